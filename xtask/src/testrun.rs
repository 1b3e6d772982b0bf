//! `cargo xtask test`'s runner of the test binaries that `cargo test --no-run` built.
//!
//! `cargo test` runs one binary after another. The end-to-end cycle tests (`tests/cycle.rs`,
//! nine sim runs of the real processes taking turns, five minutes) spend that time waiting for
//! the twin's real-time motion, jamming and frames: on the 2-core CI machine the cores were
//! 80 % idle through them (sampled from `/proc/stat`, 2026-12-25), and 54–82 % through the
//! calibration, link and recorder tests. So the binaries run in lanes here, side by side: each
//! of [`LANES`] runs its binaries one after another, and one more lane every other binary;
//! each binary's tests run as `cargo test` runs them (its own harness, its threads).
//! The tests were written to run concurrently (their own iceoryx2 instance, ports and temp
//! folders each), and assert no timing but the safety budgets (100 ms and more), which a
//! busy core does not approach.
//!
//! Each binary runs in its package's folder, as under `cargo test`, with its output in
//! `target/test-logs/<package>.<target>.log`, printed whole once it ends; a binary that fails
//! does not stop the others, and the summary names every failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

/// The integration tests (of `tests/`) that run in lanes of their own: long, and mostly
/// waiting for real time. The cycle tests alone take about as long as all the others.
pub const LANES: &[&[&str]] = &[&["cycle", "link"], &["calibration", "recorder"]];

/// The integration tests that run at the end of their lane: the two-host tests' heartbeats
/// cross zenoh, and beside the CPU-bound binaries and the cycle tests the planner on the other
/// host missed its 400 ms heartbeat timeout (2026-12-25), once also beside the cycle tests
/// alone; after the cycle tests, the other lanes have ended.
pub const LAST: &[&str] = &["link"];

/// One test executable cargo built.
#[derive(Debug, Clone, PartialEq)]
pub struct TestBinary {
    pub package: String,
    /// The target's name (`cycle`, `softjig_planner`, ...).
    pub target: String,
    /// `lib`, `test`, `bin`, ... (the target's first kind).
    pub kind: String,
    pub src: PathBuf,
    /// The package's folder, the binary's working directory.
    pub dir: PathBuf,
    pub exe: PathBuf,
}

impl TestBinary {
    /// Which lane runs it: its index in [`LANES`], or the last lane (at its end for [`LAST`]).
    pub fn lane(&self) -> usize {
        LANES
            .iter()
            .position(|lane| self.kind == "test" && lane.contains(&self.target.as_str()))
            .unwrap_or(LANES.len())
    }

    fn is_last(&self) -> bool {
        self.kind == "test" && LAST.contains(&self.target.as_str())
    }

    /// What `cargo test` calls it ("unittests src/lib.rs" or the test's file).
    pub fn label(&self) -> String {
        let src = self.src.strip_prefix(&self.dir).unwrap_or(&self.src);
        if self.kind == "test" {
            format!("{} {}", self.package, src.display())
        } else {
            format!("{} unittests {}", self.package, src.display())
        }
    }
}

/// The test executables in the JSON messages of `cargo test --no-run --message-format=json`,
/// by package and target (cargo lists them in the order they were built).
pub fn parse_artifacts(json_lines: &str) -> Result<Vec<TestBinary>, String> {
    let mut out = Vec::new();
    for (i, line) in json_lines.lines().enumerate() {
        if !line.starts_with('{') {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| format!("cargo's message {}: not JSON ({e})", i + 1))?;
        if v["reason"] != "compiler-artifact" || v["profile"]["test"] != true {
            continue;
        }
        let Some(exe) = v["executable"].as_str() else {
            continue;
        };
        let field = |what: &str, value: &serde_json::Value| -> Result<String, String> {
            value
                .as_str()
                .map(str::to_owned)
                .ok_or_else(|| format!("cargo's message {}: no {what}", i + 1))
        };
        let manifest = PathBuf::from(field("manifest_path", &v["manifest_path"])?);
        let dir = manifest
            .parent()
            .ok_or_else(|| format!("{}: no folder", manifest.display()))?
            .to_path_buf();
        // The package id names the package ("path+file:///w/tests#softjig-tests@0.1.0"), or
        // its folder does ("path+file:///w/xtask#0.1.0").
        let id = field("package_id", &v["package_id"])?;
        let (url, tail) = id.rsplit_once('#').unwrap_or((id.as_str(), ""));
        let package = match tail.split_once('@') {
            Some((name, _)) => name,
            None => url.rsplit('/').next().unwrap_or(url),
        }
        .to_owned();
        out.push(TestBinary {
            package,
            target: field("target.name", &v["target"]["name"])?,
            kind: field("target.kind", &v["target"]["kind"][0])?,
            src: PathBuf::from(field("target.src_path", &v["target"]["src_path"])?),
            dir,
            exe: PathBuf::from(exe),
        });
    }
    out.sort_by_key(|b| (b.package.clone(), b.kind != "lib", b.target.clone()));
    Ok(out)
}

