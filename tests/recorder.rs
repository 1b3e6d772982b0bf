//! Bags end to end: a sim run recorded to MCAP (every topic, its layout as the schema), read
//! back by the recorder's `info` and by PyPI's `mcap` reader with no softjig code (counts and
//! decoded messages agree with ours), converted to a rerun recording, replayed through the live grader and planner (plans and
//! grades bit-identical; a changed grader limit named in each grade's diff), the supervisor
//! re-simulated on the bag's clock (every message it sent identical; a changed speed named in
//! each free move), the trajectory generator re-simulated (every setpoint bit-identical; a
//! changed jerk limit named), the vacuum driver's decisions re-simulated from its pressure
//! trace (every state; a longer settle named); and a SIGKILLed
//! recorder's bag read up to its last complete chunk.

use softjig_recorder::info;
use softjig_shared::topics::TOPICS;
use softjig_shared::wire;
use softjig_tests::{
    ChildGuard, InstanceGuard, TempDir, bin_dir, cell_config_with_port, free_port, launch_report,
    sim_topology_with_cell, unique_instance, workspace_root,
};
use std::collections::BTreeMap;
use std::path::Path;
use xtask::launch::{self, LaunchOptions, StopHandle};

/// `recorder info --json BAG`.
fn bag_info(bag: &Path) -> serde_json::Value {
    let out = std::process::Command::new(bin_dir().join("recorder"))
        .arg("info")
        .arg(bag)
        .arg("--json")
        .output()
        .expect("recorder info");
    assert!(
        out.status.success(),
        "recorder info: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

fn count(info: &serde_json::Value, topic: &str) -> u64 {
    info["topics"]
        .as_array()
        .and_then(|t| t.iter().find(|t| t["topic"] == topic))
        .and_then(|t| t["messages"].as_u64())
        .unwrap_or(0)
}

#[test]
fn a_recorded_run_holds_every_topic_reads_in_python_and_replays_bit_identical_through_grader_and_planner()
 {
    let dir = TempDir::new("bag");
    let instance = unique_instance("bag");
    let cell = cell_config_with_port(&dir, free_port());
    let cell_path = cell.clone();
    let bag = dir.path().join("run.mcap");
    let topology = softjig_shared::config::Topology::load(
        &workspace_root().join("config/topologies/sim.toml"),
    )
    .expect("sim.toml");
    let stats = dir.path().join("bag-stats.json");
    let recording = launch::with_recorder(
        &topology,
        &bag,
        softjig_shared::bag::CloudPolicy::Graded,
        Some(&stats),
    )
    .expect("recorder");
    assert_eq!(recording.processes[0].name, "recorder");
    let opts = LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(instance.clone()),
        log_dir: Some(dir.path().to_path_buf()),
        env: vec![
            ("SOFTJIG_LOG".into(), "info".into()),
            ("SOFTJIG_PARTS".into(), "a".into()),
            ("SOFTJIG_CYCLES".into(), "1".into()),
            ("SOFTJIG_SEED".into(), "1".into()),
            (
                "SOFTJIG_RUN_DIR".into(),
                dir.path().join("run").display().to_string(),
            ),
        ],
        cell_config: Some(cell),
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let outcome =
        launch::launch(&recording, &opts, &StopHandle::new(), &mut |_| {}).expect("launch");
    assert!(outcome.success(), "{}", launch_report(&dir, &outcome));
    let recorder_log =
        std::fs::read_to_string(dir.path().join("recorder.log")).expect("recorder.log");
    assert!(
        recorder_log.contains(" dropped") && recorder_log.contains("closed: "),
        "{recorder_log}"
    );

    // Ours: a finished bag, every topic a channel, the cycle's traffic in it.
    let ours = bag_info(&bag);
    assert!(ours["truncated"].is_null(), "{ours}");
    for t in TOPICS {
        assert!(
            ours["topics"]
                .as_array()
                .is_some_and(|a| a.iter().any(|c| c["topic"] == t.name)),
            "{} has no channel: {ours}",
            t.name
        );
    }
    for topic in [
        "softjig/heartbeat",
        "softjig/plan/request",
        "softjig/plan",
        "softjig/motion/command",
        "softjig/robot/setpoint",
        "softjig/robot/state",
        "softjig/vacuum/command",
        "softjig/vacuum/state",
        "softjig/grade/request",
        "softjig/grade/cavity",
        "softjig/grade/placement",
        "softjig/supervisor/state",
        "softjig/camera/cloud",
    ] {
        assert!(count(&ours, topic) > 0, "{topic}: nothing recorded: {ours}");
    }
    // Each grade request's frame is in the bag: at least as many clouds as requests.
    assert!(count(&ours, "softjig/camera/cloud") >= count(&ours, "softjig/grade/request"));
    // Nothing was dropped at the default settings.
    assert!(recorder_log.contains(" 0 dropped"), "{recorder_log}");
    // Every setpoint and heartbeat its publisher numbered is in the bag, or counted in the
    // bag's closing record as missed: the record accounts for each gap in `seq`.
    for topic in ["softjig/robot/setpoint", "softjig/heartbeat"] {
        let layout = softjig_recorder::service::layout_of(topic).expect("a topic of the table");
        let mut last: BTreeMap<String, u64> = BTreeMap::new();
        let mut gaps = 0;
        info::for_each_message(&bag, |m| {
            if m.channel.topic == topic {
                let v = wire::decode(&layout, &m.data).expect("decodes");
                let (who, seq) = (v["pid"].to_string(), v["seq"].as_u64().expect("seq"));
                if let Some(prev) = last.insert(who, seq) {
                    gaps += seq.saturating_sub(prev + 1);
                }
            }
        })
        .expect("read");
        let missed = ours["losses"][topic]["missed"].as_u64();
        assert_eq!(
            missed,
            Some(gaps),
            "{topic}: the bag's gaps against its record: {ours}"
        );
    }
    // The run log says so, with what the bag holds (what `cargo xtask sim --bag` appends).
    let log = dir.path().join("run").join(softjig_shared::runlog::FILE);
    launch::note_bag(&log, &bag, &stats, "exit status: 0").expect("note the bag");
    let (records, _) = softjig_shared::runlog::read(&log).expect("run log");
    let report = softjig_shared::runlog::report(&records, false);
    let row = report.bag.expect("a bag record");
    let written: u64 = ours["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["messages"].as_u64().unwrap())
        .sum();
    assert!(row.whole && row.dropped == 0, "{row:?}");
    assert_eq!(row.messages, written, "the log's count is the bag's");

    // PyPI's reader: the same channels, schemas and counts; the small topics decode by the
    // schema alone to what our decoder reads.
    let theirs = softjig_tests::venv_json("mcap_read.py", &[bag.as_os_str()]);
    for t in TOPICS {
        let c = &theirs["channels"][t.name];
        assert_eq!(c["schema"], t.payload, "{}", t.name);
        assert_eq!(c["schema_encoding"], wire::SCHEMA_ENCODING);
        assert_eq!(c["message_encoding"], wire::MESSAGE_ENCODING);
        assert_eq!(
            c["statistics"].as_u64(),
            Some(count(&ours, t.name)),
            "{}",
            t.name
        );
        assert_eq!(
            c["iterated"].as_u64(),
            Some(count(&ours, t.name)),
            "{}",
            t.name
        );
    }
    let mut last: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    info::for_each_message(&bag, |m| {
        last.insert(m.channel.topic.clone(), m.data.to_vec());
    })
    .expect("read");
    let mut compared = 0;
    for (topic, data) in &last {
        if topic == "softjig/camera/cloud" {
            continue;
        }
        let layout = softjig_recorder::service::layout_of(topic).expect("a topic of the table");
        let ours = wire::decode(&layout, data).expect("decodes");
        assert_eq!(theirs["last"][topic], ours, "{topic}");
        compared += 1;
    }
    assert!(compared >= 12, "{compared} topics compared");
    // The run ended Done, and the bag's last supervisor state says so.
    assert_eq!(theirs["last"]["softjig/supervisor/state"]["state"], "Done");

    // The bag as a rerun recording, read back by rerun-sdk: one row per state, per pressure
    // reading, per cloud, on the live run's entity paths.
    let rrd = dir.path().join("run.rrd");
    let out = std::process::Command::new(bin_dir().join("recorder"))
        .arg("rerun")
        .arg(&bag)
        .arg(&rrd)
        .output()
        .expect("recorder rerun");
    assert!(
        out.status.success(),
        "recorder rerun: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rrd = softjig_tests::rrd_rows(&rrd);
    for (entity, topic) in [
        ("/supervisor/state", "softjig/supervisor/state"),
        ("/plots/vacuum/pressure", "softjig/vacuum/state"),
        ("/camera/cloud", "softjig/camera/cloud"),
        ("/world/robot/tcp", "softjig/robot/state"),
    ] {
        assert_eq!(
            rrd["entities"][entity]["rows"].as_u64(),
            Some(count(&ours, topic)),
            "{entity}"
        );
    }

    // Replay through the grader and the planner, live: bit-identical plans and grades.
    let report = replay(
        &dir,
        &topology,
        &cell_path,
        &bag,
        "grader,planner",
        "identical",
    );
    assert!(report.0, "{}", report.1);
    let c: serde_json::Value = report.2;
    assert!(
        c["differences"].as_array().is_some_and(Vec::is_empty),
        "{c}"
    );
    let compared = c["compared"].as_u64().unwrap_or(0);
    let answers = count(&ours, "softjig/plan")
        + count(&ours, "softjig/grade/cavity")
        + count(&ours, "softjig/grade/placement");
    assert!(
        compared >= 3 && compared == answers,
        "{compared} of {answers}: {c}"
    );
    assert_eq!(c["identical"].as_u64(), Some(compared));

    // Re-grade with a changed limit: the grader alone, and each cavity grade names the field.
    let text = std::fs::read_to_string(&cell_path).expect("cell");
    let changed = dir.write(
        "changed.toml",
        &softjig_tests::with_keys(&text, &[("cavity_rmse_limit_mm", "3.0")]),
    );
    let report = replay(&dir, &topology, &changed, &bag, "grader", "changed");
    assert!(!report.0, "a changed limit must differ: {}", report.1);
    let diffs = report.2["differences"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert!(!diffs.is_empty(), "{}", report.2);
    for d in &diffs {
        assert_eq!(d["topic"], "softjig/grade/cavity", "{d}");
        assert!(
            d["fields"].as_array().is_some_and(|f| f
                .iter()
                .any(|f| f.as_str().is_some_and(|f| f.starts_with("limit_m: ")))),
            "{d}"
        );
    }

    // The supervisor re-simulated on the bag's clock: every message it sent, identical.
    let (code, c) = resimulate(&dir, "supervisor", &cell_path, &bag, "same");
    assert_eq!(code, Some(0), "{c}");
    let sent = count(&ours, "softjig/plan/request")
        + count(&ours, "softjig/motion/command")
        + count(&ours, "softjig/vacuum/command")
        + count(&ours, "softjig/grade/request")
        + count(&ours, "softjig/supervisor/state");
    let compared = c["compared"].as_u64().unwrap_or(0);
    // All but the status round trip's states (Startup, StatusRoundTrip), which are not the
    // cycle's.
    assert_eq!(compared + 2, sent, "{c}");
    assert_eq!(c["identical"].as_u64(), Some(compared), "{c}");
    assert_eq!(c["parts"], serde_json::json!(["a"]));
    // Slower free moves: the re-simulation names the field in each free move it sends.
    let slower = dir.write(
        "slower.toml",
        &softjig_tests::with_keys(&text, &[("free_speed", "0.8")]),
    );
    let (code, c) = resimulate(&dir, "supervisor", &slower, &bag, "slower");
    assert_eq!(code, Some(1), "{c}");
    let diffs = c["differences"].as_array().cloned().unwrap_or_default();
    assert!(!diffs.is_empty(), "{c}");
    for d in &diffs {
        assert_eq!(d["topic"], "softjig/motion/command", "{d}");
        assert_eq!(
            d["fields"],
            serde_json::json!(["velocity_scale: 1.0 → 0.8"]),
            "{d}"
        );
    }

    // The trajectory generator re-simulated: every setpoint and status, bit for bit, each
    // command at the cycle that took it.
    let (code, c) = resimulate(&dir, "trajgen", &cell_path, &bag, "trajgen");
    assert_eq!(code, Some(0), "{c}");
    let setpoints = count(&ours, "softjig/robot/setpoint");
    assert_eq!(c["setpoints_compared"].as_u64(), Some(setpoints), "{c}");
    assert_eq!(c["setpoints_identical"].as_u64(), Some(setpoints), "{c}");
    // Every status but one of a cycle whose setpoint the bag's end cut off.
    assert_eq!(
        c["statuses_identical"].as_u64().unwrap_or(0)
            + c["statuses_after_the_last_setpoint"].as_u64().unwrap_or(0)
            + c["statuses_unplaced"].as_u64().unwrap_or(0),
        count(&ours, "softjig/motion/status"),
        "{c}"
    );
    assert!(
        c["statuses_after_the_last_setpoint"].as_u64() <= Some(1),
        "{c}"
    );
    assert_eq!(
        c["inputs"].as_array().map(Vec::len),
        Some(count(&ours, "softjig/motion/command") as usize),
        "{c}"
    );
    // A lower jerk limit: the setpoints from the first motion on differ, by field.
    let softer = dir.write(
        "softer.toml",
        &softjig_tests::with_keys(&text, &[("max_linear_jerk_mm_s3", "18000.0")]),
    );
    let (code, c) = resimulate(&dir, "trajgen", &softer, &bag, "softer");
    assert_eq!(code, Some(1), "{c}");
    assert!(
        c["differences"]
            .as_array()
            .is_some_and(|d| d.iter().any(|d| d["topic"] == "softjig/robot/setpoint"
                && d["fields"].as_array().is_some_and(|f| f
                    .iter()
                    .any(|f| f.as_str().is_some_and(|f| f.starts_with("acceleration[")))))),
        "{c}"
    );

    // The vacuum driver's decisions re-simulated from its pressure trace: every state; a
    // longer settle time is named where the jam is declared later.
    let (code, c) = resimulate(&dir, "vacuum", &cell_path, &bag, "vacuum");
    assert_eq!(code, Some(0), "{c}");
    let states = count(&ours, "softjig/vacuum/state");
    assert_eq!(c["compared"].as_u64(), Some(states), "{c}");
    assert_eq!(c["identical"].as_u64(), Some(states), "{c}");
    let slower = dir.write(
        "settle.toml",
        &softjig_tests::with_keys(&text, &[("jam_settle_ms", "800")]),
    );
    let (code, c) = resimulate(&dir, "vacuum", &slower, &bag, "settle");
    assert_eq!(code, Some(1), "{c}");
    assert!(
        c["differences"]
            .as_array()
            .is_some_and(|d| d.iter().all(|d| d["fields"].as_array().is_some_and(
                |f| f.contains(&serde_json::json!("phase: \"Jammed\" → \"Settling\""))
            ))),
        "{c}"
    );
}

/// `supervisor --mode replay`, `trajgen replay` or `vacuum replay` (`bin`) of `bag` with `cell`: its exit code
/// and its comparison's JSON.
fn resimulate(
    dir: &TempDir,
    bin: &str,
    cell: &Path,
    bag: &Path,
    tag: &str,
) -> (Option<i32>, serde_json::Value) {
    let report = dir.path().join(format!("resim-{tag}.json"));
    let before_bag: &[&str] = if bin == "supervisor" {
        &["--mode", "replay", "--bag"]
    } else {
        &["replay"]
    };
    let out = std::process::Command::new(bin_dir().join(bin))
        .args(before_bag)
        .arg(bag)
        .arg("--topology")
        .arg(workspace_root().join("config/topologies/sim.toml"))
        .arg("--config")
        .arg(cell)
        .arg("--report")
        .arg(&report)
        .output()
        .expect("supervisor --mode replay");
    let json = std::fs::read_to_string(&report)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_else(|| {
            serde_json::Value::String(format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ))
        });
    (out.status.code(), json)
}

/// Replays `bag` through `only` with `cell` as the cell config: whether it succeeded, the
/// launch's report, and the comparison's JSON.
fn replay(
    dir: &TempDir,
    topology: &softjig_shared::config::Topology,
    cell: &Path,
    bag: &Path,
    only: &str,
    tag: &str,
) -> (bool, String, serde_json::Value) {
    let report = dir.path().join(format!("replay-{tag}.json"));
    let names: Vec<String> = only.split(',').map(str::to_string).collect();
    let play = vec![
        "play".to_string(),
        bag.display().to_string(),
        "--only".into(),
        only.into(),
        "--speed".into(),
        "max".into(),
        "--report".into(),
        report.display().to_string(),
    ];
    let t = launch::replay_topology(topology, &names, play).expect("replay topology");
    let logs = TempDir::new(&format!("replay_{tag}"));
    let opts = LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(unique_instance("replay")),
        log_dir: Some(logs.path().to_path_buf()),
        env: vec![("SOFTJIG_LOG".into(), "info".into())],
        cell_config: Some(cell.to_path_buf()),
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let outcome = launch::launch(&t, &opts, &StopHandle::new(), &mut |_| {}).expect("launch");
    let json = std::fs::read_to_string(&report)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (outcome.success(), launch_report(&logs, &outcome), json)
}

/// A recorder of its own on `instance`, recording `bag` (no clouds), and a supervisor-state
/// publisher it has subscribed to; `extra` are more recorder arguments. The recorder is killed
/// if the test fails.
fn recorder_with_states(
    dir: &TempDir,
    instance: &str,
    bag: &Path,
    extra: &[&std::ffi::OsStr],
) -> (
    ChildGuard,
    iceoryx2::node::Node<iceoryx2::service::ipc::Service>,
    softjig_shared::ipc::Pub<softjig_shared::topics::SupervisorStates>,
) {
    use softjig_shared::ipc::{self, Pub};
    let cell = cell_config_with_port(dir, free_port());
    let topology = sim_topology_with_cell(dir, &cell);
    let recorder = std::process::Command::new(bin_dir().join("recorder"))
        .arg("--topology")
        .arg(&topology)
        .args(["--instance", instance, "--clouds", "off"])
        .arg("--bag")
        .arg(bag)
        .args(extra)
        .env("SOFTJIG_LOG", "warn")
        .stderr(std::fs::File::create(dir.path().join("recorder.log")).expect("log"))
        .spawn()
        .expect("recorder");
    let recorder = ChildGuard(recorder);
    let node = ipc::node(instance, softjig_shared::ServiceId::Supervisor, false).expect("node");
    let states = Pub::open(&node).expect("publisher");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let (_, subscribers) =
            ipc::ports::<softjig_shared::topics::SupervisorStates>(&node).expect("ports");
        if !subscribers.is_empty() {
            states.update_connections().expect("connections");
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the recorder never subscribed"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    (recorder, node, states)
}

/// Publishes supervisor states `cycles` with `why` as their reason.
fn send_states(
    states: &softjig_shared::ipc::Pub<softjig_shared::topics::SupervisorStates>,
    cycles: std::ops::Range<u32>,
    why: &str,
) {
    use softjig_shared::msg::{CellState, PartId, Reason, SupervisorState};
    for cycle in cycles {
        states
            .send(SupervisorState {
                stamp_ns: softjig_shared::time::monotonic_ns(),
                state: CellState::Idle,
                cycle,
                part: PartId::new("a"),
                attempt: 0,
                reason: Reason::new(why),
            })
            .expect("send");
    }
}

/// `launch::note_bag` into a fresh run log under `dir`: the report's text.
fn noted(dir: &TempDir, bag: &Path, stats: &Path, exit: &str) -> String {
    let run = dir.path().join("run");
    softjig_shared::runlog::RunLog::create(&run).expect("run log");
    let log = run.join(softjig_shared::runlog::FILE);
    launch::note_bag(&log, bag, stats, exit).expect("note the bag");
    let (records, _) = softjig_shared::runlog::read(&log).expect("run log");
    softjig_shared::runlog::table(&softjig_shared::runlog::report(&records, false))
}

#[test]
fn a_killed_recorder_leaves_a_bag_that_reads_up_to_its_last_complete_chunk() {
    let dir = TempDir::new("bag_kill");
    let instance = unique_instance("bag_kill");
    let _cleanup = InstanceGuard(instance.clone());
    let bag = dir.path().join("killed.mcap");
    let (mut recorder, node, states) = recorder_with_states(&dir, &instance, &bag, &[]);
    send_states(&states, 0..20, "recorded before the kill");
    // The recorder's own heartbeats keep it writing, and it closes a chunk every second: poll
    // the unfinished file until all 20 are in a complete chunk.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let read = info::read(&bag).expect("an unfinished bag reads");
        if read
            .topics
            .iter()
            .any(|t| t.topic == "softjig/supervisor/state" && t.messages == 20)
        {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "never flushed: {}",
            read.table()
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SIGKILL: no summary, no footer.
    recorder.0.kill().expect("kill");
    recorder.0.wait().expect("wait");
    drop(states);
    drop(node);
    let _ = softjig_shared::ipc::cleanup_dead_nodes(&instance);
    let read = info::read(&bag).expect("a killed recorder's bag reads");
    assert!(read.truncated.is_some(), "{}", read.table());
    let states = read
        .topics
        .iter()
        .find(|t| t.topic == "softjig/supervisor/state")
        .expect("the channel");
    assert_eq!(states.messages, 20, "{}", read.table());
    assert!(read.table().contains("not finished"), "{}", read.table());
    // The CLI says the same and exits 0.
    let out = bag_info(&bag);
    assert!(out["truncated"].is_string(), "{out}");
    // With no closing figures, the run log calls the bag short and says why.
    let text = noted(
        &dir,
        &bag,
        &dir.path().join("none.json"),
        "killed by signal 9",
    );
    assert!(
        text.contains("SHORT") && text.contains("killed by signal 9"),
        "{text}"
    );
}

/// A full disk, as the kernel reports it: the bag is `/dev/full`, which takes the header into
/// the buffer and answers the first flush with ENOSPC. The recorder says so on its log and
/// status and goes on (it is not critical), counts what it could not write, stops cleanly on
/// SIGINT, and its closing figures carry the error into the run log's report.
#[test]
fn a_full_disk_fails_the_bag_not_the_recorder_and_the_report_says_why() {
    let dir = TempDir::new("bag_full");
    let instance = unique_instance("bag_full");
    let _cleanup = InstanceGuard(instance.clone());
    let bag = Path::new("/dev/full");
    let stats = dir.path().join("stats.json");
    let (mut recorder, node, states) = recorder_with_states(
        &dir,
        &instance,
        bag,
        &["--stats".as_ref(), stats.as_os_str()],
    );
    send_states(&states, 0..5, "before the first flush");
    // The bag closes a chunk every second: wait for the failure in the recorder's log.
    let log = dir.path().join("recorder.log");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.contains("the bag ends here, the run goes on") {
            assert!(text.contains("No space left on device"), "{text}");
            break;
        }
        assert!(
            recorder.0.try_wait().expect("wait").is_none(),
            "the recorder ended: {text}"
        );
        assert!(std::time::Instant::now() < deadline, "never failed: {text}");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // It goes on: what comes now is taken and counted as dropped.
    send_states(&states, 5..25, "after the disk filled");
    assert!(
        recorder.0.try_wait().expect("wait").is_none(),
        "still running"
    );
    // SAFETY: a plain signal to the child we spawned.
    unsafe { libc::kill(recorder.0.id() as i32, libc::SIGINT) };
    let status = recorder.0.wait().expect("wait");
    drop(states);
    drop(node);
    assert!(
        status.success(),
        "a failed bag is not a failed recorder: {status}"
    );
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("the closing figures"))
            .expect("JSON");
    assert!(
        figures["error"]
            .as_str()
            .is_some_and(|e| e.starts_with("/dev/full: ") && e.contains("No space left")),
        "{figures}"
    );
    let states = figures["topics"]
        .as_array()
        .and_then(|t| t.iter().find(|t| t["topic"] == "softjig/supervisor/state"))
        .cloned()
        .expect("the states' channel");
    assert!(
        states["dropped"].as_u64() >= Some(20),
        "the 20 after the failure are counted: {states}"
    );
    let text = noted(&dir, bag, &stats, "exit status: 0");
    assert!(
        text.contains("SHORT") && text.contains("No space left on device"),
        "{text}"
    );
}
