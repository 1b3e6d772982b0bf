//! The machine against fake services: the paper's order, retries, failures and every
//! safe-state edge.

use super::*;
use softjig_shared::config::PickFrom;
use softjig_shared::config::RegraspAt;
use softjig_shared::{Grasp, GripperAction, Pose, StabilityTest, TableRest, TableRests};
use std::collections::VecDeque;

/// The services and the robot as the machine sees them, answering every command at once.
struct Fake {
    now: u64,
    cavity: VecDeque<GradeOutcome>,
    placement: VecDeque<GradeOutcome>,
    plan_ok: bool,
    /// The n-th motion command (from 0) fails, or never answers.
    motion_fails: Option<usize>,
    motion_silent: Option<usize>,
    /// A leak fault while the cavity is graded.
    leak: bool,
    /// What the control loop reports for each motion of 1000 cycles: deadlines missed, and
    /// the cycles that ran late.
    overruns_per_motion: u64,
    late_per_motion: u64,
    control: (u64, u64, u64),
    motions: usize,
    stops: usize,
    holding: Holding,
    /// Plan requests: the cycle they were sent in, the part, asked ahead.
    requests: Vec<(u32, String, bool)>,
    /// A planner that answers only once a cycle waits in `RequestPlan`.
    slow_planner: bool,
    pending: Vec<u64>,
    /// The camera as it really is (calibration sightings), the views it cannot see (from 0).
    camera: Isometry3<f64>,
    unseen: Vec<usize>,
    sightings: usize,
    last_tcp: Isometry3<f64>,
    /// Where the placement grade sees the part: this times the SPP (jig frame); its fit.
    placed: Isometry3<f64>,
    placement_fitness: f64,
    /// The state and the TCP of every close of the gripper, and of every opening.
    closes: Vec<(CellState, Isometry3<f64>)>,
    opens: Vec<(CellState, Isometry3<f64>)>,
    /// The plan's rests on the pick table, and where the grader finds the part there (world
    /// frame; which rest), or why not.
    table: TableRests,
    on_table: Result<(Isometry3<f64>, u32), String>,
    /// Sightings answered before `on_table`, first first (the feeder's earlier presentations).
    table_sightings: VecDeque<Result<(Isometry3<f64>, u32), String>>,
    /// Every event and command as a bag would hold them, in order (a µs apart).
    tape: Vec<softjig_shared::bag::BagMessage>,
    /// The records of the last run.
    records: Vec<Record>,
}

impl Fake {
    fn new() -> Self {
        Self {
            now: 0,
            cavity: VecDeque::new(),
            placement: VecDeque::new(),
            plan_ok: true,
            motion_fails: None,
            motion_silent: None,
            leak: false,
            overruns_per_motion: 0,
            late_per_motion: 0,
            control: (0, 0, 0),
            motions: 0,
            stops: 0,
            holding: Holding::Nothing,
            requests: Vec::new(),
            slow_planner: false,
            pending: Vec::new(),
            camera: CellConfig::default().camera_frame(),
            unseen: Vec::new(),
            sightings: 0,
            last_tcp: Isometry3::identity(),
            placed: Isometry3::identity(),
            placement_fitness: 0.9,
            closes: Vec::new(),
            opens: Vec::new(),
            table: TableRests::NONE,
            on_table: Err("no part on the table".into()),
            table_sightings: VecDeque::new(),
            tape: Vec::new(),
            records: Vec::new(),
        }
    }

    /// Appends `value` on `topic` to the tape, at the current time.
    fn taped<T: softjig_shared::wire::WireLayout>(&mut self, topic: &str, value: &T) {
        let t = 1_000_000_000 + self.now * 1_000_000 + self.tape.len() as u64 * 1_000;
        self.tape
            .push(softjig_shared::bag::BagMessage::of(topic, t, value));
    }

    fn tape_command(&mut self, c: &Command) {
        use softjig_shared::topics::*;
        match c {
            Command::Plan(r) => self.taped(PlanRequests::INFO.name, r),
            Command::Motion(m) => self.taped(MotionCommands::INFO.name, m),
            Command::Vacuum(v) => self.taped(VacuumCommands::INFO.name, v),
            Command::Grade(g) => self.taped(GradeRequests::INFO.name, g),
            // Stamped as the driver does, as it sends.
            Command::State(s) => {
                let t = 1_000_000_000 + self.now * 1_000_000 + self.tape.len() as u64 * 1_000;
                self.taped(
                    SupervisorStates::INFO.name,
                    &SupervisorState { stamp_ns: t, ..*s },
                )
            }
        }
    }

    fn tape_event(&mut self, e: &Event) {
        use softjig_shared::topics::*;
        match e {
            Event::Tick => {}
            Event::Plan(p) => self.taped(Plans::INFO.name, p),
            Event::Motion(m) => self.taped(MotionStatuses::INFO.name, m),
            Event::Robot(r) => self.taped(RobotStates::INFO.name, r),
            Event::Vacuum(v) => self.taped(VacuumStates::INFO.name, v),
            Event::Cavity(g) => self.taped(CavityGrades::INFO.name, g),
            Event::Placement(g) => self.taped(PlacementGrades::INFO.name, g),
            Event::Sighting(g) => self.taped(Sightings::INFO.name, g),
        }
    }

