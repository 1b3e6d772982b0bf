//! Unit tests of the motion model and the loop, without IPC.

use crate::control::{self, LoopConfig, LoopIo, Poll};
use crate::limits::{Limits, Workspace};
use crate::motion::{Generator, Rejection};
use crate::offline::{self, State};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use softjig_shared::LoopCount;
use softjig_shared::convert::pose_to_isometry;
use softjig_shared::*;

const DT: f64 = 0.001;

fn limits() -> Limits {
    Limits {
        max_velocity: [0.5, 0.5, 0.5, 3.0, 3.0, 3.0],
        max_acceleration: [2.0, 2.0, 2.0, 12.0, 12.0, 12.0],
        max_jerk: [20.0, 20.0, 20.0, 120.0, 120.0, 120.0],
    }
}

fn workspace() -> Workspace {
    Workspace {
        min_m: [-1.0, -1.0, -0.5],
        max_m: [1.0, 1.0, 1.0],
    }
}

fn home() -> Isometry3<f64> {
    Isometry3::from_parts(
        Vector3::new(0.4, 0.0, 0.3).into(),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    )
}

fn move_to(id: u64, iso: &Isometry3<f64>) -> MotionCommand {
    MotionCommand {
        command_id: id,
        kind: MotionKind::MoveTo,
        segment: Segment::Transfer,
        target: convert::isometry_to_pose(iso, FrameId::World),
        gripper: GripperCommand::close(softjig_shared::Holding::Part),
        velocity_scale: 1.0,
    }
}

fn stop_cmd(id: u64) -> MotionCommand {
    MotionCommand {
        kind: MotionKind::Stop,
        ..move_to(id, &home())
    }
}

/// Runs until the motion ends; returns the six-DoF states of every cycle.
fn run_to_end(g: &mut Generator, max: usize) -> Vec<([f64; 6], [f64; 6], [f64; 6])> {
    let mut states = Vec::new();
    for _ in 0..max {
        g.step(0);
        states.push(g.dof_state());
        if !g.is_moving() {
            return states;
        }
    }
    panic!("motion did not end within {max} cycles");
}

/// Checks velocity and acceleration against the limits, and jerk by finite differences.
fn assert_within_limits(states: &[([f64; 6], [f64; 6], [f64; 6])], l: &Limits) {
    for (n, (_, v, a)) in states.iter().enumerate() {
        for k in 0..6 {
            assert!(
                v[k].abs() <= l.max_velocity[k] * (1.0 + 1e-9) + 1e-12,
                "cycle {n} dof {k}: v {}",
                v[k]
            );
            assert!(
                a[k].abs() <= l.max_acceleration[k] * (1.0 + 1e-9) + 1e-12,
                "cycle {n} dof {k}: a {}",
                a[k]
            );
        }
    }
}

fn assert_jerk_within(states: &[([f64; 6], [f64; 6], [f64; 6])], l: &Limits) {
    for w in states.windows(2) {
        for k in 0..6 {
            let jerk = (w[1].2[k] - w[0].2[k]) / DT;
            assert!(
                jerk.abs() <= l.max_jerk[k] * (1.0 + 1e-6) + 1e-9,
                "dof {k}: jerk {jerk}"
            );
        }
    }
}