/// How one binary ended.
#[derive(Debug)]
pub struct Ran {
    pub binary: TestBinary,
    pub passed: bool,
    pub seconds: f64,
    /// `test result: …`, or the exit status when the harness printed none.
    pub result: String,
}

/// Runs `binaries` in their lanes, their logs under `log_dir`; returns them in the order given.
pub fn run(binaries: &[TestBinary], log_dir: &Path) -> Result<Vec<Ran>, String> {
    std::fs::create_dir_all(log_dir).map_err(|e| format!("{}: {e}", log_dir.display()))?;
    let print = Mutex::new(());
    let lanes: Vec<Vec<usize>> = (0..=LANES.len())
        .map(|lane| {
            (0..binaries.len())
                .filter(|&i| binaries[i].lane() == lane)
                .collect::<Vec<_>>()
        })
        .map(|mut lane| {
            lane.sort_by_key(|&i| binaries[i].is_last());
            lane
        })
        .collect();
    let mut ran: Vec<Option<Ran>> = (0..binaries.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = lanes
            .iter()
            .map(|lane| {
                let print = &print;
                // Each lane spawns its binaries from its own thread and waits for them there:
                // their parent-death signal follows that thread (`die_with_launcher`).
                scope.spawn(move || {
                    lane.iter()
                        .map(|&i| (i, run_one(&binaries[i], log_dir, print)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for handle in handles {
            for (i, r) in handle.join().expect("a lane panicked") {
                ran[i] = Some(r?);
            }
        }
        Ok::<(), String>(())
    })?;
    Ok(ran.into_iter().flatten().collect())
}

fn run_one(binary: &TestBinary, log_dir: &Path, print: &Mutex<()>) -> Result<Ran, String> {
    let log = log_dir.join(format!("{}.{}.log", binary.package, binary.target));
    let file = std::fs::File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
    let err = file
        .try_clone()
        .map_err(|e| format!("{}: {e}", log.display()))?;
    let mut cmd = Command::new(&binary.exe);
    cmd.current_dir(&binary.dir)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err);
    // As under `cargo test`: the package's own variables, not those `cargo run` gave xtask.
    crate::paths::without_cargo_run_env(&mut cmd);
    cmd.env("CARGO_MANIFEST_DIR", &binary.dir)
        .env("CARGO_PKG_NAME", &binary.package);
    crate::launch::die_with_launcher(&mut cmd);
    let started = Instant::now();
    let status = cmd
        .status()
        .map_err(|e| format!("{}: cannot run: {e}", binary.exe.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    let output = std::fs::read_to_string(&log).unwrap_or_default();
    let result = output
        .lines()
        .rev()
        .find(|l| l.starts_with("test result:"))
        .map_or_else(|| format!("exited: {status}"), str::to_owned);
    let _turn = print.lock().unwrap_or_else(|e| e.into_inner());
    eprintln!("     Running {} ({})", binary.label(), binary.exe.display());
    eprint!("{output}");
    Ok(Ran {
        binary: binary.clone(),
        passed: status.success(),
        seconds,
        result,
    })
}

/// The summary: a line per binary (lane, seconds, result), slowest first.
pub fn summary(ran: &[Ran]) -> String {
    let mut rows: Vec<&Ran> = ran.iter().collect();
    rows.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
    let mut out = String::from("lane  seconds  binary\n");
    for r in rows {
        out.push_str(&format!(
            "{:>4} {:>8.1}  {}{}\n",
            r.binary.lane(),
            r.seconds,
            r.binary.label(),
            if r.passed {
                String::new()
            } else {
                format!("  FAILED ({})", r.result)
            }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const MESSAGES: &str = r#"{"reason":"compiler-artifact","package_id":"path+file:///w/tests#softjig-tests@0.1.0","manifest_path":"/w/tests/Cargo.toml","target":{"kind":["test"],"crate_types":["bin"],"name":"cycle","src_path":"/w/tests/cycle.rs"},"profile":{"test":true},"executable":"/w/target/debug/deps/cycle-1"}
{"reason":"compiler-artifact","package_id":"path+file:///w/services/planner#softjig-planner@0.1.0","manifest_path":"/w/services/planner/Cargo.toml","target":{"kind":["lib"],"crate_types":["lib"],"name":"softjig_planner","src_path":"/w/services/planner/src/lib.rs"},"profile":{"test":true},"executable":"/w/target/debug/deps/softjig_planner-2"}
{"reason":"compiler-artifact","package_id":"path+file:///w/services/planner#softjig-planner@0.1.0","manifest_path":"/w/services/planner/Cargo.toml","target":{"kind":["lib"],"crate_types":["lib"],"name":"softjig_planner","src_path":"/w/services/planner/src/lib.rs"},"profile":{"test":false},"executable":null}
{"reason":"compiler-artifact","package_id":"path+file:///w/xtask#0.1.0","manifest_path":"/w/xtask/Cargo.toml","target":{"kind":["lib"],"crate_types":["lib"],"name":"xtask","src_path":"/w/xtask/src/lib.rs"},"profile":{"test":true},"executable":"/w/target/debug/deps/xtask-3"}
{"reason":"build-finished","success":true}
"#;

    #[test]
    fn the_test_executables_are_read_from_cargos_messages_with_their_lanes() {
        let found = parse_artifacts(MESSAGES).expect("parse");
        assert_eq!(found.len(), 3, "{found:?}");
        // By package, whatever order cargo built them in.
        assert_eq!(found[0].package, "softjig-planner");
        assert_eq!(
            found[0].exe,
            PathBuf::from("/w/target/debug/deps/softjig_planner-2")
        );
        assert_eq!(found[0].lane(), LANES.len());
        assert_eq!(found[0].label(), "softjig-planner unittests src/lib.rs");
        assert_eq!(found[1].package, "softjig-tests");
        assert_eq!(found[1].target, "cycle");
        assert_eq!(found[1].dir, PathBuf::from("/w/tests"));
        assert_eq!(found[1].lane(), 0);
        assert_eq!(found[1].label(), "softjig-tests cycle.rs");
        assert_eq!(found[2].package, "xtask");
    }

    #[test]
    fn a_message_that_is_not_json_is_an_error_naming_its_line() {
        let err = parse_artifacts("{\"reason\": 1}\n{oops").unwrap_err();
        assert!(err.contains("message 2"), "{err}");
    }

    #[test]
    fn a_failing_binary_is_run_to_its_end_and_named_in_the_summary() {
        let dir = std::env::temp_dir().join(format!("softjig-testrun-{}", std::process::id()));
        let fake = |name: &str, exe: &str| TestBinary {
            package: "p".into(),
            target: name.into(),
            kind: "test".into(),
            src: std::env::temp_dir().join(format!("{name}.rs")),
            dir: std::env::temp_dir(),
            exe: PathBuf::from(exe),
        };
        let ran = run(&[fake("cycle", "true"), fake("b", "false")], &dir).expect("run");
        std::fs::remove_dir_all(&dir).ok();
        assert!(ran[0].passed && !ran[1].passed, "{ran:?}");
        assert_eq!(ran[0].binary.lane(), 0);
        assert_eq!(ran[1].binary.lane(), LANES.len());
        assert!(ran[1].result.starts_with("exited:"), "{}", ran[1].result);
        let table = summary(&ran);
        assert!(table.contains("p b.rs  FAILED"), "{table}");
        assert!(!table.contains("cycle.rs  FAILED"), "{table}");
    }
}
