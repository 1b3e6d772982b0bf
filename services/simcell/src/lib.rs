//! # simcell
//!
//! The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
//!
//! Models: [`pneumatics`] (the bag's pressure), [`io_module`] (the Modbus TCP I/O module
//! serving the cell's register map), [`robot`] (tracks the setpoint stream with a lag, carries
//! the stamp), [`jig`] (the membrane's height field: stamped, jammed, reset), [`camera`] (the
//! depth camera's ray cast) and [`campaign`] (drop trials per part). The part's drop onto the
//! compliant membrane is the shared model's (`softjig_model::drop`, which the planner's drop
//! check runs too).
//!
//! As a process (node `simcell`) it serves the I/O module, runs the robot thread (500 Hz) and
//! the world thread: at `camera.rate_hz` the [`scene`] advances (the jig with the pneumatic
//! pressure and the held stamp; the part presented, carried, dropped and handed off as the robot
//! and the supervisor's cycle go), and the camera publishes its cloud zero-copy on
//! `softjig/camera/cloud`. Ground truth (the surface, the part's pose) goes to rerun and to the
//! twin's own log, never to the services.

pub mod camera;
pub mod campaign;
pub mod io_module;
pub mod jig;
pub mod pneumatics;
pub mod robot;
pub mod rtde_server;
pub mod scene;
pub mod tcp_server;
pub mod ur_controller;

use softjig_shared::ServiceId;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Simcell;

