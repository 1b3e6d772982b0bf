//! The benchmarks' figures in one table: what each benchmark measured (`target/bench/*.json`),
//! against its target (`xtask/bench-targets.toml`), with the date, machine and command of the
//! run that measured it.
//!
//! * `cargo xtask bench <name>` runs one benchmark; [`stamp`] then adds a `meta` object to its
//!   JSON (UTC date, machine, the command, the commit), so a figure never loses its provenance.
//! * `cargo xtask bench report [--markdown] [--check]` reads them all: [`rows`] pairs each figure
//!   of the targets file with its measured value, [`markdown`] renders `docs/benchmarks.md`, and
//!   [`misses`] lists the figures off their target (a figure never measured counts as a miss).
//! * `cargo xtask bench all ...` runs every benchmark first.
//!
//! Timing targets live here and never in the test command: the machines are shared and noisy.

use serde::Deserialize;
use serde_json::Value;
use std::path::Path;

/// The targets file, compiled in so that the report cannot disagree with the repository.
pub const TARGETS: &str = include_str!("../bench-targets.toml");

/// The targets file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Targets {
    /// The benchmarks, in the order of the table.
    pub bench: Vec<BenchInfo>,
    /// Every figure.
    pub figure: Vec<Figure>,
}

/// One benchmark: the JSON files it writes and how to run it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchInfo {
    /// The JSON file's stem under `target/bench/`.
    pub name: String,
    /// The command that measures it.
    pub command: String,
    /// What it measures, in a sentence.
    pub what: String,
}

/// One figure: a number read from a benchmark's JSON, with its target.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figure {
    /// The JSON file's stem (a [`BenchInfo::name`]).
    pub bench: String,
    /// What the figure is.
    pub name: String,
    /// A JSON pointer to the value (`/pose/iceoryx2/p99_us`) ...
    #[serde(default)]
    pub value: Option<String>,
    /// ... or the ratio of two.
    #[serde(default)]
    pub ratio: Option<[String; 2]>,
    /// Its unit.
    pub unit: String,
    /// The target: at most this ...
    #[serde(default)]
    pub max: Option<f64>,
    /// ... or at least this.
    #[serde(default)]
    pub min: Option<f64>,
}

/// A figure with what was measured.
#[derive(Debug)]
pub struct Row<'a> {
    /// The figure.
    pub figure: &'a Figure,
    /// The measured value; `None` when the benchmark has not run (or its JSON lacks it).
    pub value: Option<f64>,
    /// The run's provenance (`meta` of the JSON), if any.
    pub meta: Option<Meta>,
}

/// Where a figure comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    /// UTC, `YYYY-MM-DD HH:MM`.
    pub date: String,
    /// The machine.
    pub machine: String,
    /// The command.
    pub command: String,
    /// The commit measured.
    pub commit: String,
}

impl Targets {
    /// Parses the compiled-in targets and checks that every figure names a benchmark, a value
    /// and at most one target.
    pub fn load() -> Result<Self, String> {
        let t: Targets =
            toml::from_str(TARGETS).map_err(|e| format!("xtask/bench-targets.toml: {e}"))?;
        for f in &t.figure {
            if !t.bench.iter().any(|b| b.name == f.bench) {
                return Err(format!(
                    "xtask/bench-targets.toml: figure {:?} names the unknown bench {:?}",
                    f.name, f.bench
                ));
            }
            if f.value.is_some() == f.ratio.is_some() {
                return Err(format!(
                    "xtask/bench-targets.toml: figure {:?} needs exactly one of value, ratio",
                    f.name
                ));
            }
            if f.max.is_some() && f.min.is_some() {
                return Err(format!(
                    "xtask/bench-targets.toml: figure {:?} has both max and min",
                    f.name
                ));
            }
        }
        Ok(t)
    }
}