    fn plan(&self, request_id: u64) -> CavityPlan {
        let at = |z: f64| Pose {
            frame: FrameId::Jig,
            position_m: [0.0, 0.0, z],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        };
        CavityPlan {
            request_id,
            part: Text::new("a"),
            ok: self.plan_ok,
            reason: Text::new(if self.plan_ok { "" } else { "no stable pose" }),
            d_star_m: 0.02,
            lambda: 0.5,
            accepted_by: StabilityTest::Wrench,
            margin: 0.1,
            n_grasps: 5,
            drop_height_m: 0.04,
            cavity_frame: at(0.016),
            spp: at(0.03),
            ddp: at(0.07),
            regrasp: Grasp {
                tcp: Pose {
                    orientation_wxyz: [0.0, 1.0, 0.0, 0.0],
                    ..at(0.04)
                },
                width_m: 0.03,
            },
            table: self.table,
        }
    }

    fn vacuum(id: u64, phase: VacuumPhase, fault: VacuumFault) -> VacuumState {
        VacuumState {
            stamp_ns: 0,
            command_id: id,
            pressure_pa: -91_000.0,
            vacuum_valve: false,
            reset_valve: false,
            phase,
            jammed: phase == VacuumPhase::Jammed,
            fault,
            reason: Text::new(if fault == VacuumFault::None {
                ""
            } else {
                "leak"
            }),
            valve_reasserts: 0,
            stalls_survived: 0,
        }
    }

