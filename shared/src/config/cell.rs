//! `config/cell.toml`: the physical cell (jig, stamp, gripper, camera, motion limits, I/O
//! addresses, timing). Every section and field may be left out and then takes the default
//! documented here; the defaults describe the paper's cell.

use super::{Check, ConfigError, load_toml};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Standard atmosphere, kPa: a gauge pressure below −101.325 kPa is impossible.
pub const ATMOSPHERE_KPA: f64 = 101.325;

/// The whole cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CellConfig {
    /// The soft jig.
    pub jig: JigConfig,
    /// The triangular-pyramid stamp.
    pub stamp: StampConfig,
    /// The two-finger gripper.
    pub gripper: GripperConfig,
    /// The depth camera.
    pub camera: CameraConfig,
    /// Cartesian motion limits and the control loop.
    pub motion: MotionConfig,
    /// The I/O module (Modbus TCP) and the pneumatics.
    pub io: IoConfig,
    /// Heartbeats and timeouts.
    pub timing: TimingConfig,
    /// The camera grader.
    pub grader: GraderConfig,
    /// The robot (its model in the twin, and its home pose).
    pub robot: RobotConfig,
    /// The placement planner (the paper's Section III).
    pub planner: PlannerConfig,
    /// The digital twin's models (sim only).
    pub twin: TwinConfig,
    /// The regrasp cycle: stations, speeds, dwell, timeouts and retries.
    pub supervisor: SupervisorConfig,
}

/// What the cell does when a cycle fails after its retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnCycleFailure {
    /// Log the failure and start the next part.
    Continue,
    /// Log the failure and end the run (exit non-zero).
    Stop,
}

/// The supervisor's regrasp cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Where the feeder presents a part: the origin of its frame, world frame, mm. It holds the
    /// part in its planned SPP's orientation (in sim the twin places it so, with the grasp
    /// uncertainty of `twin.release_sigma_*`).
    pub pick_station_mm: [f64; 3],
    /// Where the regrasped part is handed off: the TCP, world frame, mm.
    pub handoff_position_mm: [f64; 3],
    /// Free moves approach and leave every station this far above it, mm.
    pub clearance_mm: f64,
    /// Speed of free moves, as a fraction of the motion limits, (0, 1].
    pub free_speed: f64,
    /// Speed of the press, the descents and the release, (0, 1].
    pub contact_speed: f64,
    /// Time the dropped part is given to come to rest before it is graded, ms.
    pub settle_ms: u64,
    /// Longest wait for the planner's answer, ms.
    pub plan_timeout_ms: u64,
    /// Plans requested ahead: once a cycle has its plan, the plans of up to this many next
    /// parts are requested, so that the planner works while the cell moves (0: none).
    pub plan_lookahead: u32,
    /// Longest wait for one motion, ms.
    pub motion_timeout_ms: u64,
    /// Longest wait for a vacuum action (reset, jam), ms.
    pub vacuum_timeout_ms: u64,
    /// Longest wait for a grade, ms.
    pub grade_timeout_ms: u64,
    /// A cavity that fails its grade is reset and stamped again at most this often.
    pub max_restamps: u32,
    /// A placement that fails its grade is picked and dropped again at most this often.
    pub max_redrops: u32,
    /// What a cycle that failed after its retries does to the run.
    pub on_cycle_failure: OnCycleFailure,
    /// A motion in which more than this fraction of the 1 kHz loop's cycles missed their
    /// deadline (counted once 250 cycles have passed) is an overrun flood → safe state.
    pub max_overrun_fraction: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            pick_station_mm: [450.0, 200.0, 20.0],
            handoff_position_mm: [300.0, 200.0, 150.0],
            clearance_mm: 30.0,
            free_speed: 1.0,
            contact_speed: 0.5,
            settle_ms: 500,
            plan_timeout_ms: 60_000,
            plan_lookahead: 2,
            motion_timeout_ms: 15_000,
            vacuum_timeout_ms: 10_000,
            grade_timeout_ms: 10_000,
            max_restamps: 1,
            max_redrops: 2,
            on_cycle_failure: OnCycleFailure::Continue,
            max_overrun_fraction: 0.25,
        }
    }
}

