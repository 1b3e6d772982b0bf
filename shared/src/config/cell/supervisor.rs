//! `[supervisor]`: the regrasp cycle's stations, speeds, timeouts and retries.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// What the cell does when a cycle fails after its retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnCycleFailure {
    /// Log the failure and start the next part.
    Continue,
    /// Log the failure and end the run (exit non-zero).
    Stop,
}

/// Where the regrasp grasps a placed part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegraspAt {
    /// Where the placement grade saw the part: the planned grasp, in the part's frame, moved
    /// with the part's measured pose (within the grader's placement limits of the SPP).
    Seen,
    /// At the planned regrasp, trusting the jig alone (the paper's open loop).
    Plan,
}

/// How a part arrives at the pick station.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PickFrom {
    /// A fixture holds it in its planned SPP's orientation with its frame at
    /// `pick_station_mm`: the cell picks it with the regrasp's grasp, without looking.
    Fixture,
    /// It lies on the table (the jig frame's plane z = 0) near `pick_station_mm`'s x, y, in one
    /// of its resting poses at any yaw: the camera locates it (`LocatePart`) and the cell picks
    /// it with the plan's pick grasp for that rest, or fails the cycle saying why.
    Table,
}

impl PickFrom {
    /// Both, as the config and the launcher's `--pick-from` spell them.
    pub const ALL: [PickFrom; 2] = [PickFrom::Fixture, PickFrom::Table];

    /// Its name in the config (`pick_from = "table"`).
    pub fn name(self) -> &'static str {
        match self {
            PickFrom::Fixture => "fixture",
            PickFrom::Table => "table",
        }
    }
}

/// The supervisor's regrasp cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Where the feeder presents a part: the origin of its frame, world frame, mm. It holds the
    /// part in its planned SPP's orientation (in sim the twin places it so, with the grasp
    /// uncertainty of `twin.release_sigma_*`).
    pub pick_station_mm: [f64; 3],
    /// How a part is presented: `fixture` (SPP-oriented, picked blind) or `table` (in a resting
    /// pose, located by the camera).
    pub pick_from: PickFrom,
    /// With `pick_from = "table"`: how far from the station's x, y the part may lie, beyond
    /// twice its own size (a part that tips over as it lands moves by up to its size), mm:
    /// what the camera's search covers.
    pub pick_search_mm: f64,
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
    /// Longest wait for the planner's answer, ms. A hang detector, not a deadline: a dead planner
    /// is known from its heartbeat within `timing.heartbeat_timeout_ms`, and a plan that takes
    /// several times its usual seconds on a loaded PC is no failure.
    pub plan_timeout_ms: u64,
    /// Plans requested ahead: once a cycle has its plan, the plans of up to this many next
    /// parts are requested, so that the planner works while the cell moves (0: none).
    pub plan_lookahead: u32,
    /// Longest wait for one motion, ms.
    pub motion_timeout_ms: u64,
    /// Longest wait for a vacuum action (reset, jam), ms.
    pub vacuum_timeout_ms: u64,
    /// Longest wait for a grade, ms (a hang detector, as `plan_timeout_ms`).
    pub grade_timeout_ms: u64,
    /// A cavity that fails its grade is reset and stamped again at most this often.
    pub max_restamps: u32,
    /// A placement that fails its grade is picked and dropped again at most this often.
    pub max_redrops: u32,
    /// ... and only when the grade's fit of the part matches at least this fraction of its
    /// visible model: a poorer fit (ICP from the SPP caught on a part lying far off it) is no
    /// pose to pick by, and the fingers would close on nothing.
    pub repick_min_fitness: f64,
    /// With `pick_from = "table"`: a part the camera does not find, or finds in a rest no pick
    /// takes to the DDP, is presented again by the feeder at most this often (0: the cycle
    /// fails at once).
    pub max_refeeds: u32,
    /// How long the feeder takes to present a part again, ms: a flexible feeder's shake and
    /// settle (the part is then given `settle_ms` and looked for again).
    pub refeed_ms: u64,
    /// Where the regrasp grasps the placed part: `seen` (the placement grade's pose) or `plan`.
    /// Why `seen` by default: a passing placement may lie up to `grader.placement_position_mm`
    /// off its SPP, and a grasp on a 4 mm flange planned at the SPP closes beside it.
    pub regrasp_at: RegraspAt,
    /// What a cycle that failed after its retries does to the run.
    pub on_cycle_failure: OnCycleFailure,
    /// More than this fraction of the control loop's last second of cycles late (each late
    /// cycle counted once, however many deadlines it missed), while a motion runs, is an
    /// overrun flood → safe state.
    pub max_overrun_fraction: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            pick_station_mm: [450.0, 200.0, 20.0],
            pick_from: PickFrom::Fixture,
            pick_search_mm: 20.0,
            handoff_position_mm: [300.0, 200.0, 150.0],
            clearance_mm: 30.0,
            free_speed: 1.0,
            contact_speed: 0.5,
            settle_ms: 500,
            plan_timeout_ms: 180_000,
            plan_lookahead: 2,
            motion_timeout_ms: 15_000,
            vacuum_timeout_ms: 10_000,
            grade_timeout_ms: 30_000,
            max_restamps: 1,
            max_redrops: 2,
            repick_min_fitness: 0.6,
            max_refeeds: 3,
            refeed_ms: 1500,
            regrasp_at: RegraspAt::Seen,
            on_cycle_failure: OnCycleFailure::Continue,
            max_overrun_fraction: 0.25,
        }
    }
}