impl Figure {
    /// The figure's value in a benchmark's JSON.
    pub fn read(&self, doc: &Value) -> Option<f64> {
        let at = |p: &str| doc.pointer(p).and_then(Value::as_f64);
        match (&self.value, &self.ratio) {
            (Some(p), _) => at(p),
            (_, Some([a, b])) => Some(at(a)? / at(b)?).filter(|v| v.is_finite()),
            _ => None,
        }
    }

    /// Whether `value` meets the target (`None`: no target).
    pub fn met(&self, value: f64) -> Option<bool> {
        match (self.max, self.min) {
            (Some(max), _) => Some(value <= max),
            (_, Some(min)) => Some(value >= min),
            _ => None,
        }
    }

    /// The target as text (`≤ 10 µs`).
    pub fn target(&self) -> String {
        match (self.max, self.min) {
            (Some(max), _) => format!("≤ {} {}", num(max), self.unit),
            (_, Some(min)) => format!("≥ {} {}", num(min), self.unit),
            _ => "—".into(),
        }
    }
}

fn num(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e9 {
        format!("{v:.0}")
    } else if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Every figure with its measured value from `dir` (`target/bench`).
pub fn rows<'a>(targets: &'a Targets, dir: &Path) -> Vec<Row<'a>> {
    let docs: std::collections::HashMap<&str, Value> = targets
        .bench
        .iter()
        .filter_map(|b| {
            let text = std::fs::read_to_string(dir.join(format!("{}.json", b.name))).ok()?;
            Some((b.name.as_str(), serde_json::from_str(&text).ok()?))
        })
        .collect();
    targets
        .figure
        .iter()
        .map(|f| {
            let doc = docs.get(f.bench.as_str());
            Row {
                figure: f,
                value: doc.and_then(|d| f.read(d)),
                meta: doc.and_then(meta_of),
            }
        })
        .collect()
}

fn meta_of(doc: &Value) -> Option<Meta> {
    let m = doc.get("meta")?;
    let s = |k: &str| m.get(k).and_then(Value::as_str).unwrap_or("?").to_string();
    Some(Meta {
        date: s("date"),
        machine: s("machine"),
        command: s("command"),
        commit: s("commit"),
    })
}

/// The figures off their target, as lines; a figure with a target that was never measured is
/// one of them.
pub fn misses(rows: &[Row]) -> Vec<String> {
    rows.iter()
        .filter_map(|r| {
            let f = r.figure;
            f.max.or(f.min)?;
            match r.value {
                None => Some(format!(
                    "{} / {}: not measured (target {})",
                    f.bench,
                    f.name,
                    f.target()
                )),
                Some(v) if f.met(v) == Some(false) => Some(format!(
                    "{} / {}: {} {} misses its target {}",
                    f.bench,
                    f.name,
                    num(v),
                    f.unit,
                    f.target()
                )),
                _ => None,
            }
        })
        .collect()
}

/// The table as text for the terminal.
pub fn table(rows: &[Row]) -> String {
    let mut out = format!(
        "{:<12} {:<52} {:>12} {:<6} {:>14} {:<5}\n",
        "bench", "figure", "value", "unit", "target", "met"
    );
    for r in rows {
        let f = r.figure;
        let (value, met) = match r.value {
            Some(v) => (num(v), met_word(f.met(v))),
            None => (
                "—".into(),
                if f.max.or(f.min).is_some() { "no" } else { "" },
            ),
        };
        out += &format!(
            "{:<12} {:<52} {:>12} {:<6} {:>14} {:<5}\n",
            f.bench,
            f.name,
            value,
            f.unit,
            f.target(),
            met
        );
    }
    out
}

fn met_word(m: Option<bool>) -> &'static str {
    match m {
        Some(true) => "yes",
        Some(false) => "NO",
        None => "",
    }
}

/// The cells of a previous `docs/benchmarks.md`: each figure's row by (bench, figure), and each
/// benchmark's machine.
#[derive(Debug, Default)]
pub struct Previous {
    figures: std::collections::HashMap<(String, String), Vec<String>>,
    machines: std::collections::HashMap<String, String>,
}

