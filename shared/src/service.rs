//! The lifecycle every service binary shares: `configure` (flags, config, node, heartbeat and
//! status ports), `run` (a `WaitSet` loop), `shutdown` (on SIGINT/SIGTERM: finish the current
//! step, drop the iceoryx2 ports and node, exit 0).
//!
//! A service's `main` is a few lines over its library: parse its flags (which flatten
//! [`CommonArgs`]), call [`Runtime::configure`], run its loop, and return
//! [`exit_code`]. Services attach their own listeners to a `WaitSet` next to the runtime's
//! heartbeat interval and status listener, or call [`Runtime::run_until_stopped`] when they only
//! need to be alive.

use crate::config::{CellConfig, ConfigError, PartCatalog, Topology};
use crate::ipc::{self, Ipc, IpcError, Pub, Sub};
use crate::msg::{Heartbeat, Lifecycle, Reason, ServiceId, StatusReport, Text};
use crate::time::monotonic_ns;
use crate::topics::{Heartbeats, StatusReports, StatusRequests};
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetGuard;
use iceoryx2::waitset::WaitSetRunResult;
use std::cell::Cell;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The environment variable that names the topology file (the `--topology` default).
pub const TOPOLOGY_ENV: &str = "SOFTJIG_TOPOLOGY";

/// Flags every service binary takes (the launcher passes all three).
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The topology this process runs in (gives the cell config, the parts and the instance).
    #[arg(
        long,
        global = true,
        value_name = "FILE",
        env = TOPOLOGY_ENV,
        default_value = "config/topologies/sim.toml"
    )]
    pub topology: PathBuf,
    /// Override the topology's cell config.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override the topology's iceoryx2 instance.
    #[arg(long, global = true, env = ipc::INSTANCE_ENV, value_name = "NAME")]
    pub instance: Option<String>,
    /// Live monitoring: off, save:PATH (.rrd), connect[:HOST:PORT] (default 127.0.0.1:9876) or
    /// spawn (a local viewer).
    #[arg(
        long,
        global = true,
        env = crate::telemetry::RERUN_ENV,
        value_name = "SINK",
        default_value = "off"
    )]
    pub rerun: crate::telemetry::Sink,
}

impl CommonArgs {
    /// For an offline command that reads no cell config: a given `--config` is refused rather
    /// than silently ignored (the user meant it to count).
    pub fn refuse_config(&self, command: &str) -> Result<(), String> {
        match &self.config {
            Some(path) => Err(format!(
                "--config {}: `{command}` reads no cell config",
                path.display()
            )),
            None => Ok(()),
        }
    }

    /// The topology and its cell config (or the `--config` override), validated.
    pub fn load_configs(&self) -> Result<(Topology, CellConfig), ConfigError> {
        let topology = Topology::load(&self.topology).map_err(|e| {
            e.hint(&format!(
                "run from the repository root, or give --topology FILE or {TOPOLOGY_ENV}"
            ))
        })?;
        let cell = topology.load_cell(self.config.as_deref())?;
        Ok((topology, cell))
    }
}

/// Why a service could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// A config file is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// iceoryx2 failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The service's own logic failed.
    #[error("{0}")]
    Service(String),
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shutdown {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM.
    Terminate,
    /// The service finished its work.
    Finished,
}

impl From<WaitSetRunResult> for Shutdown {
    fn from(r: WaitSetRunResult) -> Self {
        match r {
            WaitSetRunResult::Interrupt => Shutdown::Interrupt,
            WaitSetRunResult::TerminationRequest => Shutdown::Terminate,
            WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {
                Shutdown::Finished
            }
        }
    }
}

/// Registers iceoryx2's signal handler (first call) and takes a pending SIGINT/SIGTERM.
fn take_termination_request() -> Option<Shutdown> {
    use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
    match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) => Some(Shutdown::Interrupt),
        Some(NonFatalFetchableSignal::Terminate) => Some(Shutdown::Terminate),
        _ => None,
    }
}