/// The digital twin's physical parameters (sim only; the cell ignores them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwinConfig {
    /// Fraction of the imprint's local depth that springs back when the jig jams.
    pub springback_fraction: f64,
    /// Standard deviation of the jammed surface's noise, mm.
    pub surface_noise_mm: f64,
    /// Correlation length (Gaussian σ) of that noise, mm: the membrane bridges a few beads, so
    /// the surface cannot wrinkle on the scale of one grid node. 0 = independent per node.
    pub surface_noise_correlation_mm: f64,
    /// Time constant with which an unjammed membrane recovers its dome after the stamp, ms.
    pub recover_time_ms: f64,
    /// Gauge pressure above which the membrane is being reset to its dome, kPa.
    pub reset_pressure_kpa: f64,
    /// Restitution of the membrane in a drop at 1 m/s (its elasticity).
    pub restitution: f64,
    /// Winkler stiffness of the membrane over the jammed beads, kPa per mm of indentation
    /// (E/t of the 1 mm Shore-2A silicone sheet: about 60).
    pub membrane_stiffness_kpa_per_mm: f64,
    /// Grasp uncertainty at release: σ of the position, mm ...
    pub release_sigma_mm: f64,
    /// ... and of the orientation, deg.
    pub release_sigma_deg: f64,
    /// Depth noise σ = k·z² of the camera, k in mm per m² (D455-like: about 2 mm at 1 m).
    pub depth_noise_mm_per_m2: f64,
    /// Fraction of the camera's pixels dropped at random.
    pub dropout_fraction: f64,
    /// Physics time step of the drop, ms.
    pub physics_step_ms: f64,
    /// Seed of every random draw of the twin.
    pub seed: u64,
    /// Fault injection: in these cycles (from 0) the first stamping is spoiled (the jig
    /// jams before the stamp is down: a cavity of a third of the depth).
    pub fault_bad_cavity_cycles: Vec<u32>,
    /// Fault injection: in these cycles the first release slips 15 mm sideways.
    pub fault_failed_drop_cycles: Vec<u32>,
    /// Fault injection: in these cycles a leak of `fault_leak_kpa_s` opens once the jig jams.
    pub fault_leak_cycles: Vec<u32>,
    /// The injected leak, kPa/s.
    pub fault_leak_kpa_s: f64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self {
            springback_fraction: 0.03,
            surface_noise_mm: 0.2,
            surface_noise_correlation_mm: 3.0,
            recover_time_ms: 300.0,
            reset_pressure_kpa: 10.0,
            restitution: 0.1,
            membrane_stiffness_kpa_per_mm: 60.0,
            release_sigma_mm: 1.0,
            release_sigma_deg: 2.0,
            depth_noise_mm_per_m2: 2.0,
            dropout_fraction: 0.01,
            physics_step_ms: 0.2,
            seed: 7,
            fault_bad_cavity_cycles: Vec::new(),
            fault_failed_drop_cycles: Vec::new(),
            fault_leak_cycles: Vec::new(),
            fault_leak_kpa_s: 20.0,
        }
    }
}

/// The placement planner's search: weights, sampling and tolerances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The weight λ ∈ [0, 1] of the grasp count against the stability margin (paper: 0.5).
    pub lambda: f64,
    /// The torque scale ρ of the wrench space, mm; 0 = the part's largest distance from its COM.
    pub torque_scale_mm: f64,
    /// A surface point closer than this to the jig counts as a contact, mm.
    pub contact_tolerance_mm: f64,
    /// Spacing of the points sampled on the part's surface for seating, mm.
    pub surface_spacing_mm: f64,
    /// Grid spacing of the jig's surface model, mm.
    pub grid_mm: f64,
    /// Orientation candidates: the largest convex-hull faces used ...
    pub hull_faces: u32,
    /// ... each turned about its normal in this many steps ...
    pub spins: u32,
    /// ... plus this many seeded random orientations.
    pub random_orientations: u32,
    /// Antipodal grasp candidates sampled on the part.
    pub grasp_candidates: u32,
    /// Approach directions tried per grasp, evenly about the grasp axis.
    pub approach_directions: u32,
    /// The two contact normals may deviate from antiparallel by at most this, deg.
    pub antipodal_tolerance_deg: f64,
    /// Fingers stand off the part by this before closing, mm.
    pub finger_clearance_mm: f64,
    /// The tilt check: a seat is preferred when, tilted this much about any horizontal axis
    /// and let go, it settles back (the drop's pose uncertainty); 0 = off, deg.
    pub tilt_check_deg: f64,
    /// The drop check: the seat chosen at a depth is dropped this often in simulation (the
    /// twin's membrane model; the first drop exactly from the DDP, the others with the release
    /// uncertainty below) and the depth counts as landing when every drop ends within the
    /// grader's placement limits; 0 = off.
    pub drop_check_trials: u32,
    /// ... for at most this many depths, best first, until one lands.
    pub drop_check_depths: u32,
    /// The release uncertainty the check draws: position sigma, mm ...
    pub drop_check_sigma_mm: f64,
    /// ... and orientation sigma, deg.
    pub drop_check_sigma_deg: f64,
    /// Seed of every random choice, so a plan is repeatable.
    pub seed: u64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            lambda: 0.5,
            torque_scale_mm: 0.0,
            contact_tolerance_mm: 0.5,
            surface_spacing_mm: 2.0,
            grid_mm: 1.0,
            hull_faces: 6,
            spins: 4,
            random_orientations: 12,
            grasp_candidates: 48,
            approach_directions: 8,
            antipodal_tolerance_deg: 10.0,
            finger_clearance_mm: 1.0,
            tilt_check_deg: 15.0,
            drop_check_trials: 3,
            drop_check_depths: 6,
            drop_check_sigma_mm: 1.0,
            drop_check_sigma_deg: 2.0,
            seed: 1,
        }
    }
}

