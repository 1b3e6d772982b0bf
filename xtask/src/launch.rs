//! The launcher: runs the processes of a topology file and leaves nothing behind.
//!
//! * Each child runs in its own process group, so a terminal's Ctrl-C reaches only the launcher,
//!   which forwards it (SIGINT) to every group; teardown sends SIGTERM (both in waves: the
//!   processes no running one depends on first, e.g. the supervisor), and SIGKILL after the
//!   topology's `stop_timeout_ms`.
//! * A process counts as **ready** at its first heartbeat (the `Heartbeats` topic, waited on
//!   with a `WaitSet`); a process listed with `after` starts once those are ready.
//! * A critical process that dies stops the whole topology; `on-failure` restarts come first,
//!   with exponential backoff, up to `max_restarts`. An `ends_run` process that exits 0 ends
//!   the run.
//! * After the last child is gone, the dead nodes' resources (e.g. of a SIGKILLed child) and the
//!   instance's management segment are removed, and anything left of the instance is reported.
//!
//! The one timed wake-up is a 20 ms supervision tick of the `WaitSet` that reaps children with
//! `waitpid(WNOHANG)` and checks timeouts; heartbeats wake it at once.

use iceoryx2::prelude::*;
use softjig_shared::ServiceId;
use softjig_shared::config::{CellConfig, PartCatalog, ProcessConfig, RestartPolicy, Topology};
use softjig_shared::ipc::{self, Ipc, IpcError, Sub};
use softjig_shared::telemetry::{self, Sink};
use softjig_shared::topics::Heartbeats;

/// The environment variable through which the launcher tells a child its host.
pub const HOST_ENV: &str = "SOFTJIG_HOST";
use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// How long between supervision ticks.
const TICK: Duration = Duration::from_millis(20);

/// How to launch.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// Folder of the service binaries.
    pub bin_dir: PathBuf,
    /// Overrides the topology's iceoryx2 instance (tests use a unique one each).
    pub instance: Option<String>,
    /// When set, each child's stdout and stderr go to `<log_dir>/<name>.log` instead of the
    /// terminal.
    pub log_dir: Option<PathBuf>,
    /// Extra environment for every child.
    pub env: Vec<(String, String)>,
    /// Overrides the topology's cell config for every child (`--config`); tests use it to give
    /// each run its own Modbus port.
    pub cell_config: Option<PathBuf>,
    /// Live monitoring for every child, all in one rerun recording (one recording id per
    /// launch). `save:DIR` gives each process its own `DIR/<name>.rrd`; `connect[:ADDR]` streams
    /// all of them to one viewer or recorder.
    pub rerun: Sink,
}

/// Asks a running launch to stop, as Ctrl-C does: the first request forwards SIGINT, a second
/// one kills the children.
#[derive(Debug, Clone, Default)]
pub struct StopHandle(Arc<AtomicU32>);

impl StopHandle {
    /// A new handle.
    pub fn new() -> Self {
        Self::default()
    }

    /// Requests a stop (counted).
    pub fn stop(&self) {
        self.0.fetch_add(1, Ordering::SeqCst);
    }

    /// How many stops were requested.
    pub fn requests(&self) -> u32 {
        self.0.load(Ordering::SeqCst)
    }
}

/// How a child ended, as a shell reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExitInfo {
    /// The exit code, or 128 + signal for a child killed by a signal.
    pub code: i32,
    /// The signal that killed it, if one did.
    pub signal: Option<i32>,
}

impl ExitInfo {
    fn from_status(status: ExitStatus) -> Self {
        match (status.code(), status.signal()) {
            (Some(code), _) => Self { code, signal: None },
            (None, Some(sig)) => Self {
                code: 128 + sig,
                signal: Some(sig),
            },
            (None, None) => Self {
                code: 255,
                signal: None,
            },
        }
    }

    /// Exit status 0.
    pub fn success(&self) -> bool {
        self.code == 0
    }
}

