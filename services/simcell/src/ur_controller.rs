//! The twin's Universal Robots controller: what a UR e-Series (or CB3) controller and its
//! Robotiq URCap show softjig's robot bridge, on loopback, over the same protocols.
//!
//! * RTDE ([`RtdeServer`], `robot.rtde_port`): the robot model's TCP pose and speed in the
//!   base frame, the modes and status words, the control program's output registers; the
//!   bridge's input registers come back.
//! * The script interface (`robot.script_port`): a program is the bytes a connection sends
//!   until it closes. Only softjig's control program is run (its header,
//!   [`softjig_ur::program::HEADER`], and its parameters, [`ServoParams::parse`]); another is
//!   refused with its reason logged, as a controller would show it in its log.
//! * The dashboard (`robot.dashboard_port`): the modes, the program state, power and brakes,
//!   `unlock protective stop` (refused during the 5 s after the stop, as UR does) and popups.
//! * The Robotiq socket (`robot.gripper_port`): `SET ACT/GTO/POS/SPE/FOR`, `GET STA/POS/OBJ/FLT`
//!   on the robot model's fingers.
//!
//! **The program, once per controller cycle** ([`ProgramRunner::cycle`]), does what
//! `softjig_servo.script` does: a sequence counter that did not advance for more than
//! `watchdog_cycles` cycles, or the stop command, stops the arm (`stopl`) and ends the
//! program; otherwise the target registers become the robot model's target. The arm's
//! response is the robot model's first-order lag (`robot.tracking_lag_ms`); servoj's lookahead
//! and gain are checked and accepted, not modelled beyond that lag. `stopl(a)` is modelled as
//! a target at the stopping distance `v²/(2a)` ahead along the TCP's velocity.
//!
//! **Safety.** A protective stop or an emergency stop (fault injection, [`SafetyPanel`]) sets
//! the safety words, halts the program and holds the arm where it is; it stays until the
//! dashboard's `unlock protective stop` (the emergency stop: until the panel releases it).
//! A stalled controller sends no data packages ([`RtdeServer::stall`]); a dropped connection
//! is [`RtdeServer::drop_connections`].

use crate::robot::Robot;
use crate::rtde_server::{ControllerInputs, ControllerState, RtdeServer};
use crate::tcp_server::{TcpServer, serve_lines};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::{CellConfig, Controller, RobotConfig};
use softjig_ur::dashboard::{self, Command};
use softjig_ur::program::{self, ProgramState, ServoParams, regs};
use softjig_ur::robotiq::{Request, Var};
use softjig_ur::rtde::vars::{robot_bits, robot_mode, runtime_state, safety_bits, safety_mode};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// What the program does on the registers, once per controller cycle.
#[derive(Debug, Clone, Default)]
pub struct ProgramRunner {
    params: Option<ServoParams>,
    state: Option<ProgramState>,
    last_seq: i32,
    missed: u32,
}

/// What a cycle of the program did, for the twin's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgramEvent {
    /// The watchdog stopped the arm: the counter stood still for more than the cycles.
    WatchdogStop,
    /// The bridge's stop command.
    CommandStop,
}

impl ProgramRunner {
    /// Starts `params`'s program (replacing a running one), counting from `inputs`' counter.
    pub fn start(&mut self, params: ServoParams, inputs: &ControllerInputs) {
        self.params = Some(params);
        self.state = Some(ProgramState::Servoing);
        self.last_seq = inputs.int[regs::FIRST];
        self.missed = 0;
    }

    /// The program's state register.
    pub fn state(&self) -> ProgramState {
        self.state.unwrap_or(ProgramState::NotRunning)
    }

    /// True while it servos.
    pub fn running(&self) -> bool {
        self.state == Some(ProgramState::Servoing)
    }

    /// The program ends without stopping the arm itself (a safety stop did that).
    pub fn halt(&mut self) {
        if self.running() {
            self.state = Some(ProgramState::NotRunning);
        }
    }

