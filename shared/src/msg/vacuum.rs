//! The jig's pneumatics: commands to the vacuum driver and its state.

use super::Reason;
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// What the supervisor asks of the jig.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum VacuumAction {
    /// Positive-pressure pulse of the configured length, then vent: restores the membrane's dome.
    Reset,
    /// Evacuate to the jamming threshold and hold it for the settle time: the jig turns rigid.
    Jam,
    /// Vent to atmosphere: the jig turns soft.
    Release,
    /// Keep the valves as they are.
    Hold,
}

/// A command to the vacuum driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct VacuumCommand {
    /// Unique per command; the state names the last one accepted.
    pub command_id: u64,
    /// The action.
    pub action: VacuumAction,
}

/// The driver's phase.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum VacuumPhase {
    /// Both valves closed, the jig at atmosphere.
    Vented,
    /// Positive-pressure pulse running.
    Resetting,
    /// Pump valve open, pressure falling towards the threshold.
    Evacuating,
    /// At or below the threshold, waiting out the settle time.
    Settling,
    /// Jammed: at or below the threshold for the settle time.
    Jammed,
    /// A fault; `fault` and `reason` say which. Only a new command leaves it.
    Fault,
}

/// Which supervision check fired.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum VacuumFault {
    /// No fault.
    None,
    /// The threshold was not reached in the configured time.
    ThresholdTimeout,
    /// Pressure rose faster than the configured rate while jammed.
    Leak,
    /// The sensor reading is outside its valid range.
    SensorOutOfRange,
    /// The I/O module does not answer.
    ConnectionLost,
}

/// Published by the vacuum driver at a fixed rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct VacuumState {
    /// Measurement time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// The last command accepted.
    pub command_id: u64,
    /// Gauge pressure in the jig, Pa (≈ −90 000 when jammed).
    pub pressure_pa: f64,
    /// The valve to the pump is open.
    pub vacuum_valve: bool,
    /// The positive-pressure (reset) valve is open.
    pub reset_valve: bool,
    /// The driver's phase.
    pub phase: VacuumPhase,
    /// True only while jammed and no fault is active.
    pub jammed: bool,
    /// The active fault.
    pub fault: VacuumFault,
    /// The fault's reason; empty otherwise.
    pub reason: Reason,
    /// How often the driver found the module's valves other than it had set them (a module
    /// restarted without dropping the connection, a coil toggled by hand) and wrote them again.
    pub valve_reasserts: u32,
    /// How often the module stalled (requests unanswered) and answered again within
    /// `io.stall_budget_ms`, so that no fault was raised.
    pub stalls_survived: u32,
}
