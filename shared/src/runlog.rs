//! The run log: one JSON object per line in `RUN_DIR/run.jsonl`, appended by the supervisor on
//! every state transition, plan, grade and cycle end, and flushed (`fsync`) per record, so a
//! crash loses no completed record. [`report`] turns a log into the per-part table that
//! `cargo xtask report RUN_DIR` and `cargo xtask sim` print.
//!
//! Units are in the field names (`_s`, `_mm`, `_deg`); times are seconds since the run started.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The log's file name inside a run directory.
pub const FILE: &str = "run.jsonl";
/// The twin's log of ground truth beside it (sim only): [`Truth`] records, appended by the
/// twin, which alone knows where the part really is.
pub const TRUTH_FILE: &str = "twin.jsonl";

/// Which grasp a [`Truth::Grasp`] was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraspAt {
    /// The part taken from the pick station.
    Pick,
    /// The part taken again from the jig after a failed placement, to drop it again.
    RePick,
    /// The part taken from its seat on the jig: the regrasp the cycle is for.
    Regrasp,
}

/// One line of the twin's truth log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Truth {
    /// The fingers closed on the part: how far its true pose in the fingers (after the slip of
    /// the closing, `twin.grip_slip_*`) is from the one the cell believes it holds (the plan's
    /// regrasp: the SPP in the TCP frame). The part's pose error as the grader judges a
    /// placement: its COM's distance, and its turn (of its axis, for a part symmetric about it).
    Grasp {
        /// `CLOCK_MONOTONIC` when the fingers closed, ns (to line it up with the run log).
        mono_ns: u64,
        /// The supervisor's cycle number.
        cycle: u32,
        /// The part.
        part: String,
        /// Which grasp.
        at: GraspAt,
        /// The COM's distance from where the cell believes it is, mm.
        position_error_mm: f64,
        /// The turn from the believed orientation, deg.
        angle_error_deg: f64,
    },
}

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Record {
    /// The run began.
    Start {
        /// Seconds since the run started (0).
        t_s: f64,
        /// The parts, in cycle order.
        parts: Vec<String>,
        /// The seed of the run.
        seed: u64,
    },
    /// The cell's calibration the run runs on: its date and residuals, "uncalibrated", or a
    /// refusal accepted with `--accept-calibration`.
    Calibration {
        /// Seconds since the run started (0).
        t_s: f64,
        /// What the supervisor found.
        note: String,
    },
    /// The supervisor entered `state`.
    Transition {
        /// Seconds since the run started.
        t_s: f64,
        /// `CLOCK_MONOTONIC` at the transition, ns (to line it up with other processes' logs).
        mono_ns: u64,
        /// Cycle number, from 0.
        cycle: u32,
        /// The cycle's part.
        part: String,
        /// The state entered (`CellState` name).
        state: String,
        /// Retries so far in this cycle (re-stamps + re-drops).
        attempt: u32,
        /// Why.
        reason: String,
    },
    /// The planner's answer.
    Plan {
        /// Seconds since the run started.
        t_s: f64,
        /// Cycle number.
        cycle: u32,
        /// The part.
        part: String,
        /// False when the planner found no plan.
        ok: bool,
        /// D*, mm.
        d_star_mm: f64,
        /// The drop height, mm.
        drop_height_mm: f64,
        /// The stability margin.
        margin: f64,
        /// N_g(D*).
        n_grasps: u32,
        /// Why it failed; empty otherwise.
        reason: String,
    },
    /// A grade of the cavity or the placement.
    Grade {
        /// Seconds since the run started.
        t_s: f64,
        /// Cycle number.
        cycle: u32,
        /// The part.
        part: String,
        /// `cavity` or `placement`.
        what: String,
        /// `Pass`, `Fail` or `Invalid`.
        outcome: String,
        /// Cavity: the inlier RMSE, mm; placement: the registration's inlier RMSE, mm.
        inlier_rmse_mm: f64,
        /// The registration's fitness.
        fitness: f64,
        /// Placement only: position error, mm (NaN is written as null).
        position_error_mm: Option<f64>,
        /// Placement only: angle error, deg.
        angle_error_deg: Option<f64>,
        /// Why it failed; empty on pass.
        reason: String,
    },
    /// A cycle ended.
    Cycle {
        /// Seconds since the run started.
        t_s: f64,
        /// Cycle number.
        cycle: u32,
        /// The part.
        part: String,
        /// The part was placed within the limits, regrasped and handed off.
        success: bool,
        /// Cavities stamped again after a failed grade.
        restamps: u32,
        /// Drops repeated after a failed placement.
        redrops: u32,
        /// Times the feeder presented the part again (`supervisor.max_refeeds`); 0 in logs
        /// written before re-feeds.
        #[serde(default)]
        refeeds: u32,
        /// The last cavity grade's inlier RMSE, mm.
        cavity_rmse_mm: Option<f64>,
        /// The last placement's position error, mm.
        position_error_mm: Option<f64>,
        /// The last placement's angle error, deg.
        angle_error_deg: Option<f64>,
        /// The cycle's duration, s.
        duration_s: f64,
        /// Why it failed; empty on success.
        reason: String,
    },
    /// The bag the run was recorded to (`--bag`), as the recorder closed it: appended by the
    /// launcher once every process has exited, so that the log says when its bag is short.
    Bag {
        /// Seconds since the run started (the log's last record's).
        t_s: f64,
        /// The bag file.
        file: String,
        /// Whether the recorder finished the file and said what it holds; false when it was
        /// killed or its bag failed (the file then reads up to its last complete chunk).
        finished: bool,
        /// Messages written.
        messages: u64,
        /// Samples the recorder took but did not write (its queue full, or the bag failed).
        dropped: u64,
        /// Samples their publishers numbered that the recorder never saw (gaps in `seq`:
        /// setpoints, heartbeats, clouds).
        missed: u64,
        /// Drains that found a subscriber's buffer full (samples may have been overwritten).
        full_buffers: u64,
        /// What the launcher found; empty when the bag is whole.
        note: String,
    },
    /// The run ended.
    End {
        /// Seconds since the run started.
        t_s: f64,
        /// False when the run ended in the safe state or was stopped by a failed cycle.
        ok: bool,
        /// The final state (`Done` or `Safe`).
        state: String,
        /// Why.
        reason: String,
        /// Deadlines the control loop missed during the run.
        #[serde(default)]
        control_overruns: u64,
        /// Control-loop cycles that ran late during the run (each once, however many deadlines
        /// it missed); absent in logs before 2026-12-21.
        #[serde(default)]
        control_late_cycles: u64,
        /// Control-loop cycles run during the run.
        #[serde(default)]
        control_cycles: u64,
        /// The largest fraction of late control cycles over a second of the loop's cycles while
        /// a motion ran: what `supervisor.max_overrun_fraction` is compared with.
        #[serde(default)]
        worst_motion_late: f64,
    },
}

