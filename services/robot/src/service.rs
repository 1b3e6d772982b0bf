//! The bridge as a process: its threads over iceoryx2, the driver and the gripper socket.
//!
//! * the main thread: the [`Runtime`] (heartbeat, status). Its first heartbeat, which the
//!   launcher takes as ready, goes out only once the control program servos.
//! * [`rtde_loop`]: one RTDE data package per controller cycle (the process's real-time
//!   settings apply to it): the newest setpoint, the state, a stop, the input package.
//! * [`gripper_loop`]: the Robotiq socket, request-reply, off the RTDE loop.

use crate::bridge::{Bridge, FingerState, Mailbox};
use crate::driver::{ArmSample, DriverError, RobotDriver};
use crate::frames::BaseFrame;
use crate::gripper::Fingers;
use crate::safety::StopCause;
use crate::stats::CycleStats;
use crate::ur::{self, UrDriver};
use softjig_shared::config::CellConfig;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::{EStop, GripperAction, Holding, Reason, ServiceId};
use softjig_ur::robotiq;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Robot;

/// The bridge: connects, starts the control program, reports ready (its first heartbeat) once
/// the program servos and the measured pose is published, then runs until SIGINT/SIGTERM or
/// the controller is lost.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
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
            .spawn(move || {
                let mut stats = CycleStats::default();
                let r = rtde_loop(
                    &instance,
                    &cell,
                    &stop,
                    (&cmd, &fingers),
                    &ready_tx,
                    &mut stats,
                );
                tracing::info!("robot: {}", stats.summary());
                r
            })
            .map_err(|e| RuntimeError::Service(format!("cannot start the RTDE thread: {e}")))?
    };
    let gripper = {
        let (cell, stop) = (rt.cell.clone(), stop.clone());
        let (cmd, fingers) = (mailbox_cmd.clone(), mailbox_fingers.clone());
        std::thread::Builder::new()
            .name("robot-gripper".into())
            .spawn(move || gripper_loop(&cell, &stop, &cmd, &fingers))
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

/// The gripper thread's poll period.
const GRIPPER_POLL: Duration = Duration::from_millis(20);

/// How long the program may take to start servoing after it was sent.
const PROGRAM_START: Duration = Duration::from_secs(5);

/// The RTDE loop until `stop` or a lost controller: connects, sends the control program once
/// the counter advances, reports `ready` once it servos, then one cycle per data package.
/// `mailboxes`: gripper commands out, finger states in. Each cycle's timing goes to `stats`.
pub fn rtde_loop(
    instance: &str,
    cell: &CellConfig,
    stop: &AtomicBool,
    (commands, fingers): (&Mailbox, &Mailbox),
    ready: &std::sync::mpsc::Sender<Result<(), String>>,
    stats: &mut CycleStats,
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
    let period_ns = (1e9 / cfg.rtde_frequency_hz) as u64;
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
        stats.received(now, period_ns);
        let mut newest = None;
        while let Some(sp) = setpoints.take().map_err(|e| e.to_string())? {
            // trajgen sends an open or a close on one setpoint and Keep after it: a Keep never
            // replaces a command the gripper thread has not taken yet.
            if sp.gripper.action != GripperAction::Keep {
                commands.put_command(&sp.gripper);
            }
            newest = Some(sp);
        }
        setpoints.clear_events();
        if let Some(sp) = newest {
            bridge.on_setpoint(&sp);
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
            Some(t) => {
                driver.send_target(&t).map_err(|e| e.0)?;
                let sent = softjig_shared::time::monotonic_ns();
                stats.sent(now, sent, newest.map(|sp| sp.stamp_ns));
            }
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
                Some(_) if crate::safety::program_running(&sample) => {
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
pub fn gripper_loop(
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
    let mut polls = 0u32;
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
        // The opening and the object every poll; activation and faults every 10th.
        let s = robotiq::Status {
            activation: 3,
            position: g.get(robotiq::Var::Pos).map_err(io)?,
            object: g.get(robotiq::Var::Obj).map_err(io)?,
            fault: if polls.is_multiple_of(10) {
                g.get(robotiq::Var::Flt).map_err(io)?
            } else {
                0
            },
        };
        polls = polls.wrapping_add(1);
        if s.fault != 0 {
            return Err(format!("gripper {addr}: fault {}", s.fault));
        }
        fingers.put_fingers(FingerState {
            width_m: f.width_at(s.position),
            holding: Fingers::holding(&s, grasp),
        });
        // 50 Hz: the fingers move 2 mm between polls at full speed.
        std::thread::sleep(GRIPPER_POLL);
    }
    Ok(())
}
