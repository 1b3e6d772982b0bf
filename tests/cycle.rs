//! The regrasp cycle end to end: `cargo xtask sim`'s launch of the real processes (the
//! services, the robot bridge and the twin), the supervisor's run log read back. The runs here
//! take turns (one at a time): the sim topology is seven processes, and the machine has two
//! cores.

use softjig_shared::runlog::{self, GraspAt, Record, Truth};
use softjig_tests::{MISTYPED_CELL, TempDir, bin_dir, cell_config_with_port, free_port};
use softjig_tests::{dump_log_tails, process_exists, workspace_root};
use softjig_tests::{run_calibration, unique_instance, wait_for_state, wait_until, with_keys};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Mutex;
use xtask::launch::{self, Event, LaunchOptions, Outcome, StopHandle};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

struct Run {
    outcome: Outcome,
    records: Vec<Record>,
    /// The twin's ground truth of the run's grasps.
    truth: Vec<Truth>,
    dir: TempDir,
}

impl Run {
    fn transitions(&self) -> Vec<(u32, String, String)> {
        self.records
            .iter()
            .filter_map(|r| match r {
                Record::Transition {
                    cycle,
                    state,
                    reason,
                    ..
                } => Some((*cycle, state.clone(), reason.clone())),
                _ => None,
            })
            .collect()
    }

    /// The Safe transition's reason and `mono_ns`.
    fn safe_transition(&self) -> (String, u64) {
        self.records
            .iter()
            .find_map(|r| match r {
                Record::Transition {
                    state,
                    reason,
                    mono_ns,
                    ..
                } if state == "Safe" => Some((reason.clone(), *mono_ns)),
                _ => None,
            })
            .expect("a Safe transition")
    }

    fn dump_logs(&self) {
        dump_log_tails(self.dir.path(), 30);
    }
}

/// Launches the sim topology for `parts` with `[twin]` lines replaced by `twin` (`key = value`),
/// calling `on_ready(pids, run_dir)` once every process is up.
fn run_sim(
    tag: &str,
    parts: &str,
    twin: &[(&str, &str)],
    on_ready: impl FnMut(&BTreeMap<String, u32>, &Path),
) -> Run {
    run_sim_with(tag, parts, twin, false, on_ready)
}

/// [`run_sim`], calibrating the cell first when `calibrate` (`supervisor --mode calibrate`
/// through the same processes, the file beside the run's cell config).
fn run_sim_with(
    tag: &str,
    parts: &str,
    twin: &[(&str, &str)],
    calibrate: bool,
    mut on_ready: impl FnMut(&BTreeMap<String, u32>, &Path),
) -> Run {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = unique_instance(tag);
    let dir = TempDir::new(tag);
    let cell = cell_config_with_port(&dir, free_port());
    let text = std::fs::read_to_string(&cell).expect("cell copy");
    std::fs::write(&cell, with_keys(&text, twin)).expect("write cell");
    if calibrate {
        let outcome = run_calibration(&dir, &cell, &instance, "calibrate");
        assert!(outcome.success(), "calibration: {:?}", outcome.failure);
    }
    let run_dir = dir.path().join("run");
    let topology = softjig_shared::config::Topology::load(
        &workspace_root().join("config/topologies/sim.toml"),
    )
    .expect("sim.toml");
    let opts = LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(instance.clone()),
        log_dir: Some(dir.path().to_path_buf()),
        env: vec![
            ("SOFTJIG_LOG".into(), "info".into()),
            ("SOFTJIG_PARTS".into(), parts.into()),
            ("SOFTJIG_CYCLES".into(), "1".into()),
            ("SOFTJIG_SEED".into(), "1".into()),
            ("SOFTJIG_RUN_DIR".into(), run_dir.display().to_string()),
        ],
        cell_config: Some(cell),
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let mut pids = BTreeMap::new();
    let outcome = launch::launch(&topology, &opts, &StopHandle::new(), &mut |e| match e {
        Event::Started { name, pid } => {
            pids.insert(name.clone(), *pid);
        }
        Event::AllReady => on_ready(&pids, &run_dir),
        _ => {}
    })
    .expect("launch");
    // The launcher cleans up, also after a SIGKILL.
    assert!(
        softjig_shared::ipc::leftovers(&instance)
            .expect("scan")
            .is_empty(),
        "iceoryx2 files left behind"
    );
    for (name, pid) in &pids {
        assert!(
            !process_exists(*pid),
            "{name} (pid {pid}) outlived the launcher"
        );
    }
    let mut run = Run {
        outcome,
        records: Vec::new(),
        truth: Vec::new(),
        dir,
    };
    if !run.outcome.success() {
        run.dump_logs();
    }
    let (records, cut) = runlog::read(&run_dir.join(runlog::FILE)).unwrap_or_else(|e| {
        panic!(
            "no valid run log ({e}); the launch: {:?}",
            run.outcome.failure
        )
    });
    assert!(!cut, "every record of the log is complete");
    run.records = records;
    run.truth = runlog::read_truth(&run_dir).expect("the twin's truth log");
    run
}

