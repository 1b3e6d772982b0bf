//! The launcher, through the xtask library, on the real sim topology and the real binaries:
//! readiness comes from heartbeats (no sleeps), SIGINT stops everything cleanly, a SIGKILLed
//! service is reported and cleaned up, a SIGKILLed launcher takes its services with it, and no
//! process or iceoryx2 file survives.

use softjig_shared::config::Topology;
use softjig_shared::ipc;
use softjig_tests::{
    TempDir, bin_dir, cell_config_with_port, free_port, process_exists, unique_instance,
    workspace_root,
};
use std::collections::BTreeMap;
use xtask::launch::{self, Event, LaunchOptions, Outcome, StopHandle};

/// The sim topology with the supervisor in its status round trip (the cycle has tests/cycle.rs).
fn sim_topology() -> Topology {
    let mut t =
        Topology::load(&workspace_root().join("config/topologies/sim.toml")).expect("sim.toml");
    t.process_mut("supervisor").expect("supervisor").args =
        vec!["--mode".into(), "round-trip".into()];
    t
}

fn options(instance: &str, logs: &TempDir) -> LaunchOptions {
    LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(instance.to_string()),
        log_dir: Some(logs.path().to_path_buf()),
        env: vec![("SOFTJIG_LOG".into(), "warn".into())],
        // Each run its own Modbus port: the twin's I/O module binds it.
        cell_config: Some(cell_config_with_port(logs, free_port())),
        rerun: softjig_shared::telemetry::Sink::Off,
    }
}

/// Runs `topology`, calling `on_ready` once every process has sent its first heartbeat.
fn run(
    topology: &Topology,
    tag: &str,
    mut on_ready: impl FnMut(&BTreeMap<String, u32>, &StopHandle),
) -> (Outcome, BTreeMap<String, u32>, Vec<Event>) {
    let instance = unique_instance(tag);
    let logs = TempDir::new(tag);
    let stop = StopHandle::new();
    let mut pids = BTreeMap::new();
    let mut events = Vec::new();
    let outcome = launch::launch(topology, &options(&instance, &logs), &stop, &mut |e| {
        match e {
            Event::Started { name, pid } => {
                pids.insert(name.clone(), *pid);
            }
            Event::AllReady => on_ready(&pids, &stop),
            _ => {}
        }
        events.push(e.clone());
    })
    .expect("launch");
    assert!(
        ipc::leftovers(&instance).expect("scan").is_empty(),
        "iceoryx2 files left behind"
    );
    for (name, pid) in &pids {
        assert!(
            !process_exists(*pid),
            "{name} (pid {pid}) outlived the launcher"
        );
    }
    if !outcome.success() {
        for entry in std::fs::read_dir(logs.path()).expect("logs").flatten() {
            let text = std::fs::read_to_string(entry.path()).unwrap_or_default();
            eprintln!("--- {}\n{text}", entry.path().display());
        }
    }
    (outcome, pids, events)
}

#[test]
fn sim_round_trip_ends_the_run_with_every_process_exiting_zero() {
    let (outcome, _, events) = run(&sim_topology(), "rt", |_, _| {});
    assert!(outcome.success(), "{outcome:?}");
    assert_eq!(outcome.exits.len(), sim_processes());
    assert!(events.iter().any(
        |e| matches!(e, Event::Stopping { reason } if reason.contains("supervisor finished"))
    ));
}

#[test]
fn sigint_stops_every_process_cleanly() {
    let mut topology = sim_topology();
    let supervisor = topology.process_mut("supervisor").expect("supervisor");
    supervisor.args = vec!["--mode".into(), "serve".into()];
    let (outcome, _, events) = run(&topology, "int", |_, stop| stop.stop());
    assert!(outcome.success(), "{outcome:?}");
    assert_eq!(outcome.exits.len(), sim_processes(), "{:?}", outcome.exits);
    assert!(outcome.exits.iter().all(|e| e.exit.code == 0));
    assert!(events.iter().any(|e| matches!(e, Event::AllReady)));
}