#[test]
fn single_dof_rest_to_rest_durations_equal_the_analytic_optimum() {
    // (d, v, a, j, analytic T): the four regimes of the jerk-limited rest-to-rest profile.
    let vp = 1.0 * (-0.2 + (0.04_f64 + 2.0).sqrt()); // peak velocity when only a is reached
    let cases = [
        (1.0, 1.0, 2.0, 10.0, 1.0 / 1.0 + 1.0 / 2.0 + 2.0 / 10.0), // v and a reached
        (
            1.0,
            0.1,
            2.0,
            10.0,
            1.0 / 0.1 + 2.0 * (0.1_f64 / 10.0).sqrt(),
        ), // v reached, a not
        (1.0, 10.0, 2.0, 10.0, 2.0 * (vp / 2.0 + 2.0 / 10.0)),     // a reached, v not
        (1.0, 10.0, 10.0, 1.0, 4.0 * (1.0_f64 / 2.0).cbrt()),      // neither: pure jerk
    ];
    for (d, v, a, j, expected) in cases {
        let mut l = limits();
        l.max_velocity[0] = v;
        l.max_acceleration[0] = a;
        l.max_jerk[0] = j;
        let from = State {
            position: [0.0; 6],
            velocity: [0.0; 6],
            acceleration: [0.0; 6],
        };
        let mut to = from;
        to.position[0] = d;
        let p = offline::plan(&from, &to, &l, &Workspace::unbounded(), 0.01).expect("plan");
        assert!(
            (p.duration_s - expected).abs() < 1e-9,
            "d {d} v {v} a {a} j {j}: {} s, analytic {expected} s",
            p.duration_s
        );
        let last = p.samples.last().expect("samples");
        assert!((last.position[0] - d).abs() < 1e-12 && (last.t - p.duration_s).abs() < 1e-12);
    }
}

#[test]
fn every_sample_is_within_limits_and_the_target_is_reached_exactly() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let target = Isometry3::from_parts(
        Vector3::new(0.1, 0.25, 0.05).into(),
        home().rotation * UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.9, 1.2)),
    );
    g.command(&move_to(1, &target)).expect("valid");
    let states = run_to_end(&mut g, 20_000);
    assert_within_limits(&states, &limits());
    assert_jerk_within(&states, &limits());
    let reached = g.pose();
    assert!((reached.translation.vector - target.translation.vector).norm() < 1e-9);
    assert!(reached.rotation.angle_to(&target.rotation) < 1e-9);
    let status = g.status(&LoopCount::default(), 0);
    assert_eq!(
        (status.state, status.command_id, status.progress),
        (MotionState::Done, 1, 1.0)
    );
    assert_eq!(
        g.step(0).gripper.action,
        GripperAction::Close,
        "gripper applied at the target"
    );
    // Phase synchronisation: a straight line from rest.
    let start = home().translation.vector;
    let dir = (target.translation.vector - start).normalize();
    for (p, _, _) in &states {
        let off = Vector3::new(p[0], p[1], p[2]) - start;
        assert!(
            (off - dir * off.dot(&dir)).norm() < 1e-9,
            "left the straight line"
        );
    }
}

#[test]
fn a_rotation_takes_the_short_way() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let target = Isometry3::from_parts(
        home().translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 190f64.to_radians()) * home().rotation,
    );
    g.command(&move_to(2, &target)).expect("valid");
    let mut max_angle: f64 = 0.0;
    for _ in 0..20_000 {
        g.step(0);
        max_angle = max_angle.max(g.pose().rotation.angle_to(&home().rotation));
        if !g.is_moving() {
            break;
        }
    }
    assert!(g.pose().rotation.angle_to(&target.rotation) < 1e-9);
    assert!(
        (max_angle - 170f64.to_radians()).abs() < 1e-6,
        "turned {max_angle} rad"
    );
}