/// The robot arm as the cell knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The TCP's home position (the twin starts there), world frame, mm.
    pub home_position_mm: [f64; 3],
    /// The TCP's home orientation as roll, pitch, yaw (about x, y, z of the world), deg.
    pub home_rpy_deg: [f64; 3],
    /// The twin's tracking lag: a first-order time constant from setpoint to measured pose, ms.
    pub tracking_lag_ms: f64,
    /// Robot-state publication rate, Hz.
    pub state_rate_hz: f64,
    /// Gripper finger speed, mm/s.
    pub gripper_speed_mm_s: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            home_position_mm: [450.0, 0.0, 250.0],
            home_rpy_deg: [180.0, 0.0, 0.0],
            tracking_lag_ms: 5.0,
            state_rate_hz: 500.0,
            gripper_speed_mm_s: 100.0,
        }
    }
}

/// The camera grader: filters, registration and pass limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraderConfig {
    /// Voxel edge of the downsampling, mm.
    pub voxel_mm: f64,
    /// Correspondence distance of the registration, mm.
    pub max_distance_mm: f64,
    /// A cavity passes when its inlier RMSE is at most this, mm (paper: at most 4.4 mm).
    pub cavity_rmse_limit_mm: f64,
    /// ... and at least this fraction of the observed points has a correspondence.
    pub cavity_min_fitness: f64,
    /// ... and the registration moved the observed cavity at most this far onto the plan, mm.
    pub cavity_offset_limit_mm: f64,
    /// A placement passes within this position error, mm (paper: 5 mm).
    pub placement_position_mm: f64,
    /// ... and this angle error, deg (paper: 5°).
    pub placement_angle_deg: f64,
    /// A placement fit matching less than this fraction of the model's points found no part.
    pub placement_min_fitness: f64,
}

impl Default for GraderConfig {
    fn default() -> Self {
        Self {
            voxel_mm: 2.0,
            max_distance_mm: 5.0,
            cavity_rmse_limit_mm: 4.4,
            cavity_min_fitness: 0.5,
            cavity_offset_limit_mm: 3.0,
            placement_position_mm: 5.0,
            placement_angle_deg: 5.0,
            placement_min_fitness: 0.3,
        }
    }
}

/// The jig: glass beads in a silicone membrane inside a rigid ring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JigConfig {
    /// The jig frame's origin (centre of the ring's top plane) in the world frame, mm.
    pub position_mm: [f64; 3],
    /// Inner radius of the rigid ring, mm.
    pub ring_radius_mm: f64,
    /// Curvature radius of the membrane's free surface, mm (paper: about 60 mm).
    pub dome_radius_mm: f64,
    /// Thickness of the bead bed under the dome's apex, mm: no cavity may be deeper.
    pub bed_thickness_mm: f64,
    /// Friction coefficient of the silicone membrane (paper: 1.97 in sliding tests).
    pub membrane_friction: f64,
    /// Gauge pressure at or below which the jig counts as jammed, kPa (paper: about −90 kPa).
    pub jam_threshold_kpa: f64,
}

impl Default for JigConfig {
    fn default() -> Self {
        Self {
            position_mm: [450.0, 0.0, 0.0],
            ring_radius_mm: 55.0,
            dome_radius_mm: 60.0,
            bed_thickness_mm: 45.0,
            membrane_friction: 1.97,
            jam_threshold_kpa: -90.0,
        }
    }
}

/// The stamp: a triangular pyramid with filleted edges, pressed apex-first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StampConfig {
    /// Angle between any two of the pyramid's three edges at the apex, deg. 90° is the cube
    /// corner (three mutually orthogonal faces, the cube's diagonal vertical, each face at 54.7°
    /// to the horizontal); see the planner's docs for why not the paper's "45°".
    pub corner_angle_deg: f64,
    /// Fillet radius of the pyramid's edges and apex, mm.
    pub fillet_radius_mm: f64,
    /// Height of the pyramid from apex to base, mm (designed to match the jig's thickness).
    pub height_mm: f64,
    /// The smallest stamping depth the planner scans, mm.
    pub depth_min_mm: f64,
    /// The largest stamping depth the planner scans, mm.
    pub depth_max_mm: f64,
    /// The planner's depth step, mm.
    pub depth_step_mm: f64,
    /// Where the stamp waits between uses: the TCP grasps its handle there, world frame, mm.
    pub holder_position_mm: [f64; 3],
    /// Width of the stamp's handle between the gripper's fingers, mm.
    pub handle_width_mm: f64,
}

impl Default for StampConfig {
    fn default() -> Self {
        Self {
            corner_angle_deg: 90.0,
            fillet_radius_mm: 3.0,
            height_mm: 45.0,
            depth_min_mm: 8.0,
            depth_max_mm: 30.0,
            depth_step_mm: 1.0,
            holder_position_mm: [300.0, -200.0, 60.0],
            handle_width_mm: 20.0,
        }
    }
}

