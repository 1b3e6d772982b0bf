//! Helpers for the end-to-end tests: unique iceoryx2 instances, temporary folders that remove
//! themselves, and where the workspace and the service binaries are; [`robot`]: the twin's
//! UR controller and the bridge against it; [`camera`]: librealsense from PyPI and recordings.

pub mod camera;
pub mod robot;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The folder of the service binaries this test binary was built with (`target/<profile>`).
/// `cargo xtask test` builds them first; a missing one fails the test with that hint.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .expect("target/<profile>/deps/<test>");
    for bin in [
        "planner",
        "trajgen",
        "vacuum",
        "grader",
        "supervisor",
        "simcell",
        "robot",
        "camera",
        "recorder",
        "xtask",
    ] {
        assert!(
            dir.join(bin).is_file(),
            "{} is missing: run `cargo build --workspace --bins` first (`cargo xtask test` does)",
            dir.join(bin).display()
        );
    }
    dir
}

/// An iceoryx2 instance name no other test, run or topology uses: `t<pid>_<tag>_<n>`. The first
/// call of a test binary sweeps away what dead test binaries left ([`sweep_dead_test_binaries`]).
pub fn unique_instance(tag: &str) -> String {
    static SWEEP: std::sync::Once = std::sync::Once::new();
    // Before this binary's first name exists, names with its own pid are stale too (an earlier
    // binary that had the same pid).
    SWEEP.call_once(|| {
        sweep(true);
    });
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::SeqCst);
    softjig_shared::ipc::pid_instance(softjig_shared::ipc::TEST, &format!("{tag}_{n}"))
}

/// The pid a [`TempDir`]'s name carries (`softjig-t<pid>_…`).
fn temp_pid(name: &str) -> Option<u32> {
    softjig_shared::ipc::instance_pid(softjig_shared::ipc::TEST, name.strip_prefix(TEMP_PREFIX)?)
}

/// Removes what test binaries that died without their teardown (a SIGKILL, a CI job cut off)
/// left behind, and returns the instances it removed. A test's teardown (the launcher, the
/// services on their way out) removes its own instance; nothing else would remove those of a
/// binary killed mid-test, and their segments would stay in /dev/shm until a reboot.
///
/// What goes: the instances named after a pid that no longer runs (`ipc::sweep_dead`, which
/// keeps an instance with a node alive: the orphans of a killed binary that still run keep
/// theirs), and the [`TempDir`]s of such a pid once none of its instances is kept.
/// [`unique_instance`] runs it once per test binary.
pub fn sweep_dead_test_binaries() -> Vec<String> {
    sweep(false)
}

fn sweep(own_is_stale: bool) -> Vec<String> {
    let own = std::process::id();
    let stale = |pid: u32| (own_is_stale && pid == own) || (pid != own && !process_exists(pid));
    let swept = softjig_shared::ipc::sweep_dead(softjig_shared::ipc::TEST, stale);
    let tmp = std::env::temp_dir();
    for name in file_names(&tmp) {
        if temp_pid(&name).is_some_and(|pid| stale(pid) && !swept.kept.contains(&pid)) {
            let _ = std::fs::remove_dir_all(tmp.join(name));
        }
    }
    swept.removed
}

fn file_names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// What a [`TempDir`]'s name starts with, before the pid: the sweep tells them apart by it.
const TEMP_PREFIX: &str = "softjig-";

/// A temporary folder, removed (with its contents) on drop.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates a fresh folder under the system's temp dir.
    pub fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("{TEMP_PREFIX}{}", unique_instance(tag)));
        std::fs::create_dir_all(&dir).expect("create temp dir");
        Self(dir)
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// Writes `text` to `name` inside it and returns the file's path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.0.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).expect("create parent");
        }
        std::fs::write(&path, text).expect("write file");
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// True while a process with `pid` runs (`ipc::process_runs`).
pub fn process_exists(pid: u32) -> bool {
    softjig_shared::ipc::process_runs(pid)
}