    /// One controller cycle: the target to servo to (base frame), or the stop.
    pub fn cycle(
        &mut self,
        inputs: &ControllerInputs,
        robot: &mut Robot,
        world_from_base: &Isometry3<f64>,
        tcp_velocity: &Vector3<f64>,
    ) -> Option<ProgramEvent> {
        let params = self.params?;
        if !self.running() {
            return None;
        }
        let seq = inputs.int[regs::FIRST];
        if seq == self.last_seq {
            self.missed += 1;
        } else {
            self.missed = 0;
            self.last_seq = seq;
        }
        let event = if self.missed > params.watchdog_cycles {
            self.state = Some(ProgramState::WatchdogStopped);
            Some(ProgramEvent::WatchdogStop)
        } else if inputs.int[regs::FIRST + 1] == program::COMMAND_STOP {
            self.state = Some(ProgramState::Stopped);
            Some(ProgramEvent::CommandStop)
        } else {
            None
        };
        if event.is_some() {
            robot.set_target(stopping_pose(
                &robot.tcp(),
                tcp_velocity,
                params.stop_deceleration_m_s2,
            ));
            return event;
        }
        let d = &inputs.double[regs::FIRST..regs::FIRST + 6];
        let target = [d[0], d[1], d[2], d[3], d[4], d[5]];
        if target.iter().all(|v| v.is_finite()) {
            robot.set_target(world_from_base * from_ur(&target));
        }
        None
    }
}

/// Where `stopl(a)` brings a TCP moving at `v`: `v²/(2a)` ahead, orientation kept.
pub fn stopping_pose(tcp: &Isometry3<f64>, v: &Vector3<f64>, a: f64) -> Isometry3<f64> {
    let speed = v.norm();
    let ahead = if speed > 0.0 {
        v * (speed / (2.0 * a))
    } else {
        Vector3::zeros()
    };
    Isometry3::from_parts(
        Translation3::from(tcp.translation.vector + ahead),
        tcp.rotation,
    )
}

/// UR's `[x, y, z, rx, ry, rz]` (m, axis-angle rad) as an isometry.
pub fn from_ur(p: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(p[3], p[4], p[5])),
    )
}

/// An isometry as UR's `[x, y, z, rx, ry, rz]`.
pub fn to_ur(iso: &Isometry3<f64>) -> [f64; 6] {
    let t = iso.translation.vector;
    let r = iso.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// The safety stops fault injection and the dashboard set and clear.
#[derive(Debug, Default)]
pub struct SafetyPanel {
    protective: Mutex<Option<Instant>>,
    emergency: AtomicBool,
}

impl SafetyPanel {
    fn lock(&self) -> MutexGuard<'_, Option<Instant>> {
        self.protective.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A protective stop now.
    pub fn protective_stop(&self) {
        *self.lock() = Some(Instant::now());
    }

    /// An emergency stop pressed (`true`) or released.
    pub fn emergency_stop(&self, pressed: bool) {
        self.emergency.store(pressed, Ordering::Relaxed);
    }

    /// `unlock protective stop`: refused within 5 s of the stop, as the controller does.
    fn unlock(&self) -> Result<(), &'static str> {
        let mut p = self.lock();
        match *p {
            Some(t) if t.elapsed() < Duration::from_secs(5) => Err(
                "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking",
            ),
            _ => {
                *p = None;
                Ok(())
            }
        }
    }

    fn words(&self) -> (i32, u32) {
        if self.emergency.load(Ordering::Relaxed) {
            (
                safety_mode::ROBOT_EMERGENCY_STOP,
                safety_bits::ROBOT_EMERGENCY_STOPPED | safety_bits::EMERGENCY_STOPPED,
            )
        } else if self.lock().is_some() {
            (
                safety_mode::PROTECTIVE_STOP,
                safety_bits::PROTECTIVE_STOPPED,
            )
        } else {
            (safety_mode::NORMAL, safety_bits::NORMAL_MODE)
        }
    }
}

/// Injects the scene's robot faults into a running controller.
#[derive(Debug, Clone)]
pub struct ControllerFaults {
    shared: Arc<Shared>,
    rtde: crate::rtde_server::RtdeFaults,
}