/// The two-finger parallel gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GripperConfig {
    /// Largest opening between the fingers, mm.
    pub stroke_mm: f64,
    /// Finger width across the grasp axis, mm.
    pub finger_width_mm: f64,
    /// Finger thickness along the grasp axis, mm.
    pub finger_thickness_mm: f64,
    /// Finger length from palm to tip, mm.
    pub finger_length_mm: f64,
    /// Palm width (along the grasp axis), mm.
    pub palm_width_mm: f64,
    /// Palm depth (across the grasp axis), mm.
    pub palm_depth_mm: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            stroke_mm: 85.0,
            finger_width_mm: 20.0,
            finger_thickness_mm: 8.0,
            finger_length_mm: 45.0,
            palm_width_mm: 110.0,
            palm_depth_mm: 40.0,
        }
    }
}

/// The depth camera (D455-like by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Depth image width, pixels (at most 848).
    pub width_px: u32,
    /// Depth image height, pixels (at most 480).
    pub height_px: u32,
    /// Focal length x, pixels.
    pub fx_px: f64,
    /// Focal length y, pixels.
    pub fy_px: f64,
    /// Principal point x, pixels.
    pub cx_px: f64,
    /// Principal point y, pixels.
    pub cy_px: f64,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// The optical centre in the world frame, mm.
    pub position_mm: [f64; 3],
    /// The point the optical axis passes through, world frame, mm.
    pub look_at_mm: [f64; 3],
    /// Nearest valid depth, mm.
    pub min_depth_mm: f64,
    /// Farthest valid depth, mm.
    pub max_depth_mm: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 848,
            height_px: 480,
            fx_px: 428.0,
            fy_px: 428.0,
            cx_px: 424.0,
            cy_px: 240.0,
            rate_hz: 30.0,
            position_mm: [450.0, -200.0, 500.0],
            look_at_mm: [450.0, 0.0, 0.0],
            min_depth_mm: 400.0,
            max_depth_mm: 6000.0,
        }
    }
}

/// Cartesian TCP limits (linear for x, y, z; angular for the rotation vector) and the loop rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Control-loop rate, Hz.
    pub rate_hz: f64,
    /// Motion-status publication rate, Hz.
    pub status_rate_hz: f64,
    /// Linear velocity limit, mm/s.
    pub max_linear_velocity_mm_s: f64,
    /// Linear acceleration limit, mm/s².
    pub max_linear_acceleration_mm_s2: f64,
    /// Linear jerk limit, mm/s³.
    pub max_linear_jerk_mm_s3: f64,
    /// Angular velocity limit, deg/s.
    pub max_angular_velocity_deg_s: f64,
    /// Angular acceleration limit, deg/s².
    pub max_angular_acceleration_deg_s2: f64,
    /// Angular jerk limit, deg/s³.
    pub max_angular_jerk_deg_s3: f64,
    /// Lower corner of the TCP's workspace box, world frame, mm.
    pub workspace_min_mm: [f64; 3],
    /// Upper corner of the TCP's workspace box, world frame, mm.
    pub workspace_max_mm: [f64; 3],
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            status_rate_hz: 50.0,
            max_linear_velocity_mm_s: 500.0,
            max_linear_acceleration_mm_s2: 2000.0,
            max_linear_jerk_mm_s3: 20000.0,
            max_angular_velocity_deg_s: 180.0,
            max_angular_acceleration_deg_s2: 720.0,
            max_angular_jerk_deg_s3: 7200.0,
            workspace_min_mm: [100.0, -400.0, -50.0],
            workspace_max_mm: [800.0, 400.0, 600.0],
        }
    }
}

/// Where a Modbus value lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegisterKind {
    /// A read-only input register (function code 4).
    Input,
    /// A holding register (function code 3).
    Holding,
}

/// The I/O module and the pneumatics it drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IoConfig {
    /// The I/O module's host (an IP address or a name).
    pub host: String,
    /// The Modbus TCP port.
    pub port: u16,
    /// The Modbus unit id.
    pub unit_id: u8,
    /// Coil address of the vacuum valve (to the pump).
    pub vacuum_valve_coil: u16,
    /// Coil address of the positive-pressure (reset) valve.
    pub reset_valve_coil: u16,
    /// Register address of the pressure sensor.
    pub pressure_register: u16,
    /// Whether the pressure sensor is an input or a holding register.
    pub pressure_register_kind: RegisterKind,
    /// Sensor scale: pressure = raw × scale + offset, kPa per count.
    pub pressure_scale_kpa_per_count: f64,
    /// Sensor offset, kPa.
    pub pressure_offset_kpa: f64,
    /// Lowest plausible reading, kPa gauge; below is a sensor fault.
    pub sensor_min_kpa: f64,
    /// Highest plausible reading, kPa gauge; above is a sensor fault.
    pub sensor_max_kpa: f64,
    /// Length of the positive-pressure reset pulse, ms.
    pub reset_pulse_ms: u64,
    /// Time the pressure must stay at or below the threshold before "jammed", ms.
    pub jam_settle_ms: u64,
    /// Time allowed to reach the threshold, ms.
    pub jam_timeout_ms: u64,
    /// Hysteresis above the threshold before a jammed jig counts as lost, kPa.
    pub jam_hysteresis_kpa: f64,
    /// Pressure rise rate that counts as a leak while jammed, kPa/s.
    pub leak_rate_kpa_s: f64,
    /// State publication rate, Hz.
    pub state_rate_hz: f64,
    /// Vent the jig when the driver exits (SIGINT/SIGTERM).
    pub vent_on_exit: bool,
    /// Timeout of one Modbus request (and of connecting), ms; keep it below
    /// `timing.heartbeat_timeout_ms` so a dead module cannot stall the driver's heartbeat.
    pub request_timeout_ms: u64,
}

