//! The supervisor's published state and the E-stop event.

use super::{PartId, Reason};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// The states of the regrasp cycle (see ARCHITECTURE.md for the transitions).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum CellState {
    /// Waiting for the services' first heartbeats.
    Startup,
    /// Asking every service for its status (the foundation's round trip).
    StatusRoundTrip,
    /// Between cycles.
    Idle,
    /// Waiting for the planner.
    RequestPlan,
    /// Positive-pressure reset of the membrane.
    ResetMembrane,
    /// Picking the stamp from its holder.
    PickStamp,
    /// Pressing the stamp to D* along C_f.
    Press,
    /// Evacuating the jig while the stamp holds.
    Jam,
    /// Retracting and returning the stamp.
    RetractStamp,
    /// Grading the cavity.
    GradeCavity,
    /// Picking the part.
    PickPart,
    /// Moving to the DDP.
    MoveToDdp,
    /// Opening the gripper.
    Release,
    /// Grading the placement.
    GradePlacement,
    /// Regrasping with the planned grasp.
    Regrasp,
    /// Handing the part off.
    HandOff,
    /// The run ended normally.
    Done,
    /// Safe state: motion stopped, jig kept; only reset/abort are accepted.
    Safe,
    /// Calibration: the camera looks at the undisturbed dome and ring.
    LocateJig,
    /// Calibration: the arm shows the held stamp to the camera, view after view.
    ShowStamp,
    /// Calibration: the stamp goes back to its holder.
    ReturnStamp,
    /// Locating the part on the pick table (`supervisor.pick_from = "table"`).
    LocatePart,
    /// The feeder presents the part again (a flexible feeder shakes it into another rest):
    /// it was not found, or lay where no pick takes it to the DDP (`supervisor.max_refeeds`).
    Refeed,
}

/// Published on every transition.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct SupervisorState {
    /// Transition time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// The state entered.
    pub state: CellState,
    /// The cycle number, from 0.
    pub cycle: u32,
    /// The part of this cycle.
    pub part: PartId,
    /// Retry count in this state.
    pub attempt: u32,
    /// Why the transition happened (always set for `Safe`).
    pub reason: Reason,
}

/// An emergency stop from any source. Engaged → the supervisor enters the safe state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct EStop {
    /// Event time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// True when engaged, false when released.
    pub engaged: bool,
    /// Who pressed it.
    pub source: Reason,
}
