//! The trajgen process: the main thread keeps the service alive (heartbeat, status, signals);
//! a real-time thread runs the control loop over iceoryx2.
//!
//! The control thread opens its own iceoryx2 node (ports of the single-threaded `ipc` service
//! stay on the thread that made them). It waits for the robot's first measured state, so the
//! first setpoint equals where the robot is, then runs [`control::run`]. SIGINT/SIGTERM reach
//! the main thread's `WaitSet`; it raises a flag the loop polls, the loop brakes to rest, and
//! both threads end with exit 0.

use crate::SERVICE;
use crate::control::{self, LoopConfig, LoopIo, Poll};
use crate::limits::{Limits, Workspace};
use crate::motion::Generator;
use iceoryx2::prelude::*;
use softjig_shared::convert::pose_to_isometry;
use softjig_shared::ipc::{self, Ipc, IpcError, Pub, Sub};
use softjig_shared::service::{CommonArgs, RtThread, Runtime, RuntimeError, Shutdown};
use softjig_shared::topics::{
    EStops, Heartbeats, MotionCommands, MotionStatuses, RobotSetpoints, RobotStates,
};
use softjig_shared::{MotionStatus, RobotSetpoint, RobotState, ServiceId, telemetry, time};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::time::Duration;

/// What the control thread is doing, for the status detail.
#[derive(Debug, Default)]
struct Shared {
    stop: AtomicBool,
    phase: AtomicU8,
    overruns: AtomicU64,
    failed: AtomicBool,
    /// The control thread's scheduling, as read back from the OS.
    sched: std::sync::Mutex<String>,
}

/// Every how many cycles a setpoint goes to rerun (100 Hz at 1 kHz).
const TRACE_EVERY: u64 = 10;
/// Points of the TCP path kept in the 3-D view (20 s at 100 Hz).
const PATH_POINTS: usize = 2000;

const WAITING: u8 = 0;
const RUNNING: u8 = 1;
const ENDED: u8 = 2;

/// The iceoryx2 side of the loop.
struct IpcIo<'a> {
    commands: Sub<MotionCommands>,
    estops: Sub<EStops>,
    heartbeats: Sub<Heartbeats>,
    setpoints: Pub<RobotSetpoints>,
    statuses: Pub<MotionStatuses>,
    shared: &'a Shared,
    /// Decimated setpoints for the rerun logger thread (`try_send`: never blocks the loop).
    trace: Option<SyncSender<RobotSetpoint>>,
    heartbeat_timeout_ns: u64,
    last_supervisor_ns: Option<u64>,
    supervisor_lost: bool,
}

impl LoopIo for IpcIo<'_> {
    fn poll(&mut self, generator: &mut Generator, now_ns: u64) -> Poll {
        let mut got = false;
        while let Ok(Some(cmd)) = self.commands.take() {
            got = true;
            // A refused command is reported in the status; nothing else to do here.
            let _ = generator.command(&cmd);
        }
        if got {
            self.commands.clear_events();
        }
        got = false;
        while let Ok(Some(e)) = self.estops.take() {
            got = true;
            if e.engaged {
                generator.stop("E-stop engaged");
            }
        }
        if got {
            self.estops.clear_events();
        }
        got = false;
        while let Ok(Some(hb)) = self.heartbeats.take() {
            got = true;
            if hb.service == ServiceId::Supervisor {
                self.last_supervisor_ns = Some(hb.stamp_ns);
                self.supervisor_lost = false;
            }
        }
        if got {
            self.heartbeats.clear_events();
        }
        if let Some(last) = self.last_supervisor_ns
            && !self.supervisor_lost
            && now_ns.saturating_sub(last) > self.heartbeat_timeout_ns
        {
            self.supervisor_lost = true;
            if generator.is_moving() {
                generator.stop("lost the supervisor's heartbeat");
            }
        }
        if self.shared.stop.load(Ordering::Relaxed) {
            Poll::Shutdown
        } else {
            Poll::Continue
        }
    }

    fn publish_setpoint(&mut self, setpoint: &RobotSetpoint) {
        // A failed send (no shared memory left) shows up as a missing setpoint at the robot,
        // whose own watchdog stops it; the loop must not block or log here.
        let _ = self.setpoints.send(*setpoint);
        if let Some(tx) = &self.trace
            && setpoint.seq.is_multiple_of(TRACE_EVERY)
        {
            // A full channel drops the sample: monitoring must never slow the loop.
            let _ = tx.try_send(*setpoint);
        }
    }

    fn publish_status(&mut self, status: &MotionStatus) {
        self.shared
            .overruns
            .store(status.control.overruns, Ordering::Relaxed);
        let _ = self.statuses.send(*status);
    }
}

