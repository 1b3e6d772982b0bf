//! The twin's UR controller stepped by a test, and the robot bridge run against it: what
//! `tests/robot.rs` and `tests/rtde.rs` share.

use crate::{
    ChildGuard, InstanceGuard, TempDir, cell_config_with_lines, sim_topology_file, spawn_service,
    unique_instance,
};
use softjig_shared::config::{CellConfig, RobotConfig};
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{EStops, Heartbeats, RobotSetpoints, RobotStates};
use softjig_shared::{FrameId, GripperCommand, Pose, RobotSetpoint, RobotState, ServiceId};
use softjig_simcell::robot::Robot;
use softjig_simcell::ur_controller::{Ports, UrController};
use softjig_ur::program::ProgramState;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The twin's controller and robot, stepped every 2 ms on a thread until dropped.
#[derive(Debug)]
pub struct Twin {
    cell: Arc<Mutex<(UrController, Robot)>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Twin {
    /// On ports the OS picks.
    pub fn start() -> Self {
        Self::start_with_rtde("127.0.0.1:0".parse().expect("addr"))
    }

    /// With RTDE on `rtde` (ur-rtde's fixed 30004), the rest on ports the OS picks.
    pub fn start_with_rtde(rtde: std::net::SocketAddr) -> Self {
        let cell = CellConfig::default();
        let any = Ports {
            rtde,
            script: "127.0.0.1:0".parse().expect("addr"),
            dashboard: "127.0.0.1:0".parse().expect("addr"),
            gripper: "127.0.0.1:0".parse().expect("addr"),
        };
        let controller = UrController::start(&cell, any).expect("the twin's controller");
        let robot = Robot::with_stamp(&cell.robot, &cell.stamp);
        let cell = Arc::new(Mutex::new((controller, robot)));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (cell, stop) = (cell.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut last = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(2));
                    let now = Instant::now();
                    let mut c = cell.lock().unwrap_or_else(|e| e.into_inner());
                    let (controller, robot) = &mut *c;
                    if let Some(said) = controller.cycle(robot, (now - last).as_secs_f64()) {
                        eprintln!("twin: {said}");
                    }
                    last = now;
                }
            })
        };
        Self {
            cell,
            stop,
            thread: Some(thread),
        }
    }

    /// Runs `f` on the controller and the robot model.
    pub fn with<T>(&self, f: impl FnOnce(&mut UrController, &mut Robot) -> T) -> T {
        let mut c = self.cell.lock().unwrap_or_else(|e| e.into_inner());
        let (controller, robot) = &mut *c;
        f(controller, robot)
    }

    /// `config/cell.toml` with the twin's ports.
    pub fn config(&self, dir: &TempDir) -> std::path::PathBuf {
        let p = self.with(|c, _| c.ports());
        cell_config_with_lines(
            dir,
            &[
                ("rtde_port = ", format!("rtde_port = {}", p.rtde.port())),
                (
                    "script_port = ",
                    format!("script_port = {}", p.script.port()),
                ),
                (
                    "dashboard_port = ",
                    format!("dashboard_port = {}", p.dashboard.port()),
                ),
                (
                    "gripper_port = ",
                    format!("gripper_port = {}", p.gripper.port()),
                ),
            ],
        )
    }
}

impl Drop for Twin {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The bridge running against the twin, and the test's ends of its topics.
#[allow(missing_debug_implementations)] // iceoryx2 ports and nodes are not Debug
pub struct Bridged {
    /// The `robot` process.
    pub bridge: ChildGuard,
    setpoints: Pub<RobotSetpoints>,
    states: Sub<RobotStates>,
    estops: Sub<EStops>,
    /// Its cell config.
    pub config: std::path::PathBuf,
    _node: iceoryx2::node::Node<Ipc>,
    _dir: TempDir,
    _cleanup: InstanceGuard,
}

impl Bridged {
    /// Starts the bridge against `twin` in an instance of its own; returns once it is ready.
    pub fn start(twin: &Twin, tag: &str) -> Self {
        let dir = TempDir::new(tag);
        let config = twin.config(&dir);
        let instance = unique_instance(tag);
        let cleanup = InstanceGuard(instance.clone());
        let node = ipc::node(&instance, ServiceId::Trajgen, false).expect("node");
        let setpoints = Pub::<RobotSetpoints>::open(&node).expect("setpoints");
        let states = Sub::<RobotStates>::open(&node).expect("states");
        let estops = Sub::<EStops>::open(&node).expect("estops");
        let beats = Sub::<Heartbeats>::open(&node).expect("heartbeats");
        let bridge = spawn_service(
            "robot",
            &sim_topology_file(),
            &instance,
            &["--config".as_ref(), config.as_os_str()],
        );
        // Ready is the first heartbeat, sent once the program servos.
        let t0 = Instant::now();
        'ready: loop {
            while let Some(b) = beats.take().expect("take") {
                if b.service == ServiceId::Robot {
                    break 'ready;
                }
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the bridge never reported ready"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(
            twin.with(|c, _| c.program_state()),
            ProgramState::Servoing,
            "ready before the program ran"
        );
        Self {
            bridge,
            setpoints,
            states,
            estops,
            config,
            _node: node,
            _dir: dir,
            _cleanup: cleanup,
        }
    }

    /// The next E-stop event, within 1 s.
    pub fn next_estop(&self, what: &str) -> softjig_shared::EStop {
        let mut estop = None;
        within(Duration::from_secs(1), what, || {
            estop = self.estops.take().expect("take");
            estop.is_some()
        });
        estop.expect("an E-stop")
    }

    /// An E-stop event, if one is waiting.
    pub fn estop_now(&self) -> Option<softjig_shared::EStop> {
        self.estops.take().expect("take")
    }

    /// The newest robot state the bridge published, if any since the last call.
    pub fn latest_state(&self) -> Option<RobotState> {
        let mut last = None;
        while let Some(s) = self.states.take().expect("take") {
            last = Some(s);
        }
        last
    }

    /// Publishes a setpoint at `position_m`, the home orientation.
    pub fn send(&self, seq: u64, position_m: [f64; 3], gripper: GripperCommand) {
        let home = RobotConfig::default();
        let [r, p, y] = home.home_rpy_deg.map(f64::to_radians);
        let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, y);
        self.setpoints
            .send(RobotSetpoint {
                seq,
                stamp_ns: monotonic_ns(),
                tcp: Pose {
                    frame: FrameId::World,
                    position_m,
                    orientation_wxyz: [q.w, q.i, q.j, q.k],
                },
                velocity: [0.0; 6],
                acceleration: [0.0; 6],
                gripper,
            })
            .expect("send");
    }
}

/// Keep the fingers as they are.
pub const KEEP: GripperCommand = GripperCommand::KEEP;

/// Waits (polling the twin, up to `limit`) until `done`; returns how long it took.
pub fn within(limit: Duration, what: &str, mut done: impl FnMut() -> bool) -> Duration {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
    t0.elapsed()
}