impl core::fmt::Display for ExitInfo {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.signal {
            Some(sig) => write!(f, "killed by {} (exit {})", signal_name(sig), self.code),
            None => write!(f, "exit {}", self.code),
        }
    }
}

fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGKILL => "SIGKILL".into(),
        libc::SIGSEGV => "SIGSEGV".into(),
        libc::SIGABRT => "SIGABRT".into(),
        other => format!("signal {other}"),
    }
}

/// What happens during a launch, for a progress display or a test.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A process was spawned.
    Started {
        /// Its name.
        name: String,
        /// Its pid.
        pid: u32,
    },
    /// Its first heartbeat arrived.
    Ready {
        /// Its name.
        name: String,
        /// Its pid.
        pid: u32,
        /// Time from spawn to first heartbeat.
        after: Duration,
    },
    /// Every process of the topology is ready.
    AllReady,
    /// A process exited.
    Exited {
        /// Its name.
        name: String,
        /// Its pid.
        pid: u32,
        /// How.
        exit: ExitInfo,
    },
    /// A process will be restarted.
    Restarting {
        /// Its name.
        name: String,
        /// Restart number, from 1.
        attempt: u32,
        /// Wait before the restart.
        backoff: Duration,
    },
    /// The topology is being stopped.
    Stopping {
        /// Why.
        reason: String,
    },
    /// A child did not stop in time and is being killed.
    Killing {
        /// Its name.
        name: String,
    },
    /// Dead nodes whose iceoryx2 resources were removed.
    CleanedUp {
        /// The nodes' names.
        nodes: Vec<String>,
    },
}

/// The final exit of one process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessExit {
    /// Its name.
    pub name: String,
    /// Its last pid.
    pub pid: u32,
    /// How it ended.
    pub exit: ExitInfo,
}

/// How a launch ended.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Every process's last exit, in start order.
    pub exits: Vec<ProcessExit>,
    /// Why the launch failed (a critical process died, a timeout, ...), if it did.
    pub failure: Option<String>,
    /// Files of the instance still on disk after cleanup (should be empty).
    pub leftovers: Vec<PathBuf>,
}

impl Outcome {
    /// True when no failure happened, every process exited 0 and nothing was left behind.
    pub fn success(&self) -> bool {
        self.failure.is_none()
            && self.exits.iter().all(|e| e.exit.success())
            && self.leftovers.is_empty()
    }
}

