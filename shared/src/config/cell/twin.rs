//! `[twin]`: the digital twin's physical parameters and fault injection (sim only).

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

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
    /// With `supervisor.pick_from = "table"`: the feeder drops the part from a random
    /// orientation with its x and y uniform within this of the station, mm.
    pub feeder_spread_mm: f64,
    /// The part slips in the fingers as they close, on every grasp (the pick and the regrasp):
    /// σ of the slip's displacement in a random direction, mm ...
    pub grip_slip_mm: f64,
    /// ... and of its rotation about a random axis, deg.
    pub grip_slip_deg: f64,
    /// Depth noise σ = k·z² of the camera, k in mm per m² (D455-like: about 2 mm at 1 m).
    pub depth_noise_mm_per_m2: f64,
    /// Fraction of the camera's pixels dropped at random.
    pub dropout_fraction: f64,
    /// Physics time step of the drop, ms.
    pub physics_step_ms: f64,
    /// The jig's shake in the vibration what-ifs (`campaign --what-if vibration` and
    /// `vibration-recovery`): its peak acceleration at 40 Hz in a random direction, m/s².
    pub vibration_m_s2: f64,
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
    /// Fault injection: in these cycles the I/O module answers nothing for `fault_io_stall_ms`
    /// once the jig jams (a frozen module; its valves hold).
    pub fault_io_stall_cycles: Vec<u32>,
    /// The injected stall, ms.
    pub fault_io_stall_ms: u64,
    /// Fault injection: in these cycles the I/O module turns its outputs off once the jig jams
    /// (it rebooted without dropping the connection: the vacuum valve vents).
    pub fault_io_reset_cycles: Vec<u32>,
    /// Fault injection: in these cycles the robot controller protective-stops as the stamp
    /// goes down (the supervisor in `Press`, the stamp held).
    pub fault_protective_stop_cycles: Vec<u32>,
    /// Fault injection: in these cycles the robot's emergency stop is pressed at the same moment.
    pub fault_estop_cycles: Vec<u32>,
    /// Fault injection: in these cycles the controller drops its RTDE connections then.
    pub fault_rtde_drop_cycles: Vec<u32>,
    /// Fault injection: in these cycles the controller sends no RTDE data package for
    /// `fault_rtde_stall_ms` then.
    pub fault_rtde_stall_cycles: Vec<u32>,
    /// The injected controller stall, ms.
    pub fault_rtde_stall_ms: u64,
    /// The cell as it really is, unknown to the services: the camera's optical centre sits this
    /// far from `[camera] position_mm`, world frame, mm (what a calibration has to find) ...
    pub camera_position_error_mm: [f64; 3],
    /// ... and the camera is turned about it by this rotation vector, world frame, deg.
    pub camera_rotation_error_deg: [f64; 3],
    /// The jig sits this far from `jig.position_mm`, world frame, mm.
    pub jig_position_error_mm: [f64; 3],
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
            feeder_spread_mm: 10.0,
            release_sigma_deg: 2.0,
            grip_slip_mm: 0.2,
            grip_slip_deg: 0.5,
            depth_noise_mm_per_m2: 2.0,
            dropout_fraction: 0.01,
            physics_step_ms: 0.2,
            vibration_m_s2: 3.0,
            seed: 7,
            fault_bad_cavity_cycles: Vec::new(),
            fault_failed_drop_cycles: Vec::new(),
            fault_leak_cycles: Vec::new(),
            fault_leak_kpa_s: 20.0,
            fault_io_stall_cycles: Vec::new(),
            fault_io_stall_ms: 150,
            fault_io_reset_cycles: Vec::new(),
            fault_protective_stop_cycles: Vec::new(),
            fault_estop_cycles: Vec::new(),
            fault_rtde_drop_cycles: Vec::new(),
            fault_rtde_stall_cycles: Vec::new(),
            fault_rtde_stall_ms: 100,
            camera_position_error_mm: [0.0; 3],
            camera_rotation_error_deg: [0.0; 3],
            jig_position_error_mm: [0.0; 3],
        }
    }
}

impl TwinConfig {
    /// The camera's true optical frame in the world: `[camera]`'s, moved by the configured
    /// errors (turned about its optical centre).
    pub fn true_camera_frame(&self, camera: &super::CameraConfig) -> nalgebra::Isometry3<f64> {
        use nalgebra::{Translation3, UnitQuaternion, Vector3};
        let believed = camera.optical_frame();
        let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
        let turn =
            UnitQuaternion::from_scaled_axis(v(self.camera_rotation_error_deg) * 1f64.to_radians());
        nalgebra::Isometry3::from_parts(
            Translation3::from(
                believed.translation.vector + v(self.camera_position_error_mm) * 1e-3,
            ),
            turn * believed.rotation,
        )
    }

    /// The jig's true position in the world, m.
    pub fn true_jig_position_m(&self, jig: &super::JigConfig) -> [f64; 3] {
        std::array::from_fn(|i| (jig.position_mm[i] + self.jig_position_error_mm[i]) * 1e-3)
    }

    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let tw = self;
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
            ("twin.feeder_spread_mm", tw.feeder_spread_mm),
            ("twin.depth_noise_mm_per_m2", tw.depth_noise_mm_per_m2),
        ] {
            c.that(
                v.is_finite() && v >= 0.0,
                field,
                v,
                "must be a finite number ≥ 0",
            )?;
        }
        for (field, v, max) in [
            ("twin.grip_slip_mm", tw.grip_slip_mm, 10.0),
            ("twin.grip_slip_deg", tw.grip_slip_deg, 20.0),
        ] {
            c.that(
                v.is_finite() && (0.0..=max).contains(&v),
                field,
                v,
                &format!("must be in [0, {max}] (a slip beyond it is a dropped part)"),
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
        c.that(
            tw.vibration_m_s2.is_finite() && (0.0..=50.0).contains(&tw.vibration_m_s2),
            "twin.vibration_m_s2",
            tw.vibration_m_s2,
            "must be in [0, 50] m/s² (5 g)",
        )?;
        c.positive("twin.fault_leak_kpa_s", tw.fault_leak_kpa_s)?;
        c.that(
            (1..=10_000).contains(&tw.fault_io_stall_ms),
            "twin.fault_io_stall_ms",
            tw.fault_io_stall_ms,
            "must be in 1..=10000 ms",
        )?;
        c.that(
            (1..=10_000).contains(&tw.fault_rtde_stall_ms),
            "twin.fault_rtde_stall_ms",
            tw.fault_rtde_stall_ms,
            "must be in 1..=10000 ms",
        )?;
        let norm = |v: &[f64; 3]| v.iter().map(|c| c * c).sum::<f64>().sqrt();
        for (field, v, max, unit) in [
            (
                "twin.camera_position_error_mm",
                &tw.camera_position_error_mm,
                100.0,
                "mm",
            ),
            (
                "twin.camera_rotation_error_deg",
                &tw.camera_rotation_error_deg,
                20.0,
                "deg",
            ),
            (
                "twin.jig_position_error_mm",
                &tw.jig_position_error_mm,
                50.0,
                "mm",
            ),
        ] {
            c.finite_all(field, v)?;
            c.that(
                norm(v) <= max,
                field,
                format!("{v:?}"),
                &format!("must be at most {max} {unit} long (an error a calibration finds, not a different cell)"),
            )?;
        }
        Ok(())
    }
}
