//! # simcell
//!
//! The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
//!
//! Models built so far: [`pneumatics`] (the bag's pressure) and [`io_module`] (the Modbus TCP
//! I/O module serving the cell's register map).
//!
//! It joins its topology like every service (node `simcell`, heartbeat, status replies, clean
//! SIGINT/SIGTERM shutdown); the models still missing are named in its status detail, so that
//! nobody mistakes it for the whole twin.

pub mod io_module;
pub mod pneumatics;

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Simcell;

/// configure → run → shutdown. Serves the I/O module (Modbus TCP on `[io] host:port`) while
/// alive; the robot, jig, camera and drop models land with the twin's issue.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let io = &rt.cell.io;
    let addr = std::net::ToSocketAddrs::to_socket_addrs(&(io.host.as_str(), io.port))
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| {
            RuntimeError::Service(format!("io.host {}:{} does not resolve", io.host, io.port))
        })?;
    let server = io_module::IoModuleServer::start(
        addr,
        io_module::RegisterMap::from_config(io),
        pneumatics::PneumaticParams::default(),
    )
    .map_err(|e| RuntimeError::Service(format!("cannot serve the I/O module on {addr}: {e}")))?;
    tracing::info!("simcell: I/O module (Modbus TCP) on {}", server.addr());
    rt.set_detail(&format!(
        "I/O module on {} (pneumatics model); robot, jig, camera not implemented yet",
        server.addr()
    ));
    let result = rt.run_until_stopped();
    drop(server);
    result
}
