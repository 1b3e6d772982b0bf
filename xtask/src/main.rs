//! `cargo xtask`: see `cargo xtask --help`.

use clap::{Args, Parser, Subcommand};
use softjig_shared::config::Topology;
use std::path::PathBuf;
use std::process::{Command, ExitCode};
use xtask::launch::{self, LaunchOptions, StopHandle};
use xtask::paths;

/// softjig's automation: run the cell, the tests and the benchmarks.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", bin_name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Run the sim topology: the five services with the digital twin standing in for the hardware.
    Sim(RunArgs),
    /// Run the cell topology: the five services against the real robot, I/O module and camera.
    Cell(RunArgs),
    /// Calibrate the cell (the camera's and the jig's pose, measured with the arm, the stamp and
    /// the camera; docs/calibration.md) and write `[calibration] file`; `check` measures and
    /// compares only (exit 1 when drifted).
    Calibrate(CalibrateArgs),
    /// The test command: fmt --check, clippy -D warnings, build, and every test.
    Test,
    /// Benchmarks; each prints a table and writes JSON under target/bench/.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
    /// Drop trials of parts (catalog ids, part TOMLs, meshes) into cavities stamped at their
    /// planned D*, in the twin:
    /// `simcell campaign` with these arguments (`--trials`, `--parts`, `--seed`, `--run-dir`,
    /// `--what-if`, `--plans`, `--sweep`, `--sweep-plan`, `--lambda`; see `target/debug/simcell
    /// campaign --help`). Each part is planned
    /// first by the planner binary into RUN_DIR/plans/. The run directory defaults to
    /// target/runs/campaign-<unix time>.
    Campaign {
        /// Passed to `simcell campaign`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Print the per-part table of a run (trials, successes, rate, mean cavity RMSE, mean
    /// placement errors, re-stamps and re-drops) and its failed cycles with their reasons, from
    /// RUN_DIR/run.jsonl.
    Report {
        /// The run directory.
        run_dir: PathBuf,
        /// Print the report as JSON on stdout instead of the table.
        #[arg(long)]
        json: bool,
        /// Also write the report as JSON to this file.
        #[arg(long, value_name = "FILE", conflicts_with = "follow")]
        out: Option<PathBuf>,
        /// Follow a running run: the report again each time a cycle ends (waiting for the log
        /// to appear), until the run's end record or Ctrl-C.
        #[arg(long)]
        follow: bool,
    },
    /// The ten-part sim under load (a busy loop per core) and with a process frozen for a
    /// moment; prints the report and what was injected, writes target/bench/soak-<label>.json.
    Soak(SoakArgs),
    /// Print the topic table (as embedded in ARCHITECTURE.md); or look into a running
    /// instance: `list` its live topics with their publishers and subscribers, `echo` one as
    /// JSON lines, `hz` its rate.
    Topics {
        #[command(subcommand)]
        what: Option<TopicsWhat>,
    },
    /// MCAP bags (`sim|cell --bag`): `info BAG` prints topics, counts, rates, duration and size
    /// (also of a bag whose recorder was killed); `rerun BAG OUT.rrd` converts one for the viewer.
    Bag {
        #[command(subcommand)]
        what: BagWhat,
    },
    /// Replay a bag through live services: the grader and/or the planner get the topics they
    /// consumed, as recorded; what they publish is compared with the bag (exit 0 identical,
    /// 1 with each difference by field). Runs them with the topology's config (change it to
    /// re-grade with new settings).
    Replay(ReplayArgs),
    /// The nodes of a running instance: name, pid, alive or dead.
    Nodes {
        #[command(flatten)]
        instance: InstanceArg,
    },
    /// The cell config a topology's processes run with (the topology's cell config, its
    /// overrides and a `--config` file merged), as TOML.
    Config {
        /// The topology.
        #[arg(long, value_name = "FILE")]
        topology: Option<PathBuf>,
        /// A cell config file instead of the topology's.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Install a topology on this machine as systemd services (release build, config, units).
    Install(InstallArgs),
    /// Remove exactly what `install` wrote for a topology.
    Uninstall {
        /// The prefix it was installed under.
        #[arg(long, default_value = "/usr/local")]
        prefix: PathBuf,
        /// The topology.
        #[arg(long, default_value = "cell")]
        topology: String,
    },
}

#[derive(Debug, Args)]
struct ReplayArgs {
    /// The bag (`sim|cell --bag`).
    bag: PathBuf,
    /// The services to replay: grader and planner (live), supervisor, trajgen and vacuum
    /// (re-simulated from the bag, no IPC).
    #[arg(long, default_value = "grader,planner")]
    only: String,
    /// The live services' pace: max (as fast as they answer, in lock-step) or a factor of the
    /// recorded pace (1). Default max.
    #[arg(long)]
    speed: Option<String>,
    /// Also write what they published into this bag.
    #[arg(long, value_name = "OUT.mcap")]
    bag_out: Option<PathBuf>,
    /// Write the comparison as JSON here (default: target/replay/<bag name>.json).
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// The topology whose processes and configs run (default: config/topologies/sim.toml).
    #[arg(long, value_name = "FILE")]
    topology: Option<PathBuf>,
    /// A cell config instead of the topology's (a changed grader setting, say).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The iceoryx2 instance (default: `replay`).
    #[arg(long, value_name = "NAME", default_value = "replay")]
    instance: String,
    /// Write each process's output to DIR/<name>.log.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum BagWhat {
    /// A bag as a rerun recording (.rrd), to look at with the viewer (`recorder rerun`).
    Rerun {
        /// The bag.
        bag: PathBuf,
        /// The .rrd to write.
        out: PathBuf,
    },
    /// Topics, message counts, rates, duration and size (`recorder info`).
    Info {
        /// The bag.
        bag: PathBuf,
        /// As JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Args)]
struct CalibrateArgs {
    /// `check`: measure, compare with the current calibration, write nothing.
    what: Option<CalibrateWhat>,
    /// In the sim topology (the twin's cell) instead of the cell's.
    #[arg(long)]
    sim: bool,
    /// The topology file (default: config/topologies/<sim|cell>.toml).
    #[arg(long, value_name = "FILE")]
    topology: Option<PathBuf>,
    /// Override the topology's cell config (its `[calibration] file` is written).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override the topology's iceoryx2 instance.
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Write each process's output to DIR/<name>.log instead of the terminal.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Do not build; run the binaries as they are.
    #[arg(long)]
    no_build: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum CalibrateWhat {
    /// Measure and compare only.
    Check,
}

#[derive(Debug, Args)]
struct SoakArgs {
    /// Keep this many cores busy (a busy loop each, normal priority) for the whole run.
    #[arg(long, value_name = "CORES", default_value_t = 0)]
    load: usize,
    /// Freeze PROCESS (SIGSTOP, then SIGCONT) for MS when cycle 2 enters GradeCavity; `io:MS`
    /// freezes the twin's I/O module once the jig is jammed in cycle 2.
    #[arg(long, value_name = "PROCESS:MS")]
    stall: Option<xtask::soak::Stall>,
    /// The parts: `all` or a comma-separated list of catalog ids.
    #[arg(long, default_value = "all")]
    parts: String,
    /// The run's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// How the parts arrive: fixture (SPP-oriented, picked blind) or table (in a random rest,
    /// located by the camera): `supervisor.pick_from`.
    #[arg(long, value_name = "FROM", default_value = "fixture", value_parser = parse_pick_from)]
    pick_from: softjig_shared::config::PickFrom,
    /// Do not build; run the binaries as they are.
    #[arg(long)]
    no_build: bool,
}

/// `--pick-from`: `fixture` or `table`.
fn parse_pick_from(s: &str) -> Result<softjig_shared::config::PickFrom, String> {
    use softjig_shared::config::PickFrom;
    PickFrom::ALL
        .into_iter()
        .find(|p| p.name() == s)
        .ok_or_else(|| format!("{s:?}: fixture or table"))
}

#[derive(Debug, Args)]
struct InstallArgs {
    /// Where to install (bin/, etc/softjig/, lib/systemd/system/, ...).
    #[arg(long, default_value = "/usr/local")]
    prefix: PathBuf,
    /// The topology to install: cell or sim (config/topologies/<name>.toml).
    #[arg(long, default_value = "cell")]
    topology: String,
    /// Print what would be written, write nothing.
    #[arg(long)]
    dry_run: bool,
    /// Install the binaries as they are in target/release (no build).
    #[arg(long)]
    no_build: bool,
    /// In a topology over several hosts, this host's processes (its units; the topology file
    /// is installed whole, as each host's link and supervisor read it).
    #[arg(long, value_name = "NAME")]
    host: Option<String>,
}

#[derive(Debug, Subcommand)]
enum Bench {
    /// iceoryx2 against a Unix socket: a pose at 1 kHz and full 848x480 clouds at 30 Hz.
    Ipc {
        /// Samples per case (at least 1000 for the reported figures).
        #[arg(long, default_value_t = 1000)]
        samples: usize,
    },
    /// The grader: cavity grade on a 50k-point crop and on a full 848x480 frame.
    Grader,
    /// The link between hosts: one-way latency of a pose and of a 50k-point cloud across two
    /// `link` processes on loopback, beside the same topics within one host (release); writes
    /// target/bench/link.json.
    Link,
    /// The planner: a whole plan (seats, stability, grasps, depth scan) per catalog part.
    Planner,
    /// The robot bridge's RTDE loop against the twin's controller for 10 s: turnaround,
    /// setpoint age, package period (release); writes target/bench/robot.json.
    Robot,
    /// The camera: a full 848x480 cloud published by the twin and by the bridge (a recording
    /// played through librealsense from target/venv), the points alone against the producer's
    /// path; writes target/bench/camera.json.
    Camera,
    /// The twin's drop campaign, plain, lubricated and with vibration, and over the real CAD
    /// meshes (20 trials, seed 1; release); writes target/bench/campaign.json and the plots
    /// docs/campaign-catalog.svg, docs/campaign-meshes.svg.
    Campaign,
    /// The bag recorder on a one-part sim run (release), at the default cloud policy and with
    /// every cloud: its CPU and bytes per second, drops; then a replay of the every-cloud bag
    /// through the grader at --speed max; writes target/bench/recorder.json.
    Recorder,
    /// The campaign sweeps of the paper's studies and the drop check's (20 trials, seed 1,
    /// release): λ, the stamp's reading of C_f, the check off, the check's model ±30 %, the
    /// restitution the config says, the release uncertainty the jig absorbs; writes
    /// target/bench/studies.json and docs/study-*.svg.
    Studies,
    /// Every benchmark in turn, then the figures against their targets.
    All {
        /// Write docs/benchmarks.md from the results.
        #[arg(long)]
        markdown: bool,
        /// Exit 1 when a figure misses its target (xtask/bench-targets.toml).
        #[arg(long)]
        check: bool,
    },
    /// The figures of the benchmarks already run (target/bench/*.json) against their targets.
    Report {
        /// Write docs/benchmarks.md.
        #[arg(long)]
        markdown: bool,
        /// Exit 1 when a figure misses its target (or was never measured).
        #[arg(long)]
        check: bool,
    },
    /// The trajgen control loop: compute per online update, 1 kHz period jitter, allocations.
    Trajgen {
        /// Seconds of the 1 kHz loop.
        #[arg(long, default_value_t = 10)]
        seconds: u64,
        /// Measure the jitter twice, SCHED_OTHER and SCHED_FIFO, under a CPU load on every
        /// core; writes target/bench/trajgen-rt.json.
        #[arg(long)]
        load: bool,
    },
}

#[derive(Debug, Args)]
struct RunArgs {
    /// The topology file (default: config/topologies/<sim|cell>.toml).
    #[arg(long, value_name = "FILE")]
    topology: Option<PathBuf>,
    /// A cell config for every process instead of the topology's (its overrides still apply):
    /// a copy of config/cell.toml with `supervisor.pick_from = "table"`, say.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override the topology's iceoryx2 instance (1 to 24 of a-z, 0-9, '_').
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Start only the processes of this host (a topology over several hosts names each
    /// process's `host`).
    #[arg(long, value_name = "NAME")]
    host: Option<String>,
    /// How the parts arrive, overriding the config's `supervisor.pick_from`: fixture
    /// (SPP-oriented, picked blind) or table (in a random rest, located by the camera).
    #[arg(long, value_name = "FROM", value_parser = parse_pick_from)]
    pick_from: Option<softjig_shared::config::PickFrom>,
    /// Build and run the release binaries.
    #[arg(long)]
    release: bool,
    /// Do not build; run the binaries as they are.
    #[arg(long)]
    no_build: bool,
    /// Write each process's output to DIR/<name>.log instead of the terminal.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Live monitoring, one rerun recording for the run: off, save:DIR (DIR/<process>.rrd) or
    /// connect[:HOST:PORT] (a running viewer, default 127.0.0.1:9876).
    #[arg(long, value_name = "SINK", default_value = "off")]
    rerun: softjig_shared::telemetry::Sink,
    /// The parts to cycle: `all` or a comma-separated list of catalog ids.
    #[arg(long, default_value = "all")]
    parts: String,
    /// Cycles of each part (the parts take turns).
    #[arg(long, default_value_t = 1)]
    cycles: u32,
    /// The run's seed (the twin's random draws).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The run directory (run.jsonl, report.json); default target/runs/<topology>-<unix time>.
    #[arg(long, value_name = "DIR")]
    run_dir: Option<PathBuf>,
    /// Start a rerun viewer (the `rerun` CLI, see README) and stream every process to it; the
    /// launcher waits for the viewer to be closed after the run.
    #[arg(long, conflicts_with_all = ["record", "rerun"])]
    viewer: bool,
    /// Record the whole run headless into one .rrd file (a `rerun --save` recorder on loopback
    /// that every process streams to).
    #[arg(long, value_name = "PATH.rrd", conflicts_with = "rerun")]
    record: Option<PathBuf>,
    /// Record every topic into an MCAP bag (the recorder process; `cargo xtask bag info BAG`).
    #[arg(long, value_name = "PATH.mcap")]
    bag: Option<PathBuf>,
    /// Which point clouds the bag keeps: graded (those a grade can have used, and one a
    /// second), all, off, or a rate in Hz (5, 5_hz).
    #[arg(
        long,
        value_name = "POLICY",
        default_value = "graded",
        requires = "bag"
    )]
    bag_clouds: softjig_shared::bag::CloudPolicy,
}

/// Which running instance to look into.
#[derive(Debug, clap::Args)]
struct InstanceArg {
    /// The iceoryx2 instance (default: the sim topology's).
    #[arg(long, env = "SOFTJIG_INSTANCE")]
    instance: Option<String>,
}

impl InstanceArg {
    fn name(&self) -> Result<String, Failure> {
        match &self.instance {
            Some(i) => Ok(i.clone()),
            None => softjig_shared::config::Topology::load(&paths::topology_file("sim"))
                .map(|t| t.instance)
                .map_err(|e| Failure::Input(e.to_string())),
        }
    }
}

#[derive(Debug, Subcommand)]
enum TopicsWhat {
    /// The table's topics that are live in the instance, with the nodes that publish and
    /// subscribe.
    List {
        #[command(flatten)]
        instance: InstanceArg,
    },
    /// Print a state topic's samples as JSON lines (`{"topic", "t_s", "sample"}`; a cloud as
    /// its header and point counts) until Ctrl-C, `--count` samples or `--timeout`.
    Echo {
        /// The topic: its service name (`softjig/heartbeat`) or marker (`Heartbeats`).
        topic: String,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<usize>,
        /// The same as `--count 1`.
        #[arg(long, conflicts_with = "count")]
        once: bool,
        /// Give up (exit 1) after this many seconds without the samples asked for.
        #[arg(long, value_name = "S")]
        timeout: Option<f64>,
        #[command(flatten)]
        instance: InstanceArg,
    },
    /// A state topic's rate: samples counted for `--seconds`.
    Hz {
        /// The topic.
        topic: String,
        /// How long to count, s.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        #[command(flatten)]
        instance: InstanceArg,
    },
}

fn topics(what: Option<TopicsWhat>) -> Result<(), Failure> {
    use xtask::inspect::{self, Watch};
    let seconds = |flag: &str, s: f64| {
        if s.is_finite() && s > 0.0 && s <= 86_400.0 {
            Ok(std::time::Duration::from_secs_f64(s))
        } else {
            Err(Failure::Input(format!(
                "{flag} {s}: must be in (0, 86400] s"
            )))
        }
    };
    match what {
        None => {
            print!("{}", softjig_shared::topics::markdown_table());
            Ok(())
        }
        Some(TopicsWhat::List { instance }) => {
            let rows = inspect::topics(&instance.name()?)?;
            print!("{}", inspect::topics_table(&rows));
            Ok(())
        }
        Some(TopicsWhat::Echo {
            topic,
            count,
            once,
            timeout,
            instance,
        }) => {
            let count = if once { Some(1) } else { count };
            if count == Some(0) {
                return Err(Failure::Input("--count 0: at least one sample".into()));
            }
            let timeout = timeout.map(|t| seconds("--timeout", t)).transpose()?;
            inspect::watch(
                &instance.name()?,
                &topic,
                Watch::Echo { count, timeout },
                &mut |line| println!("{line}"),
            )
            .map_err(Failure::from)?;
            Ok(())
        }
        Some(TopicsWhat::Hz {
            topic,
            seconds: s,
            instance,
        }) => {
            let d = seconds("--seconds", s)?;
            let r = inspect::watch(&instance.name()?, &topic, Watch::Rate(d), &mut |_| {})
                .map_err(Failure::from)?
                .ok_or_else(|| Failure::Runtime("no rate measured".into()))?;
            println!(
                "{topic}: {} samples in {:.1} s, {:.2} Hz, longest gap {:.3} s",
                r.samples, r.seconds, r.hz, r.max_gap_s
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.task,
        Task::Report { .. }
            | Task::Topics { .. }
            | Task::Nodes { .. }
            | Task::Config { .. }
            | Task::Bag { .. }
    ) {
        softjig_shared::service::quiet_broken_pipe();
    }
    let json = matches!(cli.task, Task::Report { json: true, .. });
    let result: Result<(), Failure> = match cli.task {
        Task::Sim(args) => run_topology("sim", args),
        Task::Cell(args) => run_topology("cell", args),
        Task::Calibrate(args) => calibrate(args),
        Task::Test => test().map_err(Failure::from),
        Task::Bench { which } => bench(which).map_err(Failure::from),
        Task::Campaign { mut args } => {
            if !args
                .iter()
                .any(|a| a == "--run-dir" || a.starts_with("--run-dir="))
            {
                let secs = softjig_shared::time::unix_secs();
                let dir = paths::workspace_root().join(format!("target/runs/campaign-{secs}"));
                args.extend(["--run-dir".to_string(), dir.display().to_string()]);
            }
            // The twin drops what the planner planned: simcell runs the planner binary beside it
            // for each part (RUN_DIR/plans/<id>.json) unless `--plans DIR` names plans already made.
            build_services(false).map_err(Failure::from).and_then(|()| {
                run_child(
                    "campaign (simcell campaign)",
                    Command::new(paths::bin_dir(false).join("simcell"))
                        .current_dir(paths::workspace_root())
                        .arg("campaign")
                        .args(&args),
                )
            })
        }
        // Everything a report can trip over is the run directory it was given.
        Task::Report {
            run_dir,
            json,
            follow: true,
            ..
        } => follow_report(&run_dir, json),
        Task::Report {
            run_dir, json, out, ..
        } => report(&run_dir, out.as_deref(), json)
            .map(|_| ())
            .map_err(Failure::Input),
        Task::Soak(args) => soak(args),
        Task::Topics { what } => topics(what),
        Task::Bag { what } => {
            // The reader is the recorder's (xtask links no MCAP code); its exit status is kept.
            let mut cmd = Command::new(paths::bin_dir(false).join("recorder"));
            let bag = match what {
                BagWhat::Info { bag, json } => {
                    cmd.arg("info").arg(&bag);
                    if json {
                        cmd.arg("--json");
                    }
                    bag
                }
                BagWhat::Rerun { bag, out } => {
                    cmd.arg("rerun").arg(&bag).arg(&out);
                    bag
                }
            };
            build_services(false).map_err(Failure::from).and_then(|()| {
                let status = cmd
                    .status()
                    .map_err(|e| Failure::Runtime(format!("recorder: {e}")))?;
                match status.code() {
                    Some(0) => Ok(()),
                    Some(2) => Err(Failure::Input(format!("bag {}", bag.display()))),
                    _ => Err(Failure::Runtime(format!("bag {}", bag.display()))),
                }
            })
        }
        Task::Replay(args) => replay(args),
        Task::Nodes { instance } => instance.name().and_then(|i| {
            print!("{}", xtask::inspect::nodes_table(&i)?);
            Ok(())
        }),
        Task::Config { topology, config } => {
            let file = topology.unwrap_or_else(|| paths::topology_file("sim"));
            launch::preflight(&file, config.as_deref())
                .map_err(Failure::Input)
                .and_then(|(_, cell, _)| {
                    print!("{}", softjig_shared::config::to_toml(&cell)?);
                    Ok(())
                })
        }
        Task::Install(args) => install(args).map_err(Failure::from),
        Task::Uninstall { prefix, topology } => xtask::install::uninstall(&prefix, &topology)
            .map(|removed| {
                for p in &removed {
                    println!("removed {}", p.display());
                }
            })
            .map_err(|e| Failure::Runtime(e.to_string())),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => softjig_shared::service::fail(f.message(), json, f.code()),
    }
}

/// Why a task failed, with the exit status every softjig binary uses: 2 for bad input or usage
/// (a config, a flag, a file named on the command line), 1 for a failure while running (a
/// build, a process, a peer).
#[derive(Debug)]
enum Failure {
    Input(String),
    Runtime(String),
}

impl From<String> for Failure {
    fn from(e: String) -> Self {
        Failure::Runtime(e)
    }
}

impl Failure {
    fn code(&self) -> u8 {
        match self {
            Failure::Input(_) => 2,
            Failure::Runtime(_) => 1,
        }
    }

    fn message(&self) -> &str {
        match self {
            Failure::Input(m) | Failure::Runtime(m) => m,
        }
    }
}

impl From<xtask::inspect::WatchError> for Failure {
    fn from(e: xtask::inspect::WatchError) -> Self {
        match e {
            xtask::inspect::WatchError::Usage(m) => Failure::Input(m),
            xtask::inspect::WatchError::Runtime(m) => Failure::Runtime(m),
        }
    }
}

/// Runs `what` as a child process, announced, and gives its exit status.
fn run_status(what: &str, cmd: &mut Command) -> Result<std::process::ExitStatus, String> {
    eprintln!("==> {what}");
    cmd.status().map_err(|e| format!("{what}: cannot run: {e}"))
}

/// `what`, as a child process; its exit status 2 (bad input) stays bad input.
fn run_child(what: &str, cmd: &mut Command) -> Result<(), Failure> {
    let status = run_status(what, cmd)?;
    match status.code() {
        Some(0) => Ok(()),
        Some(2) => Err(Failure::Input(format!("{what}: bad input ({status})"))),
        _ => Err(Failure::Runtime(format!("{what} failed ({status})"))),
    }
}

/// The cargo that runs us, in the workspace. Without the variables `cargo run` set for xtask
/// itself (`CARGO_PKG_*`, `CARGO_MANIFEST_*`, ...): they leak into the build's fingerprints, and
/// every `cargo xtask sim` after a plain `cargo build` (and the reverse) rebuilt the services.
fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(paths::workspace_root());
    paths::without_cargo_run_env(&mut cmd);
    cmd
}

fn run_step(what: &str, cmd: &mut Command) -> Result<(), String> {
    let started = std::time::Instant::now();
    let status = run_status(what, cmd)?;
    // Where a long command's time went (CI's log keeps it).
    eprintln!("<== {what}: {:.0} s", started.elapsed().as_secs_f64());
    if status.success() {
        Ok(())
    } else {
        Err(format!("{what} failed ({status})"))
    }
}

fn build_services(release: bool) -> Result<(), String> {
    let mut cmd = cargo();
    cmd.args(["build", "--bins", "--workspace", "--exclude", "xtask"]);
    if release {
        cmd.arg("--release");
    }
    run_step("building the services", &mut cmd)
}

/// `cargo xtask replay`: the chosen live services and the player on a fresh instance, and
/// the supervisor's re-simulation.
fn replay(args: ReplayArgs) -> Result<(), Failure> {
    use softjig_shared::bag::{LIVE, parse_only};
    let file = args.topology.unwrap_or_else(|| paths::topology_file("sim"));
    let (topology, _, _) =
        launch::preflight(&file, args.config.as_deref()).map_err(Failure::Input)?;
    let bag = std::path::absolute(&args.bag).map_err(|e| format!("{}: {e}", args.bag.display()))?;
    if !bag.is_file() {
        return Err(Failure::Input(format!("{}: no such bag", bag.display())));
    }
    let only = parse_only(&args.only).map_err(Failure::Input)?;
    let live: Vec<String> = only
        .iter()
        .filter(|s| LIVE.contains(s))
        .map(|s| s.name().to_string())
        .collect();
    // The re-simulated ones: each its binary's replay command, no IPC.
    let resim: Vec<(&str, Vec<&str>)> = only
        .iter()
        .filter_map(|s| match s {
            softjig_shared::ServiceId::Supervisor => {
                Some(("supervisor", vec!["--mode", "replay", "--bag"]))
            }
            softjig_shared::ServiceId::Trajgen => Some(("trajgen", vec!["replay"])),
            softjig_shared::ServiceId::Vacuum => Some(("vacuum", vec!["replay"])),
            _ => None,
        })
        .collect();
    if live.is_empty() && (args.speed.is_some() || args.bag_out.is_some()) {
        return Err(Failure::Input(
            "--speed and --bag-out are for the live grader and planner: the supervisor, trajgen and vacuum are re-simulated as fast as they compute"
                .into(),
        ));
    }
    let speed = args.speed.unwrap_or_else(|| "max".into());
    speed
        .parse::<softjig_shared::bag::Speed>()
        .map_err(Failure::Input)?;
    let report = args.report.unwrap_or_else(|| {
        let stem = bag.file_stem().unwrap_or_default().to_string_lossy();
        paths::target_dir().join(format!("replay/{stem}.json"))
    });
    let report = std::path::absolute(&report).map_err(|e| format!("{}: {e}", report.display()))?;
    if let Some(dir) = report.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    // A re-simulated service's comparison beside the live one's (`<report>.<name>.json`),
    // unless it runs alone.
    let report_of = |name: &str| {
        if live.is_empty() && resim.len() == 1 {
            report.clone()
        } else {
            report.with_extension(format!("{name}.json"))
        }
    };
    build_services(false)?;
    let mut failures = Vec::new();
    if !live.is_empty() {
        let mut play = vec![
            "play".to_string(),
            bag.display().to_string(),
            "--only".into(),
            live.join(","),
            "--speed".into(),
            speed,
            "--report".into(),
            report.display().to_string(),
        ];
        if let Some(out) = &args.bag_out {
            let out = std::path::absolute(out).map_err(|e| format!("{}: {e}", out.display()))?;
            play.extend(["--bag-out".to_string(), out.display().to_string()]);
        }
        let topology = launch::replay_topology(&topology, &live, play).map_err(Failure::Input)?;
        let stop = ctrl_c_stop()?;
        let opts = LaunchOptions {
            bin_dir: paths::bin_dir(false),
            instance: Some(args.instance),
            log_dir: args.log_dir,
            env: Vec::new(),
            cell_config: args.config.clone(),
            rerun: softjig_shared::telemetry::Sink::Off,
        };
        let outcome = launch::launch(&topology, &opts, &stop, &mut |e| {
            println!("{}", launch::describe(e))
        })
        .map_err(|e| e.to_string())?;
        println!("[replay] the comparison: {}", report.display());
        if !outcome.success() {
            failures.push(
                outcome
                    .failure
                    .unwrap_or_else(|| "the replay differs from the bag".into()),
            );
        }
    }
    for (name, args_before_bag) in &resim {
        let out = report_of(name);
        let mut cmd = Command::new(paths::bin_dir(false).join(name));
        cmd.args(args_before_bag)
            .arg(&bag)
            .arg("--report")
            .arg(&out)
            .arg("--topology")
            .arg(&file);
        if let Some(c) = &args.config {
            cmd.arg("--config").arg(c);
        }
        let status = cmd
            .status()
            .map_err(|e| format!("{name} {}: {e}", args_before_bag.join(" ")))?;
        println!("[replay] {name}'s comparison: {}", out.display());
        match status.code() {
            Some(0) => {}
            Some(2) => {
                return Err(Failure::Input(format!(
                    "{name} cannot re-simulate this bag (its message above)"
                )));
            }
            _ => failures.push(format!("{name}'s re-simulation differs ({status})")),
        }
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(Failure::Runtime(failures.join("; ")))
    }
}

fn calibrate(args: CalibrateArgs) -> Result<(), Failure> {
    let file = args
        .topology
        .unwrap_or_else(|| paths::topology_file(if args.sim { "sim" } else { "cell" }));
    let (topology, cell, _) =
        launch::preflight(&file, args.config.as_deref()).map_err(Failure::Input)?;
    let check = args.what == Some(CalibrateWhat::Check);
    let topology = launch::with_supervisor_mode(
        &topology,
        if check {
            "calibrate-check"
        } else {
            "calibrate"
        },
    )?;
    let cell_path = topology.cell_path(args.config.as_deref());
    let written = cell.calibration_path(&cell_path);
    if !check && written.is_none() {
        return Err(Failure::Input(format!(
            "{}: [calibration] file is \"\": name the file the calibration is written to",
            cell_path.display()
        )));
    }
    if !args.no_build {
        build_services(false)?;
    }
    let stop = StopHandle::new();
    let handler_stop = stop.clone();
    ctrlc::set_handler(move || handler_stop.stop())
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    let secs = softjig_shared::time::unix_secs();
    let run_dir = paths::target_dir().join(format!("runs/calibration-{secs}"));
    let opts = LaunchOptions {
        bin_dir: paths::bin_dir(false),
        instance: args.instance,
        log_dir: args.log_dir,
        env: vec![("SOFTJIG_RUN_DIR".into(), run_dir.display().to_string())],
        cell_config: args.config.map(|p| std::path::absolute(&p).unwrap_or(p)),
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    println!(
        "[launcher] calibration{} in topology {} ({})",
        if check { " check" } else { "" },
        topology.name,
        file.display()
    );
    let outcome = launch::launch(&topology, &opts, &stop, &mut |e| {
        println!("{}", launch::describe(e))
    })
    .map_err(|e| e.to_string())?;
    if !outcome.success() {
        return Err(Failure::Runtime(outcome.failure.unwrap_or_else(|| {
            "a process exited non-zero (its log says why)".into()
        })));
    }
    if let (false, Some(f)) = (check, written) {
        println!("[launcher] calibration: {}", f.display());
    }
    Ok(())
}

fn run_topology(default: &str, args: RunArgs) -> Result<(), Failure> {
    let file = args
        .topology
        .unwrap_or_else(|| paths::topology_file(default));
    // Every config is checked before any process starts: a bad file stops the launch here.
    let config = args
        .config
        .as_deref()
        .map(|c| std::path::absolute(c).map_err(|e| format!("{}: {e}", c.display())))
        .transpose()?;
    let (topology, cell, catalog) =
        launch::preflight(&file, config.as_deref()).map_err(Failure::Input)?;
    catalog.select(&args.parts).map_err(Failure::Input)?;
    let cell_source = topology.cell_path(config.as_deref());
    let topology = match &args.host {
        Some(host) => topology.on_host(host).map_err(Failure::Input)?,
        None if topology.hosts().len() > 1 => {
            return Err(Failure::Input(format!(
                "topology {} ({}) runs on hosts {}: start each host's processes there with \
                 --host NAME",
                topology.name,
                file.display(),
                topology.hosts().join(", ")
            )));
        }
        None => topology,
    };
    if args.cycles == 0 {
        return Err(Failure::Input("--cycles 0: at least one cycle".into()));
    }
    let run_dir = args.run_dir.clone().unwrap_or_else(|| {
        let secs = softjig_shared::time::unix_secs();
        paths::target_dir().join(format!("runs/{}-{secs}", topology.name))
    });
    let run_dir =
        std::path::absolute(&run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    // A flag that changes the cell: a copy with it, beside the run log, for every process.
    let config = match args.pick_from {
        Some(from) if from != cell.supervisor.pick_from => {
            let mut cell = cell;
            cell.supervisor.pick_from = from;
            let path = launch::derived_cell(&cell, &cell_source, &run_dir)?;
            println!("[launcher] --pick-from {}: {}", from.name(), path.display());
            Some(path)
        }
        _ => config,
    };
    // The recorder's closing figures go beside the run log, which then says what the bag holds.
    let bag_stats = run_dir.join("bag-stats.json");
    let bag = args
        .bag
        .as_deref()
        .map(|b| std::path::absolute(b).map_err(|e| format!("{}: {e}", b.display())))
        .transpose()?;
    let topology = match &bag {
        Some(bag) => {
            println!("[launcher] recording every topic to {}", bag.display());
            // A stale file from an earlier run in this directory must not speak for this bag.
            let _ = std::fs::remove_file(&bag_stats);
            launch::with_recorder(&topology, bag, args.bag_clouds, Some(&bag_stats))
                .map_err(Failure::Input)?
        }
        None => topology,
    };
    if !args.no_build {
        build_services(args.release)?;
    }
    let stop = StopHandle::new();
    let handler_stop = stop.clone();
    ctrlc::set_handler(move || handler_stop.stop())
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    let record = args
        .record
        .as_deref()
        .map(|p| std::path::absolute(p).map_err(|e| format!("{}: {e}", p.display())))
        .transpose()?;
    let peer = if args.viewer || record.is_some() {
        let peer = xtask::rerun_peer::RerunPeer::start(record.as_deref())?;
        println!(
            "[launcher] rerun {} on {}",
            if args.viewer { "viewer" } else { "recorder" },
            peer.addr
        );
        Some(peer)
    } else {
        None
    };
    let rerun = match &peer {
        Some(p) => softjig_shared::telemetry::Sink::Connect(p.addr.clone()),
        None => args.rerun.clone(),
    };
    let opts = LaunchOptions {
        bin_dir: paths::bin_dir(args.release),
        instance: args.instance,
        log_dir: args.log_dir,
        env: vec![
            ("SOFTJIG_PARTS".into(), args.parts.clone()),
            ("SOFTJIG_CYCLES".into(), args.cycles.to_string()),
            ("SOFTJIG_SEED".into(), args.seed.to_string()),
            ("SOFTJIG_RUN_DIR".into(), run_dir.display().to_string()),
        ],
        cell_config: config,
        rerun,
    };
    if opts.rerun == softjig_shared::telemetry::Sink::Spawn {
        return Err(Failure::Input(
            "--rerun spawn would start one viewer per process: start `rerun` and use --rerun connect"
                .into(),
        ));
    }
    println!(
        "[launcher] topology {} ({}), {} processes",
        topology.name,
        file.display(),
        topology.processes.len()
    );
    let outcome = launch::launch(&topology, &opts, &stop, &mut |e| {
        println!("{}", launch::describe(e))
    });
    match peer {
        Some(p) if args.viewer && outcome.is_ok() => {
            println!("[launcher] the run is over; close the viewer (or Ctrl-C) to exit");
            let before = stop.requests();
            p.wait(|| stop.requests() > before)?;
        }
        Some(p) => {
            p.stop()?;
            if let Some(path) = &record {
                println!("[launcher] recording: {}", path.display());
            }
        }
        None => {}
    }
    let outcome = outcome.map_err(|e| e.to_string())?;
    println!("[launcher] exit statuses:");
    for e in &outcome.exits {
        println!("[launcher]   {:<10} pid {:>7}: {}", e.name, e.pid, e.exit);
    }
    for path in &outcome.leftovers {
        println!("[launcher] left behind: {}", path.display());
    }
    let log = run_dir.join(softjig_shared::runlog::FILE);
    if let (Some(bag), true) = (&bag, log.exists()) {
        let exit = outcome
            .exits
            .iter()
            .find(|e| e.name == "recorder")
            .map_or("it never started".to_string(), |e| e.exit.to_string());
        launch::note_bag(&log, bag, &bag_stats, &exit)?;
    }
    let safe = if log.exists() {
        let r = report(&run_dir, Some(&run_dir.join("report.json")), false)?;
        println!("[launcher] run directory: {}", run_dir.display());
        r.end_state == "Safe"
    } else {
        false
    };
    if safe {
        return Err(Failure::Runtime("the run ended in the safe state".into()));
    }
    match (&outcome.failure, outcome.success()) {
        (_, true) => Ok(()),
        (Some(f), _) => Err(Failure::Runtime(f.clone())),
        (None, false) if !outcome.leftovers.is_empty() => Err(Failure::Runtime(
            "iceoryx2 resources were left behind".into(),
        )),
        (None, false) => Err(Failure::Runtime("a process exited with a failure".into())),
    }
}

/// Prints the run's report and writes it as JSON when asked.
/// The run's report: printed as the table (or, with `json`, as JSON on stdout), and written
/// as JSON to `out`.
fn report(
    run_dir: &std::path::Path,
    out: Option<&std::path::Path>,
    json: bool,
) -> Result<softjig_shared::runlog::Report, String> {
    use softjig_shared::runlog;
    let r = runlog::report_dir(run_dir)?;
    let text = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
    if json {
        println!("{text}");
    } else {
        print!("{}", runlog::table(&r));
    }
    if let Some(path) = out {
        std::fs::write(path, &text).map_err(|e| format!("{}: {e}", path.display()))?;
        if !json {
            println!("wrote {}", path.display());
        }
    }
    Ok(r)
}

/// `report --follow`: the report each time the log's cycles or end change, until its end
/// record or Ctrl-C. The log is looked at every 250 ms (a file, not a topic: the report works
/// on a run of another host's, or one already over).
fn follow_report(run_dir: &std::path::Path, json: bool) -> Result<(), Failure> {
    use softjig_shared::runlog;
    let stop = ctrl_c_stop()?;
    let path = run_dir.join(runlog::FILE);
    let mut shown: Option<(u32, String)> = None;
    let mut told = false;
    while stop.requests() == 0 {
        if path.exists() {
            let r = runlog::report_dir(run_dir).map_err(Failure::Input)?;
            let now = (r.cycles, r.end_state.clone());
            if shown.as_ref() != Some(&now) {
                if json {
                    println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
                } else {
                    println!("--- {}", path.display());
                    print!("{}", runlog::table(&r));
                }
                shown = Some(now);
            }
            if r.end_state != "running" {
                return Ok(());
            }
        } else if !told {
            eprintln!("waiting for {}", path.display());
            told = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(250));
    }
    Ok(())
}

fn test() -> Result<(), String> {
    run_step(
        "cargo fmt --check",
        cargo().args(["fmt", "--all", "--check"]),
    )?;
    run_step(
        "cargo clippy -D warnings",
        cargo().args([
            "clippy",
            "--workspace",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ]),
    )?;
    // The end-to-end tests launch the real service binaries, and talk to peers from PyPI. The
    // binaries are built with the tests in one build: `cargo test` turns the dev-dependencies'
    // features on, and a `build --bins` without them resolves other features for the shared
    // dependencies (rerun and arrow among them), which `cargo test` then compiled a second time.
    run_step(
        "building the services and the tests",
        cargo().args(["build", "--workspace", "--bins", "--tests"]),
    )?;
    python_venv()?;
    // The build above made every test binary; this lists them (it builds nothing).
    let listed = cargo()
        .args(["test", "--workspace", "--no-run", "--message-format=json"])
        .stderr(std::process::Stdio::inherit())
        .output()
        .map_err(|e| format!("cargo test --no-run: cannot run: {e}"))?;
    if !listed.status.success() {
        return Err(format!("cargo test --no-run failed ({})", listed.status));
    }
    let binaries = xtask::testrun::parse_artifacts(&String::from_utf8_lossy(&listed.stdout))?;
    let lanes: Vec<String> = xtask::testrun::LANES.iter().map(|l| l.join(", ")).collect();
    eprintln!(
        "==> the tests: {} binaries in {} lanes ({}; the rest)",
        binaries.len(),
        lanes.len() + 1,
        lanes.join("; ")
    );
    let started = std::time::Instant::now();
    let ran = xtask::testrun::run(&binaries, &paths::target_dir().join("test-logs"))?;
    eprint!("{}", xtask::testrun::summary(&ran));
    eprintln!("<== the tests: {:.0} s", started.elapsed().as_secs_f64());
    let failed: Vec<String> = ran
        .iter()
        .filter(|r| !r.passed)
        .map(|r| r.binary.label())
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!("tests failed: {}", failed.join("; ")))
    }
}

/// Creates `target/venv` with the pinned test peers of `tests/requirements.txt` (pymodbus), once
/// per change of that file.
fn python_venv() -> Result<(), String> {
    let venv = paths::target_dir().join("venv");
    let requirements = paths::workspace_root().join("tests/requirements.txt");
    let stamp = venv.join("installed-requirements.txt");
    let wanted = std::fs::read_to_string(&requirements)
        .map_err(|e| format!("{}: {e}", requirements.display()))?;
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
        return Ok(());
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    run_step(
        "creating target/venv",
        Command::new(&python)
            .arg("-m")
            .arg("venv")
            .arg("--clear")
            .arg(&venv),
    )?;
    run_step(
        "installing the test peers (tests/requirements.txt)",
        Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
            .arg(&requirements),
    )?;
    std::fs::write(&stamp, wanted).map_err(|e| format!("{}: {e}", stamp.display()))
}

/// The stop handle Ctrl-C triggers; the handler is installed once per process (`bench all`
/// runs several soaks).
fn ctrl_c_stop() -> Result<StopHandle, String> {
    static STOP: std::sync::OnceLock<StopHandle> = std::sync::OnceLock::new();
    if let Some(stop) = STOP.get() {
        return Ok(stop.clone());
    }
    let stop = StopHandle::new();
    let handler_stop = stop.clone();
    ctrlc::set_handler(move || handler_stop.stop())
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    Ok(STOP.get_or_init(|| stop).clone())
}

fn soak(args: SoakArgs) -> Result<(), Failure> {
    let file = paths::topology_file("sim");
    let (_, _, catalog) = launch::preflight(&file, None).map_err(Failure::Input)?;
    catalog.select(&args.parts).map_err(Failure::Input)?;
    if !args.no_build {
        build_services(false)?;
    }
    let opts = xtask::soak::SoakOptions {
        load: args.load,
        stall: args.stall,
        parts: args.parts,
        seed: args.seed,
        pick_from: args.pick_from,
        bin_dir: paths::bin_dir(false),
        run_dir: paths::target_dir()
            .join(format!("runs/soak-{}", softjig_shared::time::unix_secs())),
    };
    let stop = ctrl_c_stop()?;
    println!(
        "[soak] {} (run directory {})",
        opts.label(),
        opts.run_dir.display()
    );
    let r = xtask::soak::run(&file, &opts, &stop, &mut |e| {
        println!("{}", launch::describe(e))
    })?;
    for what in &r.injected {
        println!("[soak] injected: {what}");
    }
    println!(
        "[soak] {} of {} cycles, ended {}{}{}; {:.0} s wall; control loop {} of {} cycles late ({:.1} %), {} deadlines missed",
        r.successes,
        r.cycles,
        r.end_state,
        if r.end_reason.is_empty() { "" } else { ": " },
        r.end_reason,
        r.wall_s,
        r.control_late_cycles,
        r.control_cycles,
        100.0 * r.late_fraction,
        r.control_overruns
    );
    let name = format!("soak-{}", r.label);
    let path = bench_dir()?.join(format!("{name}.json"));
    let text = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut command = "cargo xtask soak".to_string();
    if opts.load > 0 {
        command += &format!(" --load {}", opts.load);
    }
    if let Some(s) = &opts.stall {
        command += &format!(" --stall {}:{}", s.target, s.ms);
    }
    if opts.pick_from == softjig_shared::config::PickFrom::Table {
        command += " --pick-from table";
    }
    stamp_bench(&name, &command)?;
    println!("[soak] wrote {}", path.display());
    Ok(())
}

fn bench(which: Bench) -> Result<(), String> {
    // A Ctrl-C ends the benchmark running (the terminal signals its whole process group), not
    // this process: what the benchmark's iceoryx2 instances left is swept after it.
    ctrl_c_stop()?;
    let result = run_bench(which);
    softjig_shared::ipc::sweep_dead_benchmarks();
    result
}

fn run_bench(which: Bench) -> Result<(), String> {
    match which {
        Bench::Ipc { samples } => bench_ipc(samples),
        Bench::Trajgen { seconds, load } => bench_trajgen(seconds, load),
        Bench::Grader => bench_harness("softjig-grader", "grader"),
        Bench::Link => bench_harness("softjig-link", "link"),
        Bench::Planner => bench_harness("softjig-planner", "planner"),
        Bench::Robot => bench_harness("softjig-robot", "robot"),
        Bench::Camera => {
            python_venv()?;
            bench_harness("softjig-camera", "camera")
        }
        Bench::Campaign => bench_campaign(),
        Bench::Recorder => bench_recorder(),
        Bench::Studies => bench_studies(),
        Bench::All { markdown, check } => {
            bench_ipc(1000)?;
            bench_trajgen(10, false)?;
            bench_trajgen(10, true)?;
            bench_harness("softjig-grader", "grader")?;
            bench_harness("softjig-planner", "planner")?;
            bench_harness("softjig-robot", "robot")?;
            bench_harness("softjig-link", "link")?;
            python_venv()?;
            bench_harness("softjig-camera", "camera")?;
            bench_campaign()?;
            bench_studies()?;
            bench_recorder()?;
            use softjig_shared::config::PickFrom::{Fixture, Table};
            for (load, stall, pick_from) in [
                (0, None, Fixture),
                (2, None, Fixture),
                (0, Some("io:150"), Fixture),
                (0, Some("grader:150"), Fixture),
                (0, None, Table),
            ] {
                soak(SoakArgs {
                    load,
                    stall: stall.map(|s: &str| s.parse()).transpose()?,
                    parts: "all".into(),
                    seed: 1,
                    pick_from,
                    no_build: false,
                })
                .map_err(|f| f.message().to_string())?;
            }
            bench_report(markdown, check)
        }
        Bench::Report { markdown, check } => bench_report(markdown, check),
    }
}

/// Prints every figure against its target; writes docs/benchmarks.md with `markdown`; fails
/// with `check` when a figure misses.
fn bench_report(markdown: bool, check: bool) -> Result<(), String> {
    use xtask::bench;
    let targets = bench::Targets::load()?;
    let rows = bench::rows(&targets, &paths::target_dir().join("bench"));
    print!("{}", bench::table(&rows));
    if markdown {
        let path = paths::workspace_root().join("docs/benchmarks.md");
        let previous = bench::Previous::parse(&std::fs::read_to_string(&path).unwrap_or_default());
        std::fs::write(&path, bench::markdown(&targets, &rows, &previous))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    let misses = bench::misses(&rows);
    if check && !misses.is_empty() {
        for m in &misses {
            println!("miss: {m}");
        }
        return Err(format!("{} figure(s) miss their target", misses.len()));
    }
    Ok(())
}

/// Adds the run's date, machine, command and commit to target/bench/<name>.json.
fn stamp_bench(name: &str, command: &str) -> Result<(), String> {
    xtask::bench::stamp(
        &paths::target_dir()
            .join("bench")
            .join(format!("{name}.json")),
        command,
        &paths::workspace_root(),
    )
}

/// Runs `package`'s harness-less bench `name` in release; it writes target/bench/<name>.json.
fn bench_harness(package: &str, name: &str) -> Result<(), String> {
    let out = bench_dir()?;
    run_step(
        &format!("{name} benchmark (release)"),
        cargo()
            .args(["bench", "-p", package, "--bench", name, "--", "--json"])
            .arg(out.join(format!("{name}.json"))),
    )?;
    stamp_bench(name, &format!("cargo xtask bench {name}"))
}

/// The drop campaigns of seed 1 in the release twin, into target/bench/campaign.json: the
/// catalog plain, lubricated and with vibration, and the real CAD meshes of
/// tests/data/o2ac-meshes/parts plain, as `{"none" | "lubricated" | "vibration" | "meshes":
/// {campaign.json, "rate": landed / dropped}}`. The plain ones' plots go to
/// docs/campaign-catalog.svg and docs/campaign-meshes.svg.
/// The studies' sweeps (`simcell campaign --sweep|--sweep-plan|--lambda`, 20 trials, seed 1,
/// release) into target/bench/studies.json: `{key: {"flag", "spec", "field", "applies_to",
/// "values", "rates": [landed / dropped per value], "sweep": sweep.json}}`; their plots go to
/// docs/study-<key>.svg.
fn bench_studies() -> Result<(), String> {
    let out = bench_dir()?;
    build_services(true)?;
    const NONE: &[&str] = &[];
    let studies: [(&str, &str, &str, &[&str]); 9] = [
        ("lambda", "--lambda", "0.3,0.5,0.7", NONE),
        (
            "stamp",
            "--sweep",
            "stamp.corner_angle_deg=75.52,90.0,101.54",
            NONE,
        ),
        (
            "check-off",
            "--sweep-plan",
            "planner.drop_check_trials=0",
            NONE,
        ),
        (
            "check-stiffness",
            "--sweep-plan",
            "twin.membrane_stiffness_kpa_per_mm=42.0,78.0",
            NONE,
        ),
        (
            "check-restitution",
            "--sweep-plan",
            "twin.restitution=0.07,0.13",
            NONE,
        ),
        (
            "check-friction",
            "--sweep-plan",
            "jig.membrane_friction=1.38,2.56",
            NONE,
        ),
        (
            "restitution-exact",
            "--sweep",
            "twin.restitution=0.138",
            NONE,
        ),
        // How much pick uncertainty the jig absorbs: the twin's in-hand error at the pick,
        // position and angle paired level by level, the plans made once; the rate and the
        // in-hand error left after a blind regrasp.
        (
            "pick-sigma",
            "--pick-sigma-mm",
            "1,3,5,10",
            &["--pick-sigma-deg", "2,5,10,20"],
        ),
        // Vibration as the paper used it, a recovery for a part at rest outside its seat: how
        // strong a shake the twin's membrane friction needs (the config's 3 m/s², then more).
        (
            "recovery",
            "--sweep",
            "twin.vibration_m_s2=3.0,10.0,20.0",
            &["--what-if", "vibration-recovery"],
        ),
    ];
    // The config's own values (the 146 of `bench campaign`) are the λ study's 0.5 and the
    // stamp's 90°: the other sweeps leave them out.
    let mut doc = serde_json::Map::new();
    for (key, flag, spec, extra) in studies {
        let run_dir = out.join(format!("study-{key}"));
        run_step(
            &format!("study {key}: {flag} {spec} {} (release)", extra.join(" ")),
            Command::new(paths::bin_dir(true).join("simcell"))
                .current_dir(paths::workspace_root())
                .args(["campaign", "--trials", "20", "--seed", "1", flag, spec])
                .args(extra)
                .arg("--run-dir")
                .arg(&run_dir),
        )?;
        let path = run_dir.join("sweep.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let sweep: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let campaigns = || sweep["campaigns"].as_array().into_iter().flatten();
        let rates: Vec<f64> = campaigns().map(campaign_rate).collect();
        // The in-hand errors over all parts, mm: after the pick (all trials) and after the
        // regrasp (the landed ones).
        let pooled = |c: &serde_json::Value, error: &str, weight: &str| {
            let parts = c["parts"].as_array().cloned().unwrap_or_default();
            let (sum, n) = parts.iter().fold((0.0, 0.0), |(s, n), p| {
                let w = p[weight].as_f64().unwrap_or(0.0);
                (s + p[error].as_f64().unwrap_or(0.0) * w, n + w)
            });
            sum / f64::max(n, 1.0)
        };
        let pick_mm: Vec<f64> = campaigns()
            .map(|c| pooled(c, "pick_position_error_mm", "trials"))
            .collect();
        let regrasp_mm: Vec<f64> = campaigns()
            .map(|c| pooled(c, "regrasp_position_error_mm", "successes"))
            .collect();
        doc.insert(
            key.into(),
            serde_json::json!({
                "flag": flag,
                "spec": spec,
                "field": sweep["field"],
                "applies_to": sweep["applies_to"],
                "values": sweep["values"],
                "rates": rates,
                "pick_mm": pick_mm,
                "regrasp_mm": regrasp_mm,
                "sweep": sweep,
            }),
        );
        plot_to_docs(&run_dir.join("sweep.svg"), &format!("study-{key}.svg"))?;
        if sweep["applies_to"] == "twin" {
            plot_to_docs(
                &run_dir.join("sweep-regrasp.svg"),
                &format!("study-{key}-regrasp.svg"),
            )?;
        }
    }
    finish_bench(&out, "studies", doc)
}

/// Landed over dropped, all parts of a campaign.json.
fn campaign_rate(c: &serde_json::Value) -> f64 {
    let parts = c["parts"].as_array().cloned().unwrap_or_default();
    let sum = |k: &str| parts.iter().filter_map(|p| p[k].as_f64()).sum::<f64>();
    sum("successes") / sum("trials").max(1.0)
}

/// Copies a benchmark's plot into docs/ as `name`.
fn plot_to_docs(from: &std::path::Path, name: &str) -> Result<(), String> {
    let to = paths::workspace_root().join("docs").join(name);
    std::fs::copy(from, &to)
        .map(|_| ())
        .map_err(|e| format!("{} -> {}: {e}", from.display(), to.display()))
}

/// Writes target/bench/<name>.json and stamps it with `cargo xtask bench <name>`.
fn finish_bench(
    out: &std::path::Path,
    name: &str,
    doc: serde_json::Map<String, serde_json::Value>,
) -> Result<(), String> {
    let path = out.join(format!("{name}.json"));
    let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    stamp_bench(name, &format!("cargo xtask bench {name}"))
}

fn bench_campaign() -> Result<(), String> {
    let out = bench_dir()?;
    build_services(true)?;
    let mut doc = serde_json::Map::new();
    let runs = [
        ("none", "none", "all", Some("campaign-catalog.svg")),
        ("lubricated", "lubricated", "all", None),
        ("vibration", "vibration", "all", None),
        (
            "meshes",
            "none",
            "tests/data/o2ac-meshes/parts",
            Some("campaign-meshes.svg"),
        ),
    ];
    for (key, what_if, parts, plot) in runs {
        let run_dir = out.join(format!("campaign-{key}"));
        run_step(
            &format!("campaign benchmark, {key} (release)"),
            Command::new(paths::bin_dir(true).join("simcell"))
                .current_dir(paths::workspace_root())
                .args(["campaign", "--trials", "20", "--seed", "1"])
                .args(["--what-if", what_if, "--parts", parts])
                .arg("--run-dir")
                .arg(&run_dir),
        )?;
        let path = run_dir.join("campaign.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut c: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        c["rate"] = campaign_rate(&c).into();
        doc.insert(key.into(), c);
        if let Some(name) = plot {
            plot_to_docs(&run_dir.join("campaign.svg"), name)?;
        }
    }
    finish_bench(&out, "campaign", doc)
}

/// `cargo xtask bench recorder`: a one-part sim run (release) recorded at the default cloud
/// policy and with every cloud, the recorder's own figures (`recorder --stats`), and a replay of
/// the every-cloud bag through the grader at `--speed max`.
fn bench_recorder() -> Result<(), String> {
    use softjig_shared::bag::CloudPolicy;
    let out = bench_dir()?;
    build_services(true)?;
    let sim = softjig_shared::config::Topology::load(&paths::topology_file("sim"))
        .map_err(|e| e.to_string())?;
    let read = |path: &std::path::Path| -> Result<serde_json::Value, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    };
    let launch_quiet = |topology: &softjig_shared::config::Topology,
                        name: &str,
                        env: Vec<(String, String)>|
     -> Result<(), String> {
        let dir = out.join(format!("recorder-{name}"));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let opts = LaunchOptions {
            bin_dir: paths::bin_dir(true),
            instance: Some(format!("bench_rec_{name}")),
            log_dir: Some(dir.clone()),
            env,
            cell_config: None,
            rerun: softjig_shared::telemetry::Sink::Off,
        };
        eprintln!("==> recorder benchmark: {name} (logs in {})", dir.display());
        let outcome = launch::launch(topology, &opts, &StopHandle::new(), &mut |_| {})
            .map_err(|e| e.to_string())?;
        if outcome.success() {
            Ok(())
        } else {
            Err(format!("recorder benchmark {name}: {:?}", outcome.failure))
        }
    };
    let mut doc = serde_json::Map::new();
    for (key, policy) in [("default", CloudPolicy::Graded), ("all", CloudPolicy::All)] {
        let bag = out.join(format!("recorder-{key}.mcap"));
        let stats = out.join(format!("recorder-{key}.stats.json"));
        let t = launch::with_recorder(&sim, &bag, policy, Some(&stats))?;
        let run_dir = out.join(format!("recorder-{key}/run"));
        launch_quiet(
            &t,
            key,
            vec![
                ("SOFTJIG_PARTS".into(), "a".into()),
                ("SOFTJIG_CYCLES".into(), "1".into()),
                ("SOFTJIG_SEED".into(), "1".into()),
                ("SOFTJIG_RUN_DIR".into(), run_dir.display().to_string()),
            ],
        )?;
        let s = read(&stats)?;
        let clouds = s["topics"]
            .as_array()
            .and_then(|t| t.iter().find(|t| t["topic"] == "softjig/camera/cloud"))
            .cloned()
            .unwrap_or_default();
        doc.insert(
            key.into(),
            serde_json::json!({
                "policy": policy.to_string(),
                "cpu_percent": s["cpu_percent"],
                "wall_s": s["wall_s"],
                "messages": s["messages"],
                "dropped": s["dropped"],
                // Samples their publishers numbered that never reached the recorder.
                "missed": s["missed"],
                "file_mb_per_s": s["file_bytes_per_s"].as_f64().unwrap_or(0.0) / 1e6,
                "file_mb": s["file_bytes"].as_f64().unwrap_or(0.0) / 1e6,
                "clouds": clouds["messages"],
                "clouds_dropped": clouds["dropped"],
                "clouds_missed": clouds["missed"],
                // Drains that found a buffer full: samples of a state topic may have been
                // overwritten before the recorder took them.
                "full_buffers": s["topics"]
                    .as_array()
                    .map_or(0, |t| t.iter().filter_map(|t| t["full_buffers"].as_u64()).sum::<u64>()),
            }),
        );
    }
    // Replay the every-cloud bag through the grader, lock-step.
    let report = out.join("recorder-replay.json");
    let play = vec![
        "play".to_string(),
        out.join("recorder-all.mcap").display().to_string(),
        "--only".into(),
        "grader".into(),
        "--speed".into(),
        "max".into(),
        "--report".into(),
        report.display().to_string(),
    ];
    let t = launch::replay_topology(&sim, &["grader".to_string()], play)?;
    launch_quiet(&t, "replay", Vec::new())?;
    let r = read(&report)?;
    let elapsed = r["elapsed_s"].as_f64().unwrap_or(f64::NAN);
    let fed = r["clouds_fed"].as_f64().unwrap_or(0.0);
    doc.insert(
        "replay".into(),
        serde_json::json!({
            "elapsed_s": elapsed,
            "clouds_fed": r["clouds_fed"],
            "clouds_per_s": fed / elapsed,
            "compared": r["compared"],
            "identical": r["identical"],
        }),
    );
    let json = serde_json::Value::Object(doc);
    println!(
        "{:<10} {:>8} {:>10} {:>9} {:>8} {:>8} {:>8}",
        "recorder", "CPU %", "MB/s disk", "messages", "clouds", "dropped", "missed"
    );
    for key in ["default", "all"] {
        let v = &json[key];
        println!(
            "{key:<10} {:>8.1} {:>10.2} {:>9} {:>8} {:>8} {:>8}",
            v["cpu_percent"].as_f64().unwrap_or(f64::NAN),
            v["file_mb_per_s"].as_f64().unwrap_or(f64::NAN),
            v["messages"].as_u64().unwrap_or(0),
            v["clouds"].as_u64().unwrap_or(0),
            v["dropped"].as_u64().unwrap_or(0),
            v["missed"].as_u64().unwrap_or(0)
        );
    }
    println!(
        "replay through the grader at --speed max: {} clouds in {elapsed:.1} s ({:.2} clouds/s), {} of {} answers identical",
        r["clouds_fed"],
        fed / elapsed,
        r["identical"],
        r["compared"]
    );
    let path = out.join("recorder.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|e| format!("{}: {e}", path.display()))?;
    stamp_bench("recorder", "cargo xtask bench recorder")
}

fn bench_dir() -> Result<PathBuf, String> {
    let out = paths::target_dir().join("bench");
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(out)
}

fn bench_trajgen(seconds: u64, load: bool) -> Result<(), String> {
    let out = bench_dir()?;
    let mut cmd = cargo();
    cmd.args([
        "bench",
        "-p",
        "softjig-trajgen",
        "--bench",
        "trajgen",
        "--",
        "--seconds",
    ])
    .arg(seconds.to_string())
    .arg("--json")
    .arg(out.join(if load {
        "trajgen-rt.json"
    } else {
        "trajgen.json"
    }));
    if load {
        cmd.arg("--load");
    }
    run_step("trajgen benchmark (release)", &mut cmd)?;
    if load {
        stamp_bench("trajgen-rt", "cargo xtask bench trajgen --load")
    } else {
        stamp_bench(
            "trajgen",
            &format!("cargo xtask bench trajgen --seconds {seconds}"),
        )
    }
}

fn install(args: InstallArgs) -> Result<(), String> {
    let file = paths::topology_file(&args.topology);
    let topology = Topology::load(&file).map_err(|e| e.to_string())?;
    topology.load_cell(None).map_err(|e| e.to_string())?;
    let topology = match &args.host {
        Some(host) => topology.on_host(host)?,
        None if topology.hosts().len() > 1 => {
            return Err(format!(
                "topology {} runs on hosts {}: install each host's share there with --host NAME",
                topology.name,
                topology.hosts().join(", ")
            ));
        }
        None => topology,
    };
    if !args.no_build && !args.dry_run {
        build_services(true)?;
    }
    let plan = xtask::install::plan(
        &topology,
        &args.prefix,
        &paths::bin_dir(true),
        &paths::workspace_root().join("config"),
        !args.dry_run,
    )
    .map_err(|e| e.to_string())?;
    if args.dry_run {
        print!("{}", xtask::install::describe(&plan));
        return Ok(());
    }
    let manifest = xtask::install::apply(&plan).map_err(|e| e.to_string())?;
    println!(
        "installed the {} topology under {} ({} files; manifest {})",
        topology.name,
        args.prefix.display(),
        plan.files.len(),
        manifest.display()
    );
    println!(
        "next: systemd-sysusers; systemctl daemon-reload; systemctl enable --now softjig-{}.target",
        topology.name
    );
    Ok(())
}

fn bench_ipc(samples: usize) -> Result<(), String> {
    let out = bench_dir()?;
    run_step(
        "IPC benchmark (release)",
        cargo()
            .args([
                "bench",
                "-p",
                "softjig-shared",
                "--bench",
                "ipc",
                "--",
                "--samples",
                &samples.to_string(),
                "--json",
            ])
            .arg(out.join("ipc.json")),
    )?;
    let command = format!("cargo xtask bench ipc --samples {samples}");
    stamp_bench("ipc", &command)?;
    stamp_bench("ipc-waitset", &command)
}
