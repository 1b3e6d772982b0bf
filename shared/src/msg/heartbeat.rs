//! Liveness and the status round trip.

use super::{Reason, ServiceId};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// Where a process is in its lifecycle (`configure` → `run` → `shutdown`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum Lifecycle {
    /// Configured and serving.
    Running,
    /// Finishing its current step after SIGINT/SIGTERM.
    ShuttingDown,
    /// Running, but in a fault it reports in its status.
    Fault,
}

/// Sent by every process at its configured heartbeat period. The launcher takes a process's first
/// heartbeat as "ready"; the supervisor watches them with a deadline.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct Heartbeat {
    /// Who beats.
    pub service: ServiceId,
    /// The OS process id, so a launcher can tell a restarted process from the old one.
    pub pid: u32,
    /// Counts up from 0 at process start; a gap means lost beats.
    pub seq: u64,
    /// Send time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// The process's lifecycle state.
    pub lifecycle: Lifecycle,
}

/// A request that every process answers with a [`StatusReport`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct StatusRequest {
    /// Echoed in every report, so answers to an old request are told apart.
    pub request_id: u64,
    /// Send time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// Who asks.
    pub from: ServiceId,
}

/// A process's answer to a [`StatusRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct StatusReport {
    /// The request this answers.
    pub request_id: u64,
    /// Who answers.
    pub service: ServiceId,
    /// Its OS process id.
    pub pid: u32,
    /// Time since the process started, s.
    pub uptime_s: f64,
    /// Heartbeats sent so far.
    pub heartbeats: u64,
    /// Its lifecycle state.
    pub lifecycle: Lifecycle,
    /// Answer time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// One line on what the process is doing (e.g. its mode, or its fault).
    pub detail: Reason,
}