#[test]
fn retargeting_mid_motion_is_continuous() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let a = Isometry3::from_parts(Vector3::new(0.6, 0.3, 0.4).into(), home().rotation);
    let b = Isometry3::from_parts(
        Vector3::new(0.2, -0.3, 0.2).into(),
        home().rotation * UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 1.0)),
    );
    g.command(&move_to(1, &a)).expect("a");
    let mut setpoints = Vec::new();
    for _ in 0..400 {
        setpoints.push(g.step(0));
    }
    g.command(&move_to(2, &b)).expect("b");
    for _ in 0..20_000 {
        setpoints.push(g.step(0));
        if !g.is_moving() {
            break;
        }
    }
    let l = limits();
    for w in setpoints.windows(2) {
        let (p0, p1) = (pose_to_isometry(&w[0].tcp), pose_to_isometry(&w[1].tcp));
        let dp = (p1.translation.vector - p0.translation.vector).norm();
        assert!(
            dp <= l.max_velocity[0] * 3f64.sqrt() * DT + 1e-12,
            "position jump {dp}"
        );
        for k in 0..3 {
            let dv = (w[1].velocity[k] - w[0].velocity[k]).abs();
            assert!(
                dv <= l.max_acceleration[k] * DT * (1.0 + 1e-6) + 1e-12,
                "velocity jump {dv}"
            );
            let da = (w[1].acceleration[k] - w[0].acceleration[k]).abs();
            assert!(
                da <= l.max_jerk[k] * DT * (1.0 + 1e-6) + 1e-9,
                "acceleration jump {da}"
            );
        }
        // Angular velocity (world frame) is continuous too.
        let w0 = Vector3::new(w[0].velocity[3], w[0].velocity[4], w[0].velocity[5]);
        let w1 = Vector3::new(w[1].velocity[3], w[1].velocity[4], w[1].velocity[5]);
        assert!((w1 - w0).norm() <= l.max_acceleration[3] * 3f64.sqrt() * DT * 1.01 + 1e-9);
    }
    assert!(
        pose_to_isometry(&setpoints.last().expect("last").tcp)
            .rotation
            .angle_to(&b.rotation)
            < 1e-9
    );
}

#[test]
fn a_stop_from_full_speed_respects_jerk_and_acceleration_limits() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let far = Isometry3::from_parts(Vector3::new(-0.9, 0.0, 0.3).into(), home().rotation);
    g.command(&move_to(1, &far)).expect("far");
    let mut cruising = false;
    for _ in 0..5_000 {
        g.step(0);
        if (g.dof_state().1[0].abs() - 0.5).abs() < 1e-9 {
            cruising = true;
            break;
        }
    }
    assert!(cruising, "never reached full speed");
    g.command(&stop_cmd(2)).expect("stop");
    let states = run_to_end(&mut g, 5_000);
    assert_within_limits(&states, &limits());
    assert_jerk_within(&states, &limits());
    let (_, v, a) = g.dof_state();
    assert!(
        v.iter().chain(&a).all(|x| x.abs() < 1e-9),
        "not at rest: {v:?} {a:?}"
    );
    let status = g.status(&LoopCount::default(), 0);
    assert_eq!(status.state, MotionState::Failed);
    assert_eq!(status.reason.as_str(), "stop command");
}

#[test]
fn invalid_commands_are_rejected_without_moving() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let before = g.pose();
    let mut outside = move_to(1, &home());
    outside.target.position_m[2] = 2.5;
    let mut nan = move_to(2, &home());
    nan.target.position_m[0] = f64::NAN;
    let mut not_unit = move_to(3, &home());
    not_unit.target.orientation_wxyz = [0.5, 0.5, 0.0, 0.0];
    let mut scale = move_to(4, &home());
    scale.velocity_scale = 1.5;
    let mut frame = move_to(5, &home());
    frame.target.frame = FrameId::Jig;
    for (cmd, expect) in [
        (outside, "outside the workspace"),
        (nan, "non-finite"),
        (not_unit, "unit quaternion"),
        (scale, "velocity_scale"),
        (frame, "world frame"),
    ] {
        let err: Rejection = g.command(&cmd).expect_err("must be refused");
        assert!(err.to_string().contains(expect), "{err}");
        for _ in 0..10 {
            g.step(0);
        }
        assert!(!g.is_moving());
        assert_eq!(g.pose(), before, "a refused command moved the TCP");
        let status = g.status(&LoopCount::default(), 0);
        assert_eq!(
            (status.state, status.command_id),
            (MotionState::Failed, cmd.command_id)
        );
        assert!(status.reason.as_str().contains(expect), "{}", status.reason);
    }
}