impl ControllerFaults {
    /// Applies `f`; returns what it did, for the twin's log (empty: nothing).
    pub fn inject(&self, f: &crate::scene::RobotFaults) -> Vec<String> {
        let mut did = Vec::new();
        if f.protective_stop {
            self.shared.panel.protective_stop();
            did.push("robot controller: protective stop".to_string());
        }
        if f.emergency_stop {
            self.shared.panel.emergency_stop(true);
            did.push("robot controller: emergency stop pressed".to_string());
        }
        if f.rtde_drop {
            self.rtde.drop_connections();
            did.push("robot controller: RTDE connections dropped".to_string());
        }
        if let Some(ms) = f.rtde_stall_ms {
            self.rtde.stall(Duration::from_millis(ms));
            did.push(format!("robot controller: no RTDE data for {ms} ms"));
        }
        did
    }
}

/// The Robotiq registers the socket sets, and the status it reads.
#[derive(Debug, Clone, Copy, Default)]
struct GripperRegs {
    act: u8,
    gto: u8,
    pos: u8,
    spe: u8,
    force: u8,
    /// What `GET` answers: POS and OBJ, from the fingers.
    status_pos: u8,
    status_obj: u8,
}

#[derive(Debug, Default)]
struct Shared {
    /// A program received and not yet started.
    program: Mutex<Option<String>>,
    gripper: Mutex<GripperRegs>,
    /// `programState`'s answer.
    running: AtomicBool,
    powered: AtomicBool,
    released: AtomicBool,
    panel: SafetyPanel,
}

fn locked<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The twin's controller and its four servers.
#[derive(Debug)]
pub struct UrController {
    /// The RTDE server.
    pub rtde: RtdeServer,
    script: TcpServer,
    dash: TcpServer,
    gripper: TcpServer,
    shared: Arc<Shared>,
    runner: ProgramRunner,
    world_from_base: Isometry3<f64>,
    stroke_m: f64,
    last: Option<(Isometry3<f64>, f64)>,
    velocity: Vector3<f64>,
    started: Instant,
}

/// The addresses the controller serves on.
#[derive(Debug, Clone, Copy)]
pub struct Ports {
    /// RTDE.
    pub rtde: SocketAddr,
    /// The script interface.
    pub script: SocketAddr,
    /// The dashboard.
    pub dashboard: SocketAddr,
    /// The Robotiq socket.
    pub gripper: SocketAddr,
}

impl Ports {
    /// `[robot]`'s ports on loopback.
    pub fn loopback(cfg: &RobotConfig) -> Self {
        let at = |port| SocketAddr::from(([127, 0, 0, 1], port));
        Self {
            rtde: at(cfg.rtde_port),
            script: at(cfg.script_port),
            dashboard: at(cfg.dashboard_port),
            gripper: at(cfg.gripper_port),
        }
    }
}

impl UrController {
    /// Serves on `ports` as the controller `[robot]` describes (its family answers the
    /// version request: 5.15 e-Series, 3.15 CB3), with the gripper of `[gripper]`; powered,
    /// brakes released, no program.
    pub fn start(cell: &CellConfig, ports: Ports) -> std::io::Result<Self> {
        let cfg = &cell.robot;
        let version = match cfg.controller {
            Controller::ESeries => (5, 15, 0, 0),
            Controller::Cb3 => (3, 15, 0, 0),
        };
        let rtde = RtdeServer::start(ports.rtde, version)?;
        let shared = Arc::new(Shared::default());
        shared.powered.store(true, Ordering::Relaxed);
        shared.released.store(true, Ordering::Relaxed);
        let script = {
            let shared = shared.clone();
            TcpServer::start(ports.script, "ur-script", move |s, stop| {
                receive_program(s, stop, &shared);
            })?
        };
        let dash = {
            let shared = shared.clone();
            TcpServer::start(ports.dashboard, "ur-dashboard", move |s, stop| {
                serve_lines(s, stop, Some(dashboard::GREETING), |line| {
                    dashboard_reply(&shared, line)
                });
            })?
        };
        let gripper = {
            let shared = shared.clone();
            TcpServer::start(ports.gripper, "robotiq", move |s, stop| {
                serve_lines(s, stop, None, |line| gripper_reply(&shared, line));
            })?
        };
        let [r, p, y] = cfg.base_rpy_deg.map(f64::to_radians);
        Ok(Self {
            rtde,
            script,
            dash,
            gripper,
            shared,
            runner: ProgramRunner::default(),
            world_from_base: Isometry3::from_parts(
                Translation3::from(Vector3::from(cfg.base_position_mm.map(|v| v * 1e-3))),
                UnitQuaternion::from_euler_angles(r, p, y),
            ),
            stroke_m: cell.gripper.stroke_mm * 1e-3,
            last: None,
            velocity: Vector3::zeros(),
            started: Instant::now(),
        })
    }