impl Default for IoConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 15020,
            unit_id: 1,
            vacuum_valve_coil: 0,
            reset_valve_coil: 1,
            pressure_register: 0,
            pressure_register_kind: RegisterKind::Input,
            pressure_scale_kpa_per_count: 0.01,
            pressure_offset_kpa: -150.0,
            sensor_min_kpa: -101.325,
            sensor_max_kpa: 200.0,
            reset_pulse_ms: 500,
            jam_settle_ms: 500,
            jam_timeout_ms: 5000,
            jam_hysteresis_kpa: 5.0,
            leak_rate_kpa_s: 3.0,
            state_rate_hz: 50.0,
            vent_on_exit: true,
            request_timeout_ms: 100,
        }
    }
}

/// Liveness and timeouts shared by all processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingConfig {
    /// Every process's heartbeat period, ms.
    pub heartbeat_period_ms: u64,
    /// A critical process that has not beaten for this long counts as lost, ms.
    pub heartbeat_timeout_ms: u64,
    /// How long the supervisor waits for status reports, ms.
    pub status_timeout_ms: u64,
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self {
            heartbeat_period_ms: 50,
            heartbeat_timeout_ms: 300,
            status_timeout_ms: 3000,
        }
    }
}

impl CellConfig {
    /// Loads and validates `cell.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cfg: CellConfig = load_toml(path)?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Checks every value against its physical meaning; `file` is named in the error.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check::new(file);
        let j = &self.jig;
        c.finite_all("jig.position_mm", &j.position_mm)?;
        c.positive("jig.ring_radius_mm", j.ring_radius_mm)?;
        c.positive("jig.dome_radius_mm", j.dome_radius_mm)?;
        c.that(
            j.dome_radius_mm >= j.ring_radius_mm,
            "jig.dome_radius_mm",
            j.dome_radius_mm,
            "must be at least jig.ring_radius_mm (a dome cannot be narrower than its ring)",
        )?;
        c.positive("jig.bed_thickness_mm", j.bed_thickness_mm)?;
        c.positive("jig.membrane_friction", j.membrane_friction)?;
        c.that(
            j.jam_threshold_kpa.is_finite() && j.jam_threshold_kpa < 0.0,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "a gauge pressure below atmosphere (< 0 kPa) is needed to jam",
        )?;
        c.that(
            j.jam_threshold_kpa > -ATMOSPHERE_KPA,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "is at or below absolute vacuum (−101.325 kPa gauge) and can never be reached",
        )?;

        let s = &self.stamp;
        c.that(
            s.corner_angle_deg.is_finite()
                && s.corner_angle_deg > 20.0
                && s.corner_angle_deg < 119.0,
            "stamp.corner_angle_deg",
            s.corner_angle_deg,
            "must be in (20, 119) deg: three faces meet at an apex only below 120 deg",
        )?;
        c.that(
            s.fillet_radius_mm.is_finite() && s.fillet_radius_mm >= 0.0,
            "stamp.fillet_radius_mm",
            s.fillet_radius_mm,
            "must be a finite number ≥ 0",
        )?;
        c.positive("stamp.height_mm", s.height_mm)?;
        c.positive("stamp.depth_min_mm", s.depth_min_mm)?;
        c.positive("stamp.depth_step_mm", s.depth_step_mm)?;
        c.that(
            s.depth_max_mm.is_finite() && s.depth_max_mm > s.depth_min_mm,
            "stamp.depth_max_mm",
            s.depth_max_mm,
            "must be above stamp.depth_min_mm",
        )?;
        c.that(
            s.depth_max_mm <= s.height_mm.min(j.bed_thickness_mm),
            "stamp.depth_max_mm",
            s.depth_max_mm,
            "must not exceed the stamp's height nor the jig's bed thickness",
        )?;
        c.finite_all("stamp.holder_position_mm", &s.holder_position_mm)?;
        c.positive("stamp.handle_width_mm", s.handle_width_mm)?;
        c.that(
            s.handle_width_mm < self.gripper.stroke_mm,
            "stamp.handle_width_mm",
            s.handle_width_mm,
            "must be narrower than gripper.stroke_mm",
        )?;

        let g = &self.gripper;
        c.positive("gripper.stroke_mm", g.stroke_mm)?;
        c.positive("gripper.finger_width_mm", g.finger_width_mm)?;
        c.positive("gripper.finger_thickness_mm", g.finger_thickness_mm)?;
        c.positive("gripper.finger_length_mm", g.finger_length_mm)?;
        c.positive("gripper.palm_width_mm", g.palm_width_mm)?;
        c.positive("gripper.palm_depth_mm", g.palm_depth_mm)?;

