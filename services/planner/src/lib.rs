//! # planner
//!
//! The placement planner: picks the stamping depth D*, the stable placement pose (SPP), the deterministic dropping pose (DDP) and the regrasp (the paper's Section III).
//!
//! Today this process joins its topology like every service (node `planner`, heartbeat, status
//! replies, clean SIGINT/SIGTERM shutdown); its own capability lands with its issue, and until
//! then its status detail says so, so that nobody mistakes it for a working planner.

pub mod jig;
pub mod mesh;
pub mod part;
pub mod stability;

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Planner;

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    rt.set_detail("alive; planner capability not implemented yet");
    rt.run_until_stopped()
}
