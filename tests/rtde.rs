//! The twin's RTDE server against a client no one here wrote: PyPI's `ur-rtde` 1.6.5
//! (`RTDEReceiveInterface`, in target/venv), while softjig's robot bridge is connected to the
//! same controller. ur-rtde connects to port 30004 on loopback (its fixed port), sets up its
//! 58 default outputs at 500 Hz, and reads the TCP pose, the modes and the timestamp; the pose
//! equals what the bridge publishes on `softjig/robot/state`.

use softjig_tests::robot::{Bridged, Twin};
use softjig_tests::workspace_root;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn ur_rtde_reads_the_twins_tcp_pose_which_the_bridge_publishes() {
    let twin = Twin::start_with_rtde(std::net::SocketAddr::from((
        [127, 0, 0, 1],
        softjig_ur::rtde::PORT,
    )));
    let b = Bridged::start(&twin, "rtde_peer");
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
       "safety_mode": r.getSafetyMode(), "timestamp": r.getTimestamp(),
       "runtime_state": r.getRuntimeState()}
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
    assert_eq!(got.len(), 6, "{v}");
    assert_eq!(v["robot_mode"], 7, "RUNNING");
    assert_eq!(v["safety_mode"], 1, "NORMAL");
    assert_eq!(v["runtime_state"], 2, "PLAYING: softjig's program runs");
    assert!(v["timestamp"].as_f64().expect("timestamp") > 0.0);
    // The arm holds still (no setpoint): what the bridge publishes is the same pose. The base
    // is the world frame here ([robot] base_* are zero).
    let state = {
        let t = Instant::now();
        loop {
            if let Some(s) = b.latest_state() {
                break s;
            }
            assert!(t.elapsed() < Duration::from_secs(2), "no robot state");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    for i in 0..3 {
        assert!(
            (state.tcp.position_m[i] - got[i]).abs() < 1e-9,
            "the bridge's {:?} against ur-rtde's {got:?}",
            state.tcp.position_m
        );
    }
    let [w, x, y, z] = state.tcp.orientation_wxyz;
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let r =
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(got[3], got[4], got[5]));
    assert!(q.angle_to(&r) < 1e-9, "orientation {q:?} against {r:?}");
}