/// Waits for the robot's first measured state; `None` when asked to stop first.
fn first_robot_state(
    node: &iceoryx2::node::Node<Ipc>,
    shared: &Shared,
) -> Result<Option<RobotState>, IpcError> {
    let states = Sub::<RobotStates>::open(node)?;
    if let Some(s) = states.take()? {
        return Ok(Some(s));
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let _guard = waitset
        .attach_notification(states.listener())
        .map_err(ipc::waitset_error)?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(ipc::waitset_error)?;
    loop {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(ipc::waitset_error)?;
        states.clear_events();
        if let Some(s) = states.take()? {
            return Ok(Some(s));
        }
        if shared.stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
    }
}

/// Logs the setpoints the loop hands over: position, velocity and acceleration as time series,
/// the TCP pose and its path in 3-D. Wakes every 20 ms and drains (it never parks on the channel,
/// so the loop's `try_send` never has a sleeper to wake).
fn logger_thread(rec: telemetry::RecordingStream, rx: Receiver<RobotSetpoint>) {
    use telemetry::paths;
    let mut path: Vec<[f32; 3]> = Vec::with_capacity(PATH_POINTS);
    let mut since_path = 0;
    loop {
        let next = time::monotonic_ns() + 20_000_000;
        loop {
            let sp = match rx.try_recv() {
                Ok(sp) => sp,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    let _ = rec.flush_blocking();
                    return;
                }
            };
            telemetry::set_time(&rec, sp.stamp_ns);
            let p = sp.tcp.position_m;
            let [w, x, y, z] = sp.tcp.orientation_wxyz;
            let lin = |v: &[f64; 6]| [v[0], v[1], v[2]];
            let _ = rec.log(paths::SETPOINT_POSITION, &rerun::Scalars::new(p));
            let _ = rec.log(
                paths::SETPOINT_VELOCITY,
                &rerun::Scalars::new(lin(&sp.velocity)),
            );
            let _ = rec.log(
                paths::SETPOINT_ACCELERATION,
                &rerun::Scalars::new(lin(&sp.acceleration)),
            );
            let pf = p.map(|v| v as f32);
            let _ = rec.log(
                paths::TCP,
                &rerun::Transform3D::from_translation_rotation(
                    pf,
                    rerun::Quaternion::from_xyzw([x as f32, y as f32, z as f32, w as f32]),
                ),
            );
            if path.len() == PATH_POINTS {
                path.remove(0);
            }
            path.push(pf);
            since_path += 1;
            if since_path >= 10 {
                since_path = 0;
                let _ = rec.log(paths::TCP_PATH, &rerun::LineStrips3D::new([path.clone()]));
            }
        }
        time::sleep_until_ns(next);
    }
}

