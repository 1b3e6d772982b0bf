//! Motion commands from the supervisor to the trajectory generator, and its status.

use super::{Holding, Pose, Reason};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// What the gripper does with a setpoint.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum GripperAction {
    /// Keep the current state.
    Keep,
    /// Open to `width_m`.
    Open,
    /// Close (on the part or the stamp).
    Close,
}

/// A gripper command that travels with a motion or a setpoint.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct GripperCommand {
    /// Open, close or keep.
    pub action: GripperAction,
    /// Opening for `Open`, m.
    pub width_m: f64,
    /// For `Close`: what the fingers close on. A gripper reports only that its fingers stopped
    /// on an object; the robot bridge reports this as held then. `Nothing` otherwise.
    pub grasp: Holding,
}

impl GripperCommand {
    /// Keep the fingers as they are.
    pub const KEEP: Self = Self {
        action: GripperAction::Keep,
        width_m: 0.0,
        grasp: Holding::Nothing,
    };

    /// Open to `width_m`.
    pub const fn open(width_m: f64) -> Self {
        Self {
            action: GripperAction::Open,
            width_m,
            grasp: Holding::Nothing,
        }
    }

    /// Close on `what`.
    pub const fn close(what: Holding) -> Self {
        Self {
            action: GripperAction::Close,
            width_m: 0.0,
            grasp: what,
        }
    }
}

/// The regrasp move a command belongs to (for status, logs and per-segment limits).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum Segment {
    /// Free move above the target.
    Approach,
    /// Press the stamp into the membrane along C_f.
    Press,
    /// Hold the stamp at depth while the jig jams.
    Hold,
    /// Pull the stamp out of the jammed cavity.
    Retract,
    /// Move between stations.
    Transfer,
    /// Move above the DDP.
    PreDrop,
    /// Descend to the release height (the DDP).
    Release,
}

/// What a motion command asks for.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum MotionKind {
    /// Move the TCP to `target` (re-targets from the current state when a motion is running).
    MoveTo,
    /// Jerk-limited stop from the current state.
    Stop,
}

/// A motion command from the supervisor.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct MotionCommand {
    /// Unique per command; the status names it.
    pub command_id: u64,
    /// Move or stop.
    pub kind: MotionKind,
    /// The regrasp move this is.
    pub segment: Segment,
    /// Target TCP pose, in the world frame.
    pub target: Pose,
    /// The gripper command applied when the target is reached.
    pub gripper: GripperCommand,
    /// Scales the configured velocity limits, in (0, 1].
    pub velocity_scale: f64,
}

/// Where the current motion is.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum MotionState {
    /// No command yet.
    Idle,
    /// Moving towards the target.
    Moving,
    /// Reached the target (and applied the gripper command).
    Done,
    /// Stopped without reaching it; `reason` says why.
    Failed,
}

/// The control loop's counters (trajgen's 1 kHz loop): its report at exit, and in every
/// motion status since it started; the supervisor judges a flood on their differences.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize,
)]
pub struct LoopCount {
    /// Deadlines missed (cycles that started a full period or more late).
    pub overruns: u64,
    /// Cycles that ran past their deadline, each counted once however many deadlines it
    /// missed: a loop that cannot keep up raises this with `overruns`; one stall of the whole
    /// machine raises `overruns` by its length and this by one. The late fraction is
    /// `late_cycles / cycles`.
    pub late_cycles: u64,
    /// Cycles run.
    pub cycles: u64,
}

impl LoopCount {
    /// The counts since `earlier`.
    pub fn since(&self, earlier: &Self) -> Self {
        Self {
            overruns: self.overruns.saturating_sub(earlier.overruns),
            late_cycles: self.late_cycles.saturating_sub(earlier.late_cycles),
            cycles: self.cycles.saturating_sub(earlier.cycles),
        }
    }
}

/// Published by the trajectory generator at its status rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct MotionStatus {
    /// The command this reports on.
    pub command_id: u64,
    /// Its state.
    pub state: MotionState,
    /// Fraction of the trajectory's duration elapsed, 0..=1.
    pub progress: f64,
    /// Time left to the target, s.
    pub time_left_s: f64,
    /// The control loop's counters since trajgen started.
    pub control: LoopCount,
    /// Why it failed; empty otherwise.
    pub reason: Reason,
    /// Send time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
}
