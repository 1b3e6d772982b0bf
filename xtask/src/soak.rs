//! `cargo xtask soak`: the sim under load, and with a peer frozen for a moment.
//!
//! The ten-part sim run as `cargo xtask sim` runs it, while
//! * `--load N`: a busy loop per core on N cores at normal priority (a viewer, a browser, a
//!   backup on the cell PC), for the whole run;
//! * `--stall PROCESS:MS`: once, mid-run (when the supervisor enters `GradeCavity` of the second
//!   cycle, read from the run log), PROCESS is frozen with SIGSTOP and resumed with SIGCONT MS
//!   later; `--stall io:MS` freezes the twin's I/O module instead (its fault injection
//!   `twin.fault_io_stall_*`, once the jig is jammed in the second cycle), as a module that
//!   stops answering.
//!
//! It prints the run's report and what was injected, and writes `target/bench/soak-<label>.json`
//! (`{"label", "cycles", "successes", "end_state", "end_reason", "wall_s", "control_overruns",
//! "control_late_cycles", "control_cycles", "late_fraction", "worst_motion_late", "injected"}`) for the benchmark
//! table.

use crate::launch::{self, Event, LaunchOptions, StopHandle};
use softjig_shared::config::Topology;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What freezes, and for how long.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stall {
    /// A process of the topology, or `io` for the twin's I/O module.
    pub target: String,
    /// How long, ms.
    pub ms: u64,
}

impl std::str::FromStr for Stall {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--stall {s:?}: expected PROCESS:MS (e.g. grader:150, io:2000)");
        let (target, ms) = s.split_once(':').ok_or_else(bad)?;
        let ms: u64 = ms.parse().map_err(|_| bad())?;
        if target.is_empty() || !(1..=10_000).contains(&ms) {
            return Err(format!("--stall {s:?}: a process name and 1..=10000 ms"));
        }
        Ok(Self {
            target: target.to_string(),
            ms,
        })
    }
}

/// The soak's settings.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// Cores to keep busy.
    pub load: usize,
    /// What to freeze.
    pub stall: Option<Stall>,
    /// `all` or catalog ids.
    pub parts: String,
    /// The run's seed.
    pub seed: u64,
    /// How the parts arrive (`supervisor.pick_from`).
    pub pick_from: softjig_shared::config::PickFrom,
    /// Where the binaries are.
    pub bin_dir: PathBuf,
    /// The run directory.
    pub run_dir: PathBuf,
}

impl SoakOptions {
    /// `plain`, `load2`, `load2-stall-grader150`, ...
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if self.load > 0 {
            parts.push(format!("load{}", self.load));
        }
        if let Some(s) = &self.stall {
            parts.push(format!("stall-{}{}", s.target, s.ms));
        }
        if self.pick_from == softjig_shared::config::PickFrom::Table {
            parts.push("table".into());
        }
        if parts.is_empty() {
            "plain".into()
        } else {
            parts.join("-")
        }
    }
}

/// What a soak gave.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SoakResult {
    /// [`SoakOptions::label`].
    pub label: String,
    /// Cycles run and cycles that succeeded.
    pub cycles: u32,
    /// See `cycles`.
    pub successes: u32,
    /// `Done` or `Safe`.
    pub end_state: String,
    /// Why.
    pub end_reason: String,
    /// The launch, start to teardown, s.
    pub wall_s: f64,
    /// Deadlines the control loop missed.
    pub control_overruns: u64,
    /// Control-loop cycles that ran late, and run.
    pub control_late_cycles: u64,
    /// See `control_late_cycles`.
    pub control_cycles: u64,
    /// `control_late_cycles / control_cycles`.
    pub late_fraction: f64,
    /// The worst motion's fraction of late cycles (what `supervisor.max_overrun_fraction`
    /// guards).
    pub worst_motion_late: f64,
    /// What was injected, and when.
    pub injected: Vec<String>,
    /// How long the first cycle waited for its plan, s (the run log's).
    pub first_plan_wait_s: Option<f64>,
    /// The mean position error of the part in the fingers after the picks (re-picks
    /// included), mm: the twin's truth against the cell's belief; None without a truth log.
    pub in_hand_after_pick_mm: Option<f64>,
    /// ... and after the regrasps, mm.
    pub in_hand_after_regrasp_mm: Option<f64>,
}