/// For an offline command that prints to stdout: a reader that stops early (`| head`) ends the
/// process quietly, as it ends any Unix tool, where Rust's `println!` would panic on the broken
/// pipe. Only for offline commands: a service keeps SIGPIPE ignored (sockets are written with
/// `MSG_NOSIGNAL` either way, so a peer that closes one is an error, not a death).
pub fn quiet_broken_pipe() {
    // SAFETY: restoring the default disposition of SIGPIPE, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// How every offline command fails: `error: <message>` on stderr and, with `--json`, also
/// `{"error": <message>, "exit_code": <code>}` on stdout (a script that reads stdout sees the
/// failure, not an empty document); exit status `code` (2 bad input, 1 a runtime failure).
pub fn fail(message: &str, json: bool, code: u8) -> ExitCode {
    eprintln!("error: {message}");
    if json {
        println!(
            "{}",
            serde_json::json!({ "error": message, "exit_code": code })
        );
    }
    ExitCode::from(code)
}

/// Sets up `tracing` on stderr; `SOFTJIG_LOG` filters (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("SOFTJIG_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colour only on a terminal: a log file or the launcher's pipe gets plain text.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

/// Turns a service's result into its exit status: 0 on a clean shutdown, 1 with the error
/// logged otherwise.
pub fn exit_code(service: ServiceId, result: Result<Shutdown, RuntimeError>) -> ExitCode {
    // The last process of an instance removes its management segment, so a service run on its
    // own (not under the launcher, which does this itself) leaves nothing in /dev/shm. With any
    // node of the instance still alive (the launcher's, a sibling's) nothing is removed, and a
    // node being created meanwhile waits for the removal (ipc::remove_instance's lock).
    if let Some(instance) = INSTANCE.get()
        && let Err(e) = crate::ipc::remove_instance(instance)
    {
        tracing::debug!("{service}: instance cleanup: {e}");
    }
    match result {
        Ok(how) => {
            tracing::info!("{service}: shut down ({how:?})");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{service}: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The instance this process joined (set once by [`Runtime::configure_with`]).
static INSTANCE: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Which thread a service's real-time settings apply to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtThread {
    /// The main thread (applied in `configure`).
    Main,
    /// A thread of the service's own (it calls [`crate::realtime::apply_or_fallback`] there).
    Own,
}

/// A configured service: its config, its node, and the ports every service has.
#[derive(Debug)]
pub struct Runtime {
    /// Who this process is.
    pub service: ServiceId,
    /// The topology it runs in.
    pub topology: Topology,
    /// The cell config.
    pub cell: CellConfig,
    /// The iceoryx2 instance.
    pub instance: String,
    /// The iceoryx2 node, named after the service (ports are opened through it).
    pub node: Node<Ipc>,
    heartbeat: Pub<Heartbeats>,
    status_requests: Sub<StatusRequests>,
    status_reports: Pub<StatusReports>,
    started: Instant,
    early_stop: Cell<Option<Shutdown>>,
    seq: Cell<u64>,
    lifecycle: Cell<Lifecycle>,
    detail: Cell<Reason>,
    sched: String,
}

impl Runtime {
    /// Loads the topology and the cell config, applies the process's real-time settings to the
    /// main thread, and opens the node and the common ports.
    pub fn configure(service: ServiceId, args: &CommonArgs) -> Result<Self, RuntimeError> {
        Self::configure_with(service, args, RtThread::Main)
    }

    /// [`configure`](Self::configure), choosing which thread gets the real-time settings.
    pub fn configure_with(
        service: ServiceId,
        args: &CommonArgs,
        rt_thread: RtThread,
    ) -> Result<Self, RuntimeError> {
        // Install iceoryx2's SIGINT/SIGTERM handler before anything else, so a signal that
        // arrives before the first `WaitSet` wait is remembered, not fatal.
        let early_stop = take_termination_request();
        let (topology, cell) = args.load_configs()?;
        let instance = args
            .instance
            .clone()
            .unwrap_or_else(|| topology.instance.clone());
        let _ = INSTANCE.set(instance.clone());
        let sched = match rt_thread {
            RtThread::Main => {
                let cfg = topology
                    .process(service.name())
                    .map(|p| p.realtime.clone())
                    .unwrap_or_default();
                crate::realtime::apply_or_fallback(service.name(), &cfg)
                    .map_err(|e| RuntimeError::Service(format!("real-time settings: {e}")))?
            }
            RtThread::Own => String::new(),
        };
        let node = ipc::node(&instance, service, true)?;
        let rt = Self {
            service,
            heartbeat: Pub::open(&node)?,
            status_requests: Sub::open(&node)?,
            status_reports: Pub::open(&node)?,
            node,
            topology,
            cell,
            instance,
            started: Instant::now(),
            early_stop: Cell::new(early_stop),
            seq: Cell::new(0),
            lifecycle: Cell::new(Lifecycle::Running),
            detail: Cell::new(Text::new("running")),
            sched,
        };
        tracing::info!(
            "{service}: configured (topology {}, instance {}, pid {})",
            rt.topology.name,
            rt.instance,
            std::process::id()
        );
        Ok(rt)
    }

    /// A SIGINT/SIGTERM that arrived outside a `WaitSet` wait (during `configure` or a long
    /// step). Loops check it before they wait; the `WaitSet` reports later signals itself.
    pub fn stop_requested(&self) -> Option<Shutdown> {
        if self.early_stop.get().is_none() {
            self.early_stop.set(take_termination_request());
        }
        self.early_stop.get()
    }

    /// Loads the part catalog of the topology.
    pub fn parts(&self) -> Result<PartCatalog, RuntimeError> {
        Ok(PartCatalog::load_dir(&self.topology.parts_dir_path())?)
    }

    /// The configured heartbeat period.
    pub fn heartbeat_period(&self) -> Duration {
        Duration::from_millis(self.cell.timing.heartbeat_period_ms)
    }

    /// The real-time settings of this process in the topology.
    pub fn realtime(&self) -> crate::config::RealtimeConfig {
        self.topology
            .process(self.service.name())
            .map(|p| p.realtime.clone())
            .unwrap_or_default()
    }

    /// Sets the one-line status detail reported to status requests (the main thread's
    /// real-time policy is appended when one is set).
    pub fn set_detail(&self, detail: &str) {
        if self.sched.is_empty() || self.sched == "SCHED_OTHER" {
            self.detail.set(Text::new(detail));
        } else {
            self.detail
                .set(Text::new(&format!("{detail} [{}]", self.sched)));
        }
    }

    /// Sets the lifecycle state reported in heartbeats and status.
    pub fn set_lifecycle(&self, lifecycle: Lifecycle) {
        self.lifecycle.set(lifecycle);
    }

    /// Sends one heartbeat.
    pub fn beat(&self) -> Result<(), IpcError> {
        let seq = self.seq.get();
        self.heartbeat.send(Heartbeat {
            service: self.service,
            pid: std::process::id(),
            seq,
            stamp_ns: monotonic_ns(),
            lifecycle: self.lifecycle.get(),
        })?;
        self.seq.set(seq + 1);
        Ok(())
    }

    /// The listener that fires when a status request arrives.
    pub fn status_listener(&self) -> &iceoryx2::port::listener::Listener<Ipc> {
        self.status_requests.listener()
    }

    /// Answers every pending status request; returns how many.
    pub fn answer_status(&self) -> Result<usize, IpcError> {
        self.status_requests.clear_events();
        let mut answered = 0;
        while let Some(request) = self.status_requests.take()? {
            self.status_reports.send(StatusReport {
                request_id: request.request_id,
                service: self.service,
                pid: std::process::id(),
                uptime_s: self.started.elapsed().as_secs_f64(),
                heartbeats: self.seq.get(),
                lifecycle: self.lifecycle.get(),
                stamp_ns: monotonic_ns(),
                detail: self.detail.get(),
            })?;
            answered += 1;
        }
        Ok(answered)
    }

    /// Attaches what every service waits on — its heartbeat interval and the status-request
    /// listener — to `waitset`; the service attaches its own listeners next to them and calls
    /// [`Liveness::handle`] first in its callback.
    pub fn attach<'w>(&'w self, waitset: &'w WaitSet<Ipc>) -> Result<Liveness<'w>, IpcError> {
        Ok(Liveness {
            rt: self,
            beat: waitset
                .attach_interval(self.heartbeat_period())
                .map_err(ipc::waitset_error)?,
            status: waitset
                .attach_notification(self.status_listener())
                .map_err(ipc::waitset_error)?,
        })
    }

    /// The loop of a service that only has to be alive: heartbeat at its period, answer status
    /// requests, and return on SIGINT/SIGTERM.
    pub fn run_until_stopped(&self) -> Result<Shutdown, RuntimeError> {
        self.run_while(|| true)
    }

    /// Like [`run_until_stopped`](Self::run_until_stopped), and also returns
    /// [`Shutdown::Finished`] when `keep_going` (asked at every heartbeat) says false — for a
    /// service whose work runs on another thread.
    pub fn run_while(
        &self,
        mut keep_going: impl FnMut() -> bool,
    ) -> Result<Shutdown, RuntimeError> {
        let waitset = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(ipc::waitset_error)?;
        let live = self.attach(&waitset)?;
        if let Some(how) = live.start()? {
            self.set_lifecycle(Lifecycle::ShuttingDown);
            return Ok(how);
        }
        let result = crate::ipc::process(&waitset, |id| {
            if live.is_beat(&id) && !keep_going() {
                return Ok(false);
            }
            live.handle(&id)?;
            Ok::<_, RuntimeError>(true)
        })?;
        self.set_lifecycle(Lifecycle::ShuttingDown);
        Ok(result.into())
    }
}

/// A service's liveness on its `WaitSet`: the heartbeat interval and the status listener.
pub struct Liveness<'w> {
    rt: &'w Runtime,
    beat: WaitSetGuard<'w, 'static, Ipc>,
    status: WaitSetGuard<'w, 'w, Ipc>,
}

impl core::fmt::Debug for Liveness<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Liveness")
            .field("service", &self.rt.service)
            .finish_non_exhaustive()
    }
}

impl Liveness<'_> {
    /// Before the loop: a signal that arrived earlier ends it (returned), else the first beat.
    pub fn start(&self) -> Result<Option<Shutdown>, IpcError> {
        if let Some(how) = self.rt.stop_requested() {
            return Ok(Some(how));
        }
        self.rt.beat()?;
        Ok(None)
    }

    /// True when `id` is the heartbeat tick.
    pub fn is_beat(&self, id: &WaitSetAttachmentId<Ipc>) -> bool {
        id.has_event_from(&self.beat)
    }

    /// Beats on the heartbeat tick and answers status requests; other attachments are the
    /// caller's.
    pub fn handle(&self, id: &WaitSetAttachmentId<Ipc>) -> Result<(), IpcError> {
        if id.has_event_from(&self.beat) {
            self.rt.beat()?;
        }
        if id.has_event_from(&self.status) {
            self.rt.answer_status()?;
        }
        Ok(())
    }
}
