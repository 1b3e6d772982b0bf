//! # simcell
//!
//! The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
//!
//! Models: [`pneumatics`] (the bag's pressure), [`io_module`] (the Modbus TCP I/O module
//! serving the cell's register map), [`robot`] (tracks the setpoint stream with a lag, carries
//! the stamp), [`jig`] (the membrane's height field: stamped, jammed, reset), [`camera`] (the
//! depth camera's ray cast), [`drop`] (rigid-body drops with rapier3d) and [`campaign`] (drop
//! trials per part).
//!
//! As a process (node `simcell`) it serves the I/O module, runs the robot thread (500 Hz) and
//! the world thread: at `camera.rate_hz` the jig model advances with the pneumatic pressure and
//! the held stamp, and the camera publishes its cloud zero-copy on `softjig/camera/cloud`.
//! Parts are not placed in the running twin yet (the campaign drops them offline).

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
        "I/O module on {} (pneumatics), robot, jig and camera; parts not placed yet",
        server.addr()
    ));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let robot = {
        let (instance, cell, stop) = (rt.instance.clone(), rt.cell.clone(), stop.clone());
        std::thread::Builder::new()
            .name("simcell-robot".into())
            .spawn(move || robot_thread(&instance, &cell, &stop))
            .map_err(|e| RuntimeError::Service(format!("cannot start the robot model: {e}")))?
    };
    let rec =
        softjig_shared::telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?;
    let world = {
        let (instance, cell, stop) = (rt.instance.clone(), rt.cell.clone(), stop.clone());
        let probe = server.probe();
        std::thread::Builder::new()
            .name("simcell-world".into())
            .spawn(move || world_thread(&instance, &cell, &stop, &probe, rec.as_ref()))
            .map_err(|e| RuntimeError::Service(format!("cannot start the world model: {e}")))?
    };
    let result = rt.run_while(|| !robot.is_finished() && !world.is_finished());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let robot_result = robot
        .join()
        .map_err(|_| RuntimeError::Service("the robot model panicked".into()))?;
    let world_result = world
        .join()
        .map_err(|_| RuntimeError::Service("the world model panicked".into()))?;
    drop(server);
    robot_result?;
    world_result?;
    result
}

/// The world's loop at the camera's rate: the jig follows the pressure and the held stamp,
/// the camera renders and publishes.
fn world_thread(
    instance: &str,
    cell: &softjig_shared::config::CellConfig,
    stop: &std::sync::atomic::AtomicBool,
    probe: &io_module::PressureProbe,
    rec: Option<&softjig_shared::telemetry::RecordingStream>,
) -> Result<(), RuntimeError> {
    use iceoryx2::prelude::*;
    use softjig_shared::ipc::{self, Ipc, Pub, Sub};
    use softjig_shared::topics::RobotStates;
    use softjig_shared::{CameraIntrinsics, CloudHeader, FrameId, Holding};
    let node = ipc::node(instance, SERVICE, false)?;
    let clouds = Pub::open_clouds(&node)?;
    let robot_states = Sub::<RobotStates>::open(&node)?;
    let mut held: Option<nalgebra::Vector3<f64>> = None;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let period = std::time::Duration::from_secs_f64(1.0 / cell.camera.rate_hz);
    let _tick = waitset
        .attach_interval(period)
        .map_err(ipc::waitset_error)?;
    let mut jig = jig::JigModel::new(cell);
    let cam = camera::Camera::new(cell);
    let jig_origin =
        softjig_shared::convert::vec3(softjig_shared::convert::mm_to_m(cell.jig.position_mm));
    let mut rng = softjig_shared::rng::Rng::new(cell.twin.seed ^ 0xCA3E);
    let mut frame = Vec::with_capacity(softjig_shared::MAX_CLOUD_POINTS);
    let (mut last, mut seq) = (softjig_shared::time::monotonic_ns(), 0u64);
    let c = &cell.camera;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(ipc::waitset_error)?;
        let now = softjig_shared::time::monotonic_ns();
        while let Some(state) = robot_states.take()? {
            held = (state.holding == Holding::Stamp).then(|| {
                let tcp = softjig_shared::convert::pose_to_isometry(&state.tcp);
                robot::stamp_apex(&tcp, cell.stamp.height_mm * 1e-3)
            });
        }
        let in_jig = held.map(|a| [a.x - jig_origin.x, a.y - jig_origin.y, a.z - jig_origin.z]);
        jig.step(
            (now - last) as f64 * 1e-9,
            probe.pressure_pa() * 1e-3,
            in_jig,
        );
        last = now;
        cam.render(&jig, None, &mut rng, &mut frame);
        seq += 1;
        // Once a second: the cloud and the ground truth to rerun (not a real-time thread).
        if let Some(rec) = rec
            && seq % (cell.camera.rate_hz.round() as u64).max(1) == 1
        {
            log_world(rec, now, &jig, &cam, &frame);
        }
        clouds.publish_with(
            frame.len(),
            |i| frame[i],
            || CloudHeader {
                stamp_ns: now,
                seq,
                frame: FrameId::Camera,
                camera_pose: softjig_shared::convert::isometry_to_pose(&cam.pose, FrameId::World),
                intrinsics: CameraIntrinsics {
                    width: c.width_px,
                    height: c.height_px,
                    fx: c.fx_px,
                    fy: c.fy_px,
                    cx: c.cx_px,
                    cy: c.cy_px,
                },
                num_points: 0,
            },
        )?;
    }
    Ok(())
}

/// The camera's cloud (world frame, at most 50k points) and the true jammed surface.
fn log_world(
    rec: &softjig_shared::telemetry::RecordingStream,
    now: u64,
    jig: &jig::JigModel,
    cam: &camera::Camera,
    frame: &[softjig_shared::CloudPoint],
) {
    use softjig_shared::telemetry::{self, paths};
    telemetry::set_time(rec, now);
    let step = (frame.len() / 50_000).max(1);
    let pts: Vec<[f32; 3]> = frame
        .iter()
        .step_by(step)
        .map(|p| {
            let w = cam.pose
                * nalgebra::Point3::new(p.xyz_m[0] as f64, p.xyz_m[1] as f64, p.xyz_m[2] as f64);
            [w.x as f32, w.y as f32, w.z as f32]
        })
        .collect();
    let _ = rec.log(
        paths::CLOUD,
        &rerun::Points3D::new(pts).with_radii([0.0005]),
    );
    let (v, t) = jig.mesh(2);
    let v: Vec<[f32; 3]> = v.iter().map(|p| p.map(|c| c as f32)).collect();
    let _ = rec.log(
        format!("{}/surface", paths::TRUTH),
        &rerun::Mesh3D::new(v)
            .with_triangle_indices(t)
            .with_albedo_factor(rerun::Rgba32::from_rgb(90, 180, 120)),
    );
    let _ = rec.log(
        format!("{}/phase", paths::TRUTH),
        &rerun::TextLog::new(format!("{:?}", jig.phase)),
    );
}

/// The robot model's loop: every `1 / state_rate_hz` take the latest setpoint, advance, publish.
fn robot_thread(
    instance: &str,
    cell: &softjig_shared::config::CellConfig,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), RuntimeError> {
    let cfg = &cell.robot;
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
    let mut model =
        robot::Robot::with_stamp(cfg, cell.stamp.holder_position_mm, cell.stamp.height_mm);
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
