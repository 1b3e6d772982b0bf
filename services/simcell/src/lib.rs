//! # simcell
//!
//! The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
//!
//! Models built so far: [`pneumatics`] (the bag's pressure), [`io_module`] (the Modbus TCP
//! I/O module serving the cell's register map) and [`robot`] (tracks the setpoint stream with a
//! lag and publishes the robot state).
//!
//! It joins its topology like every service (node `simcell`, heartbeat, status replies, clean
//! SIGINT/SIGTERM shutdown); the models still missing are named in its status detail, so that
//! nobody mistakes it for the whole twin.

pub mod camera;
pub mod campaign;
pub mod drop;
pub mod io_module;
pub mod jig;
pub mod pneumatics;
pub mod robot;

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
        "I/O module on {} (pneumatics), robot (lag model); jig, camera, drop not implemented yet",
        server.addr()
    ));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let robot = {
        let (instance, cfg, stop) = (rt.instance.clone(), rt.cell.robot.clone(), stop.clone());
        std::thread::Builder::new()
            .name("simcell-robot".into())
            .spawn(move || robot_thread(&instance, &cfg, &stop))
            .map_err(|e| RuntimeError::Service(format!("cannot start the robot model: {e}")))?
    };
    let result = rt.run_while(|| !robot.is_finished());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let robot_result = robot
        .join()
        .map_err(|_| RuntimeError::Service("the robot model panicked".into()))?;
    drop(server);
    robot_result?;
    result
}

/// The robot model's loop: every `1 / state_rate_hz` take the latest setpoint, advance, publish.
fn robot_thread(
    instance: &str,
    cfg: &softjig_shared::config::RobotConfig,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), RuntimeError> {
    use iceoryx2::prelude::*;
    use softjig_shared::ipc::{self, Ipc, Pub, Sub};
    use softjig_shared::topics::{RobotSetpoints, RobotStates};
    let node = ipc::node(instance, SERVICE, false)?;
    let setpoints = Sub::<RobotSetpoints>::open(&node)?;
    let states = Pub::<RobotStates>::open(&node)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let period = std::time::Duration::from_secs_f64(1.0 / cfg.state_rate_hz);
    let _tick = waitset
        .attach_interval(period)
        .map_err(ipc::waitset_error)?;
    let mut model = robot::Robot::new(cfg);
    let mut last = softjig_shared::time::monotonic_ns();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(ipc::waitset_error)?;
        while let Some(sp) = setpoints.take()? {
            model.command(&sp);
        }
        setpoints.clear_events();
        let now = softjig_shared::time::monotonic_ns();
        model.step((now - last) as f64 * 1e-9);
        last = now;
        states.send(model.state(now))?;
    }
    Ok(())
}
