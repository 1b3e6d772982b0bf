//! # simcell
//!
//! The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
//!
//! Today this process joins its topology like every service (node `simcell`, heartbeat, status
//! replies, clean SIGINT/SIGTERM shutdown); its own capability lands with its issue, and until
//! then its status detail says so, so that nobody mistakes it for a working simcell.

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Simcell;

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    rt.set_detail("alive; simcell capability not implemented yet");
    rt.run_until_stopped()
}