fn control_thread(
    instance: String,
    cell: softjig_shared::config::CellConfig,
    realtime: softjig_shared::config::RealtimeConfig,
    shared: Arc<Shared>,
    trace: Option<SyncSender<RobotSetpoint>>,
) -> Result<(), String> {
    // Real-time settings first: memory locked and stack pre-faulted before anything else runs.
    let sched = softjig_shared::realtime::apply_or_fallback("trajgen", &realtime)
        .map_err(|e| e.to_string())?;
    tracing::info!("trajgen: control thread {sched}");
    if let Ok(mut s) = shared.sched.lock() {
        *s = sched;
    }
    let node = ipc::node(&instance, SERVICE, false).map_err(|e| e.to_string())?;
    let Some(start) = first_robot_state(&node, &shared).map_err(|e| e.to_string())? else {
        return Ok(());
    };
    let limits = Limits::from_config(&cell.motion);
    let workspace = Workspace::from_config(&cell.motion);
    let cfg = LoopConfig::from_rates(cell.motion.rate_hz, cell.motion.status_rate_hz);
    let mut generator = Generator::new(
        pose_to_isometry(&start.tcp),
        limits,
        workspace,
        cfg.period_ns as f64 * 1e-9,
    )?;
    let open = |e: IpcError| e.to_string();
    let mut io = IpcIo {
        commands: Sub::open(&node).map_err(open)?,
        estops: Sub::open(&node).map_err(open)?,
        heartbeats: Sub::open(&node).map_err(open)?,
        setpoints: Pub::open(&node).map_err(open)?,
        statuses: Pub::open(&node).map_err(open)?,
        shared: &shared,
        trace,
        heartbeat_timeout_ns: cell.timing.heartbeat_timeout_ms * 1_000_000,
        last_supervisor_ns: None,
        supervisor_lost: false,
    };
    tracing::info!(
        "trajgen: robot state received; control loop at {} Hz",
        cell.motion.rate_hz
    );
    shared.phase.store(RUNNING, Ordering::Relaxed);
    let mut timing = control::LoopTiming::default();
    let report = control::run(&mut generator, &mut io, &cfg, |t| timing.record(t));
    tracing::info!(
        "trajgen: control loop ended after {} cycles, {} overruns in {} late cycles; {}",
        report.cycles,
        report.overruns,
        report.late_cycles,
        timing.summary()
    );
    Ok(())
}

/// configure → run (main thread: liveness; control thread: the loop) → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure_with(SERVICE, args, RtThread::Own)?;
    let realtime = rt.realtime();
    let shared = Arc::new(Shared::default());
    let thread_shared = shared.clone();
    let (instance, cell) = (rt.instance.clone(), rt.cell.clone());
    let (trace, logger) =
        match telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)? {
            Some(rec) => {
                let (tx, rx) = std::sync::mpsc::sync_channel(1024);
                let logger = std::thread::Builder::new()
                    .name("trajgen-rerun".into())
                    .spawn(move || logger_thread(rec, rx))
                    .map_err(|e| {
                        RuntimeError::Service(format!("cannot start the rerun logger: {e}"))
                    })?;
                (Some(tx), Some(logger))
            }
            None => (None, None),
        };
    let control = std::thread::Builder::new()
        .name("trajgen-control".into())
        .spawn(move || {
            let result = control_thread(instance, cell, realtime, thread_shared.clone(), trace);
            if let Err(e) = &result {
                tracing::error!("trajgen: control loop failed: {e}");
                thread_shared.failed.store(true, Ordering::Relaxed);
            }
            thread_shared.phase.store(ENDED, Ordering::Relaxed);
            result
        })
        .map_err(|e| RuntimeError::Service(format!("cannot start the control thread: {e}")))?;
    rt.set_detail("waiting for the robot's first state");
    let outcome = rt.run_while(|| {
        let sched = shared.sched.lock().map(|s| s.clone()).unwrap_or_default();
        match shared.phase.load(Ordering::Relaxed) {
            WAITING => rt.set_detail(&format!(
                "waiting for the robot's first state; control thread {sched}"
            )),
            RUNNING => rt.set_detail(&format!(
                "control loop running ({sched}), {} overruns",
                shared.overruns.load(Ordering::Relaxed)
            )),
            _ => return false,
        }
        true
    });
    shared.stop.store(true, Ordering::Relaxed);
    let joined = control
        .join()
        .map_err(|_| RuntimeError::Service("the control thread panicked".into()))?;
    // The control thread dropped its sender: the logger drains, flushes and ends.
    if let Some(logger) = logger {
        let _ = logger.join();
    }
    joined.map_err(RuntimeError::Service)?;
    if shared.failed.load(Ordering::Relaxed) {
        return Err(RuntimeError::Service("control loop failed".into()));
    }
    outcome
}