    /// Runs until the machine ends (or 10 000 events); returns the states entered.
    fn run(&mut self, cycle: &mut Cycle) -> Vec<CellState> {
        let (mut cmds, mut recs) = (Vec::new(), Vec::new());
        let mut states = Vec::new();
        cycle.start(self.now, &mut cmds, &mut recs);
        for _ in 0..10_000 {
            if cycle.ended().is_some() {
                break;
            }
            let mut events = Vec::new();
            let drained = std::mem::take(&mut cmds);
            for c in drained {
                self.tape_command(&c);
                match c {
                    Command::State(s) => states.push(s.state),
                    Command::Plan(r) => {
                        self.requests
                            .push((cycle.cycle(), r.part.to_string(), r.ahead));
                        if self.slow_planner {
                            self.pending.push(r.request_id);
                        } else {
                            events.push(Event::Plan(self.plan(r.request_id)));
                        }
                    }
                    Command::Motion(m) if m.kind == MotionKind::Stop => self.stops += 1,
                    Command::Motion(m) => {
                        let n = self.motions;
                        self.motions += 1;
                        if self.motion_silent == Some(n) {
                            continue;
                        }
                        let failed = self.motion_fails == Some(n);
                        self.control.0 += self.overruns_per_motion;
                        self.control.1 += self.late_per_motion;
                        self.control.2 += 1000;
                        events.push(Event::Motion(MotionStatus {
                            command_id: m.command_id,
                            state: if failed {
                                MotionState::Failed
                            } else {
                                MotionState::Done
                            },
                            progress: 1.0,
                            time_left_s: 0.0,
                            control: softjig_shared::LoopCount {
                                overruns: self.control.0,
                                late_cycles: self.control.1,
                                cycles: self.control.2,
                            },
                            reason: Text::new(if failed { "workspace" } else { "" }),
                            stamp_ns: 0,
                        }));
                        self.holding = match m.gripper.action {
                            GripperAction::Close => {
                                let on = if cycle.state == CellState::PickStamp {
                                    Holding::Stamp
                                } else {
                                    Holding::Part
                                };
                                // The bridge reports what the close was for.
                                assert_eq!(m.gripper.grasp, on, "a close names what it closes on");
                                on
                            }
                            GripperAction::Open => Holding::Nothing,
                            GripperAction::Keep => self.holding,
                        };
                        self.last_tcp = pose_to_isometry(&m.target);
                        match m.gripper.action {
                            GripperAction::Close => self.closes.push((cycle.state, self.last_tcp)),
                            GripperAction::Open => self.opens.push((cycle.state, self.last_tcp)),
                            GripperAction::Keep => {}
                        }
                        events.push(Event::Robot(RobotState {
                            stamp_ns: 0,
                            tcp: m.target,
                            gripper_width_m: 0.02,
                            holding: self.holding,
                        }));
                    }
                    Command::Vacuum(v) => events.push(Event::Vacuum(Self::vacuum(
                        v.command_id,
                        match v.action {
                            VacuumAction::Jam => VacuumPhase::Jammed,
                            _ => VacuumPhase::Vented,
                        },
                        VacuumFault::None,
                    ))),
                    Command::Grade(g) if g.kind == GradeKind::Cavity => {
                        if self.leak {
                            events.push(Event::Vacuum(Self::vacuum(
                                0,
                                VacuumPhase::Fault,
                                VacuumFault::Leak,
                            )));
                        }
                        let outcome = self.cavity.pop_front().unwrap_or(GradeOutcome::Pass);
                        events.push(Event::Cavity(CavityGrade {
                            request_id: g.request_id,
                            cloud_seq: 0,
                            outcome,
                            transformation: Pose::identity(FrameId::Jig),
                            fitness: 0.9,
                            inlier_rmse_m: 0.001,
                            correspondences: 100,
                            limit_m: 0.0044,
                            reason: Text::empty(),
                        }));
                    }
                    Command::Grade(g) if matches!(g.kind, GradeKind::Stamp | GradeKind::Jig) => {
                        let cell = CellConfig::default();
                        let n = self.sightings;
                        self.sightings += 1;
                        let (seen, outcome) = if g.kind == GradeKind::Stamp {
                            let apex = self.last_tcp * cell.stamp.tcp_to_apex();
                            let ok = !self.unseen.contains(&n);
                            (self.camera.inverse() * apex, ok)
                        } else {
                            let jig = Isometry3::translation(0.452, 0.001, 0.0);
                            (self.camera.inverse() * jig, true)
                        };
                        events.push(Event::Sighting(Sighting {
                            request_id: g.request_id,
                            cloud_seq: 0,
                            kind: g.kind,
                            outcome: if outcome {
                                GradeOutcome::Pass
                            } else {
                                GradeOutcome::Invalid
                            },
                            estimated: isometry_to_pose(&seen, FrameId::Camera),
                            rest: 0,
                            fitness: 0.9,
                            inlier_rmse_m: 0.0005,
                            points: 5000,
                            reason: Text::new(if outcome { "" } else { "3 points: out of view" }),
                        }));
                    }
                    Command::Grade(g) if g.kind == GradeKind::Part => {
                        let sighted = self.table_sightings.pop_front();
                        let (outcome, at, rest, reason) =
                            match sighted.as_ref().unwrap_or(&self.on_table) {
                                Ok((at, rest)) => (GradeOutcome::Pass, *at, *rest, String::new()),
                                Err(why) => (
                                    GradeOutcome::Invalid,
                                    pose_to_isometry(&g.expected),
                                    0,
                                    why.clone(),
                                ),
                            };
                        events.push(Event::Sighting(Sighting {
                            request_id: g.request_id,
                            cloud_seq: 0,
                            kind: g.kind,
                            outcome,
                            estimated: isometry_to_pose(&at, FrameId::World),
                            rest,
                            fitness: 0.9,
                            inlier_rmse_m: 0.0005,
                            points: 500,
                            reason: Text::new(&reason),
                        }));
                    }
                    Command::Grade(g) => {
                        let outcome = self.placement.pop_front().unwrap_or(GradeOutcome::Pass);
                        let p = self.plan(0);
                        events.push(Event::Placement(PlacementGrade {
                            request_id: g.request_id,
                            cloud_seq: 0,
                            outcome,
                            estimated: isometry_to_pose(
                                &(self.placed * pose_to_isometry(&p.spp)),
                                FrameId::Jig,
                            ),
                            planned: p.spp,
                            position_error_m: 0.001,
                            angle_error_rad: 0.01,
                            fitness: self.placement_fitness,
                            inlier_rmse_m: 0.001,
                            reason: Text::empty(),
                        }));
                    }
                }
            }
            if events.is_empty() {
                self.now += 100;
                events.push(Event::Tick);
                if cycle.state == CellState::RequestPlan {
                    for id in std::mem::take(&mut self.pending) {
                        events.push(Event::Plan(self.plan(id)));
                    }
                }
            }
            for e in events {
                self.tape_event(&e);
                cycle.on(&e, self.now, &mut cmds, &mut recs);
            }
        }
        self.records = recs;
        for c in &cmds {
            self.tape_command(c);
        }
        for c in cmds {
            match c {
                Command::State(s) => states.push(s.state),
                Command::Motion(m) if m.kind == MotionKind::Stop => self.stops += 1,
                _ => {}
            }
        }
        states
    }
}

use CellState::*;
const ONE_CYCLE: [CellState; 13] = [
    RequestPlan,
    ResetMembrane,
    PickStamp,
    Press,
    Jam,
    RetractStamp,
    GradeCavity,
    PickPart,
    MoveToDdp,
    Release,
    GradePlacement,
    Regrasp,
    HandOff,
];

fn machine(parts: &[&str]) -> Cycle {
    Cycle::new(
        &CellConfig::default(),
        parts.iter().map(|s| s.to_string()).collect(),
    )
}