impl Record {
    /// Seconds since the run started.
    pub fn t_s(&self) -> f64 {
        match self {
            Record::Start { t_s, .. }
            | Record::Calibration { t_s, .. }
            | Record::Transition { t_s, .. }
            | Record::Plan { t_s, .. }
            | Record::Grade { t_s, .. }
            | Record::Cycle { t_s, .. }
            | Record::Bag { t_s, .. }
            | Record::End { t_s, .. } => *t_s,
        }
    }
}

/// fsyncs a directory, so the entries created in it survive a crash.
fn sync_dir(dir: &Path) -> Result<(), String> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| format!("run dir {}: sync: {e}", dir.display()))
}

/// Appends records to `RUN_DIR/run.jsonl` (or, [`RunLog::create_file`], the twin's truth log).
#[derive(Debug)]
pub struct RunLog {
    file: std::fs::File,
    path: PathBuf,
}

impl RunLog {
    /// Creates the run directory if needed and opens its log for appending. The directory is
    /// synced once the log exists, so a crash right after creation keeps the (empty) file: a
    /// record synced later always has its file. The run directory's parent is synced too when
    /// the directory was new.
    pub fn create(dir: &Path) -> Result<Self, String> {
        Self::create_file(dir, FILE)
    }

    /// As [`RunLog::create`], for the log `name` in `dir`.
    pub fn create_file(dir: &Path, name: &str) -> Result<Self, String> {
        let fresh = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| format!("run dir {}: {e}", dir.display()))?;
        let path = dir.join(name);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        sync_dir(dir)?;
        if fresh && let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            sync_dir(parent)?;
        }
        Ok(Self { file, path })
    }

    /// Appends one record as one line and syncs it to disk before returning.
    pub fn append(&mut self, record: &impl Serialize) -> Result<(), String> {
        let mut line = serde_json::to_string(record).map_err(|e| e.to_string())?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.sync_data())
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads a log. A last line cut short by a crash is skipped (`truncated` says so); any other bad
/// line is an error naming the file and the line.
pub fn read(path: &Path) -> Result<(Vec<Record>, bool), String> {
    read_lines(path)
}