/// A 64-bit FNV-1a digest, to compare data that crossed a process boundary.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The digest of a cloud: every header field and every point's bits.
pub fn cloud_digest(h: &softjig_shared::CloudHeader, points: &[softjig_shared::CloudPoint]) -> u64 {
    let mut bytes = Vec::with_capacity(128 + points.len() * 12);
    bytes.extend_from_slice(&h.stamp_ns.to_le_bytes());
    bytes.extend_from_slice(&h.seq.to_le_bytes());
    bytes.extend_from_slice(&(h.frame as u32).to_le_bytes());
    for v in h
        .camera_pose
        .position_m
        .iter()
        .chain(&h.camera_pose.orientation_wxyz)
    {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let k = &h.intrinsics;
    bytes.extend_from_slice(&k.width.to_le_bytes());
    bytes.extend_from_slice(&k.height.to_le_bytes());
    for v in [k.fx, k.fy, k.cx, k.cy] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes.extend_from_slice(&h.num_points.to_le_bytes());
    for p in points {
        for c in p.xyz_m {
            bytes.extend_from_slice(&c.to_bits().to_le_bytes());
        }
    }
    fnv1a(bytes)
}

/// A child process that is killed (and reaped) when dropped, unless it already exited, so a
/// failing assertion leaves no process behind.
#[derive(Debug)]
pub struct ChildGuard(pub std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// A TCP port on loopback that was free a moment ago, outside the ephemeral range so that no
/// connection takes it meanwhile (see [`xtask::ports`]).
pub fn free_port() -> u16 {
    xtask::ports::free_loopback_port().expect("a free port")
}

/// `config/cell.toml` with its Modbus port replaced, and the twin's robot controller on ports
/// the OS picked (so sims run beside each other), written into `dir`; returns the path.
pub fn cell_config_with_port(dir: &TempDir, port: u16) -> PathBuf {
    cell_config_with_lines(
        dir,
        &[
            ("port = ", format!("port = {port}")),
            ("rtde_port = ", format!("rtde_port = {}", free_port())),
            ("script_port = ", format!("script_port = {}", free_port())),
            (
                "dashboard_port = ",
                format!("dashboard_port = {}", free_port()),
            ),
            ("gripper_port = ", format!("gripper_port = {}", free_port())),
        ],
    )
}

/// `config/cell.toml` with the lines that start with each `(prefix, line)`'s prefix replaced by
/// its line (the first such line of the file), written into `dir`; returns the path.
pub fn cell_config_with_lines(dir: &TempDir, lines: &[(&str, String)]) -> PathBuf {
    let mut text =
        std::fs::read_to_string(workspace_root().join("config/cell.toml")).expect("cell.toml");
    for (prefix, new) in lines {
        let old = text
            .lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("cell.toml has no line starting {prefix:?}"))
            .to_string();
        text = text.replacen(&old, new, 1);
    }
    dir.write("cell.toml", &text)
}

/// Removes an iceoryx2 instance's resources when dropped, also when an assertion fails; declare
/// it before the node and the ports, so it runs after they are gone.
#[derive(Debug)]
pub struct InstanceGuard(pub String);

impl Drop for InstanceGuard {
    fn drop(&mut self) {
        let _ = softjig_shared::ipc::remove_instance(&self.0);
    }
}

/// The sim topology rewritten into `dir` with `cell` as its cell config (the parts stay the
/// repository's); returns its path.
pub fn sim_topology_with_cell(dir: &TempDir, cell: &Path) -> PathBuf {
    dir.write("sim.toml", &topology_text_with_cell("sim.toml", cell))
}

/// The text of `config/topologies/<name>` with `cell` as its cell config and the repository's
/// parts, both as absolute paths (for a copy written elsewhere).
pub fn topology_text_with_cell(name: &str, cell: &Path) -> String {
    let file = workspace_root().join("config/topologies").join(name);
    let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{name}: {e}"));
    let parts = workspace_root().join("config/parts");
    text.replace(
        "cell_config = \"../cell.toml\"",
        &format!("cell_config = \"{}\"", cell.display()),
    )
    .replace(
        "parts_dir = \"../parts\"",
        &format!("parts_dir = \"{}\"", parts.display()),
    )
}

/// Prints the last `lines` lines of every `*.log` in `dir` (a failed run's processes).
pub fn dump_log_tails(dir: &Path, lines: usize) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if entry.path().extension().is_some_and(|e| e == "log") {
            let text = std::fs::read_to_string(entry.path()).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(lines).collect();
            eprintln!("--- {}", entry.path().display());
            for l in tail.iter().rev() {
                eprintln!("{l}");
            }
        }
    }
}

/// The sim topology file.
pub fn sim_topology_file() -> PathBuf {
    workspace_root().join("config/topologies/sim.toml")
}