#[test]
fn two_parts_run_the_papers_cycle_in_order() {
    let mut c = machine(&["a", "b"]);
    let states = Fake::new().run(&mut c);
    let mut want: Vec<CellState> = ONE_CYCLE.to_vec();
    want.push(Idle);
    want.extend(ONE_CYCLE);
    want.extend([Idle, Done]);
    assert_eq!(states, want);
    assert_eq!((c.successes, c.cycles_done), (2, 2));
    assert_eq!(c.ended(), Some(&(true, "every cycle ran".to_string())));
}

#[test]
fn the_next_parts_plans_are_requested_while_the_current_part_cycles() {
    let mut want: Vec<CellState> = Vec::new();
    for _ in 0..3 {
        want.extend(ONE_CYCLE);
        want.push(Idle);
    }
    want.push(Done);
    // Answered at once (kept until their cycle), or only once a cycle waits in
    // RequestPlan: the same cycles, each part planned once; with the lookahead of 2, b and
    // c are requested (ahead: one planner thread) while a cycles, without it each in its
    // own cycle.
    // A plan asked ahead that is not there when its cycle begins is asked again as urgent
    // (the same request: it runs behind the cell until then); the slow planner answers every
    // pending request once a cycle waits, so c's is there when its cycle begins.
    let early = vec![
        (0, "a".into(), false),
        (0, "b".into(), true),
        (0, "c".into(), true),
    ];
    let promoted = vec![
        (0, "a".into(), false),
        (0, "b".into(), true),
        (0, "c".into(), true),
        (1, "b".into(), false),
    ];
    let late = vec![
        (0, "a".into(), false),
        (1, "b".into(), false),
        (2, "c".into(), false),
    ];
    for (lookahead, slow, requests) in [
        (2, false, early),
        (2, true, promoted),
        (0, false, late.clone()),
        (0, true, late),
    ] {
        {
            let mut c = machine(&["a", "b", "c"]);
            c.cell.supervisor.plan_lookahead = lookahead;
            let mut f = Fake::new();
            f.slow_planner = slow;
            let states = f.run(&mut c);
            assert_eq!(states, want, "lookahead {lookahead}, slow planner: {slow}");
            assert_eq!(f.requests, requests, "lookahead {lookahead}, slow: {slow}");
            assert_eq!((c.successes, c.cycles_done), (3, 3));
        }
    }
}

#[test]
fn a_failed_cavity_is_reset_and_stamped_again_up_to_the_limit() {
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.cavity = [GradeOutcome::Fail].into();
    let states = f.run(&mut c);
    let resets = states.iter().filter(|s| **s == ResetMembrane).count();
    assert_eq!(resets, 2);
    assert_eq!(c.successes, 1);
    // Failing again after the last re-stamp (max 1) fails the cycle; the run goes on.
    let mut c = machine(&["a", "b"]);
    let mut f = Fake::new();
    f.cavity = [GradeOutcome::Fail, GradeOutcome::Invalid].into();
    let states = f.run(&mut c);
    assert_eq!((c.successes, c.cycles_done), (1, 2));
    assert!(!states.contains(&Safe));
    assert_eq!(c.ended().map(|e| e.0), Some(true));
}

#[test]
fn a_failed_placement_is_picked_where_it_lies_and_dropped_again() {
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.placement = [GradeOutcome::Fail, GradeOutcome::Fail].into();
    let states = f.run(&mut c);
    assert_eq!(states.iter().filter(|s| **s == PickPart).count(), 3);
    assert_eq!(c.successes, 1);
    // A part the grader cannot find is not picked again: the cycle fails.
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.placement = [GradeOutcome::Invalid].into();
    let states = f.run(&mut c);
    assert_eq!(states.iter().filter(|s| **s == PickPart).count(), 1);
    assert_eq!(c.successes, 0);
    // Nor is one the grader's fit barely holds (ICP from the SPP caught on a part lying far
    // off it): the fingers would close where it is not. The cycle fails saying why.
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.placement = [GradeOutcome::Fail].into();
    f.placement_fitness = 0.44;
    let states = f.run(&mut c);
    assert_eq!(states.iter().filter(|s| **s == PickPart).count(), 1);
    assert_eq!(c.successes, 0);
    assert!(
        f.records
            .iter()
            .any(|r| matches!(r, Record::Transition { state, reason, .. }
            if state == "Idle" && reason.contains("not picked again: the fit (fitness 0.44, \
                below supervisor.repick_min_fitness 0.60)"))),
        "{:?}",
        f.records
    );
}

