//! # trajgen
//!
//! The trajectory generator: turns the supervisor's motion commands into a jerk-limited TCP
//! setpoint stream for the robot (the twin's robot in sim, a robot bridge in the cell). It
//! executes motions and knows nothing of stamps and drops: the regrasp's waypoints are the
//! supervisor's.
//!
//! * [`motion`]: the online generator (Ruckig over position + rotation vector; re-targeting,
//!   jerk-limited stops, validation) — plain Rust, unit-tested without IPC.
//! * [`control`]: the fixed-rate loop with absolute deadlines and overrun counting, generic over
//!   its I/O ([`control::LoopIo`]) so the same loop runs over iceoryx2, in the benchmark and in
//!   tests.
//! * [`offline`]: the same model for `trajgen plan` (offline checks).
//! * [`replay`]: the generator re-simulated from a bag (`trajgen replay`), compared setpoint by
//!   setpoint.
//! * [`service`]: the process: iceoryx2 ports, the real-time thread, heartbeats.

pub mod control;
pub mod limits;
pub mod motion;
pub mod offline;
pub mod replay;
pub mod service;

use softjig_shared::ServiceId;

/// This process.
pub const SERVICE: ServiceId = ServiceId::Trajgen;

#[cfg(test)]
mod tests;