#[test]
fn a_sigkilled_service_is_reported_and_the_rest_is_stopped() {
    let mut topology = sim_topology();
    topology.process_mut("supervisor").expect("supervisor").args =
        vec!["--mode".into(), "serve".into()];
    let (outcome, _, _) = run(&topology, "kill", |pids, _| {
        // SAFETY: signalling a child we started and that is alive.
        unsafe { libc::kill(pids["grader"] as i32, libc::SIGKILL) };
    });
    assert!(!outcome.success());
    let failure = outcome.failure.as_deref().expect("a failure");
    assert!(
        failure.contains("grader") && failure.contains("SIGKILL"),
        "{failure}"
    );
    for e in &outcome.exits {
        if e.name == "grader" {
            assert_eq!(e.exit.code, 137, "128 + SIGKILL");
        } else {
            assert_eq!(e.exit.code, 0, "{} should stop cleanly: {}", e.name, e.exit);
        }
    }
}

#[test]
fn an_on_failure_process_is_restarted_and_the_run_goes_on() {
    let mut topology = sim_topology();
    topology.process_mut("supervisor").expect("supervisor").args =
        vec!["--mode".into(), "serve".into()];
    // sim.toml: vacuum restarts on failure (3 times, 500 ms backoff).
    let mut killed = false;
    let mut restarted_pid = None;
    let instance = unique_instance("restart");
    let logs = TempDir::new("restart");
    let stop = StopHandle::new();
    let mut first_vacuum = None;
    let outcome = launch::launch(
        &topology,
        &options(&instance, &logs),
        &stop,
        &mut |e| match e {
            Event::Started { name, pid } if name == "vacuum" => {
                if first_vacuum.is_none() {
                    first_vacuum = Some(*pid);
                } else {
                    restarted_pid = Some(*pid);
                }
            }
            Event::AllReady if !killed => {
                killed = true;
                // SAFETY: signalling a child we started and that is alive.
                unsafe { libc::kill(first_vacuum.expect("vacuum pid") as i32, libc::SIGKILL) };
            }
            Event::Ready { name, pid, .. } if name == "vacuum" && Some(*pid) == restarted_pid => {
                stop.stop()
            }
            _ => {}
        },
    )
    .expect("launch");
    assert!(
        restarted_pid.is_some() && restarted_pid != first_vacuum,
        "vacuum was not restarted"
    );
    assert!(outcome.failure.is_none(), "{outcome:?}");
    assert!(
        outcome.exits.iter().all(|e| e.exit.success()),
        "{:?}",
        outcome.exits
    );
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

#[test]
fn a_run_with_rerun_saves_one_recording_file_per_logging_process() {
    let instance = unique_instance("rr");
    let logs = TempDir::new("rr");
    let rrd = logs.path().join("rrd");
    let opts = LaunchOptions {
        rerun: softjig_shared::telemetry::Sink::Save(rrd.clone()),
        ..options(&instance, &logs)
    };
    let outcome =
        launch::launch(&sim_topology(), &opts, &StopHandle::new(), &mut |_| {}).expect("launch");
    assert!(outcome.success(), "{outcome:?}");
    for process in ["supervisor", "vacuum", "trajgen"] {
        let path = rrd.join(format!("{process}.rrd"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            bytes.starts_with(b"RRF") && bytes.len() > 500,
            "{}: {} bytes",
            path.display(),
            bytes.len()
        );
    }
}

#[test]
fn a_service_run_on_its_own_leaves_no_shared_memory_after_ctrl_c() {
    // No launcher and no other node of the instance: the service itself removes what iceoryx2
    // created for the instance when it exits.
    let instance = softjig_tests::unique_instance("solo");
    let _guard = softjig_tests::InstanceGuard(instance.clone());
    let mut child = softjig_tests::spawn_service(
        "planner",
        &softjig_tests::sim_topology_file(),
        &instance,
        &[],
    );
    let start = std::time::Instant::now();
    while ipc::leftovers(&instance).expect("scan").is_empty() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(20),
            "the planner never created its node"
        );
        std::thread::yield_now();
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGINT) };
    assert!(child.0.wait().expect("exit").success());
    let left = ipc::leftovers(&instance).expect("scan");
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn a_sigkilled_launcher_takes_its_services_with_it() {
    use std::io::{BufRead, BufReader};
    let dir = TempDir::new("orphans");
    let cell = cell_config_with_port(&dir, free_port());
    let topology = softjig_tests::sim_topology_with_cell(&dir, &cell);
    let instance = unique_instance("orphans");
    let _files = softjig_tests::InstanceGuard(instance.clone());
    let mut launcher = softjig_tests::ChildGuard(
        std::process::Command::new(bin_dir().join("xtask"))
            .args(["sim", "--no-build", "--parts", "a", "--instance", &instance])
            .arg("--topology")
            .arg(&topology)
            .arg("--log-dir")
            .arg(dir.path())
            .arg("--run-dir")
            .arg(dir.path().join("run"))
            .env("SOFTJIG_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("xtask sim"),
    );
    // Should the test fail, the services it saw started are stopped anyway.
    struct Services(Vec<u32>);
    impl Drop for Services {
        fn drop(&mut self) {
            for &pid in &self.0 {
                if process_exists(pid) {
                    // SAFETY: kill(2) on a pid this test saw its launcher start.
                    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
                }
            }
        }
    }
    let mut services = Services(Vec::new());
    let out = BufReader::new(launcher.0.stdout.take().expect("stdout"));
    for line in out.lines() {
        let line = line.expect("launcher output");
        if line.contains(" started ") {
            let pid = line.rsplit(' ').next().unwrap().parse().expect("pid");
            services.0.push(pid);
        }
        if line.contains("all processes ready") {
            break;
        }
    }
    let pids = services.0.clone();
    assert_eq!(pids.len(), sim_processes(), "{pids:?}");
    launcher.0.kill().expect("SIGKILL the launcher");
    launcher.0.wait().expect("reap the launcher");
    // The kernel's SIGTERM (the launcher's death) ends each service; each removes its files.
    let start = std::time::Instant::now();
    loop {
        let alive: Vec<u32> = pids
            .iter()
            .copied()
            .filter(|&p| process_exists(p))
            .collect();
        let left = ipc::leftovers(&instance).expect("scan");
        if alive.is_empty() && left.is_empty() {
            break;
        }
        assert!(
            start.elapsed() < std::time::Duration::from_secs(15),
            "15 s after the launcher's SIGKILL: alive {alive:?}, left behind {left:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// The sim topology's processes (every one of them must have started and exited).
fn sim_processes() -> usize {
    softjig_shared::config::Topology::load(&softjig_tests::sim_topology_file())
        .expect("sim.toml")
        .processes
        .len()
}

/// `cargo xtask nodes` and `topics list|echo|hz` look into a running instance (here a planner
/// on its own): they see its node and pid, its topics with their ends, its heartbeats as JSON
/// and their rate; a command topic and an unknown one are refused as bad usage; and once the
/// service is gone nothing of the instance is left.
#[test]
fn the_inspector_sees_a_running_instance_and_leaves_nothing() {
    let instance = unique_instance("inspect");
    let _files = softjig_tests::InstanceGuard(instance.clone());
    let topology = softjig_tests::sim_topology_file();
    let mut planner = softjig_tests::ChildGuard(
        std::process::Command::new(bin_dir().join("planner"))
            .arg("--topology")
            .arg(&topology)
            .args(["--instance", &instance])
            .env_remove("SOFTJIG_LOG")
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start planner"),
    );
    let xtask = |args: &[&str]| {
        let out = std::process::Command::new(bin_dir().join("xtask"))
            .current_dir(workspace_root())
            .args(args)
            .args(["--instance", &instance])
            .output()
            .expect("run xtask");
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };
    // The first heartbeat says the planner is up (no sleep: echo waits for it).
    let (code, out, err) = xtask(&[
        "topics",
        "echo",
        "softjig/heartbeat",
        "--once",
        "--timeout",
        "60",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let line: serde_json::Value = serde_json::from_str(out.trim()).expect("a JSON line");
    assert_eq!(line["topic"], "softjig/heartbeat");
    assert_eq!(line["sample"]["service"], "Planner");
    let pid = planner.0.id();
    assert_eq!(line["sample"]["pid"].as_u64(), Some(u64::from(pid)));
    let (code, out, err) = xtask(&["nodes"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.lines().any(|l| l.starts_with("planner")
            && l.contains(&pid.to_string())
            && l.ends_with("alive")),
        "{out}"
    );
    let (code, out, err) = xtask(&["topics", "list"]);
    assert_eq!(code, Some(0), "{err}");
    let row = |topic: &str| {
        out.lines()
            .find(|l| l.starts_with(&format!("{topic} ")))
            .unwrap_or("")
    };
    assert!(row("softjig/heartbeat").contains("planner"), "{out}");
    assert!(row("softjig/plan/request").contains("planner"), "{out}");
    assert!(
        !out.contains("inspect"),
        "the inspector lists itself: {out}"
    );
    let (code, out, err) = xtask(&["topics", "hz", "Heartbeats", "--seconds", "1.5"]);
    assert_eq!(code, Some(0), "{err}");
    let hz: f64 = out
        .split(", ")
        .nth(1)
        .and_then(|s| s.strip_suffix(" Hz"))
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0);
    assert!(hz > 0.0, "{out}");
    for (args, says) in [
        (
            vec!["topics", "echo", "softjig/plan/request", "--once"],
            "command topic",
        ),
        (vec!["topics", "echo", "softjig/nope", "--once"], "no topic"),
        (
            vec!["topics", "hz", "Heartbeats", "--seconds", "0"],
            "--seconds 0",
        ),
    ] {
        let (code, _, err) = xtask(&args);
        assert_eq!(code, Some(2), "xtask {args:?}: {err}");
        assert!(err.contains(says), "xtask {args:?}: {err}");
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    assert!(planner.0.wait().expect("planner exits").success());
    // Its log, piped: plain text, no terminal colours.
    let mut log = String::new();
    std::io::Read::read_to_string(&mut planner.0.stderr.take().unwrap(), &mut log).unwrap();
    assert!(
        log.contains("planner: configured") && !log.contains('\u{1b}'),
        "{log:?}"
    );
    let (code, _, err) = xtask(&[
        "topics",
        "echo",
        "softjig/heartbeat",
        "--once",
        "--timeout",
        "1",
    ]);
    assert_eq!(code, Some(1), "nothing runs any more: {err}");
    assert!(err.contains("not live"), "{err}");
    assert_eq!(
        ipc::leftovers(&instance).unwrap(),
        Vec::<std::path::PathBuf>::new()
    );
}

/// `cargo xtask report RUN_DIR --follow` waits for a run's log, prints the report each time a
/// cycle ends and stops at the run's end record (a real run's log, written out as it was).
#[test]
fn report_follow_tails_a_run_until_its_end() {
    use std::io::{BufRead, BufReader, Write};
    let dir = TempDir::new("follow");
    let sample = std::fs::read_to_string(workspace_root().join("tests/data/run-sample.jsonl"))
        .expect("run-sample.jsonl");
    let lines: Vec<&str> = sample.lines().collect();
    let first_cycle = lines
        .iter()
        .position(|l| l.contains("\"kind\":\"cycle\""))
        .expect("a cycle record");
    let mut follow = softjig_tests::ChildGuard(
        std::process::Command::new(bin_dir().join("xtask"))
            .args(["report", "--follow"])
            .arg(dir.path())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("xtask report --follow"),
    );
    let mut out = BufReader::new(follow.0.stdout.take().expect("stdout")).lines();
    let mut until = |wanted: &str| -> Vec<String> {
        let mut seen = Vec::new();
        for line in out.by_ref() {
            let line = line.expect("a line");
            let done = line.contains(wanted);
            seen.push(line);
            if done {
                return seen;
            }
        }
        panic!("the follower ended before {wanted:?}: {seen:?}");
    };
    // The log appears, whole, with the run's first cycle (renamed into place, so that the
    // follower cannot see it empty).
    let log = dir.path().join(softjig_shared::runlog::FILE);
    let part = dir.path().join("run.jsonl.part");
    std::fs::write(&part, lines[..=first_cycle].join("\n") + "\n").unwrap();
    std::fs::rename(&part, &log).unwrap();
    let mut file = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
    let first = until("cycles succeeded");
    assert!(
        first
            .iter()
            .any(|l| l.contains("1 of 1 cycles succeeded; the run ended running")),
        "{first:?}"
    );
    // The rest of the run, its end record last: the final report, and the follower exits.
    for l in &lines[first_cycle + 1..] {
        writeln!(file, "{l}").unwrap();
    }
    drop(file);
    let last = until("the run ended Done");
    assert!(
        last.iter().any(|l| l.contains("4 of 4 cycles succeeded")),
        "{last:?}"
    );
    assert!(
        last.iter()
            .any(|l| l.starts_with("f ") && l.contains("100%")),
        "{last:?}"
    );
    let status = follow.0.wait().expect("the follower exits");
    assert!(status.success(), "{status}");
}