/// The twin's truth log of run directory `dir`: none when the run had no twin (a cell run).
pub fn read_truth(dir: &Path) -> Result<Vec<Truth>, String> {
    let path = dir.join(TRUTH_FILE);
    if !path.exists() {
        return Ok(Vec::new());
    }
    read_lines(&path).map(|(t, _)| t)
}

fn read_lines<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(Vec<T>, bool), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() && !complete => return Ok((out, true)),
            Err(e) => return Err(format!("{}: line {}: {e}", path.display(), i + 1)),
        }
    }
    Ok((out, false))
}

/// One part's row of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartRow {
    /// The part.
    pub part: String,
    /// Cycles run.
    pub trials: u32,
    /// Cycles that succeeded.
    pub successes: u32,
    /// successes / trials.
    pub rate: f64,
    /// Mean of the cycles' last cavity RMSE, mm (null when none was graded).
    pub mean_cavity_rmse_mm: Option<f64>,
    /// Mean of the cycles' last placement position error, mm.
    pub mean_position_error_mm: Option<f64>,
    /// Mean of the cycles' last placement angle error, deg.
    pub mean_angle_error_deg: Option<f64>,
    /// Cavities stamped again after a failed grade, over its cycles.
    #[serde(default)]
    pub restamps: u32,
    /// Drops repeated after a failed placement, over its cycles.
    #[serde(default)]
    pub redrops: u32,
    /// Times the feeder presented the part again, over its cycles.
    #[serde(default)]
    pub refeeds: u32,
    /// Sim only, from the twin's truth log: the mean in-hand error of the part's picks (and
    /// re-picks), what it carried to the drop, mm and deg ...
    #[serde(default)]
    pub in_hand_after_pick: Option<InHand>,
    /// ... and of its regrasps from the jig, what the jig left of it.
    #[serde(default)]
    pub in_hand_after_regrasp: Option<InHand>,
}

/// A mean in-hand error: the twin's truth against what the cell believes it holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InHand {
    /// Grasps counted.
    pub grasps: u32,
    /// Mean COM distance, mm.
    pub position_mm: f64,
    /// Mean turn, deg.
    pub angle_deg: f64,
}

/// A cycle that failed, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedCycle {
    /// Cycle number, from 0.
    pub cycle: u32,
    /// The part.
    pub part: String,
    /// Why (the supervisor's reason).
    pub reason: String,
}