        let cam = &self.camera;
        c.that(
            (1..=crate::DEPTH_WIDTH).contains(&cam.width_px),
            "camera.width_px",
            cam.width_px,
            "must be in 1..=848 (one D455 depth frame)",
        )?;
        c.that(
            (1..=crate::DEPTH_HEIGHT).contains(&cam.height_px),
            "camera.height_px",
            cam.height_px,
            "must be in 1..=480 (one D455 depth frame)",
        )?;
        c.positive("camera.fx_px", cam.fx_px)?;
        c.positive("camera.fy_px", cam.fy_px)?;
        c.finite("camera.cx_px", cam.cx_px)?;
        c.finite("camera.cy_px", cam.cy_px)?;
        c.positive("camera.rate_hz", cam.rate_hz)?;
        c.finite_all("camera.position_mm", &cam.position_mm)?;
        c.finite_all("camera.look_at_mm", &cam.look_at_mm)?;
        c.that(
            cam.position_mm != cam.look_at_mm,
            "camera.look_at_mm",
            format!("{:?}", cam.look_at_mm),
            "must differ from camera.position_mm",
        )?;
        c.positive("camera.min_depth_mm", cam.min_depth_mm)?;
        c.that(
            cam.max_depth_mm > cam.min_depth_mm,
            "camera.max_depth_mm",
            cam.max_depth_mm,
            "must be above camera.min_depth_mm",
        )?;

        let m = &self.motion;
        c.positive("motion.rate_hz", m.rate_hz)?;
        c.that(
            m.status_rate_hz.is_finite() && m.status_rate_hz > 0.0 && m.status_rate_hz <= m.rate_hz,
            "motion.status_rate_hz",
            m.status_rate_hz,
            "must be above 0 and at most motion.rate_hz",
        )?;
        c.positive(
            "motion.max_linear_velocity_mm_s",
            m.max_linear_velocity_mm_s,
        )?;
        c.positive(
            "motion.max_linear_acceleration_mm_s2",
            m.max_linear_acceleration_mm_s2,
        )?;
        c.positive("motion.max_linear_jerk_mm_s3", m.max_linear_jerk_mm_s3)?;
        c.positive(
            "motion.max_angular_velocity_deg_s",
            m.max_angular_velocity_deg_s,
        )?;
        c.positive(
            "motion.max_angular_acceleration_deg_s2",
            m.max_angular_acceleration_deg_s2,
        )?;
        c.positive("motion.max_angular_jerk_deg_s3", m.max_angular_jerk_deg_s3)?;
        c.finite_all("motion.workspace_min_mm", &m.workspace_min_mm)?;
        c.finite_all("motion.workspace_max_mm", &m.workspace_max_mm)?;
        for i in 0..3 {
            c.that(
                m.workspace_max_mm[i] > m.workspace_min_mm[i],
                &format!("motion.workspace_max_mm[{i}]"),
                m.workspace_max_mm[i],
                "must be above motion.workspace_min_mm on every axis",
            )?;
        }

        let io = &self.io;
        c.that(
            !io.host.trim().is_empty(),
            "io.host",
            "\"\"",
            "must name a host",
        )?;
        c.that(
            io.port != 0,
            "io.port",
            io.port,
            "must be a TCP port in 1..=65535",
        )?;
        c.that(
            io.vacuum_valve_coil != io.reset_valve_coil,
            "io.reset_valve_coil",
            io.reset_valve_coil,
            "overlaps io.vacuum_valve_coil: each valve needs its own coil",
        )?;
        c.that(
            io.pressure_scale_kpa_per_count.is_finite() && io.pressure_scale_kpa_per_count != 0.0,
            "io.pressure_scale_kpa_per_count",
            io.pressure_scale_kpa_per_count,
            "must be a finite, non-zero scale",
        )?;
        c.finite("io.pressure_offset_kpa", io.pressure_offset_kpa)?;
        c.that(
            io.sensor_min_kpa.is_finite() && io.sensor_min_kpa >= -ATMOSPHERE_KPA,
            "io.sensor_min_kpa",
            io.sensor_min_kpa,
            "must be at or above absolute vacuum (−101.325 kPa gauge)",
        )?;
        c.that(
            io.sensor_max_kpa.is_finite() && io.sensor_max_kpa > io.sensor_min_kpa,
            "io.sensor_max_kpa",
            io.sensor_max_kpa,
            "must be above io.sensor_min_kpa",
        )?;
        c.that(
            j.jam_threshold_kpa > io.sensor_min_kpa,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "lies below the sensor's range (io.sensor_min_kpa) and could never be read",
        )?;
        c.that(
            io.reset_pulse_ms > 0,
            "io.reset_pulse_ms",
            io.reset_pulse_ms,
            "must be above 0",
        )?;
        c.that(
            io.jam_timeout_ms > io.jam_settle_ms,
            "io.jam_timeout_ms",
            io.jam_timeout_ms,
            "must be longer than io.jam_settle_ms",
        )?;
        c.that(
            io.jam_hysteresis_kpa.is_finite() && io.jam_hysteresis_kpa >= 0.0,
            "io.jam_hysteresis_kpa",
            io.jam_hysteresis_kpa,
            "must be a finite number ≥ 0",
        )?;
        c.positive("io.leak_rate_kpa_s", io.leak_rate_kpa_s)?;
        c.positive("io.state_rate_hz", io.state_rate_hz)?;

