//! The camera grader's requests and results (the paper's Experiments 1 and 2).

use super::{Pose, Reason};
use iceoryx2::prelude::ZeroCopySend;

/// What to grade.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub enum GradeKind {
    /// The stamped cavity against the planned one.
    Cavity,
    /// The dropped part's pose against the planned SPP.
    Placement,
}

/// Asks the grader to grade the next camera frame against the plan `plan_request_id`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct GradeRequest {
    /// Echoed in the grade.
    pub request_id: u64,
    /// Which plan the grade compares with.
    pub plan_request_id: u64,
    /// Cavity or placement.
    pub kind: GradeKind,
}

/// A grade's verdict.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub enum GradeOutcome {
    /// Within the configured limits.
    Pass,
    /// Measured, but outside the limits.
    Fail,
    /// Not measurable (empty or degenerate crop, no plan); `reason` says why. Never a number.
    Invalid,
}

/// The cavity grade: the observed cavity registered to the planned surface.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct CavityGrade {
    /// The request this answers.
    pub request_id: u64,
    /// The verdict.
    pub outcome: GradeOutcome,
    /// The registration: the observed cloud onto the planned surface, jig frame.
    pub transformation: Pose,
    /// Open3D's fitness: correspondences / source points.
    pub fitness: f64,
    /// Open3D's inlier_rmse: RMS distance over the correspondences, m.
    pub inlier_rmse_m: f64,
    /// Number of correspondences within the max distance.
    pub correspondences: u32,
    /// The pass limit on `inlier_rmse_m`, m.
    pub limit_m: f64,
    /// Why it failed or is invalid; empty on pass.
    pub reason: Reason,
}

/// The placement grade: the dropped part's estimated pose against the planned SPP.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct PlacementGrade {
    /// The request this answers.
    pub request_id: u64,
    /// The verdict.
    pub outcome: GradeOutcome,
    /// The part's estimated pose, jig frame.
    pub estimated: Pose,
    /// The planned SPP it is compared with, jig frame.
    pub planned: Pose,
    /// Distance between the two positions, m.
    pub position_error_m: f64,
    /// Angle of the relative rotation, rad.
    pub angle_error_rad: f64,
    /// Registration fitness of the model to the scene.
    pub fitness: f64,
    /// Registration inlier RMSE, m.
    pub inlier_rmse_m: f64,
    /// Why it failed or is invalid; empty on pass.
    pub reason: Reason,
}
