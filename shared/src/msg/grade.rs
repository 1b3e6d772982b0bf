//! The camera grader's requests and results (the paper's Experiments 1 and 2).

use super::{Pose, Reason};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// What to grade.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum GradeKind {
    /// The stamped cavity against the planned one.
    Cavity,
    /// The dropped part's pose against the planned SPP.
    Placement,
    /// Calibration: the stamp held by the arm, located near `expected` (a [`Sighting`]).
    Stamp,
    /// Calibration: the undisturbed dome and ring, located near `expected` (a [`Sighting`]).
    Jig,
    /// The part on the pick table, located over its plan's resting poses near `expected` (the
    /// pick station, world frame; a [`Sighting`] in the world frame).
    Part,
}

/// Asks the grader to grade the next camera frame against the plan `plan_request_id`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct GradeRequest {
    /// When it was asked, `CLOCK_MONOTONIC` ns (set as it is sent): the grader grades the first
    /// cloud stamped at or after it, never a frame from before the ask that waited in its
    /// buffer. 0: any frame.
    pub stamp_ns: u64,
    /// Echoed in the grade.
    pub request_id: u64,
    /// Which plan the grade compares with.
    pub plan_request_id: u64,
    /// Cavity, placement, or a calibration sighting.
    pub kind: GradeKind,
    /// Where the sighted body is believed to be, world frame (the stamp's apex frame, or the
    /// jig frame): where the grader looks, and its fit's start. Identity for grades.
    pub expected: Pose,
}

/// A grade's verdict.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct CavityGrade {
    /// The request this answers.
    pub request_id: u64,
    /// The `seq` of the cloud this was measured on (its [`CloudHeader`](super::CloudHeader)'s):
    /// a replay feeds the same frame again; 0 when no cloud was used.
    pub cloud_seq: u64,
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct PlacementGrade {
    /// The request this answers.
    pub request_id: u64,
    /// The `seq` of the cloud this was measured on (its [`CloudHeader`](super::CloudHeader)'s):
    /// a replay feeds the same frame again; 0 when no cloud was used.
    pub cloud_seq: u64,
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

/// A calibration sighting: the stamp or the jig located in one camera frame, in the camera's
/// optical frame (so that a wrong camera pose in the config does not enter it).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct Sighting {
    /// The request this answers.
    pub request_id: u64,
    /// The `seq` of the cloud this was measured on (its [`CloudHeader`](super::CloudHeader)'s):
    /// a replay feeds the same frame again; 0 when no cloud was used.
    pub cloud_seq: u64,
    /// Stamp, jig or part.
    pub kind: GradeKind,
    /// `Pass`: located; `Invalid`: not (`reason` says why: out of view, occluded, no fit).
    pub outcome: GradeOutcome,
    /// The body's pose: in the camera's optical frame for the stamp's apex frame and the jig
    /// frame (calibration does not trust the camera's pose); in the world frame for a part on
    /// the pick table (its frame, as the plan's poses are).
    pub estimated: Pose,
    /// For a part on the pick table: which of its plan's resting poses ([`TableRests`]
    /// index) it lies in; 0 otherwise.
    ///
    /// [`TableRests`]: super::TableRests
    pub rest: u32,
    /// Registration fitness of the body's model to the cloud.
    pub fitness: f64,
    /// Registration inlier RMSE, m.
    pub inlier_rmse_m: f64,
    /// Cloud points near the expected pose.
    pub points: u32,
    /// Why it is invalid; the fit's numbers otherwise.
    pub reason: Reason,
}

impl Sighting {
    /// The answer to `r` that found nothing: `Invalid`, its expected pose echoed, and why.
    pub fn invalid(r: &GradeRequest, why: &str) -> Self {
        Self {
            request_id: r.request_id,
            cloud_seq: 0,
            kind: r.kind,
            outcome: GradeOutcome::Invalid,
            estimated: r.expected,
            rest: 0,
            fitness: 0.0,
            inlier_rmse_m: 0.0,
            points: 0,
            reason: Reason::new(why),
        }
    }
}