        let gr = &self.grader;
        c.that(
            gr.voxel_mm.is_finite() && gr.voxel_mm >= 0.0,
            "grader.voxel_mm",
            gr.voxel_mm,
            "must be a finite number ≥ 0 (0: no downsampling)",
        )?;
        c.positive("grader.max_distance_mm", gr.max_distance_mm)?;
        c.positive("grader.cavity_rmse_limit_mm", gr.cavity_rmse_limit_mm)?;
        c.that(
            (0.0..=1.0).contains(&gr.cavity_min_fitness),
            "grader.cavity_min_fitness",
            gr.cavity_min_fitness,
            "must be in [0, 1]",
        )?;
        c.that(
            (0.0..=1.0).contains(&gr.placement_min_fitness),
            "grader.placement_min_fitness",
            gr.placement_min_fitness,
            "must be in [0, 1]",
        )?;
        c.positive("grader.cavity_offset_limit_mm", gr.cavity_offset_limit_mm)?;
        c.positive("grader.placement_position_mm", gr.placement_position_mm)?;
        c.positive("grader.placement_angle_deg", gr.placement_angle_deg)?;

        let p = &self.planner;
        c.that(
            (0.0..=1.0).contains(&p.lambda),
            "planner.lambda",
            p.lambda,
            "must be in [0, 1]",
        )?;
        c.that(
            p.torque_scale_mm.is_finite() && p.torque_scale_mm >= 0.0,
            "planner.torque_scale_mm",
            p.torque_scale_mm,
            "must be a finite number ≥ 0 (0: the part's radius about its COM)",
        )?;
        c.positive("planner.contact_tolerance_mm", p.contact_tolerance_mm)?;
        c.positive("planner.surface_spacing_mm", p.surface_spacing_mm)?;
        c.that(
            p.tilt_check_deg.is_finite() && (0.0..=45.0).contains(&p.tilt_check_deg),
            "planner.tilt_check_deg",
            p.tilt_check_deg,
            "must be in [0, 45] deg (0: off)",
        )?;
        c.that(
            p.drop_check_trials <= 20,
            "planner.drop_check_trials",
            p.drop_check_trials,
            "must be at most 20 (0: off)",
        )?;
        c.that(
            (1..=64).contains(&p.drop_check_depths),
            "planner.drop_check_depths",
            p.drop_check_depths,
            "must be in [1, 64]",
        )?;
        c.that(
            p.drop_check_sigma_mm.is_finite() && (0.0..=10.0).contains(&p.drop_check_sigma_mm),
            "planner.drop_check_sigma_mm",
            p.drop_check_sigma_mm,
            "must be in [0, 10] mm",
        )?;
        c.that(
            p.drop_check_sigma_deg.is_finite() && (0.0..=10.0).contains(&p.drop_check_sigma_deg),
            "planner.drop_check_sigma_deg",
            p.drop_check_sigma_deg,
            "must be in [0, 10] deg",
        )?;
        c.that(
            p.grid_mm.is_finite() && (0.1..=5.0).contains(&p.grid_mm),
            "planner.grid_mm",
            p.grid_mm,
            "must be in [0.1, 5] mm",
        )?;
        c.that(
            p.hull_faces + p.random_orientations > 0,
            "planner.hull_faces",
            p.hull_faces,
            "hull_faces and random_orientations must not both be 0",
        )?;
        c.that(p.spins > 0, "planner.spins", p.spins, "must be above 0")?;
        c.that(
            p.approach_directions > 0,
            "planner.approach_directions",
            p.approach_directions,
            "must be above 0",
        )?;
        c.that(
            p.antipodal_tolerance_deg.is_finite()
                && (0.0..90.0).contains(&p.antipodal_tolerance_deg),
            "planner.antipodal_tolerance_deg",
            p.antipodal_tolerance_deg,
            "must be in [0, 90) deg",
        )?;
        c.that(
            p.finger_clearance_mm.is_finite() && p.finger_clearance_mm >= 0.0,
            "planner.finger_clearance_mm",
            p.finger_clearance_mm,
            "must be a finite number ≥ 0",
        )?;