/// The run's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Per part, in the order the parts first ran.
    pub parts: Vec<PartRow>,
    /// Cycles in the log.
    pub cycles: u32,
    /// Cycles that succeeded.
    pub successes: u32,
    /// How the run ended (`Done`, `Safe`, or `running` when the log has no end yet).
    pub end_state: String,
    /// The end's reason.
    pub end_reason: String,
    /// The log's last line was cut short.
    pub truncated: bool,
    /// Deadlines the control loop missed (from the end record).
    #[serde(default)]
    pub control_overruns: u64,
    /// Control-loop cycles that ran late, and cycles run (from the end record).
    #[serde(default)]
    pub control_late_cycles: u64,
    /// See `control_late_cycles`.
    #[serde(default)]
    pub control_cycles: u64,
    /// The run's duration, s (from the end record).
    #[serde(default)]
    pub duration_s: f64,
    /// The cycles that failed, in order, with their reasons.
    #[serde(default)]
    pub failed: Vec<FailedCycle>,
    /// How long the first cycle waited for its plan, s (from its `RequestPlan` to the plan):
    /// the one plan a run waits for, the later ones being asked ahead.
    #[serde(default)]
    pub first_plan_wait_s: Option<f64>,
    /// The worst motion's fraction of late control cycles (from the end record).
    #[serde(default)]
    pub worst_motion_late: f64,
    /// The run's bag, when it was recorded (`--bag`): (file, whether it is whole, what the
    /// launcher said of it).
    #[serde(default)]
    pub bag: Option<BagRow>,
}

/// The bag line of a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagRow {
    /// The bag file.
    pub file: String,
    /// Finished, nothing dropped and no sample missed.
    pub whole: bool,
    /// Messages written.
    pub messages: u64,
    /// Samples dropped.
    pub dropped: u64,
    /// Samples missed (gaps in `seq`).
    pub missed: u64,
    /// The launcher's note.
    pub note: String,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The per-part table of a log's cycles.
pub fn report(records: &[Record], truncated: bool) -> Report {
    let mut order: Vec<String> = Vec::new();
    let mut by: BTreeMap<String, Vec<&Record>> = BTreeMap::new();
    let (mut end_state, mut end_reason) = ("running".to_string(), String::new());
    let (mut control_overruns, mut control_late_cycles, mut control_cycles) = (0, 0, 0);
    let (mut duration_s, mut worst_motion_late) = (0.0, 0.0);
    let mut failed = Vec::new();
    let (mut asked, mut first_plan_wait_s) = (None, None);
    let mut bag = None;
    for r in records {
        match r {
            Record::Bag {
                file,
                finished,
                messages,
                dropped,
                missed,
                note,
                ..
            } => {
                bag = Some(BagRow {
                    file: file.clone(),
                    whole: *finished && *dropped == 0 && *missed == 0,
                    messages: *messages,
                    dropped: *dropped,
                    missed: *missed,
                    note: note.clone(),
                });
            }
            Record::Transition {
                t_s, cycle, state, ..
            } if *cycle == 0 && state == "RequestPlan" && asked.is_none() => asked = Some(*t_s),
            Record::Plan { t_s, cycle, .. } if *cycle == 0 && first_plan_wait_s.is_none() => {
                first_plan_wait_s = asked.map(|a| t_s - a);
            }
            Record::Cycle {
                part,
                cycle,
                success,
                reason,
                ..
            } => {
                if !by.contains_key(part) {
                    order.push(part.clone());
                }
                by.entry(part.clone()).or_default().push(r);
                if !success {
                    failed.push(FailedCycle {
                        cycle: *cycle,
                        part: part.clone(),
                        reason: reason.clone(),
                    });
                }
            }
            Record::End {
                state,
                reason,
                t_s,
                control_overruns: o,
                control_late_cycles: l,
                control_cycles: c,
                worst_motion_late: w,
                ..
            } => {
                end_state = state.clone();
                end_reason = reason.clone();
                (control_overruns, control_late_cycles, control_cycles) = (*o, *l, *c);
                (duration_s, worst_motion_late) = (*t_s, *w);
            }
            _ => {}
        }
    }
    let parts: Vec<PartRow> = order
        .iter()
        .map(|p| {
            let (mut ok, mut rmse, mut pe, mut ae) = (0, Vec::new(), Vec::new(), Vec::new());
            let (mut restamped, mut redropped, mut refed) = (0, 0, 0);
            for r in &by[p] {
                if let Record::Cycle {
                    success,
                    cavity_rmse_mm,
                    position_error_mm,
                    angle_error_deg,
                    restamps,
                    redrops,
                    refeeds,
                    ..
                } = r
                {
                    ok += u32::from(*success);
                    restamped += *restamps;
                    redropped += *redrops;
                    refed += *refeeds;
                    rmse.extend(*cavity_rmse_mm);
                    pe.extend(*position_error_mm);
                    ae.extend(*angle_error_deg);
                }
            }
            let trials = by[p].len() as u32;
            PartRow {
                part: p.clone(),
                trials,
                successes: ok,
                rate: f64::from(ok) / f64::from(trials),
                mean_cavity_rmse_mm: mean(&rmse),
                mean_position_error_mm: mean(&pe),
                mean_angle_error_deg: mean(&ae),
                restamps: restamped,
                redrops: redropped,
                refeeds: refed,
                in_hand_after_pick: None,
                in_hand_after_regrasp: None,
            }
        })
        .collect();
    Report {
        cycles: parts.iter().map(|p| p.trials).sum(),
        successes: parts.iter().map(|p| p.successes).sum(),
        parts,
        end_state,
        end_reason,
        truncated,
        control_overruns,
        control_late_cycles,
        control_cycles,
        duration_s,
        worst_motion_late,
        failed,
        first_plan_wait_s,
        bag,
    }
}