impl Previous {
    /// Reads the tables of a generated `docs/benchmarks.md`.
    pub fn parse(text: &str) -> Self {
        let mut p = Self::default();
        for line in text.lines().filter(|l| l.starts_with("| ")) {
            let cells: Vec<String> = line
                .trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().to_string())
                .collect();
            match cells.len() {
                7 if cells[2] != "value" && cells[2] != "not measured" => {
                    p.figures
                        .insert((cells[0].clone(), cells[1].clone()), cells);
                }
                4 if cells[2] != "machine" && cells[2] != "—" => {
                    p.machines.insert(cells[0].clone(), cells[2].clone());
                }
                _ => {}
            }
        }
        p
    }
}

/// `docs/benchmarks.md`: every figure in one table with its date, machine and command, then what
/// each benchmark measures. A figure with no JSON under `target/bench/` (a fresh clone, a
/// benchmark not run since) keeps its row from `previous` — its value, date and commit as they
/// were measured.
pub fn markdown(targets: &Targets, rows: &[Row], previous: &Previous) -> String {
    let mut out = String::from(
        "# Benchmarks\n\n\
         <!-- Generated by `cargo xtask bench report --markdown` from target/bench/*.json and \
         xtask/bench-targets.toml: edit those, not this file. -->\n\n\
         Every measured figure of softjig, with the run that measured it. Regenerate with\n\
         `cargo xtask bench all --markdown` (runs every benchmark, about fifty minutes on 2 cores, \
         release builds), or `cargo xtask bench report --markdown` from the JSON already under \
         `target/bench/`; a figure not measured since keeps its row, with the date and commit \
         it was measured at. `cargo xtask bench all --check` runs them all and exits 1 when a \
         figure misses its target; run it before a change that touches a real-time path, the \
         planner or the grader, on a machine that is otherwise idle. Timing is never asserted \
         in the test command: the machines are shared and noisy, and ratios are measured side \
         by side in one run.\n\n\
         | bench | figure | value | target | met | measured (UTC) | commit |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let f = r.figure;
        let kept = previous
            .figures
            .get(&(f.bench.clone(), f.name.clone()))
            .filter(|_| r.value.is_none());
        let (value, met) = match (r.value, kept) {
            (Some(v), _) => (
                format!("{} {}", num(v), f.unit),
                met_word(f.met(v)).to_string(),
            ),
            (None, Some(old)) => (old[2].clone(), old[4].clone()),
            (None, None) => ("not measured".into(), String::new()),
        };
        let (date, commit) = match (&r.meta, kept) {
            (Some(m), _) => (m.date.clone(), m.commit.clone()),
            (None, Some(old)) => (old[5].clone(), old[6].clone()),
            (None, None) => ("—".into(), "—".into()),
        };
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            f.bench,
            f.name,
            value,
            f.target(),
            met,
            date,
            commit
        );
    }
    out += "\n## The benchmarks\n\n| bench | command | machine | what it measures |\n|---|---|---|---|\n";
    for b in &targets.bench {
        let machine = rows
            .iter()
            .find(|r| r.figure.bench == b.name)
            .and_then(|r| r.meta.as_ref())
            .map(|m| m.machine.clone())
            .or_else(|| previous.machines.get(&b.name).cloned())
            .unwrap_or_else(|| "—".to_string());
        out += &format!(
            "| {} | `{}` | {} | {} |\n",
            b.name, b.command, machine, b.what
        );
    }
    out
}

/// Adds `meta` (date, machine, command, commit) to the benchmark JSON at `path`.
pub fn stamp(path: &Path, command: &str, root: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut doc: Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let meta = serde_json::json!({
        "date": utc_now(),
        "machine": machine(),
        "command": command,
        "commit": commit(root),
    });
    doc.as_object_mut()
        .ok_or_else(|| format!("{}: not a JSON object", path.display()))?
        .insert("meta".into(), meta);
    let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))
}

/// The machine in one line: CPUs, model, kernel.
pub fn machine() -> String {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    format!("{cpus} CPUs, {model}, Linux {kernel}")
}