#[test]
fn the_regrasp_grasps_the_part_where_the_placement_grade_saw_it() {
    // Seen 3 mm and 4° off its SPP (a passing placement).
    let placed = Isometry3::from_parts(
        nalgebra::Translation3::new(0.003, -0.001, 0.0),
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 4f64.to_radians()),
    );
    let regrasp_close = |at: RegraspAt| {
        let mut cell = CellConfig::default();
        cell.supervisor.regrasp_at = at;
        let mut c = Cycle::new(&cell, vec!["a".into()]);
        let mut f = Fake::new();
        f.placed = placed;
        f.run(&mut c);
        assert_eq!(c.successes, 1);
        let regrasps: Vec<_> = f.closes.iter().filter(|(s, _)| *s == Regrasp).collect();
        assert_eq!(regrasps.len(), 1, "{:?}", f.closes);
        regrasps[0].1
    };
    let (planned, seen) = (
        regrasp_close(RegraspAt::Plan),
        regrasp_close(RegraspAt::Seen),
    );
    // The planned grasp in the part's frame is kept: seen = W·placed·R where planned = W·R.
    let regrasp = pose_to_isometry(&Fake::new().plan(0).regrasp.tcp);
    let expected = planned * regrasp.inverse() * placed * regrasp;
    assert!(
        (seen.translation.vector - expected.translation.vector).norm() < 1e-9
            && seen.rotation.angle_to(&expected.rotation) < 1e-9,
        "{seen:?} vs {expected:?}"
    );
    assert!((seen.translation.vector - planned.translation.vector).norm() > 2e-3);
}

/// Two rests on the table: on its base, picked from above by the grasp `pick` (TCP in the part
/// frame); upside down, with no pick.
fn table_rests(pick: &Isometry3<f64>) -> TableRests {
    let mut t = TableRests::NONE;
    t.count = 2;
    t.rests[0] = TableRest {
        rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        tipping_rad: 1.0,
        pickable: true,
        pick: Grasp {
            tcp: isometry_to_pose(pick, FrameId::Part),
            width_m: 0.025,
        },
        reason: Text::empty(),
    };
    t.rests[1] = TableRest {
        rotation_wxyz: [0.0, 1.0, 0.0, 0.0],
        tipping_rad: 0.5,
        reason: Text::new("at the DDP the TCP would point 180° from straight down"),
        ..TableRest::NONE
    };
    t
}

#[test]
fn a_part_on_the_table_is_located_picked_with_its_rests_grasp_and_carried_so_to_the_ddp() {
    let mut cell = CellConfig::default();
    cell.supervisor.pick_from = PickFrom::Table;
    // The pick: from above, 12 mm over the part frame's origin, fingers along x.
    let pick = Isometry3::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 0.012),
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            std::f64::consts::PI,
        ),
    );
    // Found 7 mm off the station, turned 40° about the vertical.
    let found = Isometry3::from_parts(
        nalgebra::Translation3::new(0.457, 0.2, 0.0),
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 40f64.to_radians()),
    );
    let mut c = Cycle::new(&cell, vec!["a".into()]);
    let mut f = Fake::new();
    f.table = table_rests(&pick);
    f.on_table = Ok((found, 0));
    let states = f.run(&mut c);
    let mut want: Vec<CellState> = ONE_CYCLE.to_vec();
    let at = want.iter().position(|s| *s == PickPart).unwrap();
    want.insert(at, LocatePart);
    want.extend([Idle, Done]);
    assert_eq!(states, want);
    assert_eq!(c.successes, 1);
    let close = |state| {
        f.closes
            .iter()
            .find(|(s, _)| *s == state)
            .map(|(_, t)| *t)
            .unwrap_or_else(|| panic!("no close in {state:?}: {:?}", f.closes))
    };
    let near = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        (a.translation.vector - b.translation.vector).norm() < 1e-9
            && a.rotation.angle_to(&b.rotation) < 1e-9
    };
    let picked = close(PickPart);
    assert!(near(&picked, &(found * pick)), "{picked:?}");
    // Carried as picked: released with the TCP at the DDP (world) times the pick.
    let plan = f.plan(0);
    let ddp = Isometry3::translation(0.45, 0.0, 0.0) * pose_to_isometry(&plan.ddp);
    let released = f
        .opens
        .iter()
        .find(|(s, _)| *s == Release)
        .map(|(_, t)| *t)
        .expect("an opening at the release");
    assert!(near(&released, &(ddp * pick)), "{released:?}");
    // The regrasp is the plan's again.
    let regrasp = Isometry3::translation(0.45, 0.0, 0.0) * pose_to_isometry(&plan.regrasp.tcp);
    assert!(near(&close(Regrasp), &regrasp));
}

#[test]
fn a_part_lying_where_no_pick_takes_it_or_not_found_fails_its_cycle_saying_why() {
    let mut cell = CellConfig::default();
    cell.supervisor.pick_from = PickFrom::Table;
    cell.supervisor.max_refeeds = 0;
    for (on_table, says) in [
        (
            Ok((Isometry3::translation(0.45, 0.2, 0.01), 1)),
            "lies in its resting pose 1, which no pick takes to the DDP: at the DDP the TCP \
             would point 180° from straight down (turning a part over is not done)",
        ),
        (
            Err("nothing on the pick table within 48 mm of the station".to_string()),
            "the part was not found on the pick table: nothing on the pick table",
        ),
    ] {
        let mut c = Cycle::new(&cell, vec!["a".into(), "b".into()]);
        let mut f = Fake::new();
        f.table = table_rests(&Isometry3::identity());
        f.on_table = on_table;
        let states = f.run(&mut c);
        assert_eq!(states.iter().filter(|s| **s == PickPart).count(), 0);
        assert_eq!((c.successes, c.cycles_done), (0, 2), "the run goes on to b");
        assert!(!states.contains(&Safe));
        let said = f.records.iter().any(|r| {
            matches!(r, Record::Transition { state, reason, .. }
                if state == "Idle" && reason.contains(says))
        });
        assert!(said, "no transition says {says:?}: {:#?}", f.records);
    }
}