    /// The addresses served.
    pub fn ports(&self) -> Ports {
        Ports {
            rtde: self.rtde.addr(),
            script: self.script.addr(),
            dashboard: self.dash.addr(),
            gripper: self.gripper.addr(),
        }
    }

    /// The safety panel (fault injection).
    pub fn panel(&self) -> &SafetyPanel {
        &self.shared.panel
    }

    /// A handle for fault injection from another thread (the twin's world).
    pub fn faults(&self) -> ControllerFaults {
        ControllerFaults {
            shared: self.shared.clone(),
            rtde: self.rtde.faults(),
        }
    }

    /// The program's state.
    pub fn program_state(&self) -> ProgramState {
        self.runner.state()
    }

    /// The TCP's measured linear speed, m/s.
    pub fn speed(&self) -> f64 {
        self.velocity.norm()
    }

    /// One controller cycle of `dt_s`: start a received program, run the program on the
    /// inputs, drive the fingers, step the robot model and publish the outputs.
    pub fn cycle(&mut self, robot: &mut Robot, dt_s: f64) -> Option<String> {
        let mut said = None;
        let inputs = self.rtde.inputs();
        if let Some(text) = locked(&self.shared.program).take() {
            match ServoParams::parse(&text) {
                Ok(p) => {
                    self.runner.start(p, &inputs);
                    said = Some(format!("control program started: {p}"));
                }
                Err(e) => {
                    self.runner.halt();
                    said = Some(format!("program refused: {e}"));
                }
            }
        }
        let (mode, bits) = self.shared.panel.words();
        if bits & safety_bits::NORMAL_MODE == 0 {
            if self.runner.running() {
                said = Some(format!("safety stop (safety_mode {mode}): program halted"));
            }
            self.runner.halt();
            robot.set_target(robot.tcp());
        }
        if let Some(e) = self
            .runner
            .cycle(&inputs, robot, &self.world_from_base, &self.velocity)
        {
            said = Some(format!("control program: {e:?}"));
        }
        let g = *locked(&self.shared.gripper);
        if g.act == 1 && g.gto == 1 {
            robot.set_finger_target(self.stroke_m * (1.0 - f64::from(g.pos) / 255.0));
        }
        robot.step(dt_s);
        let now = self.started.elapsed().as_secs_f64();
        let tcp = robot.tcp();
        if let Some((prev, t)) = self.last
            && now > t
        {
            self.velocity = (tcp.translation.vector - prev.translation.vector) / (now - t);
        }
        self.last = Some((tcp, now));
        self.running_flag();
        let (width, target) = robot.fingers();
        {
            let mut g = locked(&self.shared.gripper);
            g.status_pos = ((1.0 - width / self.stroke_m).clamp(0.0, 1.0) * 255.0).round() as u8;
            g.status_obj = if robot.fingers_blocked() {
                if target < width { 2 } else { 1 }
            } else if (width - target.min(self.stroke_m)).abs() < 1e-6 {
                3
            } else {
                0
            };
        }
        let base = self.world_from_base.inverse() * tcp;
        let v = self
            .world_from_base
            .inverse_transform_vector(&self.velocity);
        let state = self.runner.state();
        let running = self.runner.running();
        self.rtde.update(|s: &mut ControllerState| {
            s.timestamp_s = now;
            s.tcp_pose = to_ur(&base);
            s.tcp_speed = [v.x, v.y, v.z, 0.0, 0.0, 0.0];
            s.robot_mode = robot_mode::RUNNING;
            s.safety_mode = mode;
            s.safety_status_bits = bits;
            s.runtime_state = if running {
                runtime_state::PLAYING
            } else {
                runtime_state::STOPPED
            };
            s.robot_status_bits = robot_bits::POWER_ON
                | if running {
                    robot_bits::PROGRAM_RUNNING
                } else {
                    0
                };
            s.output_int[regs::FIRST] = state.code();
            s.output_int[regs::FIRST + 1] = inputs.int[regs::FIRST];
        });
        said
    }