#[test]
fn an_invalid_target_in_motion_brakes_within_limits() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    g.command(&move_to(
        1,
        &Isometry3::from_parts(Vector3::new(-0.5, 0.0, 0.3).into(), home().rotation),
    ))
    .expect("valid");
    for _ in 0..300 {
        g.step(0);
    }
    let mut bad = move_to(2, &home());
    bad.target.position_m[1] = 9.0;
    assert!(g.command(&bad).is_err());
    assert!(g.is_moving(), "must brake, not freeze");
    let states = run_to_end(&mut g, 5_000);
    assert_within_limits(&states, &limits());
    assert_eq!(
        g.status(&LoopCount::default(), 0).state,
        MotionState::Failed
    );
}

/// A fake I/O: one command at the first cycle, shutdown after `shutdown_at` cycles, and the
/// cycle `stall_at` held up for `stall` (a host that takes the CPU away).
struct FakeIo {
    cycle: u64,
    shutdown_at: u64,
    stall_at: u64,
    stall: std::time::Duration,
    command: Option<MotionCommand>,
    setpoints: Vec<RobotSetpoint>,
    statuses: Vec<MotionStatus>,
}

impl FakeIo {
    /// Shuts down at cycle `shutdown_at`, after `command` if any; nothing stalls.
    fn new(shutdown_at: u64, command: Option<MotionCommand>) -> Self {
        Self {
            cycle: 0,
            shutdown_at,
            stall_at: 0,
            stall: std::time::Duration::ZERO,
            command,
            setpoints: Vec::new(),
            statuses: Vec::new(),
        }
    }
}

impl LoopIo for FakeIo {
    fn poll(&mut self, g: &mut Generator, _now: u64) -> Poll {
        self.cycle += 1;
        if self.cycle == self.stall_at {
            std::thread::sleep(self.stall);
        }
        if let Some(cmd) = self.command.take() {
            g.command(&cmd).expect("valid");
        }
        if self.cycle >= self.shutdown_at {
            Poll::Shutdown
        } else {
            Poll::Continue
        }
    }
    fn publish_setpoint(&mut self, s: &RobotSetpoint) {
        self.setpoints.push(*s);
    }
    fn publish_status(&mut self, s: &MotionStatus) {
        self.statuses.push(*s);
    }
}

#[test]
fn the_loop_brakes_to_rest_on_shutdown_and_reports_status() {
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let target = Isometry3::from_parts(Vector3::new(-0.5, 0.0, 0.3).into(), home().rotation);
    let mut io = FakeIo::new(200, Some(move_to(7, &target)));
    let cfg = LoopConfig::from_rates(1000.0, 50.0);
    let report = control::run(&mut g, &mut io, &cfg, |_| {});
    assert!(!g.is_moving());
    assert_eq!(report.cycles as usize, io.setpoints.len());
    assert!(report.cycles > 200, "braked for some cycles after shutdown");
    let last = io.statuses.last().expect("final status");
    assert_eq!((last.command_id, last.state), (7, MotionState::Failed));
    assert_eq!(last.reason.as_str(), "shutdown");
    assert!(
        io.statuses.len() as u64 >= report.cycles / 20,
        "status at 50 Hz"
    );
    assert!(io.setpoints.windows(2).all(|w| w[1].seq == w[0].seq + 1));
}

#[test]
fn a_move_from_rest_along_a_tilted_axis_stays_on_that_axis() {
    // The press along C_f (here tilted 20° about x): the supervisor commands the TCP from 50 mm
    // above the cavity along its axis down onto it; the generator must keep the TCP on the line.
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians());
    let axis = tilt * Vector3::z();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI) * tilt;
    let at_depth = Isometry3::from_parts(Vector3::new(0.45, 0.0, 0.14).into(), down);
    let above = Isometry3::from_parts((at_depth.translation.vector + axis * 0.05).into(), down);
    let mut g = Generator::new(above, limits(), workspace(), DT).expect("generator");
    let press = MotionCommand {
        segment: Segment::Press,
        velocity_scale: 0.1,
        ..move_to(1, &at_depth)
    };
    g.command(&press).expect("press");
    let start = above.translation.vector;
    let mut travelled: f64 = 0.0;
    for _ in 0..20_000 {
        g.step(0);
        let off = g.pose().translation.vector - start;
        assert!((off - axis * off.dot(&axis)).norm() < 1e-9, "left the axis");
        assert!(g.pose().rotation.angle_to(&down) < 1e-9, "turned");
        travelled = travelled.max(-off.dot(&axis));
        if !g.is_moving() {
            break;
        }
    }
    assert!((travelled - 0.05).abs() < 1e-9, "pressed {travelled} m");
}