/// The report of run directory `dir`: its run log, and the twin's truth when it has one.
pub fn report_dir(dir: &Path) -> Result<Report, String> {
    let (records, cut) = read(&dir.join(FILE))?;
    let mut r = report(&records, cut);
    add_truth(&mut r, &read_truth(dir)?);
    Ok(r)
}

/// Adds the twin's truth to a report: each part's mean in-hand errors after its picks and its
/// regrasps.
pub fn add_truth(report: &mut Report, truth: &[Truth]) {
    for row in &mut report.parts {
        let mean = |pick: bool| {
            let (mut n, mut pe, mut ae) = (0u32, 0.0, 0.0);
            for t in truth {
                let Truth::Grasp {
                    part,
                    at,
                    position_error_mm,
                    angle_error_deg,
                    ..
                } = t;
                if *part == row.part && (*at == GraspAt::Regrasp) != pick {
                    (n, pe, ae) = (n + 1, pe + position_error_mm, ae + angle_error_deg);
                }
            }
            (n > 0).then(|| InHand {
                grasps: n,
                position_mm: pe / f64::from(n),
                angle_deg: ae / f64::from(n),
            })
        };
        row.in_hand_after_pick = mean(true);
        row.in_hand_after_regrasp = mean(false);
    }
}

/// The report as a table for the terminal.
pub fn table(r: &Report) -> String {
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mut out = format!(
        "{:<10} {:>6} {:>9} {:>6} {:>15} {:>12} {:>13} {:>8} {:>7} {:>7}\n",
        "part",
        "trials",
        "successes",
        "rate",
        "cavity_rmse_mm",
        "pos_err_mm",
        "ang_err_deg",
        "restamps",
        "redrops",
        "refeeds"
    );
    for p in &r.parts {
        out.push_str(&format!(
            "{:<10} {:>6} {:>9} {:>5.0}% {:>15} {:>12} {:>13} {:>8} {:>7} {:>7}\n",
            p.part,
            p.trials,
            p.successes,
            p.rate * 100.0,
            f(p.mean_cavity_rmse_mm),
            f(p.mean_position_error_mm),
            f(p.mean_angle_error_deg),
            p.restamps,
            p.redrops,
            p.refeeds
        ));
    }
    if r.parts.iter().any(|p| p.in_hand_after_pick.is_some()) {
        let g = |v: Option<InHand>| {
            v.map_or("-".to_string(), |h| {
                format!("{:.2} mm {:.2}° ({})", h.position_mm, h.angle_deg, h.grasps)
            })
        };
        out.push_str("in hand, the twin's truth against the cell's belief (grasps):\n");
        for p in &r.parts {
            out.push_str(&format!(
                "{:<10} after the pick {:<24} after the regrasp {}\n",
                p.part,
                g(p.in_hand_after_pick),
                g(p.in_hand_after_regrasp)
            ));
        }
    }
    for c in &r.failed {
        out.push_str(&format!(
            "cycle {} ({}) failed: {}\n",
            c.cycle + 1,
            c.part,
            if c.reason.is_empty() {
                "(no reason logged)"
            } else {
                &c.reason
            }
        ));
    }
    out.push_str(&format!(
        "{} of {} cycles succeeded; the run ended {}{}{}\n",
        r.successes,
        r.cycles,
        r.end_state,
        if r.end_reason.is_empty() { "" } else { ": " },
        r.end_reason
    ));
    if let Some(w) = r.first_plan_wait_s {
        out.push_str(&format!("the first cycle waited {w:.2} s for its plan\n"));
    }
    if r.control_cycles > 0 {
        out.push_str(&format!(
            "control loop: {} of {} cycles late ({:.1} %; the worst second {:.1} %), {} deadlines missed, {:.1} s of cycles\n",
            r.control_late_cycles,
            r.control_cycles,
            100.0 * r.control_late_cycles as f64 / r.control_cycles as f64,
            100.0 * r.worst_motion_late,
            r.control_overruns,
            r.duration_s
        ));
    }
    if let Some(b) = &r.bag {
        out.push_str(&format!(
            "bag {}: {} messages, {} dropped, {} missed{}{}\n",
            b.file,
            b.messages,
            b.dropped,
            b.missed,
            if b.whole { "" } else { "; SHORT: " },
            if b.whole { "" } else { b.note.as_str() }
        ));
    }
    if r.truncated {
        out.push_str("(the log's last line was cut short and is not counted)\n");
    }
    out
}