#[test]
fn every_catalog_part_runs_a_full_cycle_through_the_real_processes() {
    // On a cell typed 5 mm and 1° off at the camera and 3 mm at the jig, calibrated first.
    let run = run_sim_with("all", "all", &MISTYPED_CELL, true, |_, _| {});
    assert!(
        run.records.iter().any(
            |r| matches!(r, Record::Calibration { note, .. } if note.starts_with("calibration of "))
        ),
        "the run logs the calibration it runs on"
    );
    let mut report = runlog::report(&run.records, false);
    runlog::add_truth(&mut report, &run.truth);
    println!("{}", runlog::table(&report));
    assert!(run.outcome.success(), "{:?}", run.outcome.failure);
    assert_eq!(report.end_state, "Done", "{}", report.end_reason);
    assert_eq!(report.cycles, 10);
    let ids: Vec<&str> = report.parts.iter().map(|p| p.part.as_str()).collect();
    assert_eq!(ids, ["a", "b", "c", "d", "e", "f", "g", "h", "i", "j"]);
    // Each part: planned, stamped, its cavity passed, dropped and its placement graded (a part
    // the drop throws off the jig is graded Invalid: nothing to measure).
    for part in &ids {
        let grades: Vec<(&str, &str, Option<f64>)> = run
            .records
            .iter()
            .filter_map(|r| match r {
                Record::Grade {
                    part: p,
                    what,
                    outcome,
                    position_error_mm,
                    ..
                } if p == part => Some((what.as_str(), outcome.as_str(), *position_error_mm)),
                _ => None,
            })
            .collect();
        assert!(
            grades.contains(&("cavity", "Pass", None)),
            "{part}: {grades:?}"
        );
        assert!(
            grades
                .iter()
                .any(|g| g.0 == "placement" && (g.1 == "Invalid") == g.2.is_none()),
            "{part}: {grades:?}"
        );
    }
    // Every cycle succeeded (re-drops allowed), through the regrasp and the hand-off.
    assert_eq!(
        report.successes,
        10,
        "not every cycle succeeded:\n{}",
        runlog::table(&report)
    );
    let t = run.transitions();
    for r in &run.records {
        if let Record::Cycle {
            cycle,
            success: true,
            ..
        } = r
        {
            let states: Vec<&str> = t
                .iter()
                .filter(|x| x.0 == *cycle)
                .map(|x| x.1.as_str())
                .collect();
            assert!(
                states.ends_with(&["GradePlacement", "Regrasp", "HandOff", "Idle"]),
                "{states:?}"
            );
            // The twin saw the cycle's pick and its regrasp, and the part left the jig in
            // the fingers within the placement limits of where the cell believes it holds it.
            let grasps: Vec<(GraspAt, f64, f64)> = (run.truth.iter())
                .map(
                    |Truth::Grasp {
                         cycle: c,
                         at,
                         position_error_mm: p,
                         angle_error_deg: a,
                         ..
                     }| { (*c, (*at, *p, *a)) },
                )
                .filter(|(c, _)| c == cycle)
                .map(|(_, g)| g)
                .collect();
            assert_eq!(
                grasps.first().map(|g| g.0),
                Some(GraspAt::Pick),
                "{grasps:?}"
            );
            let last = grasps.last().filter(|g| g.0 == GraspAt::Regrasp);
            assert!(
                last.is_some_and(|g| g.1 <= 5.0 && g.2 <= 5.0),
                "cycle {cycle}: {grasps:?}"
            );
        }
    }
    // What the jig is for: the cell knows the part in its fingers better after the regrasp
    // than after the pick (the feeder's 1 mm / 2° and the fingers' slip), over all parts.
    let mean = |at: GraspAt| {
        let v: Vec<f64> = (run.truth.iter())
            .filter_map(
                |Truth::Grasp {
                     at: a,
                     position_error_mm,
                     ..
                 }| { (*a == at).then_some(*position_error_mm) },
            )
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let (pick, regrasp) = (mean(GraspAt::Pick), mean(GraspAt::Regrasp));
    assert!(
        regrasp < pick,
        "in hand: {pick:.2} mm after the pick, {regrasp:.2} mm after the regrasp"
    );
}

/// The paper's "randomly oriented target part": the twin's feeder drops each part on the pick
/// table from a random orientation, the camera finds it there in one of its plan's resting
/// poses, and the cell picks it with that rest's grasp and carries it so to the DDP. A cycle
/// either runs through, holding the part after the pick where the camera located it (its COM
/// within 3 mm: the fingers' slip and the camera's fit), or fails saying why: a rest no pick
/// takes to the DDP (the part would have to be turned over), after the feeder presented it
/// again three times (`supervisor.max_refeeds`), each time looked for again; or a drop that
/// missed its seat, the part picked as believed.
#[test]
fn parts_fed_on_the_table_in_random_rests_are_located_and_picked_with_their_rests_grasp() {
    let run = run_sim("table", "d,e,j", &[("pick_from", "\"table\"")], |_, _| {});
    let mut report = runlog::report(&run.records, false);
    runlog::add_truth(&mut report, &run.truth);
    println!("{}", runlog::table(&report));
    assert!(run.outcome.success(), "{:?}", run.outcome.failure);
    assert_eq!(report.end_state, "Done", "{}", report.end_reason);
    assert_eq!(report.cycles, 3);
    let t = run.transitions();
    for cycle in 0..3u32 {
        let states: Vec<&str> = (t.iter().filter(|x| x.0 == cycle))
            .map(|x| x.1.as_str())
            .collect();
        let located = states.iter().position(|s| *s == "LocatePart");
        assert!(
            located.is_some_and(|k| states[..k].ends_with(&["GradeCavity"])),
            "cycle {cycle}: the part is looked for after the cavity's grade: {states:?}"
        );
        // A part the feeder presented again is looked for again.
        let refeeds = states.iter().filter(|s| **s == "Refeed").count();
        assert!(
            refeeds <= 3 && (states.windows(2)).all(|w| w[0] != "Refeed" || w[1] == "LocatePart"),
            "cycle {cycle}: {states:?}"
        );
        let succeeded = run
            .records
            .iter()
            .any(|r| matches!(r, Record::Cycle { cycle: c, success: true, .. } if *c == cycle));
        let pick = (run.truth.iter()).find_map(
            |Truth::Grasp {
                 cycle: c,
                 at,
                 position_error_mm: p,
                 angle_error_deg: a,
                 ..
             }| (*c == cycle && *at == GraspAt::Pick).then_some((*p, *a)),
        );
        // Its COM: a part located turned by its own symmetry (a block end for end) is held as
        // the cell believes up to that turn, which the angle would count.
        let held = || {
            assert!(
                pick.is_some_and(|(p, _)| p <= 3.0),
                "cycle {cycle}: after the pick the part is held {pick:?} (mm, °) from where the \
                 cell believes"
            )
        };
        let why = t
            .iter()
            .find(|x| x.0 == cycle && x.1 == "Idle")
            .map(|x| x.2.clone())
            .unwrap_or_default();
        if succeeded {
            held();
        } else if why.starts_with("placement ") {
            // Picked as believed and dropped, it missed its seat (the drop check's rate is not
            // one): the table's part of the cycle ran.
            held();
        } else {
            assert!(
                why.contains("which no pick takes to the DDP")
                    && why.ends_with("(after 3 re-feeds)"),
                "cycle {cycle} failed, neither for a rest without a pick after the feeder's three \
                 re-feeds nor for its drop: {why}"
            );
        }
    }
    assert!(
        report.successes >= 1,
        "no cycle ran through:\n{}",
        runlog::table(&report)
    );
}

#[test]
fn an_injected_bad_cavity_is_stamped_again_and_a_failed_drop_dropped_again() {
    // The terminal block: released 15 mm off its DDP it comes to rest on the jig, off its seat
    // (6 mm, 52° in `drop_probe` with SLIP=15); the pulleys, a shaft or the bearing holder
    // slide off the membrane, and a part the camera cannot find is not dropped again.
    let run = run_sim(
        "faults",
        "d",
        &[
            ("fault_bad_cavity_cycles", "[0]"),
            ("fault_failed_drop_cycles", "[0]"),
        ],
        |_, _| {},
    );
    assert!(run.outcome.success(), "{:?}", run.outcome.failure);
    let t = run.transitions();
    let grades: Vec<String> = run
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Grade { what, outcome, .. } => Some(format!("{what} {outcome}")),
            _ => None,
        })
        .collect();
    assert_ne!(grades[0], "cavity Pass", "{grades:?}");
    assert!(
        t.iter()
            .any(|x| x.1 == "ResetMembrane" && x.2.starts_with("re-stamp 1")),
        "{t:?}"
    );
    assert!(grades.contains(&"cavity Pass".to_string()), "{grades:?}");
    assert!(
        t.iter()
            .any(|x| x.1 == "PickPart" && x.2.starts_with("re-drop 1")),
        "{t:?}"
    );
}