impl SupervisorConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let sv = self;
        let m = &cell.motion;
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
        c.positive("supervisor.pick_search_mm", sv.pick_search_mm)?;
        if sv.pick_from == PickFrom::Table {
            let station = sv.pick_station_mm;
            let jig = cell.jig.position_mm;
            let off = ((station[0] - jig[0]).powi(2) + (station[1] - jig[1]).powi(2)).sqrt();
            c.that(
                off > cell.jig.ring_radius_mm + 2.0 * sv.pick_search_mm,
                "supervisor.pick_station_mm",
                format!("{station:?}"),
                "with pick_from = \"table\" must lie on the table beside the jig (its x, y more \
                 than ring_radius_mm + 2 × pick_search_mm from the jig's centre)",
            )?;
            // The camera that grades the cavity locates the part too: the station, on the
            // table, must be in its view with room for the search around it.
            let cam = &cell.camera;
            let on_table = nalgebra::Point3::new(station[0], station[1], jig[2]) * 1e-3;
            let at = cam.optical_frame().inverse() * on_table;
            let margin = 40.0;
            let seen = at.z > 0.0 && {
                let (u, v) = (
                    cam.fx_px * at.x / at.z + cam.cx_px,
                    cam.fy_px * at.y / at.z + cam.cy_px,
                );
                (margin..f64::from(cam.width_px) - margin).contains(&u)
                    && (margin..f64::from(cam.height_px) - margin).contains(&v)
            };
            c.that(
                seen,
                "supervisor.pick_station_mm",
                format!("{station:?}"),
                "with pick_from = \"table\" must be in the camera's view, 40 px inside its image \
                 (the camera at [camera] position_mm looking at look_at_mm locates the part there)",
            )?;
        }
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
        c.that(
            (1..=60_000).contains(&sv.refeed_ms),
            "supervisor.refeed_ms",
            sv.refeed_ms,
            "must be in [1, 60000] ms (a feeder's shake and settle)",
        )?;
        c.that(
            (0.0..=1.0).contains(&sv.repick_min_fitness),
            "supervisor.repick_min_fitness",
            sv.repick_min_fitness,
            "must be in [0, 1] (a fraction of the part's visible model)",
        )?;
        c.that(
            sv.max_refeeds <= 20,
            "supervisor.max_refeeds",
            sv.max_refeeds,
            "must be at most 20 (a part twenty shakes do not present is not coming)",
        )?;
        Ok(())
    }
}