/// Busy loops at normal priority, one thread per core asked, until dropped.
struct Hog {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hog {
    fn start(cores: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..cores)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Waits (reading the run log every 10 ms) until the supervisor entered `state` in `cycle`, or
/// `done`.
fn wait_for_state(log: &Path, cycle: u32, state: &str, done: &AtomicBool) -> bool {
    use softjig_shared::runlog::Record;
    while !done.load(Ordering::Relaxed) {
        let (records, _) = softjig_shared::runlog::read(log).unwrap_or_default();
        if records.iter().any(|r| {
            matches!(r, Record::Transition { cycle: c, state: s, .. } if *c == cycle && s == state)
        }) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// Runs the soak of `topology_file`; `on_event` sees the launcher's events.
pub fn run(
    topology_file: &Path,
    opts: &SoakOptions,
    stop: &StopHandle,
    on_event: &mut dyn FnMut(&Event),
) -> Result<SoakResult, String> {
    let topology = Topology::load(topology_file).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&opts.run_dir)
        .map_err(|e| format!("{}: {e}", opts.run_dir.display()))?;
    let mut injected = Vec::new();
    // The I/O module's stall is the twin's own fault, and a pick from the table the cell's
    // setting: a cell file with them, beside the run log.
    let mut cell = topology.load_cell(None).map_err(|e| e.to_string())?;
    let mut changed = false;
    match &opts.stall {
        Some(s) if s.target == "io" => {
            cell.twin.fault_io_stall_cycles = vec![1];
            cell.twin.fault_io_stall_ms = s.ms;
            changed = true;
            injected.push(format!(
                "the twin's I/O module answers nothing for {} ms once the jig is jammed in cycle 2",
                s.ms
            ));
        }
        Some(s) if topology.process(&s.target).is_none() => {
            return Err(format!(
                "--stall {}: no process {:?} in {} (or `io` for the twin's I/O module)",
                s.target,
                s.target,
                topology_file.display()
            ));
        }
        _ => {}
    }
    if opts.pick_from != cell.supervisor.pick_from {
        cell.supervisor.pick_from = opts.pick_from;
        changed = true;
    }
    let cell_config = if changed {
        let source = topology.cell_path(None);
        Some(crate::launch::derived_cell(&cell, &source, &opts.run_dir)?)
    } else {
        None
    };
    let launch_opts = LaunchOptions {
        bin_dir: opts.bin_dir.clone(),
        instance: None,
        log_dir: Some(opts.run_dir.clone()),
        env: vec![
            ("SOFTJIG_PARTS".into(), opts.parts.clone()),
            ("SOFTJIG_CYCLES".into(), "1".into()),
            ("SOFTJIG_SEED".into(), opts.seed.to_string()),
            ("SOFTJIG_RUN_DIR".into(), opts.run_dir.display().to_string()),
        ],
        cell_config,
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let _hog = (opts.load > 0).then(|| {
        injected.push(format!(
            "a busy loop on {} core(s) for the whole run",
            opts.load
        ));
        Hog::start(opts.load)
    });
    let done = Arc::new(AtomicBool::new(false));
    let mut freezer: Option<std::thread::JoinHandle<Option<String>>> = None;
    let log = opts.run_dir.join(softjig_shared::runlog::FILE);
    let t0 = Instant::now();
    let outcome = launch::launch(&topology, &launch_opts, stop, &mut |e| {
        if let (Event::Started { name, pid }, Some(s)) = (e, &opts.stall)
            && *name == s.target
            && freezer.is_none()
        {
            let (pid, ms, done, log, name) = (*pid, s.ms, done.clone(), log.clone(), name.clone());
            freezer = Some(std::thread::spawn(move || {
                if !wait_for_state(&log, 1, "GradeCavity", &done) {
                    return None;
                }
                let at = softjig_shared::time::monotonic_ns();
                // SAFETY: signalling a child of this launcher; SIGCONT follows.
                unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
                std::thread::sleep(Duration::from_millis(ms));
                // SAFETY: as above.
                unsafe { libc::kill(pid as i32, libc::SIGCONT) };
                Some(format!(
                    "{name} (pid {pid}) frozen for {ms} ms (SIGSTOP/SIGCONT) at mono_ns {at}, \
                     when cycle 2 entered GradeCavity"
                ))
            }));
        }
        on_event(e);
    })
    .map_err(|e| e.to_string());
    let wall_s = t0.elapsed().as_secs_f64();
    done.store(true, Ordering::Relaxed);
    if let Some(f) = freezer
        && let Ok(Some(what)) = f.join()
    {
        injected.push(what);
    }
    outcome?;
    let (records, cut) = softjig_shared::runlog::read(&log)?;
    let mut r = softjig_shared::runlog::report(&records, cut);
    if let Ok(truth) = softjig_shared::runlog::read_truth(&opts.run_dir) {
        softjig_shared::runlog::add_truth(&mut r, &truth);
    }
    print!("{}", softjig_shared::runlog::table(&r));
    // The in-hand error over every part's grasps (the twin's truth against the cell's belief).
    let in_hand = |pick: bool| {
        let rows: Vec<&softjig_shared::runlog::InHand> = (r.parts.iter())
            .filter_map(|p| {
                if pick {
                    p.in_hand_after_pick.as_ref()
                } else {
                    p.in_hand_after_regrasp.as_ref()
                }
            })
            .collect();
        let n: u32 = rows.iter().map(|h| h.grasps).sum();
        (n > 0).then(|| {
            rows.iter()
                .map(|h| h.position_mm * f64::from(h.grasps))
                .sum::<f64>()
                / f64::from(n)
        })
    };
    Ok(SoakResult {
        label: opts.label(),
        cycles: r.cycles,
        successes: r.successes,
        end_state: r.end_state,
        end_reason: r.end_reason,
        wall_s,
        control_overruns: r.control_overruns,
        control_late_cycles: r.control_late_cycles,
        control_cycles: r.control_cycles,
        late_fraction: if r.control_cycles > 0 {
            r.control_late_cycles as f64 / r.control_cycles as f64
        } else {
            0.0
        },
        worst_motion_late: r.worst_motion_late,
        injected,
        first_plan_wait_s: r.first_plan_wait_s,
        in_hand_after_pick_mm: in_hand(true),
        in_hand_after_regrasp_mm: in_hand(false),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stall_options_parse_and_name_the_run() {
        assert_eq!(
            "grader:150".parse::<Stall>(),
            Ok(Stall {
                target: "grader".into(),
                ms: 150
            })
        );
        for bad in ["grader", "grader:", ":150", "io:0", "io:x", "io:20000"] {
            assert!(bad.parse::<Stall>().is_err(), "{bad}");
        }
        let mut o = SoakOptions {
            load: 0,
            stall: None,
            parts: "all".into(),
            seed: 1,
            pick_from: softjig_shared::config::PickFrom::Fixture,
            bin_dir: PathBuf::new(),
            run_dir: PathBuf::new(),
        };
        assert_eq!(o.label(), "plain");
        o.load = 2;
        o.stall = Some("io:2000".parse().unwrap());
        assert_eq!(o.label(), "load2-stall-io2000");
        o.pick_from = softjig_shared::config::PickFrom::Table;
        assert_eq!(o.label(), "load2-stall-io2000-table");
    }
}
