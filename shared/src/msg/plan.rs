//! The planner's request and answer: the cavity plan (D*, C_f, SPP, DDP, the regrasp).

use super::{PartId, Pose, Reason};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// Asks the planner for a cavity plan for one part.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct PlanRequest {
    /// Echoed in the plan.
    pub request_id: u64,
    /// The part's catalog id.
    pub part: PartId,
    /// The weight λ ∈ [0, 1] between grasp count and stability margin; NaN = configured default.
    pub lambda: f64,
    /// Asked ahead of need (a later part's plan, while the cell moves): planned on one thread,
    /// so that the control loop and the twin keep a core. Otherwise on up to two.
    pub ahead: bool,
}

/// Which test accepted the stable placement pose (the paper's two-stage criterion).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum StabilityTest {
    /// The gravity wrench lies inside the Ferrari–Canny wrench space.
    Wrench,
    /// Fallback: the COM's vertical projection lies inside the support polygon.
    Polygon,
    /// No test accepted the pose (the plan failed).
    None,
}

/// A two-finger grasp: the TCP pose that closes on the part, and the opening.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct Grasp {
    /// The TCP pose at closing, in the frame it names.
    pub tcp: Pose,
    /// Finger opening before closing, m.
    pub width_m: f64,
}

/// The most resting poses on the pick table a plan carries (the most stable first).
pub const MAX_TABLE_RESTS: usize = 8;

/// A resting pose of the part on the flat pick table, and how the cell picks it from there.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct TableRest {
    /// The rest: the part frame's rotation to the table frame at one yaw (any turn about the
    /// vertical is the same rest), wxyz.
    pub rotation_wxyz: [f64; 4],
    /// How far the part must tilt to leave it, rad (the larger, the more often a part comes
    /// to rest in it).
    pub tipping_rad: f64,
    /// A pick grasp exists whose transfer to the DDP is free; `pick` is it.
    pub pickable: bool,
    /// The TCP at closing in the part frame (frame `Part`), and the opening; zero width when
    /// not `pickable`.
    pub pick: Grasp,
    /// Why it is not pickable (lying upside down to its DDP, no grasp clear of the table);
    /// empty when it is.
    pub reason: Reason,
}

impl TableRest {
    /// An empty row.
    pub const NONE: Self = Self {
        rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        tipping_rad: 0.0,
        pickable: false,
        pick: Grasp {
            tcp: Pose::identity(super::FrameId::Part),
            width_m: 0.0,
        },
        reason: Reason::empty(),
    };
}

/// The part's resting poses on the pick table (`supervisor.pick_from = "table"`; none
/// otherwise).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct TableRests {
    /// How many of `rests` are filled.
    pub count: u32,
    /// The rests, the most stable first.
    pub rests: [TableRest; MAX_TABLE_RESTS],
}

impl TableRests {
    /// No rests: the part is presented by a fixture, not on the table.
    pub const NONE: Self = Self {
        count: 0,
        rests: [TableRest::NONE; MAX_TABLE_RESTS],
    };

    /// The filled rows.
    pub fn filled(&self) -> &[TableRest] {
        &self.rests[..(self.count as usize).min(MAX_TABLE_RESTS)]
    }
}

/// The planner's answer for one part: where and how deep to stamp, where to drop, how to regrasp.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct CavityPlan {
    /// The request this answers.
    pub request_id: u64,
    /// The part.
    pub part: PartId,
    /// False when no depth in the scanned range gave a stable pose; `reason` says why.
    pub ok: bool,
    /// Why the plan failed; empty when `ok`.
    pub reason: Reason,
    /// The optimal stamping depth D*, m.
    pub d_star_m: f64,
    /// The weight λ used.
    pub lambda: f64,
    /// Which test accepted the SPP.
    pub accepted_by: StabilityTest,
    /// The stability margin M(D*) (wrench-space units for `Wrench`, m for `Polygon`).
    pub margin: f64,
    /// N_g(D*): grasps with at least one collision-free approach.
    pub n_grasps: u32,
    /// The drop height (2 × the cavity's maximum depth), m.
    pub drop_height_m: f64,
    /// C_f, the cavity frame at the stamp's apex, in the jig frame.
    pub cavity_frame: Pose,
    /// The stable placement pose of the part, in the jig frame.
    pub spp: Pose,
    /// The deterministic dropping pose (SPP raised by the drop height), in the jig frame.
    pub ddp: Pose,
    /// The grasp that regrasps the placed part, in the jig frame.
    pub regrasp: Grasp,
    /// Its resting poses on the pick table, each with its pick grasp.
    pub table: TableRests,
}