/// Starts the service binary `name` in `instance` with `topology`, quiet logs, and `extra`
/// arguments; killed when the guard drops.
pub fn spawn_service(
    name: &str,
    topology: &Path,
    instance: &str,
    extra: &[&std::ffi::OsStr],
) -> ChildGuard {
    let child = std::process::Command::new(bin_dir().join(name))
        .arg("--topology")
        .arg(topology)
        .args(["--instance", instance])
        .args(extra)
        .env("SOFTJIG_LOG", "warn")
        .spawn()
        .unwrap_or_else(|e| panic!("start {name}: {e}"));
    ChildGuard(child)
}

/// Runs the `rerun` CLI of rerun-sdk 0.36.3 (target/venv, installed by `cargo xtask test`) on
/// `file` (`rerun rrd verify|stats|print ...`): whether it succeeded, and what it printed.
pub fn rerun(args: &[&str], file: &Path) -> (bool, String) {
    let cli = workspace_root().join("target/venv/bin/rerun");
    assert!(
        cli.exists(),
        "{} is missing: `cargo xtask test` installs tests/requirements.txt",
        cli.display()
    );
    let out = std::process::Command::new(cli)
        .args(args)
        .arg(file)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .expect("run rerun");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// What an .rrd holds, read back with rerun-sdk's own reader (`tests/support/rrd_dump.py` in
/// target/venv): `{"entities": {"/path": {"rows": n, "columns": {"Archetype:component": [...]}}}}`.
pub fn rrd_contents(file: &Path) -> serde_json::Value {
    rrd_dump(file, &[])
}

/// The rows per entity of an .rrd (no values: quick on a recording of many clouds).
pub fn rrd_rows(file: &Path) -> serde_json::Value {
    rrd_dump(file, &["--rows-only"])
}

fn rrd_dump(file: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![file.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    venv_json("rrd_dump.py", &args)
}

/// Runs `tests/support/<script>` with `args` in target/venv's Python (which `cargo xtask test`
/// installs), asserts that it succeeded, and parses the JSON it prints.
pub fn venv_json(script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let python = workspace_root().join("target/venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: `cargo xtask test` installs tests/requirements.txt",
        python.display()
    );
    let out = std::process::Command::new(python)
        .arg(workspace_root().join("tests/support").join(script))
        .args(args)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .unwrap_or_else(|e| panic!("run {script}: {e}"));
    assert!(
        out.status.success(),
        "{script} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{script} prints JSON: {e}"))
}

/// The values of `column` at `entity` in [`rrd_contents`]' output (empty when absent).
pub fn rrd_column<'a>(
    rrd: &'a serde_json::Value,
    entity: &str,
    column: &str,
) -> &'a [serde_json::Value] {
    rrd["entities"][entity]["columns"][column]
        .as_array()
        .map_or(&[], Vec::as_slice)
}

/// The repository's `config/cell.toml`.
pub fn cell() -> softjig_shared::config::CellConfig {
    softjig_shared::config::CellConfig::load(&workspace_root().join("config/cell.toml"))
        .expect("cell.toml")
}

/// A catalog part as the planner plans it (λ 0.5) and where the grading tests let it settle:
/// 1.5 mm and 2° off its SPP.
#[derive(Debug)]
pub struct PlannedPart {
    /// The planner (its jig is the planner's model of the jig).
    pub planner: softjig_planner::plan::Planner,
    /// The part.
    pub part: softjig_model::part::Part,
    /// Its plan, as the planner publishes it.
    pub plan: softjig_shared::CavityPlan,
    /// The part's settled pose, jig frame.
    pub settled: nalgebra::Isometry3<f64>,
}

/// Plans catalog part `id` as request `request_id`.
pub fn planned_part(
    cell: &softjig_shared::config::CellConfig,
    id: &str,
    request_id: u64,
) -> PlannedPart {
    use nalgebra::{Isometry3, UnitQuaternion, Vector3};
    let catalog =
        softjig_shared::config::PartCatalog::load_dir(&workspace_root().join("config/parts"))
            .expect("parts");
    let planner = softjig_planner::plan::Planner::new(cell);
    let cfg = catalog.get(id).unwrap_or_else(|| panic!("no part {id}"));
    let part = softjig_model::part::Part::build(cfg, 2.0 * planner.jig.ring_radius).expect("part");
    let request = softjig_shared::PlanRequest {
        request_id,
        part: softjig_shared::Text::new(id),
        lambda: 0.5,
        ahead: false,
    };
    let plan =
        softjig_planner::service::to_wire(&request, &Ok(planner.plan(&part, 0.5).expect("plan")));
    let spp = softjig_shared::convert::pose_to_isometry(&plan.spp);
    let settled = Isometry3::from_parts(
        (spp.translation.vector + Vector3::new(0.0015, -0.0013, 0.0)).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2f64.to_radians()) * spp.rotation,
    );
    PlannedPart {
        planner,
        part,
        plan,
        settled,
    }
}