#[test]
fn the_feeder_presents_a_part_again_until_it_lies_where_a_pick_takes_it_or_the_refeeds_run_out() {
    let mut cell = CellConfig::default();
    cell.supervisor.pick_from = PickFrom::Table;
    cell.supervisor.max_refeeds = 2;
    let upside_down = Ok((Isometry3::translation(0.45, 0.2, 0.01), 1));
    let lost = Err("nothing on the pick table within 48 mm of the station".to_string());
    let found = Ok((Isometry3::translation(0.452, 0.2, 0.0), 0));
    // Upside down, then not found, then in the rest with a pick: two re-feeds, then the cycle.
    let mut c = Cycle::new(&cell, vec!["a".into()]);
    let mut f = Fake::new();
    f.table = table_rests(&Isometry3::identity());
    f.table_sightings = VecDeque::from([upside_down.clone(), lost.clone()]);
    f.on_table = found;
    let states = f.run(&mut c);
    let mut want: Vec<CellState> = ONE_CYCLE.to_vec();
    let at = want.iter().position(|s| *s == PickPart).unwrap();
    for s in [LocatePart, Refeed, LocatePart, Refeed, LocatePart]
        .into_iter()
        .rev()
    {
        want.insert(at, s);
    }
    want.extend([Idle, Done]);
    assert_eq!(states, want);
    assert_eq!(c.successes, 1);
    let reasons: Vec<&str> = f
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Transition { state, reason, .. } if state == "Refeed" => Some(reason.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(reasons.len(), 2, "{reasons:?}");
    assert!(reasons[0].starts_with("re-feed 1 of 2: part a lies in its resting pose 1"));
    assert!(reasons[1].starts_with("re-feed 2 of 2: the part was not found"));
    assert!(!reasons[1].contains("(after"), "{}", reasons[1]);
    // Never where a pick takes it: the cycle fails after the last re-feed, saying so, and the
    // run goes on.
    let mut c = Cycle::new(&cell, vec!["a".into(), "b".into()]);
    let mut f = Fake::new();
    f.table = table_rests(&Isometry3::identity());
    f.on_table = upside_down;
    let states = f.run(&mut c);
    assert_eq!(
        states.iter().filter(|s| **s == Refeed).count(),
        4,
        "two per cycle"
    );
    assert_eq!(states.iter().filter(|s| **s == PickPart).count(), 0);
    assert_eq!((c.successes, c.cycles_done), (0, 2));
    let failed = f.records.iter().any(|r| {
        matches!(r, Record::Cycle { success: false, reason, refeeds: 2, .. }
            if reason.contains("which no pick takes to the DDP") && reason.ends_with("(after 2 re-feeds)"))
    });
    assert!(failed, "{:#?}", f.records);
}

#[test]
fn a_failed_plan_ends_the_cycle_and_stop_ends_the_run() {
    let mut cell = CellConfig::default();
    let mut f = Fake::new();
    f.plan_ok = false;
    let mut c = Cycle::new(&cell, vec!["a".into(), "b".into()]);
    let states = f.run(&mut c);
    assert_eq!(states, vec![RequestPlan, Idle, RequestPlan, Idle, Done]);
    cell.supervisor.on_cycle_failure = OnCycleFailure::Stop;
    let mut c = Cycle::new(&cell, vec!["a".into(), "b".into()]);
    let states = f.run(&mut c);
    assert_eq!(states, vec![RequestPlan, Idle, Done]);
    assert_eq!(c.ended().map(|e| e.0), Some(false));
}

#[test]
fn motion_failures_timeouts_leaks_and_faults_lead_to_the_safe_state() {
    // A motion that fails.
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.motion_fails = Some(3);
    let states = f.run(&mut c);
    assert_eq!(states.last(), Some(&Safe));
    assert_eq!(f.stops, 1, "motion is stopped");
    let (ok, why) = c.ended().unwrap();
    assert!(!ok && why.contains("motion failed: workspace"), "{why}");
    // A motion that never ends: the timeout.
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.motion_silent = Some(5);
    f.run(&mut c);
    assert_eq!(c.state, Safe);
    assert!(c.ended().unwrap().1.contains("timed out"));
    assert!(f.now >= CellConfig::default().supervisor.motion_timeout_ms);
    // A tenth of a second's cycles late is tolerated, and so is one stall of 900 deadlines a
    // second (a host that took the CPU away); three tenths late is a flood (the limit is a
    // quarter), judged from the second motion on (each motion here is 1000 cycles, and the
    // first has no second of the loop's before it).
    for (overruns, late) in [(100, 100), (900, 1)] {
        let mut c = machine(&["a"]);
        let mut f = Fake::new();
        (f.overruns_per_motion, f.late_per_motion) = (overruns, late);
        f.run(&mut c);
        assert_eq!(
            c.successes, 1,
            "{overruns} deadlines missed in {late} late cycles"
        );
        let control = c.control_loop();
        assert_eq!(control.late_cycles * overruns, control.overruns * late);
        assert!((c.worst_motion_late() - late as f64 / 1000.0).abs() < 1e-12);
    }
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    (f.overruns_per_motion, f.late_per_motion) = (300, 300);
    f.run(&mut c);
    assert_eq!(c.state, Safe);
    let why = &c.ended().unwrap().1;
    assert!(
        why.contains("overrun flood: 300 of the control loop's last 1000 cycles ran late"),
        "{why}"
    );
    // A leak while jammed.
    let mut c = machine(&["a"]);
    let mut f = Fake::new();
    f.leak = true;
    f.run(&mut c);
    assert_eq!(c.state, Safe);
    assert!(c.ended().unwrap().1.contains("Leak"));
    // An outside fault (a lost heartbeat) at any time.
    let mut c = machine(&["a"]);
    let (mut cmds, mut recs) = (Vec::new(), Vec::new());
    c.start(0, &mut cmds, &mut recs);
    c.fault("lost the heartbeat of grader", 10, &mut cmds, &mut recs);
    assert_eq!(c.state, Safe);
    assert!(
        cmds.iter()
            .any(|c| matches!(c, Command::Motion(m) if m.kind == MotionKind::Stop))
    );
    assert!(
        recs.iter()
            .any(|r| matches!(r, Record::Cycle { success: false, .. }))
    );
    // Nothing moves it out of the safe state.
    let n = cmds.len();
    c.on(&Event::Tick, 1_000_000, &mut cmds, &mut recs);
    assert_eq!((c.state, cmds.len()), (Safe, n));
}

#[test]
fn a_calibration_shows_the_stamp_fits_the_camera_then_finds_the_jig() {
    let cell = CellConfig::default();
    let mut f = Fake::new();
    f.camera = nalgebra::Translation3::new(0.004, -0.003, 0.0)
        * cell.camera_frame()
        * nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.01, 0.0, 0.012));
    f.unseen = vec![3];
    let mut cycle = Cycle::calibrate(&cell, false).unwrap();
    let states = f.run(&mut cycle);
    assert_eq!(
        states,
        [
            ResetMembrane,
            PickStamp,
            ShowStamp,
            ReturnStamp,
            LocateJig,
            Done
        ]
    );
    assert_eq!(
        cycle.ended().map(|e| e.0),
        Some(true),
        "{:?}",
        cycle.ended()
    );
    let cal = cycle.calibration.as_ref().unwrap();
    let made = cal.result.as_ref().unwrap().as_ref().unwrap();
    assert!(
        made.camera_frame()
            .translation
            .vector
            .metric_distance(&f.camera.translation.vector)
            < 1e-9
    );
    assert!(made.camera_frame().rotation.angle_to(&f.camera.rotation) < 1e-9);
    assert!(
        (nalgebra::Vector3::from(made.jig_position_mm) - nalgebra::Vector3::new(452.0, 1.0, 0.0))
            .norm()
            < 1e-6
    );
    assert_eq!(made.views_made, 12);
    assert_eq!(made.views_used, 11, "the unseen view is skipped");
    assert!(
        made.views[3].note.contains("out of view"),
        "{:?}",
        made.views[3]
    );
    assert_eq!(f.holding, Holding::Nothing, "the stamp went back");

    // Too few views seen: a clear failure, nothing made.
    let mut f = Fake::new();
    f.unseen = (0..8).collect();
    let mut cycle = Cycle::calibrate(&cell, false).unwrap();
    let states = f.run(&mut cycle);
    assert_eq!(
        states,
        [ResetMembrane, PickStamp, ShowStamp, ReturnStamp, Done],
        "a refused fit ends it before the jig is looked for"
    );
    let (ok, why) = cycle.ended().unwrap();
    assert!(!ok);
    assert!(why.contains("too few good views: 4 of 12"), "{why}");
    // The one transition function says so: a calibration is not retried.
    for state in [PickStamp, ShowStamp, ReturnStamp, LocateJig] {
        for failed in [
            Outcome::CycleFailed("x".into()),
            Outcome::GradeFailed("x".into()),
        ] {
            assert_eq!(cycle.next_state(state, &failed), Done);
        }
    }
}