/// A sample period that would ask for gigabytes is an error naming the flag and the limit,
/// before anything is allocated; the largest allowed plan still plans.
#[test]
fn an_offline_plan_too_finely_sampled_is_refused_before_allocating() {
    let from = State {
        position: [0.0; 6],
        velocity: [0.0; 6],
        acceleration: [0.0; 6],
    };
    let mut to = from;
    to.position[0] = 0.1;
    let l = limits();
    let err =
        offline::plan(&from, &to, &l, &Workspace::unbounded(), 1e-9).expect_err("84 GB of samples");
    assert!(
        err.contains("--dt") && err.contains(&offline::MAX_SAMPLES.to_string()),
        "{err}"
    );
    let duration = offline::plan(&from, &to, &l, &Workspace::unbounded(), 0.01)
        .expect("plan")
        .duration_s;
    let finest = duration / (offline::MAX_SAMPLES as f64 - 2.0);
    let p =
        offline::plan(&from, &to, &l, &Workspace::unbounded(), finest).expect("the finest allowed");
    assert!(p.samples.len() <= offline::MAX_SAMPLES + 1);
}

/// The offline plan refuses a target outside the workspace, as the service does, naming the
/// axis and the config keys.
#[test]
fn an_offline_plan_outside_the_workspace_is_refused() {
    let from = State {
        position: [0.4, 0.0, 0.3, 0.0, 0.0, 0.0],
        velocity: [0.0; 6],
        acceleration: [0.0; 6],
    };
    let mut to = from;
    to.position[1] = 0.5;
    let box_ = Workspace {
        min_m: [0.1, -0.4, -0.05],
        max_m: [0.8, 0.4, 0.6],
    };
    let err = offline::plan(&from, &to, &limits(), &box_, 0.01).expect_err("y beyond 0.4 m");
    assert!(
        err.contains("y = 0.5000 m") && err.contains("workspace_max_mm"),
        "{err}"
    );
    to.position[1] = 0.3;
    let p = offline::plan(&from, &to, &limits(), &box_, 0.01).expect("inside");
    assert!(p.samples.iter().all(|s| {
        box_.violation(&[s.position[0], s.position[1], s.position[2]])
            .is_none()
    }));
}

/// From rz = 3 rad to rz = −3 rad is 0.28 rad the short way round, not 6 rad back: the offline
/// plan turns as the service does, and its samples are the rotation vectors along the way.
#[test]
fn an_offline_rotation_takes_the_short_way() {
    let from = State {
        position: [0.4, 0.0, 0.3, 0.0, 0.0, 3.0],
        velocity: [0.0; 6],
        acceleration: [0.0; 6],
    };
    let mut to = from;
    to.position[5] = -3.0;
    let p = offline::plan(&from, &to, &limits(), &Workspace::unbounded(), 0.001).expect("plan");
    let angle = |s: &offline::Sample| {
        let r = nalgebra::Vector3::new(s.position[3], s.position[4], s.position[5]);
        nalgebra::UnitQuaternion::from_scaled_axis(r)
    };
    let (first, last) = (p.samples.first().unwrap(), p.samples.last().unwrap());
    let turned = angle(first).angle_to(&angle(last));
    assert!(
        (turned - (std::f64::consts::TAU - 6.0)).abs() < 1e-9,
        "turned {turned} rad"
    );
    assert!(
        (last.position[5] + 3.0).abs() < 1e-9,
        "ends at rz {}",
        last.position[5]
    );
    // No sample is farther from the start than the end is.
    for s in &p.samples {
        assert!(angle(first).angle_to(&angle(s)) <= turned + 1e-9);
    }
}

