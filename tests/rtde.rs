//! The twin's RTDE server against a client no one here wrote: PyPI's `ur-rtde` 1.6.5
//! (`RTDEReceiveInterface`, in target/venv). It connects to port 30004 on loopback, sets up
//! its 58 default outputs at 500 Hz, and reads the TCP pose, the modes and the timestamp.

use softjig_simcell::rtde_server::RtdeServer;
use softjig_tests::workspace_root;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn ur_rtde_reads_the_twins_tcp_pose_over_rtde() {
    let server = RtdeServer::start(
        std::net::SocketAddr::from(([127, 0, 0, 1], softjig_ur::rtde::PORT)),
        (5, 15, 0, 0),
    )
    .expect("port 30004 on loopback (ur-rtde's fixed port) must be free for this test");
    let pose = [0.45, -0.05, 0.25, 3.0, 0.2, -0.1];
    server.update(|s| {
        s.tcp_pose = pose;
        s.timestamp_s = 123.25;
    });
    let python = workspace_root().join("target/venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `cargo xtask test`",
        python.display()
    );
    let script = r#"
import json, rtde_receive
r = rtde_receive.RTDEReceiveInterface("127.0.0.1")
out = {"pose": r.getActualTCPPose(), "robot_mode": r.getRobotMode(),
       "safety_mode": r.getSafetyMode(), "timestamp": r.getTimestamp()}
r.disconnect()
print(json.dumps(out))
"#;
    let mut child = Command::new(python)
        .args(["-c", script])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python");
    // ur-rtde blocks for ever on a silent server: bounded here.
    let t0 = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("ur-rtde did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().expect("output");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ur-rtde failed: {stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON from the script");
    let got: Vec<f64> = v["pose"]
        .as_array()
        .expect("pose")
        .iter()
        .filter_map(|x| x.as_f64())
        .collect();
    assert_eq!(got, pose, "the pose ur-rtde read");
    assert_eq!(v["robot_mode"], 7, "RUNNING");
    assert_eq!(v["safety_mode"], 1, "NORMAL");
    assert_eq!(v["timestamp"], 123.25);
}