#[test]
fn killing_the_grader_mid_cycle_puts_the_cell_in_the_safe_state_within_500_ms() {
    let mut killed_at = 0;
    let run = run_sim("kill", "g", &[], |pids, run_dir| {
        // Mid-cycle: once the stamp is being pressed.
        let log = run_dir.join(runlog::FILE);
        let start = std::time::Instant::now();
        loop {
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            if text.contains("\"state\":\"Press\"") {
                break;
            }
            assert!(
                start.elapsed().as_secs() < 60,
                "the cycle never reached Press"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        killed_at = softjig_shared::time::monotonic_ns();
        // SAFETY: killing a child of this test's launcher.
        unsafe { libc::kill(pids["grader"] as i32, libc::SIGKILL) };
    });
    assert!(!run.outcome.success());
    let safe = run.safe_transition();
    assert!(safe.0.contains("grader"), "{}", safe.0);
    let ms = (safe.1 - killed_at) as f64 * 1e-6;
    assert!(ms < 500.0, "safe state {ms:.0} ms after the kill");
    assert!(matches!(
        run.records.last(),
        Some(Record::End { ok: false, .. })
    ));
}

#[test]
fn a_vacuum_leak_while_jammed_is_caught_and_reported() {
    let run = run_sim("leak", "g", &[("fault_leak_cycles", "[0]")], |_, _| {});
    assert!(!run.outcome.success());
    let Some(Record::End { state, reason, .. }) = run.records.last() else {
        panic!("no end record");
    };
    assert_eq!(state, "Safe");
    assert!(reason.contains("Leak"), "{reason}");
}

#[test]
fn a_late_io_module_and_a_frozen_grader_do_not_end_the_run() {
    // The I/O module answers nothing for 150 ms once the jig is jammed (the twin's fault), and
    // the grader is frozen for 150 ms (SIGSTOP/SIGCONT) as the cavity is graded: both are late,
    // neither is lost, and the cycle goes on to the hand-off.
    let mut freezer = None;
    let run = run_sim(
        "late",
        "g",
        &[
            ("fault_io_stall_cycles", "[0]"),
            ("fault_io_stall_ms", "150"),
        ],
        |pids, run_dir| {
            let (grader, run_dir) = (pids["grader"], run_dir.to_path_buf());
            freezer = Some(std::thread::spawn(move || {
                wait_for_state(&run_dir, "GradeCavity");
                // SAFETY: signalling a child of this test's launcher; SIGCONT follows.
                unsafe { libc::kill(grader as i32, libc::SIGSTOP) };
                std::thread::sleep(std::time::Duration::from_millis(150));
                // SAFETY: as above.
                unsafe { libc::kill(grader as i32, libc::SIGCONT) };
            }));
        },
    );
    freezer.expect("frozen").join().expect("freezer");
    let report = runlog::report(&run.records, false);
    assert!(
        run.outcome.success(),
        "{:?}\n{}",
        run.outcome.failure,
        runlog::table(&report)
    );
    assert_eq!(
        (report.cycles, report.successes),
        (1, 1),
        "{}",
        runlog::table(&report)
    );
    let log = |name: &str| std::fs::read_to_string(run.dir.path().join(format!("{name}.log")));
    assert!(
        log("simcell")
            .unwrap_or_default()
            .contains("I/O module stalled for 150 ms"),
        "the stall was not injected"
    );
    assert!(
        log("vacuum")
            .unwrap_or_default()
            .contains("answered again after"),
        "the vacuum driver did not log the stall it survived"
    );
}

#[test]
fn a_silent_io_module_is_the_safe_state_within_its_stall_budget() {
    let run = run_sim(
        "silent",
        "g",
        &[
            ("fault_io_stall_cycles", "[0]"),
            ("fault_io_stall_ms", "2000"),
        ],
        |_, _| {},
    );
    assert!(!run.outcome.success());
    let safe = run.safe_transition();
    assert!(
        safe.0.contains("ConnectionLost") && safe.0.contains("stall budget"),
        "{}",
        safe.0
    );
    // When the twin froze its module, from its own log.
    let twin = std::fs::read_to_string(run.dir.path().join("simcell.log")).expect("simcell.log");
    let at: u64 = twin
        .lines()
        .find_map(|l| l.split("stalled for 2000 ms at mono_ns ").nth(1))
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .expect("the twin logged the stall");
    let budget = softjig_shared::config::CellConfig::default()
        .io
        .stall_budget_ms as f64;
    let ms = (safe.1 - at) as f64 * 1e-6;
    assert!(
        ms <= budget + 100.0,
        "safe state {ms:.0} ms after the module fell silent (budget {budget} ms)"
    );
}

/// The twin's `mono_ns` of the fault it logged as `what ... at mono_ns N`.
fn twin_fault_at(run: &Run, what: &str) -> u64 {
    let twin = std::fs::read_to_string(run.dir.path().join("simcell.log")).expect("simcell.log");
    twin.lines()
        .filter(|l| l.contains(what))
        .find_map(|l| l.split(" at mono_ns ").nth(1))
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the twin logged no {what:?}"))
}

#[test]
fn a_protective_stop_mid_press_is_the_safe_state_within_100_ms_and_the_jig_never_jams() {
    let run = run_sim(
        "pstop",
        "g",
        &[("fault_protective_stop_cycles", "[0]")],
        |_, _| {},
    );
    assert!(!run.outcome.success());
    let safe = run.safe_transition();
    assert!(
        safe.0.contains("E-stop") && safe.0.contains("protective stop"),
        "{}",
        safe.0
    );
    let at = twin_fault_at(&run, "robot controller: protective stop");
    let ms = (safe.1 - at) as f64 * 1e-6;
    assert!(
        ms < 100.0,
        "safe state {ms:.1} ms after the protective stop"
    );
    assert!(
        !run.transitions().iter().any(|(_, s, _)| s == "Jam"),
        "the jig was jammed after the stop: {:?}",
        run.transitions()
    );
}

#[test]
fn a_lost_rtde_connection_or_a_killed_bridge_is_the_safe_state_at_once() {
    let run = run_sim(
        "rtdedrop",
        "g",
        &[("fault_rtde_drop_cycles", "[0]")],
        |_, _| {},
    );
    assert!(!run.outcome.success());
    let safe = run.safe_transition();
    assert!(
        safe.0.contains("connection lost") || safe.0.contains("robot"),
        "{}",
        safe.0
    );
    let at = twin_fault_at(&run, "RTDE connections dropped");
    let ms = (safe.1 - at) as f64 * 1e-6;
    assert!(ms < 100.0, "safe state {ms:.1} ms after the drop");

    let mut killed_at = 0;
    let run = run_sim("killrobot", "g", &[], |pids, run_dir| {
        wait_for_state(run_dir, "Press");
        killed_at = softjig_shared::time::monotonic_ns();
        // SAFETY: killing a child of this test's launcher.
        unsafe { libc::kill(pids["robot"] as i32, libc::SIGKILL) };
        // The launcher tears the run down once the cell is safe; on a loaded host that came
        // before the twin's controller had counted its 50 silent cycles (a CI run on
        // 2026-12-24). The launcher waits while this hook runs: the twin keeps cycling.
        let twin_log = run_dir
            .parent()
            .expect("the run's folder")
            .join("simcell.log");
        wait_until("the twin's control program stopped on its watchdog", || {
            std::fs::read_to_string(&twin_log)
                .is_ok_and(|t| t.contains("control program: WatchdogStop"))
        });
    });
    assert!(!run.outcome.success());
    let safe = run.safe_transition();
    assert!(safe.0.contains("robot"), "{}", safe.0);
    let ms = (safe.1 - killed_at) as f64 * 1e-6;
    assert!(ms < 500.0, "safe state {ms:.0} ms after the kill");
    // The twin's control program stopped the arm on its watchdog.
    let twin = std::fs::read_to_string(run.dir.path().join("simcell.log")).expect("simcell.log");
    assert!(
        twin.contains("control program: WatchdogStop"),
        "the twin's log: no watchdog stop"
    );
}

#[test]
fn a_bad_config_stops_the_launch_before_any_process_starts() {
    let dir = TempDir::new("badcfg");
    let text =
        std::fs::read_to_string(workspace_root().join("config/cell.toml")).expect("cell.toml");
    for (from, to, named) in [
        (
            "max_redrops = 2",
            "max_redrops = -1",
            ["cell.toml", "max_redrops"],
        ),
        (
            "contact_speed = 0.5",
            "contact_speed = 1.5",
            ["supervisor.contact_speed", "1.5"],
        ),
    ] {
        let bad = dir.write("cell.toml", &text.replace(from, to));
        let e = launch::preflight(
            &workspace_root().join("config/topologies/sim.toml"),
            Some(&bad),
        )
        .expect_err(to);
        assert!(named.iter().all(|n| e.contains(n)), "{to}: {e}");
    }
    // Through the command line (the last bad file, the speed): `cargo xtask sim` stops there,
    // with nothing started.
    let bad = dir.path().join("cell.toml");
    let xtask = bin_dir().join("xtask");
    let topo = softjig_tests::sim_topology_with_cell(&dir, &bad);
    let out = std::process::Command::new(&xtask)
        .args(["sim", "--no-build", "--topology"])
        .arg(&topo)
        .output()
        .expect("run xtask");
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(err.contains("supervisor.contact_speed"), "{err}");
    assert!(!stdout.contains("started"), "{stdout}");
}