#[test]
fn a_stall_misses_many_deadlines_in_one_late_cycle() {
    // 5 ms held up in one cycle: at least 5 deadlines missed, by that one cycle. Whatever else
    // the machine does only adds late cycles of at least one missed deadline each.
    let mut g = Generator::new(home(), limits(), workspace(), DT).expect("generator");
    let mut io = FakeIo {
        stall_at: 20,
        stall: std::time::Duration::from_millis(5),
        ..FakeIo::new(50, None)
    };
    let report = control::run(
        &mut g,
        &mut io,
        &LoopConfig::from_rates(1000.0, 50.0),
        |_| {},
    );
    assert!(report.late_cycles >= 1, "{report:?}");
    assert!(report.overruns >= report.late_cycles + 4, "{report:?}");
    let last = io.statuses.last().expect("final status");
    assert_eq!(last.control, report);
}

/// The re-simulation (`trajgen replay`) against the generator's own run, taped as a bag holds
/// it: setpoints and statuses stamped with their cycle's start, commands logged after the cycle
/// that took them (the recorder's delay).
mod replay {
    use super::*;
    use crate::replay::resimulate;
    use softjig_shared::bag::BagMessage;
    use softjig_shared::config::CellConfig;
    use softjig_shared::topics::{
        EStops, MotionCommands, MotionStatuses, RobotSetpoints, RobotStates, Topic,
    };

    /// `cycles` cycles of the generator with the cell's limits from `home`, each input taken
    /// at its cycle (`None`: an E-stop), as a bag.
    fn taped(inputs: &[(u64, Option<MotionCommand>)], cycles: u64) -> Vec<BagMessage> {
        let cell = CellConfig::default();
        let limits = Limits::from_config(&cell.motion);
        let ws = Workspace::from_config(&cell.motion);
        let status_every = (cell.motion.rate_hz / cell.motion.status_rate_hz) as u64;
        let start = RobotState {
            stamp_ns: 1,
            tcp: convert::isometry_to_pose(&home(), FrameId::World),
            gripper_width_m: 0.08,
            holding: Holding::Nothing,
        };
        let mut g = Generator::new(home(), limits, ws, 1.0 / cell.motion.rate_hz).unwrap();
        let mut bag = vec![BagMessage::of(RobotStates::INFO.name, 2, &start)];
        for k in 1..=cycles {
            let woke = 1_000_000 * k;
            for (at, input) in inputs {
                if *at == k {
                    // Published 0.3 ms before the cycle, logged 0.4 ms after it.
                    match input {
                        Some(c) => {
                            let _ = g.command(c);
                            bag.push(BagMessage::of(MotionCommands::INFO.name, woke + 400_000, c));
                        }
                        None => {
                            g.stop("E-stop engaged");
                            let e = EStop {
                                stamp_ns: woke - 300_000,
                                engaged: true,
                                source: Text::new("test"),
                            };
                            bag.push(BagMessage::of(EStops::INFO.name, woke + 400_000, &e));
                        }
                    }
                }
            }
            let sp = g.step(woke);
            bag.push(BagMessage::of(
                RobotSetpoints::INFO.name,
                woke + 100_000,
                &sp,
            ));
            if k % status_every == 0 {
                let s = g.status(
                    &LoopCount {
                        cycles: k,
                        overruns: k / 7,
                        late_cycles: k / 9,
                    },
                    woke,
                );
                bag.push(BagMessage::of(
                    MotionStatuses::INFO.name,
                    woke + 100_000,
                    &s,
                ));
            }
        }
        bag
    }