/// The re-simulation of a bag (`supervisor --mode replay`) against the machine's own run: the
/// tape of events and commands that the fake services produced, as a bag holds them.
mod replay {
    use super::*;
    use crate::replay::resimulate;
    use softjig_shared::topics::{MotionCommands, Plans, SupervisorStates, Topic};

    fn recorded() -> Vec<softjig_shared::bag::BagMessage> {
        let mut f = Fake::new();
        // A re-drop, so that a grade's answer decides what is sent next.
        f.placement = [GradeOutcome::Fail].into();
        let mut c = machine(&["a", "b"]);
        f.run(&mut c);
        assert_eq!(c.ended().map(|e| e.0), Some(true));
        f.tape
    }

    #[test]
    fn a_recorded_run_re_simulates_to_the_same_messages() {
        let bag = recorded();
        let c = resimulate(&CellConfig::default(), &bag).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        assert_eq!(c.parts, ["a", "b"]);
        let sent = bag
            .iter()
            .filter(|m| crate::replay::OUTPUTS.contains(&m.topic.as_str()))
            .count();
        assert_eq!((c.compared, c.identical), (sent, sent));
        assert!(sent > 40, "{sent}");
        // In any order of the file (a bag's chunks are per topic): sorted by log time.
        let mut shuffled = bag.clone();
        shuffled.reverse();
        assert!(
            resimulate(&CellConfig::default(), &shuffled)
                .unwrap()
                .identical()
        );
    }

