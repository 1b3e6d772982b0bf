//! The trajgen process over iceoryx2: it waits for the robot's state, streams setpoints at its
//! rate, moves to a commanded target and reports `Done`, and stops cleanly on SIGINT.

use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::topics::{
    Heartbeats, MotionCommands, MotionStatuses, RobotSetpoints, RobotStates,
};
use softjig_shared::*;
use softjig_tests::{InstanceGuard, TempDir, sim_topology_file, spawn_service, unique_instance};
use std::time::{Duration, Instant};

/// Waits on `sub`'s listener until `done` accepts a sample, at most `limit`.
fn wait_for<T: topics::Topic>(
    sub: &Sub<T>,
    limit: Duration,
    mut done: impl FnMut(&T::Payload) -> bool,
) -> bool
where
    T::Payload: Copy + ZeroCopySend + Sized,
{
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("waitset");
    let _guard = waitset.attach_notification(sub.listener()).expect("attach");
    let start = Instant::now();
    while start.elapsed() < limit {
        while let Some(s) = sub.take().expect("receive") {
            if done(&s) {
                return true;
            }
        }
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                limit.saturating_sub(start.elapsed()),
            )
            .expect("wait");
        sub.clear_events();
    }
    false
}

#[test]
fn trajgen_streams_setpoints_reaches_the_target_and_stops_on_sigint() {
    let instance = unique_instance("tg");
    let _cleanup = InstanceGuard(instance.clone());
    let dir = TempDir::new("tgrrd");
    let rrd = dir.path().join("trajgen.rrd");
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let heartbeats = Sub::<Heartbeats>::open(&node).expect("heartbeats");
    let states = Pub::<RobotStates>::open(&node).expect("robot states");
    let commands = Pub::<MotionCommands>::open(&node).expect("commands");
    let setpoints = Sub::<RobotSetpoints>::open(&node).expect("setpoints");
    let statuses = Sub::<MotionStatuses>::open(&node).expect("statuses");

    let sink = format!("save:{}", rrd.display());
    let mut trajgen = spawn_service(
        "trajgen",
        &sim_topology_file(),
        &instance,
        &["--rerun".as_ref(), sink.as_ref()],
    );
    assert!(
        wait_for(&heartbeats, Duration::from_secs(20), |hb| hb.service
            == ServiceId::Trajgen),
        "no heartbeat from trajgen"
    );

    let start = Pose {
        frame: FrameId::World,
        position_m: [0.45, 0.0, 0.25],
        orientation_wxyz: [0.0, 1.0, 0.0, 0.0],
    };
    // The robot publishes its state continuously (a late subscriber gets iceoryx2's history
    // when the publisher next sends); here every 20 ms until trajgen streams.
    let mut first = None;
    let deadline = Instant::now() + Duration::from_secs(10);
    while first.is_none() && Instant::now() < deadline {
        states
            .send(RobotState {
                stamp_ns: time::monotonic_ns(),
                tcp: start,
                gripper_width_m: 0.08,
                holding: Holding::Nothing,
            })
            .expect("robot state");
        wait_for(&setpoints, Duration::from_millis(20), |s| {
            first = Some(*s);
            true
        });
    }
    assert_eq!(
        first.expect("setpoint").tcp.position_m,
        start.position_m,
        "first setpoint is where the robot is"
    );

    let mut target = start;
    target.position_m = [0.5, 0.05, 0.2];
    commands
        .send(MotionCommand {
            command_id: 42,
            kind: MotionKind::MoveTo,
            segment: Segment::Approach,
            target,
            gripper: GripperCommand::open(0.06),
            velocity_scale: 1.0,
        })
        .expect("command");
    assert!(
        wait_for(&statuses, Duration::from_secs(10), |s| s.command_id == 42
            && s.state == MotionState::Done),
        "no Done status for the command"
    );
    let mut last = None;
    while let Some(s) = setpoints.take().expect("receive") {
        last = Some(s);
    }
    let last = last.expect("setpoints after the motion");
    for k in 0..3 {
        assert!((last.tcp.position_m[k] - target.position_m[k]).abs() < 1e-9);
    }
    assert_eq!(last.gripper.action, GripperAction::Open);

    // SAFETY: signalling the child we started.
    unsafe { libc::kill(trajgen.0.id() as i32, libc::SIGINT) };
    let status = trajgen.0.wait().expect("trajgen exit");
    assert!(status.success(), "trajgen exited with {status}");
    // The rerun recording was flushed on shutdown: read back with rerun's own reader, it holds
    // the setpoint plots and the TCP, and the last position plotted is the target.
    let rrd = softjig_tests::rrd_contents(&rrd);
    let positions = softjig_tests::rrd_column(&rrd, "/plots/trajgen/position", "Scalars:scalars");
    assert!(positions.len() > 10, "{} position samples", positions.len());
    let last: Vec<f64> = positions
        .last()
        .and_then(|v| v.as_array())
        .map(|v| v.iter().filter_map(|x| x.as_f64()).collect())
        .unwrap_or_default();
    assert_eq!(last.len(), 3, "{positions:?}");
    for k in 0..3 {
        assert!(
            (last[k] - target.position_m[k]).abs() < 1e-6,
            "plotted {last:?}"
        );
    }
    for entity in [
        "/plots/trajgen/velocity",
        "/plots/trajgen/acceleration",
        "/world/robot/tcp",
    ] {
        assert!(
            rrd["entities"][entity]["rows"].as_u64().unwrap_or(0) > 0,
            "no {entity} in the recording"
        );
    }
    drop((heartbeats, states, commands, setpoints, statuses, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

#[test]
fn trajgen_brakes_when_the_supervisors_heartbeat_is_lost() {
    let instance = unique_instance("tghb");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Supervisor, false).expect("node");
    let beats = Pub::<Heartbeats>::open(&node).expect("heartbeats");
    let states = Pub::<RobotStates>::open(&node).expect("robot states");
    let commands = Pub::<MotionCommands>::open(&node).expect("commands");
    let setpoints = Sub::<RobotSetpoints>::open(&node).expect("setpoints");
    let statuses = Sub::<MotionStatuses>::open(&node).expect("statuses");
    let mut trajgen = spawn_service("trajgen", &sim_topology_file(), &instance, &[]);
    let start = Pose {
        frame: FrameId::World,
        position_m: [0.3, -0.3, 0.3],
        orientation_wxyz: [0.0, 1.0, 0.0, 0.0],
    };
    let mut seq = 0;
    // Play the robot and the supervisor every 20 ms until `done`.
    let mut play = |beating: bool, limit: Duration, done: &mut dyn FnMut() -> bool| {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            seq += 1;
            states
                .send(RobotState {
                    stamp_ns: time::monotonic_ns(),
                    tcp: start,
                    gripper_width_m: 0.08,
                    holding: Holding::Nothing,
                })
                .expect("robot state");
            if beating {
                beats
                    .send(Heartbeat {
                        service: ServiceId::Supervisor,
                        pid: std::process::id(),
                        seq,
                        stamp_ns: time::monotonic_ns(),
                        lifecycle: Lifecycle::Running,
                    })
                    .expect("heartbeat");
            }
            if done() {
                return true;
            }
            wait_for(&statuses, Duration::from_millis(20), |_| false);
        }
        false
    };
    assert!(
        play(true, Duration::from_secs(10), &mut || setpoints
            .take()
            .expect("receive")
            .is_some()),
        "trajgen never streamed"
    );
    let mut far = start;
    far.position_m = [0.7, 0.3, 0.5];
    commands
        .send(MotionCommand {
            command_id: 9,
            kind: MotionKind::MoveTo,
            segment: Segment::Transfer,
            target: far,
            gripper: GripperCommand::KEEP,
            velocity_scale: 0.2,
        })
        .expect("command");
    let mut moving = || {
        let mut m = false;
        while let Some(s) = statuses.take().expect("receive") {
            m |= s.command_id == 9 && s.state == MotionState::Moving && s.progress > 0.05;
        }
        m
    };
    assert!(
        play(true, Duration::from_secs(10), &mut moving),
        "the move did not start"
    );
    // The supervisor falls silent: within its heartbeat timeout (300 ms) plus the braking
    // time, the motion fails with the reason.
    let mut failed = None;
    let mut lost = || {
        while let Some(s) = statuses.take().expect("receive") {
            if s.command_id == 9 && s.state == MotionState::Failed {
                failed = Some(s);
            }
        }
        failed.is_some()
    };
    assert!(
        play(false, Duration::from_secs(5), &mut lost),
        "no Failed status after the heartbeat stopped"
    );
    let status = failed.expect("status");
    assert_eq!(status.reason.as_str(), "lost the supervisor's heartbeat");
    assert!(status.progress < 1.0, "braked before the target");

    // SAFETY: signalling the child we started.
    unsafe { libc::kill(trajgen.0.id() as i32, libc::SIGINT) };
    assert!(trajgen.0.wait().expect("exit").success());
    drop((beats, states, commands, setpoints, statuses, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

/// An offline command piped into a reader that stops at once (`| head`): the process ends
/// quietly (exit 0, or SIGPIPE as any Unix tool), never a panic on the broken pipe.
#[test]
fn an_offline_command_whose_reader_stops_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // At a 0.5 ms sample period the motion's JSON is far beyond a pipe's 64 KB.
    let mut child = std::process::Command::new(softjig_tests::bin_dir().join("trajgen"))
        .args([
            "plan",
            "--from",
            r#"{"position": [0.3, 0.0, 0.3, 0.0, 0.0, 0.0]}"#,
            "--to",
            r#"{"position": [0.6, 0.2, 0.3, 0.0, 0.0, 1.0]}"#,
            "--dt",
            "0.0005",
            "--json",
            "--topology",
        ])
        .arg(softjig_tests::sim_topology_file())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run trajgen plan");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
}

/// A sample period that would be gigabytes of samples is an error naming `--dt` and the limit
/// (it aborted allocating 84 GB).
#[test]
fn trajgen_plan_refuses_a_sample_period_that_would_take_gigabytes() {
    let out = std::process::Command::new(softjig_tests::bin_dir().join("trajgen"))
        .current_dir(softjig_tests::workspace_root())
        .args([
            "plan",
            "--from",
            r#"{"position": [0, 0, 0, 0, 0, 0]}"#,
            "--to",
            r#"{"position": [0.1, 0, 0, 0, 0, 0]}"#,
            "--dt",
            "1e-9",
            "--json",
        ])
        .output()
        .expect("run trajgen plan");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--dt 1e-9 s") && err.contains("100000"),
        "{err}"
    );
    // No samples: with --json, stdout holds the error alone.
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON error");
    assert!(
        doc["error"].as_str().unwrap().contains("--dt 1e-9 s"),
        "{doc}"
    );
    assert!(doc.get("samples").is_none(), "{doc}");
}

/// Runs `trajgen plan ARGS --json` from the repository root (its default topology's config).
fn offline(args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let out = std::process::Command::new(softjig_tests::bin_dir().join("trajgen"))
        .current_dir(softjig_tests::workspace_root())
        .arg("plan")
        .args(args)
        .args(["--dt", "0.05", "--json"])
        .output()
        .expect("run trajgen plan");
    let doc = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (
        out.status.code(),
        doc,
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// A plan's regrasp (jig frame, mm, wxyz) is a target as it stands: `--to-plan` places it in
/// the world by the config's [jig] position_mm (450, 0, 0 mm), and a pose in mm is a start.
/// An infeasible plan and a target outside the workspace are refused, exit 2, named.
#[test]
fn trajgen_plans_to_a_plans_regrasp_and_applies_the_workspace() {
    let dir = TempDir::new("trajgen-to-plan");
    let pose = r#"{"position_mm": [0, 0, 40], "quat_wxyz": [1, 0, 0, 0]}"#;
    // The TCP 60 mm above the apex, pointing down (turned π about x).
    let plan = format!(
        r#"{{"part": "g", "d_star_mm": 20, "spp": {pose}, "ddp": {pose}, "feasible": true,
            "regrasp": {{"tcp": {{"position_mm": [0, 0, 60], "quat_wxyz": [0, 1, 0, 0]}}, "width_mm": 12}}}}"#
    );
    let file = dir.path().join("g.json");
    std::fs::write(&file, plan).unwrap();
    let from = r#"{"position_mm": [400, 0, 300], "quat_wxyz": [0, 1, 0, 0]}"#;
    let (code, doc, err) = offline(&["--from", from, "--to-plan", file.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    let last = doc["samples"].as_array().unwrap().last().unwrap()["position"].clone();
    let p: Vec<f64> = serde_json::from_value(last).unwrap();
    let want = [0.45, 0.0, 0.06];
    assert!(
        p.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-9),
        "{p:?}"
    );
    // Start and target both point down: no turn on the way.
    let rz = (p[3].powi(2) + p[4].powi(2) + p[5].powi(2)).sqrt();
    assert!((rz - std::f64::consts::PI).abs() < 1e-9, "{p:?}");

    let infeasible = std::fs::read_to_string(&file)
        .unwrap()
        .replace(r#""feasible": true"#, r#""feasible": false, "reasons": [{"code": "no_free_grasp", "message": "no free grasp at 20.0 mm"}]"#);
    std::fs::write(&file, infeasible).unwrap();
    let (code, doc, err) = offline(&["--from", from, "--to-plan", file.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("infeasible (no free grasp at 20.0 mm)"),
        "{err}"
    );
    assert!(
        doc["error"].as_str().unwrap().contains("infeasible"),
        "{doc}"
    );

    let outside = r#"{"position_mm": [900, 0, 300], "quat_wxyz": [1, 0, 0, 0]}"#;
    let (code, _, err) = offline(&["--from", from, "--to", outside]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("x = 0.9000 m is outside the workspace"),
        "{err}"
    );
}
