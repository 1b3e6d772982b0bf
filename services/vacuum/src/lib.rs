//! # vacuum
//!
//! The vacuum I/O driver: the jig's reset, jamming and release over Modbus TCP, with leak supervision.
//!
//! Today this process joins its topology like every service (node `vacuum`, heartbeat, status
//! replies, clean SIGINT/SIGTERM shutdown); its own capability lands with its issue, and until
//! then its status detail says so, so that nobody mistakes it for a working vacuum.

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Vacuum;

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    rt.set_detail("alive; vacuum capability not implemented yet");
    rt.run_until_stopped()
}
