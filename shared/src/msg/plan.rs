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
}