    fn running_flag(&self) {
        self.shared
            .running
            .store(self.runner.running(), Ordering::Relaxed);
    }
}

/// The script interface: the bytes until the peer closes are one program (at most 1 MiB).
fn receive_program(mut stream: std::net::TcpStream, stop: &AtomicBool, shared: &Shared) {
    use std::io::Read;
    let mut text = Vec::new();
    let mut chunk = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => {
                text.extend_from_slice(&chunk[..n]);
                if text.len() > 1 << 20 {
                    tracing::warn!("ur-script: a program over 1 MiB: refused");
                    return;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) => {}
            Err(_) => return,
        }
    }
    match String::from_utf8(text) {
        Ok(t) => *locked(&shared.program) = Some(t),
        Err(_) => tracing::warn!("ur-script: a program that is not UTF-8: refused"),
    }
}

fn dashboard_reply(shared: &Shared, line: &str) -> String {
    let Some(c) = Command::parse(line) else {
        return format!("could not understand: '{line}'");
    };
    let (mode, _) = shared.panel.words();
    match c {
        Command::PowerOn => {
            shared.powered.store(true, Ordering::Relaxed);
            "Powering on".into()
        }
        Command::PowerOff => {
            shared.powered.store(false, Ordering::Relaxed);
            "Powering off".into()
        }
        Command::BrakeRelease => {
            shared.released.store(true, Ordering::Relaxed);
            "Brake releasing".into()
        }
        Command::UnlockProtectiveStop => match shared.panel.unlock() {
            Ok(()) => "Protective stop releasing".into(),
            Err(why) => why.into(),
        },
        Command::ClosePopup => "closing popup".into(),
        Command::CloseSafetyPopup => "closing safety popup".into(),
        Command::RobotMode => format!(
            "Robotmode: {}",
            if shared.powered.load(Ordering::Relaxed) {
                "RUNNING"
            } else {
                "POWER_OFF"
            }
        ),
        Command::SafetyStatus => format!("Safetystatus: {}", dashboard::safety_mode_name(mode)),
        Command::PolyscopeVersion => "URSoftware 5.15.0 (softjig twin)".into(),
        Command::SerialNumber => "20260000000".into(),
        Command::IsInRemoteControl => "true".into(),
        Command::ProgramState => {
            if shared.running.load(Ordering::Relaxed) {
                "PLAYING softjig_servo".into()
            } else {
                "STOPPED <unnamed>".into()
            }
        }
    }
}

fn gripper_reply(shared: &Shared, line: &str) -> String {
    let mut g = locked(&shared.gripper);
    match Request::parse(line) {
        Ok(Request::Set(vars)) => {
            for (var, v) in vars {
                match var {
                    Var::Act => g.act = v,
                    Var::Gto => g.gto = v,
                    Var::Pos => g.pos = v,
                    Var::Spe => g.spe = v,
                    Var::For => g.force = v,
                    _ => {}
                }
            }
            "ack".into()
        }
        Ok(Request::Get(var)) => {
            let v = match var {
                Var::Act => g.act,
                Var::Gto => g.gto,
                Var::Sta => {
                    if g.act == 1 {
                        3
                    } else {
                        0
                    }
                }
                Var::Pos => g.status_pos,
                Var::Obj => g.status_obj,
                Var::Spe => g.spe,
                Var::For => g.force,
                Var::Pre => g.pos,
                Var::Flt => 0,
            };
            format!("{} {v}", var.name())
        }
        Err(_) => "?".into(),
    }
}
