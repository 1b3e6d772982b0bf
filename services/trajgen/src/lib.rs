//! # trajgen
//!
//! The trajectory generator: turns motion commands into a jerk-limited 1 kHz TCP setpoint stream.
//!
//! Today this process joins its topology like every service (node `trajgen`, heartbeat, status
//! replies, clean SIGINT/SIGTERM shutdown); its own capability lands with its issue, and until
//! then its status detail says so, so that nobody mistakes it for a working trajgen.

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Trajgen;

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    rt.set_detail("alive; trajgen capability not implemented yet");
    rt.run_until_stopped()
}