/// The record the launcher appends for a run's bag: from the recorder's closing figures
/// (`recorder --stats`, JSON), or, without them, what the recorder's exit says.
pub fn bag_record(t_s: f64, bag: &Path, stats: Option<&str>, exit: &str) -> Record {
    let file = bag.display().to_string();
    let figures = stats.and_then(|text| serde_json::from_str::<serde_json::Value>(text).ok());
    let Some(s) = figures else {
        return Record::Bag {
            t_s,
            file,
            finished: false,
            messages: 0,
            dropped: 0,
            missed: 0,
            full_buffers: 0,
            note: format!(
                "the recorder did not finish it ({exit}): it reads up to its last complete \
                 chunk (`cargo xtask bag info`); the recorder's log says why"
            ),
        };
    };
    let count = |key: &str| s[key].as_u64().unwrap_or(0);
    let per_topic = |key: &str| -> u64 {
        s["topics"]
            .as_array()
            .map_or(0, |t| t.iter().filter_map(|t| t[key].as_u64()).sum())
    };
    let (dropped, missed) = (count("dropped"), per_topic("missed"));
    let error = s["error"].as_str();
    let mut note = Vec::new();
    if let Some(e) = error {
        note.push(format!(
            "the bag failed ({e}): it reads up to its last complete chunk, the rest of the run \
             is not in it"
        ));
    }
    if dropped > 0 {
        note.push(format!(
            "{dropped} samples dropped (the recorder's queue was full or the disk failed)"
        ));
    }
    if missed > 0 {
        let topics: Vec<&str> = s["topics"].as_array().map_or(Vec::new(), |t| {
            t.iter()
                .filter(|t| t["missed"].as_u64().unwrap_or(0) > 0)
                .filter_map(|t| t["topic"].as_str())
                .collect()
        });
        note.push(format!(
            "{missed} samples never reached the recorder (gaps in seq: {})",
            topics.join(", ")
        ));
    }
    Record::Bag {
        t_s,
        file,
        finished: error.is_none(),
        messages: count("messages"),
        dropped,
        missed,
        full_buffers: per_topic("full_buffers"),
        note: note.join("; "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bag record says what the recorder's figures say, or that it did not finish; the
    /// report calls a bag short when anything is missing, and a log with one reads back.
    #[test]
    fn a_bag_record_says_when_the_bag_is_short() {
        let whole =
            r#"{"messages": 120, "dropped": 0, "topics": [{"missed": 0, "full_buffers": 2}]}"#;
        let short = r#"{"messages": 90, "dropped": 3, "topics": [{"topic": "softjig/robot/setpoint", "missed": 1, "full_buffers": 0}]}"#;
        let failed = r#"{"messages": 40, "dropped": 7, "topics": [], "error": "/runs/a.mcap: flushing: No space left on device (os error 28)"}"#;
        let bag = Path::new("/runs/a.mcap");
        let cases = [
            (Some(whole), true, ""),
            (Some(short), false, "3 samples dropped"),
            (
                Some(short),
                false,
                "1 samples never reached the recorder (gaps in seq: softjig/robot/setpoint)",
            ),
            (
                Some(failed),
                false,
                "the bag failed (/runs/a.mcap: flushing: No space left on device (os error 28))",
            ),
            (None, false, "did not finish it (killed by signal 9)"),
            (Some("{not json"), false, "did not finish"),
        ];
        for (stats, is_whole, says) in cases {
            let r = bag_record(12.5, bag, stats, "killed by signal 9");
            assert_eq!(r.t_s(), 12.5);
            let report = report(&[cycle("a", true, Some(1.0)), r.clone()], false);
            let row = report.bag.as_ref().expect("a bag row");
            assert_eq!(row.whole, is_whole, "{r:?}");
            assert!(row.note.contains(says), "{}", row.note);
            let text = table(&report);
            assert!(text.contains("bag /runs/a.mcap: "), "{text}");
            assert_eq!(text.contains("SHORT"), !is_whole, "{text}");
            let line = serde_json::to_string(&r).unwrap();
            assert_eq!(serde_json::from_str::<Record>(&line).unwrap(), r);
        }
        let Record::Bag {
            messages,
            full_buffers,
            ..
        } = bag_record(0.0, bag, Some(whole), "")
        else {
            panic!("not a bag record");
        };
        assert_eq!((messages, full_buffers), (120, 2));
    }

    fn cycle(part: &str, success: bool, pe: Option<f64>) -> Record {
        Record::Cycle {
            t_s: 1.0,
            cycle: 0,
            part: part.into(),
            success,
            restamps: 0,
            redrops: 0,
            refeeds: 0,
            cavity_rmse_mm: Some(1.0),
            position_error_mm: pe,
            angle_error_deg: None,
            duration_s: 10.0,
            reason: String::new(),
        }
    }

    #[test]
    fn the_twins_truth_gives_each_part_its_in_hand_errors_after_pick_and_regrasp() {
        let dir = std::env::temp_dir().join(format!("sj_truth_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(read_truth(&dir), Ok(vec![]), "no twin, no truth");
        let grasp = |part: &str, at, mm, deg| Truth::Grasp {
            mono_ns: 1,
            cycle: 0,
            part: part.into(),
            at,
            position_error_mm: mm,
            angle_error_deg: deg,
        };
        let mut log = RunLog::create_file(&dir, TRUTH_FILE).unwrap();
        for t in [
            grasp("a", GraspAt::Pick, 2.0, 4.0),
            grasp("a", GraspAt::RePick, 4.0, 2.0),
            grasp("a", GraspAt::Regrasp, 0.5, 1.0),
            grasp("b", GraspAt::Pick, 1.0, 1.0),
        ] {
            log.append(&t).unwrap();
        }
        let truth = read_truth(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(truth.len(), 4);
        let mut r = report(&[cycle("a", true, None), cycle("b", false, None)], false);
        add_truth(&mut r, &truth);
        let hand = |mm, deg, n| {
            Some(InHand {
                grasps: n,
                position_mm: mm,
                angle_deg: deg,
            })
        };
        assert_eq!(r.parts[0].in_hand_after_pick, hand(3.0, 3.0, 2));
        assert_eq!(r.parts[0].in_hand_after_regrasp, hand(0.5, 1.0, 1));
        assert_eq!(r.parts[1].in_hand_after_pick, hand(1.0, 1.0, 1));
        assert_eq!(
            r.parts[1].in_hand_after_regrasp, None,
            "b was never regrasped"
        );
        let t = table(&r);
        assert!(t.contains("after the regrasp 0.50 mm 1.00° (1)"), "{t}");
    }

    #[test]
    fn records_round_trip_and_a_cut_last_line_is_skipped_not_fatal() {
        let dir = std::env::temp_dir().join(format!("softjig-runlog-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut log = RunLog::create(&dir).unwrap();
        let mut restamped = cycle("a", false, Some(4.0));
        if let Record::Cycle {
            restamps,
            redrops,
            refeeds,
            reason,
            cycle,
            ..
        } = &mut restamped
        {
            (*restamps, *redrops, *refeeds, *cycle) = (1, 2, 3, 1);
            *reason = "placement failed after 2 re-drops".into();
        }
        let recs = [
            cycle("a", true, Some(2.0)),
            restamped,
            cycle("b", false, None),
        ];
        for r in &recs {
            log.append(r).unwrap();
        }
        let (back, cut) = read(log.path()).unwrap();
        assert_eq!((back.as_slice(), cut), (&recs[..], false));
        // A crash mid-write: the complete records survive.
        std::fs::OpenOptions::new()
            .append(true)
            .open(log.path())
            .unwrap()
            .write_all(b"{\"kind\":\"cyc")
            .unwrap();
        let (back, cut) = read(log.path()).unwrap();
        assert_eq!((back.len(), cut), (3, true));
        let r = report(&back, cut);
        assert_eq!((r.cycles, r.successes), (3, 1));
        assert_eq!(r.parts[0].part, "a");
        assert_eq!(r.parts[0].rate, 0.5);
        assert_eq!(r.parts[0].mean_position_error_mm, Some(3.0));
        assert_eq!(r.parts[1].mean_position_error_mm, None);
        assert_eq!(
            (r.parts[0].restamps, r.parts[0].redrops, r.parts[0].refeeds),
            (1, 2, 3)
        );
        // A log from before re-feeds reads with none.
        let old: Record = serde_json::from_str(
            r#"{"kind":"cycle","t_s":1.0,"cycle":0,"part":"a","success":true,"restamps":0,
                "redrops":0,"cavity_rmse_mm":null,"position_error_mm":null,
                "angle_error_deg":null,"duration_s":1.0,"reason":""}"#,
        )
        .expect("a cycle record without refeeds");
        assert!(matches!(old, Record::Cycle { refeeds: 0, .. }));
        // The failed cycles with their reasons, in order.
        let failed: Vec<(u32, &str, &str)> = (r.failed.iter())
            .map(|c| (c.cycle, c.part.as_str(), c.reason.as_str()))
            .collect();
        assert_eq!(
            failed,
            [(1, "a", "placement failed after 2 re-drops"), (0, "b", "")]
        );
        let t = table(&r);
        assert!(t.contains("cut short"));
        assert!(
            t.contains("cycle 2 (a) failed: placement failed after 2 re-drops"),
            "{t}"
        );
        assert!(t.contains("cycle 1 (b) failed: (no reason logged)"), "{t}");
        // A bad line in the middle is an error with its line number.
        std::fs::write(log.path(), "{\"kind\":\"nope\"}\n{}\n").unwrap();
        let e = read(log.path()).unwrap_err();
        assert!(e.contains("line 1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_real_runs_report_has_its_first_plan_wait() {
        let sample =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/run-sample.jsonl");
        let (records, cut) = read(&sample).unwrap();
        let r = report(&records, cut);
        assert_eq!(
            (r.cycles, r.successes, r.end_state.as_str()),
            (4, 4, "Done")
        );
        // RequestPlan at 0.009 s, the plan at 1.507 s.
        let w = r.first_plan_wait_s.unwrap();
        assert!((w - 1.498).abs() < 1e-9, "{w}");
        assert!(table(&r).contains("the first cycle waited 1.50 s for its plan"));
    }
}
