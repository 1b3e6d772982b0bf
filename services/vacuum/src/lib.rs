//! # vacuum
//!
//! The vacuum I/O driver: the jig's pneumatics over Modbus TCP. The paper's jig has a vacuum
//! valve to the pump (ON/OFF), a brief positive pressure to reset the membrane before stamping,
//! and about −90 kPa when jammed.
//!
//! * [`driver`]: the state machine (reset pulse, jam with hysteresis and settle time, leak,
//!   sensor range, lost connection) — pure logic, time passed in.
//! * [`modbus`]: the I/O module behind the [`modbus::IoModule`] seam, over tokio-modbus.
//! * [`replay`]: the driver's decisions re-simulated from a bag's pressure trace (`vacuum
//!   replay`).
//! * [`service`]: the process (commands from `softjig/vacuum/command`, state on
//!   `softjig/vacuum/state` at `io.state_rate_hz`).

pub mod driver;
pub mod modbus;
pub mod replay;
pub mod service;

#[cfg(test)]
mod tests;

use softjig_shared::ServiceId;

/// This process.
pub const SERVICE: ServiceId = ServiceId::Vacuum;
