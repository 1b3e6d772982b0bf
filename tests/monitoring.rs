//! Monitoring end to end: `cargo xtask sim --record` records a whole sim run into one .rrd
//! through a `rerun` recorder on loopback, and the file is read back with the `rerun` CLI of
//! rerun-sdk 0.36.3 (installed into target/venv by `cargo xtask test`).

use softjig_shared::runlog::{self, Record};
use softjig_tests::{TempDir, bin_dir, free_port, rerun, unique_instance};
use std::process::Command;

#[test]
fn a_recorded_sim_run_holds_every_process_the_state_sequence_and_a_cloud() {
    let dir = TempDir::new("record");
    // The sim topology with its own Modbus port, so it can run beside other tests.
    let cell = softjig_tests::cell_config_with_port(&dir, free_port());
    let topology = softjig_tests::sim_topology_with_cell(&dir, &cell);
    let rrd = dir.path().join("run.rrd");
    let run_dir = dir.path().join("run");
    let xtask = bin_dir().join("xtask");
    let out = Command::new(&xtask)
        .args(["sim", "--no-build", "--parts", "g", "--topology"])
        .arg(&topology)
        .args(["--instance", &unique_instance("rec")])
        .arg("--record")
        .arg(&rrd)
        .arg("--run-dir")
        .arg(&run_dir)
        .arg("--log-dir")
        .arg(dir.path().join("logs"))
        .output()
        .expect("xtask sim");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("rerun recorder on 127.0.0.1:"), "{stdout}");
    assert!(
        !rrd.with_extension("rrd.part").exists(),
        "the stream was merged"
    );

    let (ok, text) = rerun(&["rrd", "verify"], &rrd);
    assert!(ok, "rerun rrd verify: {text}");
    let (ok, stats) = rerun(&["rrd", "stats"], &rrd);
    assert!(ok, "{stats}");
    // Entities from every process.
    for (process, entity) in [
        ("planner", "/world/jig/plan/"),
        ("trajgen", "/plots/trajgen/position"),
        ("vacuum", "/plots/vacuum/pressure"),
        ("grader", "/grader/grades"),
        ("supervisor", "/supervisor/state"),
        ("simcell", "/camera/cloud"),
        ("simcell", "/world/jig/truth/surface"),
    ] {
        assert!(
            stats.contains(entity),
            "no {entity} from {process} in:\n{stats}"
        );
    }
    // The supervisor's whole state sequence, as in its run log, and a point cloud.
    let (ok, print) = rerun(&["rrd", "print", "-vvv"], &rrd);
    assert!(ok);
    let logged: Vec<String> = print
        .split("cycle ")
        .skip(1)
        .filter_map(|s| {
            let head: String = s.chars().take(60).collect();
            let state = head
                .split(':')
                .next()?
                .split_whitespace()
                .last()?
                .to_string();
            state
                .chars()
                .all(|c| c.is_ascii_alphabetic())
                .then_some(state)
        })
        .collect();
    let (records, _) = runlog::read(&run_dir.join(runlog::FILE)).expect("run log");
    let states: Vec<String> = records
        .iter()
        .filter_map(|r| match r {
            Record::Transition { state, .. } => Some(state.clone()),
            _ => None,
        })
        .collect();
    let mut want = vec!["Startup".to_string(), "StatusRoundTrip".to_string()];
    want.extend(states);
    assert_eq!(logged, want, "the recording's states against the run log");
    assert!(want.contains(&"GradePlacement".to_string()));
    assert!(
        print.contains("/camera/cloud") && print.contains("Points3D"),
        "no point cloud"
    );
}