        let tw = &self.twin;
        c.that(
            (0.0..0.5).contains(&tw.springback_fraction),
            "twin.springback_fraction",
            tw.springback_fraction,
            "must be in [0, 0.5)",
        )?;
        for (field, v) in [
            ("twin.surface_noise_mm", tw.surface_noise_mm),
            (
                "twin.surface_noise_correlation_mm",
                tw.surface_noise_correlation_mm,
            ),
            ("twin.release_sigma_mm", tw.release_sigma_mm),
            ("twin.release_sigma_deg", tw.release_sigma_deg),
            ("twin.depth_noise_mm_per_m2", tw.depth_noise_mm_per_m2),
        ] {
            c.that(
                v.is_finite() && v >= 0.0,
                field,
                v,
                "must be a finite number ≥ 0",
            )?;
        }
        c.positive("twin.recover_time_ms", tw.recover_time_ms)?;
        c.positive(
            "twin.membrane_stiffness_kpa_per_mm",
            tw.membrane_stiffness_kpa_per_mm,
        )?;
        c.positive("twin.reset_pressure_kpa", tw.reset_pressure_kpa)?;
        c.that(
            (0.0..=1.0).contains(&tw.restitution),
            "twin.restitution",
            tw.restitution,
            "must be in [0, 1]",
        )?;
        c.that(
            (0.0..0.9).contains(&tw.dropout_fraction),
            "twin.dropout_fraction",
            tw.dropout_fraction,
            "must be in [0, 0.9)",
        )?;
        c.that(
            tw.physics_step_ms.is_finite() && (0.01..=0.5).contains(&tw.physics_step_ms),
            "twin.physics_step_ms",
            tw.physics_step_ms,
            "must be in [0.01, 0.5] ms (the membrane contact is stiff)",
        )?;
        c.positive("twin.fault_leak_kpa_s", tw.fault_leak_kpa_s)?;

        let sv = &self.supervisor;
        for (field, v) in [
            ("supervisor.pick_station_mm", &sv.pick_station_mm),
            ("supervisor.handoff_position_mm", &sv.handoff_position_mm),
        ] {
            c.finite_all(field, v)?;
            for (i, x) in v.iter().enumerate() {
                c.that(
                    (m.workspace_min_mm[i]..=m.workspace_max_mm[i]).contains(x),
                    &format!("{field}[{i}]"),
                    *x,
                    "must lie inside the motion workspace",
                )?;
            }
        }
        c.positive("supervisor.clearance_mm", sv.clearance_mm)?;
        c.that(
            sv.max_overrun_fraction > 0.0 && sv.max_overrun_fraction <= 1.0,
            "supervisor.max_overrun_fraction",
            sv.max_overrun_fraction,
            "must be a fraction in (0, 1]",
        )?;
        for (field, v) in [
            ("supervisor.free_speed", sv.free_speed),
            ("supervisor.contact_speed", sv.contact_speed),
        ] {
            c.that(
                v.is_finite() && v > 0.0 && v <= 1.0,
                field,
                v,
                "must be a fraction of the motion limits in (0, 1]",
            )?;
        }
        c.that(
            sv.plan_lookahead <= 4,
            "supervisor.plan_lookahead",
            sv.plan_lookahead,
            "must be at most 4 (the plans in flight must fit the plan topic's buffer)",
        )?;
        for (field, v) in [
            ("supervisor.plan_timeout_ms", sv.plan_timeout_ms),
            ("supervisor.motion_timeout_ms", sv.motion_timeout_ms),
            ("supervisor.vacuum_timeout_ms", sv.vacuum_timeout_ms),
            ("supervisor.grade_timeout_ms", sv.grade_timeout_ms),
        ] {
            c.that(v > 0, field, v, "must be above 0")?;
        }

        let r = &self.robot;
        c.finite_all("robot.home_position_mm", &r.home_position_mm)?;
        c.finite_all("robot.home_rpy_deg", &r.home_rpy_deg)?;
        for i in 0..3 {
            c.that(
                (m.workspace_min_mm[i]..=m.workspace_max_mm[i]).contains(&r.home_position_mm[i]),
                &format!("robot.home_position_mm[{i}]"),
                r.home_position_mm[i],
                "must lie inside the motion workspace",
            )?;
        }
        c.positive("robot.tracking_lag_ms", r.tracking_lag_ms)?;
        c.positive("robot.state_rate_hz", r.state_rate_hz)?;
        c.positive("robot.gripper_speed_mm_s", r.gripper_speed_mm_s)?;

        let t = &self.timing;
        c.that(
            t.heartbeat_period_ms > 0,
            "timing.heartbeat_period_ms",
            t.heartbeat_period_ms,
            "must be above 0",
        )?;
        c.that(
            t.heartbeat_timeout_ms > t.heartbeat_period_ms,
            "timing.heartbeat_timeout_ms",
            t.heartbeat_timeout_ms,
            "must be longer than timing.heartbeat_period_ms",
        )?;
        c.that(
            t.status_timeout_ms > 0,
            "timing.status_timeout_ms",
            t.status_timeout_ms,
            "must be above 0",
        )?;
        c.that(
            io.request_timeout_ms > 0 && io.request_timeout_ms < self.timing.heartbeat_timeout_ms,
            "io.request_timeout_ms",
            io.request_timeout_ms,
            "must be above 0 and below timing.heartbeat_timeout_ms",
        )?;
        Ok(())
    }
}