/// configure → run → shutdown. Serves the I/O module (Modbus TCP on `[io] host:port`) and runs
/// the robot thread and the world thread (jig, part, camera) until SIGINT/SIGTERM.
///
/// With `run_dir`, the twin appends its ground truth of every grasp (the in-hand error) to
/// `run_dir/twin.jsonl` ([`softjig_shared::runlog::Truth`]), beside the supervisor's run log.
pub fn run(
    args: &CommonArgs,
    seed: Option<u64>,
    run_dir: Option<&std::path::Path>,
) -> Result<Shutdown, RuntimeError> {
    let mut rt = Runtime::configure(SERVICE, args)?;
    let truth_log = run_dir
        .map(|d| softjig_shared::runlog::RunLog::create_file(d, softjig_shared::runlog::TRUTH_FILE))
        .transpose()
        .map_err(RuntimeError::Service)?;
    if let Some(seed) = seed {
        rt.cell.twin.seed = seed;
    }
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
        "I/O module on {} (pneumatics), robot, jig, part and camera",
        server.addr()
    ));
    let catalog = softjig_shared::config::PartCatalog::load_dir(&rt.topology.parts_dir_path())
        .map_err(|e| RuntimeError::Service(e.to_string()))?;
    // The controller's servers listen before the first heartbeat: the robot bridge, started
    // after simcell is ready, connects at once.
    let mut model = robot::Robot::with_stamp(&rt.cell.robot, &rt.cell.stamp);
    let mut controller =
        ur_controller::UrController::start(&rt.cell, ur_controller::Ports::loopback(&rt.cell.robot))
            .map_err(|e| {
                RuntimeError::Service(format!(
                    "cannot serve the robot controller (RTDE {}, script {}, dashboard {}, gripper {} on 127.0.0.1): {e}",
                    rt.cell.robot.rtde_port,
                    rt.cell.robot.script_port,
                    rt.cell.robot.dashboard_port,
                    rt.cell.robot.gripper_port
                ))
            })?;
    controller.cycle(&mut model, 0.0);
    tracing::info!("simcell: robot controller {:?}", controller.ports());
    let robot_faults = controller.faults();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let slot = std::sync::Arc::new(robot::PartSlot::default());
    // The robot model's ground truth for the world thread, every cycle (bounded: a late world
    // thread loses the oldest it did not read, never blocks the robot).
    let (truth_tx, truth_rx) = std::sync::mpsc::sync_channel(1024);
    let robot = {
        let (cell, stop) = (rt.cell.clone(), stop.clone());
        let slot = slot.clone();
        std::thread::Builder::new()
            .name("simcell-robot".into())
            .spawn(move || robot_thread(&cell, &stop, &slot, model, controller, &truth_tx))
            .map_err(|e| RuntimeError::Service(format!("cannot start the robot model: {e}")))?
    };
    let rec =
        softjig_shared::telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?;
    let world = {
        let (instance, cell, stop) = (rt.instance.clone(), rt.cell.clone(), stop.clone());
        let probe = server.probe();
        std::thread::Builder::new()
            .name("simcell-world".into())
            .spawn(move || {
                let scene = scene::Scene::new(&cell, catalog);
                world_thread(
                    &instance,
                    &cell,
                    scene,
                    &stop,
                    &probe,
                    (&slot, &truth_rx, &robot_faults),
                    (rec.as_ref(), truth_log),
                )
            })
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
    mut scene: scene::Scene,
    stop: &std::sync::atomic::AtomicBool,
    probe: &io_module::PressureProbe,
    (slot, truth, robot_faults): (
        &robot::PartSlot,
        &std::sync::mpsc::Receiver<softjig_shared::RobotState>,
        &ur_controller::ControllerFaults,
    ),
    (rec, mut truth_log): (
        Option<&softjig_shared::telemetry::RecordingStream>,
        Option<softjig_shared::runlog::RunLog>,
    ),
) -> Result<(), RuntimeError> {
    use iceoryx2::prelude::*;
    use softjig_shared::ipc::{self, Ipc, Pub, Sub};
    use softjig_shared::topics::{Plans, Sightings, SupervisorStates};
    use softjig_shared::{CloudHeader, FrameId, Holding};
    let node = ipc::node(instance, SERVICE, false)?;
    let clouds = Pub::open_clouds(&node)?;
    let plans = Sub::<Plans>::open(&node)?;
    let supervisor = Sub::<SupervisorStates>::open(&node)?;
    // The grader's sightings: the twin's truth log compares with what the cell believes.
    let sightings = Sub::<Sightings>::open(&node)?;
    let mut held: Option<nalgebra::Vector3<f64>> = None;
    // The held stamp as the camera sees it (its pose in the true jig frame), and its mesh.
    let mut held_pose: Option<nalgebra::Isometry3<f64>> = None;
    let stamp_mesh = scene.jig.jig.stamp.mesh().trimesh();
    let to_jig = nalgebra::Translation3::from(-nalgebra::Vector3::from(
        cell.twin.true_jig_position_m(&cell.jig),
    ));
    let mut happened = |h: Result<Option<scene::Happening>, String>| -> Result<(), RuntimeError> {
        // The twin's own log of ground truth.
        if let Some(h) = h.map_err(RuntimeError::Service)? {
            tracing::info!("simcell: {h:?}");
            if let (
                Some(log),
                scene::Happening::Grasped {
                    part,
                    cycle,
                    at,
                    error: Some((pe, ae)),
                },
            ) = (truth_log.as_mut(), &h)
            {
                log.append(&softjig_shared::runlog::Truth::Grasp {
                    mono_ns: softjig_shared::time::monotonic_ns(),
                    cycle: *cycle,
                    part: part.clone(),
                    at: *at,
                    position_error_mm: pe * 1e3,
                    angle_error_deg: ae.to_degrees(),
                })
                .map_err(RuntimeError::Service)?;
            }
            if let Some(rec) = rec {
                let _ = rec.log(
                    format!("{}/events", softjig_shared::telemetry::paths::TRUTH),
                    &rerun::TextLog::new(format!("{h:?}")),
                );
            }
        }
        Ok(())
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let period = std::time::Duration::from_secs_f64(1.0 / cell.camera.rate_hz);
    let _tick = waitset
        .attach_interval(period)
        .map_err(ipc::waitset_error)?;
    let cam = camera::Camera::new(cell);
    let mut rng = softjig_shared::rng::Rng::new(cell.twin.seed ^ 0xCA3E);
    // The noiseless depth image between frames: a still scene is not ray-cast again.
    let mut image = camera::DepthImage::default();
    let (mut last, mut seq) = (softjig_shared::time::monotonic_ns(), 0u64);
    let c = &cell.camera;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(ipc::waitset_error)?;
        while let Some(plan) = plans.take()? {
            scene.on_plan(&plan);
        }
        while let Some(s) = supervisor.take()? {
            happened(scene.on_supervisor(&s))?;
        }
        while let Some(s) = sightings.take()? {
            scene.on_sighting(&s);
        }
        while let Ok(state) = truth.try_recv() {
            let tcp = softjig_shared::convert::pose_to_isometry(&state.tcp);
            held_pose =
                (state.holding == Holding::Stamp).then(|| to_jig * tcp * cell.stamp.tcp_to_apex());
            held = held_pose.map(|_| robot::stamp_apex(&tcp, cell.stamp.height_mm * 1e-3));
            happened(scene.on_robot(&state))?;
        }
        slot.set(scene.graspable());
        let now = softjig_shared::time::monotonic_ns();
        let stamp = scene.stamp_in_jig(held);
        let faults = scene.step(
            (now - last) as f64 * 1e-9,
            probe.pressure_pa() * 1e-3,
            stamp,
        );
        if let Some(leak) = faults.leak_pa_s {
            probe.set_leak(leak);
            let what = if leak > 0.0 {
                "leak opened"
            } else {
                "leak closed"
            };
            happened(Ok(Some(scene::Happening::Fault(what.into()))))?;
        }
        if let Some(ms) = faults.stall_ms {
            probe.stall(std::time::Duration::from_millis(ms));
            let what = format!("I/O module stalled for {ms} ms at mono_ns {now}");
            happened(Ok(Some(scene::Happening::Fault(what))))?;
        }
        for what in robot_faults.inject(&faults.robot) {
            happened(Ok(Some(scene::Happening::Fault(format!(
                "{what} at mono_ns {now}"
            )))))?;
        }
        if faults.reset_outputs {
            probe.reset_outputs();
            happened(Ok(Some(scene::Happening::Fault(
                "I/O module outputs reset (a reboot that kept the connection)".into(),
            ))))?;
        }
        last = now;
        let pose = scene.part_pose();
        let part = scene
            .part
            .as_ref()
            .zip(pose.as_ref())
            .map(|(p, pose)| (&p.mesh, pose))
            // The camera sees one body: the part, or else the held stamp.
            .or(stamp_mesh.as_ref().zip(held_pose.as_ref()));
        cam.update(&mut image, &scene.jig, part);
        seq += 1;
        // Once a second: the noiseless cloud and the ground truth to rerun (not a real-time
        // thread).
        if let Some(rec) = rec
            && seq % (cell.camera.rate_hz.round() as u64).max(1) == 1
        {
            log_world(
                rec,
                now,
                &scene,
                cell.twin.true_jig_position_m(&cell.jig),
                &cam,
                &image,
            );
        }
        // The frame's points are drawn straight into the loaned sample: no frame buffer.
        let mut exposure = cam.exposure(&mut rng);
        clouds.publish_with(
            cam.width * cam.height,
            |k| exposure.point(&image, k),
            || CloudHeader {
                stamp_ns: now,
                seq,
                frame: FrameId::Camera,
                camera_pose: softjig_shared::convert::isometry_to_pose(
                    &cam.believed,
                    FrameId::World,
                ),
                intrinsics: c.intrinsics(),
                num_points: 0,
            },
        )?;
    }
    Ok(())
}

