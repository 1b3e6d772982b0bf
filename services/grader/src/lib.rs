//! # grader
//!
//! The camera grader: the cavity's shape (RANSAC + ICP residual) and the part's placement, from depth clouds.
//!
//! Today this process joins its topology like every service (node `grader`, heartbeat, status
//! replies, clean SIGINT/SIGTERM shutdown); its own capability lands with its issue, and until
//! then its status detail says so, so that nobody mistakes it for a working grader.

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Grader;

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    rt.set_detail("alive; grader capability not implemented yet");
    rt.run_until_stopped()
}