fn commit(root: &Path) -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let head = git(&["rev-parse", "--short", "HEAD"]).unwrap_or_else(|| "?".into());
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    if dirty {
        format!("{head}+changes")
    } else {
        head
    }
}

/// Now, UTC, `YYYY-MM-DD HH:MM`.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    utc(secs)
}

/// A Unix time as `YYYY-MM-DD HH:MM` (UTC), the benchmark table's date.
pub fn utc(secs: u64) -> String {
    let mut t = softjig_shared::time::utc(secs);
    t.truncate(16);
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_targets_file_parses_and_every_bench_has_figures() {
        let t = Targets::load().unwrap();
        for b in &t.bench {
            assert!(t.figure.iter().any(|f| f.bench == b.name), "{}", b.name);
        }
    }

    #[test]
    fn figures_read_values_and_ratios_and_judge_them() {
        let t = Targets::load().unwrap();
        let doc =
            serde_json::json!({"pose": {"iceoryx2": {"p99_us": 12.0}, "socket": {"p99_us": 36.0}}});
        let f = t
            .figure
            .iter()
            .find(|f| f.value.as_deref() == Some("/pose/iceoryx2/p99_us"))
            .unwrap();
        assert_eq!(f.read(&doc), Some(12.0));
        assert_eq!(f.met(12.0), Some(false));
        assert_eq!(f.met(9.0), Some(true));
        let ratio = Figure {
            bench: "ipc".into(),
            name: "r".into(),
            value: None,
            ratio: Some(["/pose/socket/p99_us".into(), "/pose/iceoryx2/p99_us".into()]),
            unit: "x".into(),
            max: None,
            min: Some(2.0),
        };
        assert_eq!(ratio.read(&doc), Some(3.0));
        assert_eq!(ratio.met(3.0), Some(true));
        assert_eq!(ratio.read(&serde_json::json!({})), None);
    }

    #[test]
    fn a_figure_off_target_or_never_measured_is_a_miss() {
        let t = Targets::load().unwrap();
        let dir = std::env::temp_dir().join(format!("sj-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("grader.json"),
            r#"{"crop_ms": 80.0, "frame_ms": 20.0, "meta": {"date": "2026-12-16 10:00", "machine": "m", "command": "c", "commit": "abc"}}"#,
        )
        .unwrap();
        let rows = rows(&t, &dir);
        let m = misses(&rows);
        assert!(
            m.iter().any(|l| l.contains("grader") && l.contains("80")),
            "{m:?}"
        );
        assert!(
            m.iter()
                .any(|l| l.contains("ipc") && l.contains("not measured")),
            "{m:?}"
        );
        // An earlier table's row is kept for a figure not measured now, not for one measured.
        let previous = Previous::parse(
            "| bench | figure | value | target | met | measured (UTC) | commit |\n\
             |---|---|---|---|---|---|---|\n\
             | ipc | pose p99, iceoryx2 | 7.79 µs | ≤ 10 µs | yes | 2026-12-01 22:15 | old1 |\n\
             | grader | cavity grade, 50k-point crop | 9.0 ms | ≤ 50 ms | yes | 2026-12-01 22:15 | old2 |\n\
             | bench | command | machine | what it measures |\n\
             | ipc | `cargo xtask bench ipc` | 2 CPUs, old box | latency |\n",
        );
        let md = markdown(&t, &rows, &previous);
        assert!(md.contains("| grader |") && md.contains("2026-12-16 10:00") && md.contains("abc"));
        assert!(
            md.contains(
                "| ipc | pose p99, iceoryx2 | 7.79 µs | ≤ 10 µs | yes | 2026-12-01 22:15 | old1 |"
            ),
            "{md}"
        );
        assert!(
            !md.contains("old2") && md.contains("2 CPUs, old box"),
            "{md}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn utc_dates_are_civil() {
        assert_eq!(utc(0), "1970-01-01 00:00");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00");
        assert_eq!(utc(1_797_379_200 + 3_660), "2026-12-16 01:01");
    }
}