/// A launch that could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// iceoryx2 failed in the launcher itself.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A binary could not be spawned.
    #[error("cannot start {name} ({binary}): {source}")]
    Spawn {
        /// The process.
        name: String,
        /// The binary.
        binary: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A log file could not be created.
    #[error("cannot create log file {path}: {source}")]
    Log {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

#[derive(Debug)]
struct Proc {
    cfg: ProcessConfig,
    service: Option<ServiceId>,
    child: Option<Child>,
    pid: u32,
    spawned_at: Option<Instant>,
    ready: bool,
    restarts: u32,
    restart_at: Option<Instant>,
    last_exit: Option<ExitInfo>,
    done: bool,
    /// Sent the stop signal in this teardown.
    signalled: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Running,
    Stopping { since: Instant, killed: bool },
}

struct Launch<'a> {
    topology: &'a Topology,
    opts: &'a LaunchOptions,
    instance: String,
    procs: Vec<Proc>,
    phase: Phase,
    failure: Option<String>,
    all_ready_sent: bool,
    interrupts_forwarded: u32,
    /// The signal of the current teardown (SIGINT for Ctrl-C, SIGTERM otherwise).
    stop_signal: i32,
    recording_id: String,
}

/// Loads and checks every file a launch of `topology_file` reads — the topology, the cell config
/// (`cell_override` or the topology's) and the part catalog — before any process starts, so a
/// bad value stops the launch with its file and field named and nothing moves.
pub fn preflight(
    topology_file: &std::path::Path,
    cell_override: Option<&std::path::Path>,
) -> Result<(Topology, CellConfig, PartCatalog), String> {
    let topology = Topology::load(topology_file).map_err(|e| e.to_string())?;
    let cell = topology
        .load_cell(cell_override)
        .map_err(|e| e.to_string())?;
    let catalog = PartCatalog::load_dir(&topology.parts_dir_path()).map_err(|e| e.to_string())?;
    Ok((topology, cell, catalog))
}

/// Writes `cell` (loaded from `source`, changed by a flag of the launcher) as `dir/cell.toml`
/// for every process of a run, and returns its path. A relative `[calibration] file` is made
/// absolute against `source`'s folder: the copy must read the calibration its source reads.
pub fn derived_cell(cell: &CellConfig, source: &Path, dir: &Path) -> Result<PathBuf, String> {
    let mut cell = cell.clone();
    if let Some(file) = cell.calibration_path(source) {
        let file = std::path::absolute(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        cell.calibration.file = file.display().to_string();
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("cell.toml");
    let text = softjig_shared::config::to_toml(&cell)?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// `topology` with its supervisor's `--mode` set to `mode` (`calibrate`, `calibrate-check`):
/// the same processes run a calibration instead of the topology's own mode.
pub fn with_supervisor_mode(topology: &Topology, mode: &str) -> Result<Topology, String> {
    let mut t = topology.clone();
    let sv = t
        .processes
        .iter_mut()
        .find(|p| p.name == "supervisor")
        .ok_or_else(|| format!("topology {} has no supervisor process", topology.name))?;
    let mut args = Vec::new();
    let mut it = sv.args.iter();
    while let Some(a) = it.next() {
        if a == "--mode" {
            it.next();
        } else if !a.starts_with("--mode=") {
            args.push(a.clone());
        }
    }
    args.extend(["--mode".to_string(), mode.to_string()]);
    sv.args = args;
    Ok(t)
}

/// `topology` with the bag recorder added (`cargo xtask sim|cell --bag`): started first, and
/// every other process after its first heartbeat, so the bag holds the run from its first
/// message; not critical (a recorder that fails leaves the run going, short of its bag).
pub fn with_recorder(
    topology: &Topology,
    bag: &Path,
    clouds: softjig_shared::bag::CloudPolicy,
    stats: Option<&Path>,
) -> Result<Topology, String> {
    if topology.processes.iter().any(|p| p.name == "recorder") {
        return Err(format!(
            "topology {} already runs a recorder: drop --bag, or the recorder process",
            topology.name
        ));
    }
    let hosts = topology.hosts();
    if hosts.len() > 1 {
        return Err(format!(
            "--bag: topology {} runs on hosts {}; a bag records one host: add --host",
            topology.name,
            hosts.join(", ")
        ));
    }
    let mut t = topology.clone();
    for p in &mut t.processes {
        p.after.push("recorder".into());
    }
    t.processes.insert(
        0,
        ProcessConfig {
            name: "recorder".into(),
            args: [
                "--bag".into(),
                bag.display().to_string(),
                "--clouds".into(),
                clouds.to_string(),
            ]
            .into_iter()
            .chain(
                stats
                    .into_iter()
                    .flat_map(|s| ["--stats".into(), s.display().to_string()]),
            )
            .collect(),
            env: Default::default(),
            after: Vec::new(),
            critical: false,
            ends_run: false,
            restart: Default::default(),
            realtime: Default::default(),
            host: hosts.first().map(|h| h.to_string()),
        },
    );
    Ok(t)
}

/// Appends the run's bag record to its log (`log`) once every process has exited: from the
/// recorder's closing figures (`stats`, what [`with_recorder`] asked for) or, without them, its
/// `exit` (`cargo xtask sim|cell --bag`).
pub fn note_bag(log: &Path, bag: &Path, stats: &Path, exit: &str) -> Result<(), String> {
    let (records, _) = softjig_shared::runlog::read(log)?;
    let t_s = records.last().map_or(0.0, |r| r.t_s());
    let text = std::fs::read_to_string(stats).ok();
    let record = softjig_shared::runlog::bag_record(t_s, bag, text.as_deref(), exit);
    let dir = log.parent().unwrap_or(Path::new("."));
    softjig_shared::runlog::RunLog::create(dir)?.append(&record)
}

/// The replay topology of `topology` (`cargo xtask replay`): only the processes `only` (as
/// the topology configures them, waiting on nothing outside the replay), then the player
/// (`recorder play`, critical, ends the run) with `play_args`, started once they are ready.
pub fn replay_topology(
    topology: &Topology,
    only: &[String],
    play_args: Vec<String>,
) -> Result<Topology, String> {
    let mut t = topology.clone();
    for name in only {
        if !t.processes.iter().any(|p| &p.name == name) {
            return Err(format!(
                "--only {name}: topology {} has no such process",
                topology.name
            ));
        }
    }
    t.processes.retain(|p| only.contains(&p.name));
    for p in &mut t.processes {
        p.after.retain(|a| only.contains(a));
        p.ends_run = false;
    }
    let host = t.processes.first().and_then(|p| p.host.clone());
    t.processes.push(ProcessConfig {
        host,
        name: "recorder".into(),
        args: play_args,
        env: Default::default(),
        after: only.to_vec(),
        critical: true,
        ends_run: true,
        restart: Default::default(),
        realtime: Default::default(),
    });
    Ok(t)
}

/// Runs `topology` until it ends (its `ends_run` process exits 0), fails, or `stop` is
/// requested; then tears it down and cleans the instance up. `on_event` sees every step.
pub fn launch(
    topology: &Topology,
    opts: &LaunchOptions,
    stop: &StopHandle,
    on_event: &mut dyn FnMut(&Event),
) -> Result<Outcome, LaunchError> {
    let instance = opts
        .instance
        .clone()
        .unwrap_or_else(|| topology.instance.clone());
    for dir in opts.log_dir.iter().chain(match &opts.rerun {
        Sink::Save(dir) => Some(dir),
        _ => None,
    }) {
        std::fs::create_dir_all(dir).map_err(|source| LaunchError::Log {
            path: dir.clone(),
            source,
        })?;
    }
    // Resources of an earlier run that was killed before it could clean up.
    let stale = ipc::remove_instance(&instance)?;
    if !stale.is_empty() {
        on_event(&Event::CleanedUp { nodes: stale });
    }
    let mut run = Launch {
        topology,
        opts,
        instance: instance.clone(),
        procs: topology
            .processes
            .iter()
            .map(|cfg| Proc {
                cfg: cfg.clone(),
                service: ServiceId::from_name(&cfg.name),
                child: None,
                pid: 0,
                spawned_at: None,
                ready: false,
                restarts: 0,
                restart_at: None,
                last_exit: None,
                done: false,
                signalled: false,
            })
            .collect(),
        phase: Phase::Running,
        failure: None,
        all_ready_sent: false,
        interrupts_forwarded: 0,
        stop_signal: libc::SIGTERM,
        recording_id: format!(
            "softjig-{instance}-{}",
            softjig_shared::time::monotonic_ns()
        ),
    };
    let result = run.supervise(stop, on_event);
    // Whatever happened, no child outlives the launcher.
    run.kill_all();
    result?;

    let cleaned = ipc::remove_instance(&instance)?;
    if !cleaned.is_empty() {
        on_event(&Event::CleanedUp { nodes: cleaned });
    }
    // Every child is gone; a node still alive is someone else's (an inspector, `cargo xtask
    // topics echo`): the files are in use, not left behind, and go when it leaves.
    let leftovers = if ipc::alive_nodes(&instance)? > 0 {
        Vec::new()
    } else {
        ipc::leftovers(&instance)?
    };
    let exits = run
        .procs
        .iter()
        .filter_map(|p| {
            p.last_exit.map(|exit| ProcessExit {
                name: p.cfg.name.clone(),
                pid: p.pid,
                exit,
            })
        })
        .collect();
    Ok(Outcome {
        exits,
        failure: run.failure,
        leftovers,
    })
}

impl Launch<'_> {
    fn supervise(
        &mut self,
        stop: &StopHandle,
        on_event: &mut dyn FnMut(&Event),
    ) -> Result<(), LaunchError> {
        let node = ipc::node(&self.instance, ServiceId::Launcher, false)?;
        let heartbeats = Sub::<Heartbeats>::open(&node)?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(ipc::waitset_error)?;
        let hb_guard = waitset
            .attach_notification(heartbeats.listener())
            .map_err(ipc::waitset_error)?;
        let _tick = waitset.attach_interval(TICK).map_err(ipc::waitset_error)?;

        let mut error: Option<LaunchError> = None;
        while !self.finished() {
            let mut hb_fired = false;
            waitset
                .wait_and_process_once(|id| {
                    hb_fired |= id.has_event_from(&hb_guard);
                    CallbackProgression::Continue
                })
                .map_err(ipc::waitset_error)?;
            if hb_fired {
                heartbeats.clear_events();
                while let Some(hb) = heartbeats.take()? {
                    self.on_heartbeat(hb.service, hb.pid, on_event);
                }
            }
            if let Err(e) = self.tick(stop, on_event) {
                error = Some(e);
                break;
            }
        }
        match error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn finished(&self) -> bool {
        matches!(self.phase, Phase::Stopping { .. }) && self.procs.iter().all(|p| p.child.is_none())
    }

    fn on_heartbeat(&mut self, service: ServiceId, pid: u32, on_event: &mut dyn FnMut(&Event)) {
        if let Some(p) = self
            .procs
            .iter_mut()
            .find(|p| p.service == Some(service) && p.pid == pid && p.child.is_some())
            && !p.ready
        {
            p.ready = true;
            let after = p.spawned_at.map(|t| t.elapsed()).unwrap_or_default();
            on_event(&Event::Ready {
                name: p.cfg.name.clone(),
                pid,
                after,
            });
        }
        if !self.all_ready_sent && self.procs.iter().all(|p| p.ready) {
            self.all_ready_sent = true;
            on_event(&Event::AllReady);
        }
    }

    fn tick(
        &mut self,
        stop: &StopHandle,
        on_event: &mut dyn FnMut(&Event),
    ) -> Result<(), LaunchError> {
        let requests = stop.requests();
        if requests > self.interrupts_forwarded {
            self.interrupts_forwarded = requests;
            match self.phase {
                Phase::Running => {
                    self.begin_stop("stop requested (Ctrl-C)", libc::SIGINT, on_event);
                }
                Phase::Stopping { .. } if requests >= 2 => {
                    self.kill_remaining(on_event);
                }
                Phase::Stopping { .. } => {}
            }
        }
        self.reap(on_event);
        if matches!(self.phase, Phase::Stopping { killed: false, .. }) {
            self.signal_next_wave();
        }
        if self.phase == Phase::Running {
            self.start_due(on_event)?;
            self.check_readiness(on_event);
        }
        if let Phase::Stopping {
            since,
            killed: false,
        } = self.phase
            && since.elapsed() > Duration::from_millis(self.topology.stop_timeout_ms)
        {
            self.kill_remaining(on_event);
        }
        Ok(())
    }

    fn spawn(&mut self, index: usize, on_event: &mut dyn FnMut(&Event)) -> Result<(), LaunchError> {
        let opts = self.opts;
        let p = &mut self.procs[index];
        let binary = opts.bin_dir.join(&p.cfg.name);
        let mut cmd = Command::new(&binary);
        cmd.arg("--topology")
            .arg(&self.topology.file)
            .arg("--instance")
            .arg(&self.instance)
            .args(
                opts.cell_config
                    .iter()
                    .flat_map(|c| [std::ffi::OsStr::new("--config"), c.as_os_str()]),
            )
            .args(&p.cfg.args)
            .env(ipc::INSTANCE_ENV, &self.instance)
            // The host a process runs on, as its topology names it (the link's `--host`).
            .envs(p.cfg.host.iter().map(|h| (HOST_ENV, h)))
            .envs(p.cfg.env.iter())
            .envs(opts.env.iter().map(|(k, v)| (k, v)))
            .env(telemetry::RERUN_ENV, rerun_for(&opts.rerun, &p.cfg.name))
            .env(telemetry::RECORDING_ID_ENV, &self.recording_id)
            .stdin(Stdio::null())
            // Own process group: the terminal's Ctrl-C reaches only the launcher.
            .process_group(0);
        die_with_launcher(&mut cmd);
        if let Some(dir) = &opts.log_dir {
            let path = dir.join(format!("{}.log", p.cfg.name));
            let file = File::options()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(|source| LaunchError::Log {
                    path: path.clone(),
                    source,
                })?;
            let err = file
                .try_clone()
                .map_err(|source| LaunchError::Log { path, source })?;
            cmd.stdout(file).stderr(err);
        }
        let child = cmd.spawn().map_err(|source| LaunchError::Spawn {
            name: p.cfg.name.clone(),
            binary: binary.clone(),
            source,
        })?;
        p.pid = child.id();
        p.child = Some(child);
        p.spawned_at = Some(Instant::now());
        p.ready = false;
        p.restart_at = None;
        on_event(&Event::Started {
            name: p.cfg.name.clone(),
            pid: p.pid,
        });
        Ok(())
    }

    fn start_due(&mut self, on_event: &mut dyn FnMut(&Event)) -> Result<(), LaunchError> {
        for i in 0..self.procs.len() {
            let p = &self.procs[i];
            if p.child.is_some() || p.done {
                continue;
            }
            let first_start = p.spawned_at.is_none();
            let restart_due = p.restart_at.is_some_and(|t| Instant::now() >= t);
            let deps_ready = p
                .cfg
                .after
                .iter()
                .all(|d| self.procs.iter().any(|q| &q.cfg.name == d && q.ready));
            if (first_start && deps_ready) || restart_due {
                self.spawn(i, on_event)?;
            }
        }
        Ok(())
    }

    fn check_readiness(&mut self, on_event: &mut dyn FnMut(&Event)) {
        let limit = Duration::from_millis(self.topology.ready_timeout_ms);
        let late = self.procs.iter().find(|p| {
            p.child.is_some() && !p.ready && p.spawned_at.is_some_and(|t| t.elapsed() > limit)
        });
        if let Some(p) = late {
            let reason = format!(
                "{} sent no heartbeat within {} ms of its start",
                p.cfg.name,
                limit.as_millis()
            );
            self.fail(reason, on_event);
        }
    }

    fn reap(&mut self, on_event: &mut dyn FnMut(&Event)) {
        for i in 0..self.procs.len() {
            let p = &mut self.procs[i];
            let Some(child) = p.child.as_mut() else {
                continue;
            };
            let status = match child.try_wait() {
                Ok(Some(status)) => status,
                Ok(None) => continue,
                Err(_) => continue,
            };
            let exit = ExitInfo::from_status(status);
            p.child = None;
            p.last_exit = Some(exit);
            let name = p.cfg.name.clone();
            on_event(&Event::Exited {
                name: name.clone(),
                pid: p.pid,
                exit,
            });
            if self.phase != Phase::Running {
                p.done = true;
                continue;
            }
            if p.cfg.ends_run && exit.success() {
                p.done = true;
                self.begin_stop(&format!("{name} finished the run"), libc::SIGTERM, on_event);
                continue;
            }
            if let RestartPolicy::OnFailure {
                max_restarts,
                backoff_ms,
            } = p.cfg.restart
                && !exit.success()
                && p.restarts < max_restarts
            {
                p.restarts += 1;
                let backoff =
                    Duration::from_millis(backoff_ms.saturating_mul(1 << (p.restarts - 1).min(16)));
                p.restart_at = Some(Instant::now() + backoff);
                on_event(&Event::Restarting {
                    name,
                    attempt: p.restarts,
                    backoff,
                });
                continue;
            }
            p.done = true;
            if p.cfg.critical {
                // Where the process's output goes to a file, its last error says why here too.
                let why = (self.opts.log_dir.as_ref())
                    .filter(|_| !exit.success())
                    .and_then(|d| last_error(&d.join(format!("{name}.log"))));
                let reason = match why {
                    Some(why) => format!("critical process {name} {exit}: {why}"),
                    None => format!("critical process {name} {exit}"),
                };
                self.fail(reason, on_event);
            } else if !exit.success() {
                // A non-critical process failed for good: the run goes on without it.
                on_event(&Event::Stopping {
                    reason: format!("{name} {exit}; not critical, continuing without it"),
                });
            }
        }
    }

    fn fail(&mut self, reason: String, on_event: &mut dyn FnMut(&Event)) {
        if self.failure.is_none() {
            self.failure = Some(reason.clone());
        }
        self.begin_stop(&reason, libc::SIGTERM, on_event);
    }

    fn begin_stop(&mut self, reason: &str, signal: i32, on_event: &mut dyn FnMut(&Event)) {
        if self.phase != Phase::Running {
            return;
        }
        self.phase = Phase::Stopping {
            since: Instant::now(),
            killed: false,
        };
        on_event(&Event::Stopping {
            reason: reason.to_string(),
        });
        self.stop_signal = signal;
        self.signal_next_wave();
    }

    /// Teardown in waves: a running process that no other running process names in its `after`
    /// gets the stop signal now, the ones it depends on once it is gone. So the supervisor
    /// (which waits for everyone) stops first, while the services it commands still run: it can
    /// brake the robot, and a service that died is still seen dead (not yet cleaned up by the
    /// others' exits) when it decides between a clean stop and the safe state.
    fn signal_next_wave(&mut self) {
        let running: Vec<&Proc> = self.procs.iter().filter(|p| p.child.is_some()).collect();
        let wave: Vec<u32> = running
            .iter()
            .filter(|p| !p.signalled && !running.iter().any(|q| q.cfg.after.contains(&p.cfg.name)))
            .map(|p| p.pid)
            .collect();
        for p in self.procs.iter_mut().filter(|p| wave.contains(&p.pid)) {
            p.signalled = true;
            signal_group(p.pid, self.stop_signal);
        }
    }

    fn kill_remaining(&mut self, on_event: &mut dyn FnMut(&Event)) {
        if let Phase::Stopping { since, .. } = self.phase {
            self.phase = Phase::Stopping {
                since,
                killed: true,
            };
        }
        for p in &self.procs {
            if p.child.is_some() {
                on_event(&Event::Killing {
                    name: p.cfg.name.clone(),
                });
                signal_group(p.pid, libc::SIGKILL);
            }
        }
    }

    /// Last resort on any exit path: SIGKILL and reap whatever still runs.
    fn kill_all(&mut self) {
        for p in &mut self.procs {
            if let Some(mut child) = p.child.take() {
                signal_group(p.pid, libc::SIGKILL);
                if let Ok(status) = child.wait() {
                    p.last_exit = Some(ExitInfo::from_status(status));
                }
            }
        }
    }
}

/// The `--rerun` value of one child: `save:DIR` becomes that process's own file in DIR.
fn rerun_for(sink: &Sink, process: &str) -> String {
    match sink {
        Sink::Off => "off".into(),
        Sink::Save(dir) => format!("save:{}", dir.join(format!("{process}.rrd")).display()),
        Sink::Connect(addr) => format!("connect:{addr}"),
        Sink::Spawn => "spawn".into(),
    }
}

/// Makes the child `cmd` starts end with the launcher: should the launcher die, even by
/// SIGKILL, the kernel sends the child SIGTERM, on which a service shuts down cleanly (its
/// iceoryx2 files with it). The signal follows the spawning thread: launch() spawns every
/// process from its caller's thread. A child whose launcher is already gone does not start.
pub fn die_with_launcher(cmd: &mut Command) {
    let launcher = std::process::id();
    // SAFETY: between fork and exec the closure calls only prctl(2) and getppid(2), which are
    // async-signal-safe, and allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() as u32 != launcher {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

/// Sends `signal` to the process group led by `pid` (every child leads its own).
fn signal_group(pid: u32, signal: i32) {
    // SAFETY: kill(2) with a negative pid signals that process group; no memory is involved.
    unsafe {
        libc::kill(-(pid as i32), signal);
    }
}

/// One line per event, for the terminal.
pub fn describe(event: &Event) -> String {
    match event {
        Event::Started { name, pid } => format!("[launcher] {name:<10} started    pid {pid}"),
        Event::Ready { name, pid, after } => format!(
            "[launcher] {name:<10} ready      pid {pid} (first heartbeat after {} ms)",
            after.as_millis()
        ),
        Event::AllReady => "[launcher] all processes ready".into(),
        Event::Exited { name, pid, exit } => {
            format!("[launcher] {name:<10} exited     pid {pid}: {exit}")
        }
        Event::Restarting {
            name,
            attempt,
            backoff,
        } => format!(
            "[launcher] {name:<10} restarting (attempt {attempt}) in {} ms",
            backoff.as_millis()
        ),
        Event::Stopping { reason } => format!("[launcher] stopping: {reason}"),
        Event::Killing { name } => format!("[launcher] {name:<10} did not stop in time: SIGKILL"),
        Event::CleanedUp { nodes } => format!(
            "[launcher] removed iceoryx2 resources of dead nodes: {}",
            nodes.join(", ")
        ),
    }
}

/// The message of the last `ERROR` line of a process's log (`tracing`'s format: time, level,
/// message), if it has one; only the file's last 64 kB are read.
pub fn last_error(log: &Path) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = File::open(log).ok()?;
    let len = f.metadata().ok()?.len();
    f.seek(SeekFrom::Start(len.saturating_sub(64 * 1024)))
        .ok()?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).ok()?;
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .rev()
        .find_map(|l| l.split_once(" ERROR ").map(|(_, m)| m.trim().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_process_is_explained_by_its_logs_last_error() {
        let dir = std::env::temp_dir().join(format!("sj_last_error_{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let log = dir.join("link.log");
        std::fs::write(
            &log,
            "2026-12-24T09:17:27.817077Z  INFO link: configured\n\
             2026-12-24T09:17:28.000000Z ERROR link: the first\n\
             2026-12-24T09:17:28.100000Z  WARN link: a warning\n\
             2026-12-24T09:17:28.200000Z ERROR link: refused: softjig/plan: host lab offers it\n\
             2026-12-24T09:17:28.300000Z  INFO link: shut down\n",
        )
        .expect("log");
        let why = last_error(&log);
        let none = last_error(&dir.join("none.log"));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(
            why.as_deref(),
            Some("link: refused: softjig/plan: host lab offers it")
        );
        assert_eq!(none, None);
    }

    #[test]
    fn a_derived_cell_reads_back_with_its_change_and_its_sources_calibration() {
        let source = crate::paths::workspace_root().join("config/cell.toml");
        let mut cell = CellConfig::load(&source).expect("config/cell.toml");
        let from = match cell.supervisor.pick_from {
            softjig_shared::config::PickFrom::Fixture => softjig_shared::config::PickFrom::Table,
            softjig_shared::config::PickFrom::Table => softjig_shared::config::PickFrom::Fixture,
        };
        cell.supervisor.pick_from = from;
        let dir = std::env::temp_dir().join(format!("sj_derived_cell_{}", std::process::id()));
        let path = derived_cell(&cell, &source, &dir).expect("derived");
        let back = CellConfig::load(&path);
        let _ = std::fs::remove_dir_all(&dir);
        let back = back.expect("the copy loads");
        assert_eq!(back.supervisor.pick_from, from);
        assert_eq!(
            back.calibration_path(&path),
            cell.calibration_path(&source)
                .map(|f| std::path::absolute(f).unwrap()),
            "the copy reads the calibration its source names"
        );
    }
}