    #[test]
    fn a_changed_input_or_config_is_named_where_it_changes_what_is_sent() {
        let mut bag = recorded();
        // The first plan's SPP 1 mm higher: the moves at the DDP differ, in their targets.
        let m = bag
            .iter_mut()
            .find(|m| m.topic == Plans::INFO.name)
            .expect("a plan");
        let mut plan: CavityPlan = softjig_shared::wire::read(&m.data).unwrap();
        plan.ddp.position_m[2] += 0.001;
        m.data.clear();
        softjig_shared::wire::encode_into(&plan, &mut m.data);
        let c = resimulate(&CellConfig::default(), &bag).expect("re-simulates");
        assert!(!c.identical());
        assert!(
            c.differences
                .iter()
                .all(|d| d.topic == MotionCommands::INFO.name
                    && d.fields
                        .iter()
                        .all(|f| f.starts_with("target.position_m[2]: "))),
            "{:?}",
            c.differences
        );

        // An E-stop the run did not have: the re-simulation enters the safe state there.
        let mut bag = recorded();
        let at = bag[bag.len() / 2].log_ns;
        let estop = softjig_shared::EStop {
            stamp_ns: at,
            engaged: true,
            source: Text::new("test"),
        };
        bag.push(softjig_shared::bag::BagMessage::of(
            softjig_shared::topics::EStops::INFO.name,
            at,
            &estop,
        ));
        let c = resimulate(&CellConfig::default(), &bag).expect("re-simulates");
        assert!(
            c.differences.iter().any(|d| d
                .fields
                .iter()
                .any(|f| f.starts_with("reason: ") && f.contains("E-stop engaged by test"))),
            "{:?}",
            c.differences
        );

        // A config that re-drops no more: the cycle ends where the bag's re-dropped.
        let mut cell = CellConfig::default();
        cell.supervisor.max_redrops = 0;
        let c = resimulate(&cell, &recorded()).expect("re-simulates");
        assert!(
            c.differences
                .iter()
                .any(|d| d.topic == SupervisorStates::INFO.name
                    && d.fields.iter().any(|f| f.starts_with("state: "))),
            "{:?}",
            c.differences
        );
    }

    #[test]
    fn a_bag_without_the_supervisors_states_is_refused() {
        let bag: Vec<_> = recorded()
            .into_iter()
            .filter(|m| m.topic != SupervisorStates::INFO.name)
            .collect();
        let e = resimulate(&CellConfig::default(), &bag).unwrap_err();
        assert!(e.contains("no state of the cycle"), "{e}");
        // Nor a bag of the round trip alone.
        let bag: Vec<_> = recorded()
            .into_iter()
            .filter(|m| m.topic == SupervisorStates::INFO.name)
            .take(1)
            .map(|mut m| {
                let s: SupervisorState = softjig_shared::wire::read(&m.data).unwrap();
                let s = SupervisorState {
                    state: CellState::StatusRoundTrip,
                    part: Text::empty(),
                    ..s
                };
                m.data.clear();
                softjig_shared::wire::encode_into(&s, &mut m.data);
                m
            })
            .collect();
        let e = resimulate(&CellConfig::default(), &bag).unwrap_err();
        assert!(e.contains("no state of the cycle"), "{e}");
        // Damaged bytes are an error naming the topic, not a value.
        let mut bag = recorded();
        let m = bag
            .iter_mut()
            .find(|m| m.topic == Plans::INFO.name)
            .unwrap();
        m.data.truncate(10);
        let e = resimulate(&CellConfig::default(), &bag).unwrap_err();
        assert!(e.contains(Plans::INFO.name), "{e}");
    }
}