/// The camera's noiseless cloud (world frame, at most 50k points) and the true jammed surface.
fn log_world(
    rec: &softjig_shared::telemetry::RecordingStream,
    now: u64,
    scene: &scene::Scene,
    cell_jig_m: [f64; 3],
    cam: &camera::Camera,
    image: &camera::DepthImage,
) {
    use softjig_shared::telemetry::{self, paths};
    telemetry::set_time(rec, now);
    let n = cam.width * cam.height;
    let pts: Vec<[f32; 3]> = (0..n)
        .step_by((n / 50_000).max(1))
        .filter_map(|k| {
            let z = image.noiseless(k)?;
            let (u, v) = ((k % cam.width) as f64, (k / cam.width) as f64);
            let p = nalgebra::Point3::new((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z);
            let w = cam.pose * p;
            Some([w.x as f32, w.y as f32, w.z as f32])
        })
        .collect();
    let _ = rec.log(
        paths::CLOUD,
        &rerun::Points3D::new(pts).with_radii([0.0005]),
    );
    let jig = &scene.jig;
    let _ = rec.log_static(
        paths::JIG,
        &rerun::Transform3D::from_translation(cell_jig_m.map(|c| c as f32)),
    );
    if let (Some(p), Some(pose)) = (&scene.part, scene.part_pose()) {
        let _ = rec.log(
            format!("{}/part", paths::TRUTH),
            &softjig_shared::telemetry::posed_mesh(
                &p.part.mesh.vertices,
                &p.part.mesh.triangles,
                &pose,
            )
            .with_albedo_factor(rerun::Rgba32::from_rgb(200, 120, 60)),
        );
    } else {
        let _ = rec.log(format!("{}/part", paths::TRUTH), &rerun::Clear::flat());
    }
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

/// The robot's loop at the controller's cycle (`1 / robot.rtde_frequency_hz`): the twin's UR
/// controller runs softjig's control program on the RTDE input registers and drives the
/// fingers from the gripper socket, the model advances, the controller serves the outcome over
/// RTDE, and the world thread gets the model's ground truth (never through the bridge).
fn robot_thread(
    cell: &softjig_shared::config::CellConfig,
    stop: &std::sync::atomic::AtomicBool,
    slot: &robot::PartSlot,
    mut model: robot::Robot,
    mut controller: ur_controller::UrController,
    truth: &std::sync::mpsc::SyncSender<softjig_shared::RobotState>,
) -> Result<(), RuntimeError> {
    use iceoryx2::prelude::*;
    use softjig_shared::ipc::{self, Ipc};
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let period = std::time::Duration::from_secs_f64(1.0 / cell.robot.rtde_frequency_hz);
    let _tick = waitset
        .attach_interval(period)
        .map_err(ipc::waitset_error)?;
    let mut last = softjig_shared::time::monotonic_ns();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(ipc::waitset_error)?;
        let now = softjig_shared::time::monotonic_ns();
        model.part = slot.get();
        if let Some(said) = controller.cycle(&mut model, (now - last) as f64 * 1e-9) {
            tracing::info!("simcell: {said}");
        }
        last = now;
        let _ = truth.try_send(model.state(now));
    }
    Ok(())
}