/// The twin's true cell for the calibration tests: the camera 5 mm and 1° off what `[camera]`
/// says, the jig 3 mm off `[jig]` (the example errors).
pub const MISTYPED_CELL: [(&str, &str); 3] = [
    ("camera_position_error_mm", "[3.0, -4.0, 0.0]"),
    ("camera_rotation_error_deg", "[0.6, 0.0, 0.8]"),
    ("jig_position_error_mm", "[3.0, 0.0, 0.0]"),
];

/// `text` (a cell.toml) with each `key = ...` line of `lines` set to `key = value`.
pub fn with_keys(text: &str, lines: &[(&str, &str)]) -> String {
    let mut text = text.to_string();
    for (key, value) in lines {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{key} =")))
            .unwrap_or_else(|| panic!("cell.toml has no {key}"))
            .to_string();
        text = text.replace(&line, &format!("{key} = {value}"));
    }
    text
}

/// Launches the sim topology on `cell` with the supervisor in `mode` (`calibrate`,
/// `calibrate-check`), each process's log in `dir`; asserts nothing was left behind.
pub fn run_calibration(
    dir: &TempDir,
    cell: &Path,
    instance: &str,
    mode: &str,
) -> xtask::launch::Outcome {
    use xtask::launch::{self, LaunchOptions, StopHandle};
    let topology = softjig_shared::config::Topology::load(&sim_topology_file()).expect("sim.toml");
    let topology = launch::with_supervisor_mode(&topology, mode).expect("supervisor");
    let opts = LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(instance.to_string()),
        log_dir: Some(dir.path().to_path_buf()),
        env: vec![
            ("SOFTJIG_LOG".into(), "info".into()),
            (
                "SOFTJIG_RUN_DIR".into(),
                dir.path().join(format!("{mode}-run")).display().to_string(),
            ),
        ],
        cell_config: Some(cell.to_path_buf()),
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let outcome =
        launch::launch(&topology, &opts, &StopHandle::new(), &mut |_| {}).expect("launch");
    assert!(
        softjig_shared::ipc::leftovers(instance)
            .expect("scan")
            .is_empty(),
        "iceoryx2 files left behind"
    );
    outcome
}

/// Everything a failed launch leaves to read: why it failed, how each process ended, and the
/// last lines of every process's log in `dir` (the logs go with the temp dir once the test ends).
pub fn launch_report(dir: &TempDir, outcome: &xtask::launch::Outcome) -> String {
    use std::fmt::Write as _;
    let mut out = format!("failure: {:?}\n", outcome.failure);
    for e in &outcome.exits {
        let _ = writeln!(out, "  {} (pid {}): {:?}", e.name, e.pid, e.exit);
    }
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "log"))
        .collect();
    logs.sort();
    for path in logs {
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let _ = writeln!(out, "--- {} (last 15 lines)", path.display());
        for l in &lines[lines.len().saturating_sub(15)..] {
            let _ = writeln!(out, "{l}");
        }
    }
    out
}

/// Waits until the run log in `run_dir` records a transition to `state` ([`wait_until`]).
pub fn wait_for_state(run_dir: &Path, state: &str) {
    use softjig_shared::runlog::{self, Record};
    let log = run_dir.join(runlog::FILE);
    wait_until(&format!("the cycle reached {state}"), || {
        let (records, _) = runlog::read(&log).unwrap_or_default();
        // A cycle already in the safe state never gets there: say why at once.
        if state != "Safe"
            && let Some(Record::Transition { reason, .. }) = (records.iter())
                .find(|r| matches!(r, Record::Transition { state: s, .. } if s == "Safe"))
        {
            panic!("the cycle went Safe before {state}: {reason}");
        }
        records
            .iter()
            .any(|r| matches!(r, Record::Transition { state: s, .. } if s == state))
    });
}

/// Polls `done` every 10 ms until it holds; 90 s without is a failure naming `what`.
pub fn wait_until(what: &str, done: impl Fn() -> bool) {
    let start = std::time::Instant::now();
    while !done() {
        assert!(start.elapsed().as_secs() < 90, "never: {what}");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}
