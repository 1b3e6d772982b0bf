//! `robot`: the robot bridge, `robot probe` for commissioning and `robot dashboard` for the
//! operator's actions.

use clap::{Parser, Subcommand, ValueEnum};
use softjig_robot::bridge::{Bridge, FingerState, Mailbox};
use softjig_robot::driver::{ArmSample, DriverError, RobotDriver};
use softjig_robot::frames::BaseFrame;
use softjig_robot::gripper::Fingers;
use softjig_robot::safety::StopCause;
use softjig_robot::ur::{self, UrDriver};
use softjig_shared::config::{CellConfig, RobotConfig};
use softjig_shared::service::{self, CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::{EStop, Holding, Reason, ServiceId};
use softjig_ur::dashboard::{self, Command as DashCommand};
use softjig_ur::robotiq;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const SERVICE: ServiceId = ServiceId::Robot;

/// The arm and its gripper for the cell: a Universal Robots controller over RTDE, softjig's
/// control program, a Robotiq gripper over the URCap's socket.
#[derive(Debug, Parser)]
#[command(name = "robot", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Connect, print the controller's version, modes, safety status, TCP pose and the
    /// gripper's state once, and exit (the commissioning check).
    Probe {
        /// The controller's host (default: [robot] host of the config).
        #[arg(long)]
        host: Option<String>,
        /// The cell config.
        #[arg(long, value_name = "FILE", default_value = "config/cell.toml")]
        config: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// An operator's action through the dashboard server; never automatic after a stop.
    Dashboard {
        /// What to do.
        action: Action,
        /// The controller's host (default: [robot] host of the config).
        #[arg(long)]
        host: Option<String>,
        /// The cell config.
        #[arg(long, value_name = "FILE", default_value = "config/cell.toml")]
        config: PathBuf,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Action {
    PowerOn,
    BrakeRelease,
    UnlockProtectiveStop,
    ClosePopup,
    Status,
}

fn robot_config(config: &Path, host: Option<String>) -> Result<RobotConfig, String> {
    let cell = CellConfig::load(config).map_err(|e| e.to_string())?;
    let mut r = cell.robot;
    if let Some(h) = host {
        r.host = h;
    }
    Ok(r)
}

fn probe(cfg: &RobotConfig, stroke_mm: f64, json: bool) -> Result<(), String> {
    use softjig_ur::rtde::client::Client;
    let addr = ur::address(cfg, cfg.rtde_port).map_err(|e| e.0)?;
    let timeout = Duration::from_millis(cfg.connect_timeout_ms);
    let mut c = Client::connect(addr, timeout).map_err(|e| format!("RTDE {addr}: {e}"))?;
    // Outputs only: a probe never claims the inputs a running bridge writes.
    let recipe = c
        .setup_outputs(cfg.rtde_frequency_hz, &ur::OUTPUTS)
        .map_err(|e| format!("RTDE output recipe: {e}"))?;
    c.start().map_err(|e| format!("RTDE start: {e}"))?;
    let mut values: Vec<_> = recipe.variables.iter().map(|(_, t)| t.zero()).collect();
    c.receive_into(&recipe, &mut values)
        .map_err(|e| format!("RTDE data package: {e}"))?;
    let num = |i: usize| values[i].as_f64().unwrap_or(f64::NAN);
    let pose = match values[1] {
        softjig_ur::rtde::Value::Vector6d(p) => p,
        _ => [f64::NAN; 6],
    };
    let v = c.version;
    let (robot_mode, safety_mode) = (num(4) as i32, num(5) as i32);
    let gripper = robotiq_status(cfg, stroke_mm);
    if json {
        let gripper = match &gripper {
            Ok((s, width)) => serde_json::json!({
                "activation": s.activation, "position": s.position, "object": s.object,
                "fault": s.fault, "width_m": width}),
            Err(e) => serde_json::json!({ "error": e }),
        };
        println!(
            "{}",
            serde_json::json!({
                "controller_version": format!("{}.{}.{}.{}", v.major, v.minor, v.bugfix, v.build),
                "robot_mode": robot_mode,
                "robot_mode_name": dashboard::robot_mode_name(robot_mode),
                "safety_mode": safety_mode,
                "safety_mode_name": dashboard::safety_mode_name(safety_mode),
                "safety_status_bits": num(6) as u32,
                "runtime_state": num(7) as u32,
                "program_state": num(9) as i32,
                "tcp_pose_base": pose,
                "gripper": gripper,
            })
        );
    } else {
        println!(
            "{addr}: controller {}.{}.{}.{}, robot mode {robot_mode} ({}), safety {safety_mode} ({})",
            v.major,
            v.minor,
            v.bugfix,
            v.build,
            dashboard::robot_mode_name(robot_mode),
            dashboard::safety_mode_name(safety_mode)
        );
        println!(
            "TCP (base frame): x {:.4} y {:.4} z {:.4} m, rotation vector {:.4} {:.4} {:.4} rad",
            pose[0], pose[1], pose[2], pose[3], pose[4], pose[5]
        );
        match gripper {
            Ok((s, width)) => println!(
                "gripper: active {}, POS {} ({:.1} mm), OBJ {}, FLT {}",
                s.activation == 3,
                s.position,
                width * 1e3,
                s.object,
                s.fault
            ),
            Err(e) => println!("gripper: {e}"),
        }
    }
    Ok(())
}

fn robotiq_status(cfg: &RobotConfig, stroke_mm: f64) -> Result<(robotiq::Status, f64), String> {
    let addr = ur::address(cfg, cfg.gripper_port).map_err(|e| e.0)?;
    let mut g = robotiq::Client::connect(addr, Duration::from_millis(cfg.connect_timeout_ms))
        .map_err(|e| format!("gripper {addr}: {e}"))?;
    let s = g.status().map_err(|e| format!("gripper {addr}: {e}"))?;
    let f = Fingers::from_config(cfg, stroke_mm);
    Ok((s, f.width_at(s.position)))
}

fn dashboard_action(cfg: &RobotConfig, action: Action) -> Result<(), String> {
    let addr = ur::address(cfg, cfg.dashboard_port).map_err(|e| e.0)?;
    let mut d = dashboard::Client::connect(addr, Duration::from_millis(cfg.connect_timeout_ms))
        .map_err(|e| format!("dashboard {addr}: {e}"))?;
    let ask =
        |d: &mut dashboard::Client, c| d.send(c).map_err(|e| format!("dashboard {addr}: {e}"));
    match action {
        Action::PowerOn => println!("{}", ask(&mut d, DashCommand::PowerOn)?),
        Action::BrakeRelease => println!("{}", ask(&mut d, DashCommand::BrakeRelease)?),
        Action::UnlockProtectiveStop => {
            println!("{}", ask(&mut d, DashCommand::UnlockProtectiveStop)?)
        }
        Action::ClosePopup => println!("{}", ask(&mut d, DashCommand::ClosePopup)?),
        Action::Status => {
            for c in [
                DashCommand::RobotMode,
                DashCommand::SafetyStatus,
                DashCommand::ProgramState,
                DashCommand::IsInRemoteControl,
            ] {
                println!("{}", ask(&mut d, c)?);
            }
        }
    }
    Ok(())
}

/// The bridge: connects, starts the control program, reports ready (its first heartbeat) once
/// the program servos and the measured pose is published, then runs until SIGINT/SIGTERM or
/// the controller is lost.
fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let stop = Arc::new(AtomicBool::new(false));
    let mailbox_cmd = Arc::new(Mailbox::default());
    let mailbox_fingers = Arc::new(Mailbox::default());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let rtde = {
        let (instance, cell, stop) = (rt.instance.clone(), rt.cell.clone(), stop.clone());
        let (cmd, fingers) = (mailbox_cmd.clone(), mailbox_fingers.clone());
        std::thread::Builder::new()
            .name("robot-rtde".into())
            .spawn(move || rtde_thread(&instance, &cell, &stop, &cmd, &fingers, &ready_tx))
            .map_err(|e| RuntimeError::Service(format!("cannot start the RTDE thread: {e}")))?
    };
    let gripper = {
        let (cell, stop) = (rt.cell.clone(), stop.clone());
        let (cmd, fingers) = (mailbox_cmd.clone(), mailbox_fingers.clone());
        std::thread::Builder::new()
            .name("robot-gripper".into())
            .spawn(move || gripper_thread(&cell, &stop, &cmd, &fingers))
            .map_err(|e| RuntimeError::Service(format!("cannot start the gripper thread: {e}")))?
    };
    // No heartbeat before the program servos: the launcher takes the first one as ready.
    let result = loop {
        match ready_rx.recv_timeout(Duration::from_millis(50)) {
            Ok(Ok(())) => {
                tracing::info!("robot: the control program servos; ready");
                rt.set_detail("servoing");
                break rt.run_while(|| !rtde.is_finished() && !gripper.is_finished());
            }
            Ok(Err(e)) => break Err(RuntimeError::Service(e)),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                if let Some(how) = rt.stop_requested() {
                    break Ok(how);
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                break Err(RuntimeError::Service(
                    "the RTDE thread ended before the program ran".into(),
                ));
            }
        }
    };
    stop.store(true, Ordering::Relaxed);
    let rtde_result = rtde
        .join()
        .map_err(|_| RuntimeError::Service("the RTDE thread panicked".into()))?;
    let gripper_result = gripper
        .join()
        .map_err(|_| RuntimeError::Service("the gripper thread panicked".into()))?;
    let how = result?;
    rtde_result.map_err(RuntimeError::Service)?;
    gripper_result.map_err(RuntimeError::Service)?;
    Ok(how)
}

/// How long the program may take to start servoing after it was sent.
const PROGRAM_START: Duration = Duration::from_secs(5);

fn rtde_thread(
    instance: &str,
    cell: &CellConfig,
    stop: &AtomicBool,
    commands: &Mailbox,
    fingers: &Mailbox,
    ready: &std::sync::mpsc::Sender<Result<(), String>>,
) -> Result<(), String> {
    use softjig_shared::ipc::{self, Pub, Sub};
    use softjig_shared::topics::{EStops, RobotSetpoints, RobotStates};
    let fail = |e: String| {
        let _ = ready.send(Err(e.clone()));
        e
    };
    let node = ipc::node(instance, SERVICE, false).map_err(|e| fail(e.to_string()))?;
    let setpoints = Sub::<RobotSetpoints>::open(&node).map_err(|e| fail(e.to_string()))?;
    let states = Pub::<RobotStates>::open(&node).map_err(|e| fail(e.to_string()))?;
    let estops = Pub::<EStops>::open(&node).map_err(|e| fail(e.to_string()))?;
    let cfg = &cell.robot;
    let mut driver = UrDriver::connect(cfg).map_err(|e| fail(e.0))?;
    let v = driver.version();
    tracing::info!(
        "robot: RTDE to {}:{} (controller {}.{}.{}), {} Hz",
        cfg.host,
        cfg.rtde_port,
        v.major,
        v.minor,
        v.bugfix,
        cfg.rtde_frequency_hz
    );
    let mut bridge = Bridge::new(BaseFrame::from_config(cfg));
    let mut finger_state = FingerState {
        width_m: f64::NAN,
        holding: Holding::Nothing,
    };
    let estop = |why: &StopCause| {
        tracing::error!("robot: {why}");
        estops.send(EStop {
            stamp_ns: softjig_shared::time::monotonic_ns(),
            engaged: true,
            source: Reason::new(&why.to_string()),
        })
    };
    // The watchdog counter advances from the first package; the program is sent once the
    // bridge is writing, so it never starts on a silent register.
    let mut sent_at: Option<Instant> = None;
    let mut is_ready = false;
    loop {
        let sample: ArmSample = match driver.next_sample() {
            Ok(s) => s,
            Err(DriverError(why)) => {
                if let Some(c) = bridge.lost(&why) {
                    let _ = estop(&c);
                }
                return Err(fail(format!("robot: {why}")));
            }
        };
        let now = softjig_shared::time::monotonic_ns();
        let mut newest = None;
        while let Some(sp) = setpoints.take().map_err(|e| e.to_string())? {
            newest = Some(sp);
        }
        setpoints.clear_events();
        if let Some(sp) = newest {
            bridge.on_setpoint(&sp);
            commands.put_command(&sp.gripper);
        }
        if let Some(f) = fingers.fingers() {
            finger_state = f;
        }
        let cause = driver.stop_cause(&sample);
        let step = bridge.step(&sample, cause, finger_state, now);
        states.send(step.state).map_err(|e| e.to_string())?;
        if let Some(c) = &step.stopped {
            estop(c).map_err(|e| e.to_string())?;
            let _ = driver.stop();
        }
        if stop.load(Ordering::Relaxed) {
            // SIGINT/SIGTERM: the arm stops under the program's own deceleration.
            let _ = driver.stop();
            return Ok(());
        }
        match step.target {
            Some(t) => driver.send_target(&t).map_err(|e| e.0)?,
            None if !is_ready => {
                return Err(fail(format!(
                    "robot: stopped before the program ran: {}",
                    bridge.stopped().map_or_else(String::new, |c| c.to_string())
                )));
            }
            None => {}
        }
        if !is_ready {
            match sent_at {
                None => {
                    UrDriver::send_program(cfg).map_err(|e| fail(e.0))?;
                    sent_at = Some(Instant::now());
                }
                Some(_) if softjig_robot::safety::program_running(&sample) => {
                    is_ready = true;
                    let _ = ready.send(Ok(()));
                }
                Some(t) if t.elapsed() > PROGRAM_START => {
                    return Err(fail(format!(
                        "robot: the control program did not start within {} s (program state {:?}, runtime state {}); is the arm in remote control, powered and released?",
                        PROGRAM_START.as_secs(),
                        ur::program_state(&sample),
                        sample.runtime_state
                    )));
                }
                Some(_) => {}
            }
        }
    }
}

/// The gripper's socket is request-reply (ms per exchange): kept off the RTDE loop. A new
/// command is sent at once; the state is read between commands.
fn gripper_thread(
    cell: &CellConfig,
    stop: &AtomicBool,
    commands: &Mailbox,
    fingers: &Mailbox,
) -> Result<(), String> {
    let cfg = &cell.robot;
    let f = Fingers::from_config(cfg, cell.gripper.stroke_mm);
    let addr = ur::address(cfg, cfg.gripper_port).map_err(|e| e.0)?;
    let mut g = robotiq::Client::connect(addr, Duration::from_millis(cfg.connect_timeout_ms))
        .map_err(|e| format!("gripper {addr}: {e}"))?;
    let io = |e: robotiq::GripperError| format!("gripper {addr}: {e}");
    if g.get(robotiq::Var::Sta).map_err(io)? != 3 {
        g.set(&[(robotiq::Var::Act, 1)]).map_err(io)?;
    }
    let (mut last, mut grasp) = (None, Holding::Nothing);
    while !stop.load(Ordering::Relaxed) {
        if let Some(cmd) = commands.command()
            && Some(cmd) != last
        {
            if let Some(set) = f.set_for(&cmd) {
                g.set(&set).map_err(io)?;
                grasp = cmd.grasp;
            }
            last = Some(cmd);
        }
        let s = g.status().map_err(io)?;
        if s.fault != 0 {
            return Err(format!("gripper {addr}: fault {}", s.fault));
        }
        fingers.put_fingers(FingerState {
            width_m: f.width_at(s.position),
            holding: Fingers::holding(&s, grasp),
        });
        // The status takes four exchanges; a short pause keeps the socket from spinning.
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let done = |r: Result<(), String>| match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    };
    match cli.command {
        Some(Command::Probe { host, config, json }) => done((|| {
            let cell = CellConfig::load(&config).map_err(|e| e.to_string())?;
            let cfg = robot_config(&config, host)?;
            probe(&cfg, cell.gripper.stroke_mm, json)
        })()),
        Some(Command::Dashboard {
            action,
            host,
            config,
        }) => done(robot_config(&config, host).and_then(|cfg| dashboard_action(&cfg, action))),
        None => {
            service::init_logging();
            service::exit_code(SERVICE, run(&cli.common))
        }
    }
}