    fn there() -> Isometry3<f64> {
        Isometry3::translation(0.05, 0.03, -0.04) * home()
    }

    fn run() -> Vec<BagMessage> {
        taped(
            &[
                (100, Some(move_to(1, &there()))),
                // Re-targeted while moving, then an E-stop while moving back.
                (400, Some(move_to(2, &home()))),
                (650, None),
                (900, Some(move_to(3, &there()))),
            ],
            2500,
        )
    }

    #[test]
    fn a_taped_loop_re_simulates_bit_identical_with_each_input_at_its_cycle() {
        let bag = run();
        let c = resimulate(&CellConfig::default(), &bag).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        let cycles: Vec<u64> = c.inputs.iter().map(|t| t.cycle).collect();
        assert_eq!(cycles, [100, 400, 650, 900]);
        assert!(c.inputs.iter().all(|t| t.found));
        assert_eq!((c.setpoints_compared, c.setpoints_identical), (2500, 2500));
        assert_eq!((c.statuses_compared, c.statuses_identical), (125, 125));

        // A bag that ends between the last cycle's setpoint and its status: that status is
        // not compared, the rest still are.
        let seq = |m: &BagMessage| {
            (m.topic == RobotSetpoints::INFO.name)
                .then(|| m.value::<RobotSetpoint>().ok().map(|s| s.seq))
                .flatten()
        };
        let cut: Vec<BagMessage> = run().into_iter().filter(|m| seq(m) != Some(2500)).collect();
        let c = resimulate(&CellConfig::default(), &cut).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        assert_eq!(c.statuses_after_the_last_setpoint, 1);
        // One lost mid-run: its status is that cycle's, and compared.
        let gap: Vec<BagMessage> = run().into_iter().filter(|m| seq(m) != Some(1000)).collect();
        let c = resimulate(&CellConfig::default(), &gap).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        assert_eq!((c.statuses_compared, c.statuses_unplaced), (125, 0));
        // Two lost around a status: which cycle sent it is not known; counted, not compared.
        let gap: Vec<BagMessage> = run()
            .into_iter()
            .filter(|m| !matches!(seq(m), Some(1000 | 1001)))
            .collect();
        let c = resimulate(&CellConfig::default(), &gap).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        assert_eq!((c.statuses_compared, c.statuses_unplaced), (124, 1));
    }

    #[test]
    fn a_changed_limit_or_a_missing_start_is_named() {
        let mut cell = CellConfig::default();
        cell.motion.max_linear_jerk_mm_s3 *= 0.9;
        let c = resimulate(&cell, &run()).expect("re-simulates");
        assert!(!c.identical());
        assert!(
            c.differences
                .iter()
                .any(|d| d.topic == RobotSetpoints::INFO.name
                    && d.fields.iter().any(|f| f.starts_with("acceleration[0]: "))),
            "{:?}",
            c.differences
        );
        let no_start: Vec<BagMessage> = run()
            .into_iter()
            .filter(|m| m.topic != RobotStates::INFO.name)
            .collect();
        let e = resimulate(&CellConfig::default(), &no_start).unwrap_err();
        assert!(e.contains("no robot state"), "{e}");
        // A recorder that subscribed after the loop started took the state the loop read
        // later than the loop did: the start is still found, by the state's own stamp.
        let late_start: Vec<BagMessage> = run()
            .into_iter()
            .map(|mut m| {
                if m.topic == RobotStates::INFO.name {
                    m.log_ns += 5_000_000_000;
                }
                m
            })
            .collect();
        let c = resimulate(&CellConfig::default(), &late_start).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        let late: Vec<BagMessage> = run()
            .into_iter()
            .filter(|m| {
                m.topic != RobotSetpoints::INFO.name
                    || wire::read::<RobotSetpoint>(&m.data).is_ok_and(|s| s.seq > 10)
            })
            .collect();
        let e = resimulate(&CellConfig::default(), &late).unwrap_err();
        assert!(e.contains("start after cycle 1"), "{e}");
    }
}
