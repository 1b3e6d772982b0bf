//! The robot bridge (`robot`, a real process) against the twin's UR controller on loopback:
//! RTDE, the script interface, the Robotiq socket and the dashboard, each on a port the OS
//! picked, so these tests run beside each other and beside a sim.
//!
//! The twin's controller is stepped here at its 2 ms cycle by a thread of the test (the
//! clock of the simulated controller), exactly as simcell's robot thread steps it.

use softjig_shared::GripperCommand;
use softjig_shared::config::RobotConfig;
use softjig_shared::time::monotonic_ns;
use softjig_tests::robot::{Bridged, KEEP, Twin, within};
use softjig_tests::{TempDir, bin_dir, sim_topology_file};
use softjig_ur::program::ProgramState;
use std::time::{Duration, Instant};

fn robot_cli(args: &[&str], config: &std::path::Path) -> (bool, String, String) {
    let out = std::process::Command::new(bin_dir().join("robot"))
        .args(args)
        .arg("--topology")
        .arg(sim_topology_file())
        .arg("--config")
        .arg(config)
        .output()
        .expect("run robot");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn probe_and_dashboard_report_the_twins_controller() {
    let twin = Twin::start();
    let dir = TempDir::new("robot_probe");
    let config = twin.config(&dir);
    let (ok, out, err) = robot_cli(&["probe", "--json"], &config);
    assert!(ok, "robot probe failed: {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    assert_eq!(v["controller_version"], "5.15.0.0");
    assert_eq!(v["robot_mode_name"], "RUNNING");
    assert_eq!(v["safety_mode_name"], "NORMAL");
    let pose: Vec<f64> = v["tcp_pose_base"]
        .as_array()
        .expect("pose")
        .iter()
        .filter_map(|x| x.as_f64())
        .collect();
    let home = RobotConfig::default().home_position_mm;
    for i in 0..3 {
        assert!((pose[i] - home[i] * 1e-3).abs() < 1e-6, "{pose:?}");
    }
    assert_eq!(v["gripper"]["activation"], 0, "not activated by a probe");
    let (ok, out, err) = robot_cli(&["dashboard", "status"], &config);
    assert!(ok, "{err}");
    assert!(out.contains("Robotmode: RUNNING"), "{out}");
    assert!(out.contains("Safetystatus: NORMAL"), "{out}");
    // Unlocking a protective stop within 5 s of it is refused, as the controller does.
    twin.with(|c, _| c.panel().protective_stop());
    let (ok, out, _) = robot_cli(&["dashboard", "unlock-protective-stop"], &config);
    assert!(ok && out.contains("Cannot unlock"), "{out}");
    drop(twin);
    // A closed port: the error names the address.
    let (ok, _, err) = robot_cli(&["probe"], &config);
    assert!(!ok);
    assert!(err.contains("RTDE 127.0.0.1:"), "{err}");
}

#[test]
fn the_bridge_servos_the_twin_and_its_watchdog_stops_the_arm_when_the_bridge_dies() {
    let twin = Twin::start();
    let mut b = Bridged::start(&twin, "robot_servo");
    let home = RobotConfig::default().home_position_mm.map(|v| v * 1e-3);
    // A 50 mm move in x over 0.5 s at 1 kHz, as trajgen streams it.
    for i in 0..=500u64 {
        let s = i as f64 / 500.0;
        b.send(i, [home[0] + 0.05 * s, home[1], home[2]], KEEP);
        std::thread::sleep(Duration::from_millis(1));
    }
    within(Duration::from_secs(2), "the twin at the target", || {
        twin.with(|_, r| (r.tcp().translation.x - (home[0] + 0.05)).abs() < 1e-4)
    });
    within(Duration::from_secs(1), "the bridge reports it", || {
        b.latest_state()
            .is_some_and(|s| (s.tcp.position_m[0] - (home[0] + 0.05)).abs() < 2e-4)
    });
    // The gripper: closed on nothing, then opened to 50 mm.
    let close = GripperCommand::close(softjig_shared::Holding::Part);
    b.send(600, [home[0] + 0.05, home[1], home[2]], close);
    within(Duration::from_secs(3), "the fingers closed", || {
        b.latest_state().is_some_and(|s| {
            s.gripper_width_m < 1e-3 && s.holding == softjig_shared::Holding::Nothing
        })
    });
    let open = GripperCommand::open(0.05);
    b.send(601, [home[0] + 0.05, home[1], home[2]], open);
    within(Duration::from_secs(3), "the fingers at 50 mm", || {
        b.latest_state()
            .is_some_and(|s| (s.gripper_width_m - 0.05).abs() < 0.001)
    });
    // Moving again, the bridge is SIGKILLed: the program's watchdog stops the arm.
    for i in 0..200u64 {
        let s = i as f64 / 200.0;
        b.send(700 + i, [home[0] + 0.05 - 0.1 * s, home[1], home[2]], KEEP);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(twin.with(|c, _| c.speed()) > 0.01, "moving when killed");
    let _ = b.bridge.0.kill();
    let _ = b.bridge.0.wait();
    let stopped = within(Duration::from_millis(500), "the watchdog stop", || {
        twin.with(|c, _| c.program_state()) == ProgramState::WatchdogStopped
    });
    within(Duration::from_secs(1), "the arm at rest", || {
        twin.with(|c, _| c.speed()) < 1e-3
    });
    eprintln!("watchdog stop {stopped:?} after the kill");
    assert!(b.estop_now().is_none(), "a kill sends no E-stop itself");
}

#[test]
fn a_protective_stop_or_a_lost_controller_is_an_estop_at_once_and_motion_never_resumes() {
    let twin = Twin::start();
    let mut b = Bridged::start(&twin, "robot_stop");
    let t0 = monotonic_ns();
    twin.with(|c, _| c.panel().protective_stop());
    let e = b.next_estop("the E-stop");
    assert!(e.engaged);
    assert!(
        e.source.as_str().contains("protective stop"),
        "{:?}",
        e.source
    );
    let latency_ms = (e.stamp_ns.saturating_sub(t0)) as f64 * 1e-6;
    assert!(
        latency_ms < 100.0,
        "E-stop {latency_ms:.1} ms after the stop"
    );
    // A new setpoint after the stop moves nothing: the bridge sends no target once stopped,
    // and the program the stop halted does not run again by itself.
    let at = twin.with(|_, r| r.tcp().translation.vector);
    b.send(1, [at.x + 0.03, at.y, at.z], KEEP);
    std::thread::sleep(Duration::from_millis(300));
    let moved = twin.with(|_, r| (r.tcp().translation.vector - at).norm());
    assert!(moved < 1e-4, "moved {moved} m after a protective stop");
    assert!(
        b.bridge.0.try_wait().expect("wait").is_none(),
        "the bridge keeps reporting"
    );
    drop(b);

    // A dropped RTDE connection: an E-stop naming it, and the bridge exits non-zero.
    let twin = Twin::start();
    let mut b = Bridged::start(&twin, "robot_drop");
    twin.with(|c, _| c.rtde.drop_connections());
    let e = b.next_estop("the E-stop on a lost connection");
    assert!(
        e.source.as_str().contains("connection lost"),
        "{:?}",
        e.source
    );
    let status = {
        let t = Instant::now();
        loop {
            if let Some(s) = b.bridge.0.try_wait().expect("wait") {
                break s;
            }
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "the bridge did not exit"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    assert!(!status.success(), "{status}");
    drop(b);

    // A controller that goes silent: lost after robot.stale_periods periods.
    let twin = Twin::start();
    let b = Bridged::start(&twin, "robot_stall");
    let t0 = monotonic_ns();
    twin.with(|c, _| c.rtde.stall(Duration::from_secs(2)));
    let e = b.next_estop("the E-stop on a silent controller");
    assert!(
        e.source.as_str().contains("connection lost"),
        "{:?}",
        e.source
    );
    let after_ms = (e.stamp_ns.saturating_sub(t0)) as f64 * 1e-6;
    // The bridge's config: the file with the sim topology's overrides.
    let cell = softjig_shared::config::Topology::load(&sim_topology_file())
        .and_then(|t| t.load_cell(Some(&b.config)))
        .expect("the bridge's config");
    let budget = f64::from(cell.robot.stale_periods) / cell.robot.rtde_frequency_hz * 1e3;
    assert!(
        after_ms < budget + 50.0,
        "lost {after_ms:.1} ms after the stall (stale budget {budget} ms)"
    );
}
