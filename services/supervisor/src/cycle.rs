//! The regrasp cycle as one explicit state machine, without IPC: events in, commands and
//! records out. [`Cycle::next_state`] is the one transition function (drawn in ARCHITECTURE.md);
//! every state runs a short script of [`Step`]s built by [`Cycle::script`], each with a timeout.
//!
//! Per part: `RequestPlan → ResetMembrane → PickStamp → Press → Jam → RetractStamp → GradeCavity
//! → PickPart → MoveToDdp → Release → GradePlacement → Regrasp → HandOff → (next part)`.
//! Retries: a failed cavity grade resets and re-stamps (`max_restamps`); a failed placement
//! picks the part where the grader saw it and drops it again (`max_redrops`). A failed plan,
//! grade or pick ends the cycle with its reason (the run goes on or stops per
//! `on_cycle_failure`). A motion failure, a vacuum fault, a timeout of a motion or a vacuum
//! action, a lost heartbeat, an E-stop or an overrun flood is a **safe-state** condition:
//! motion stopped, the jig left as it is, the reason reported, the run ended.
//!
//! Geometry: the plan is in the jig frame (`jig.position_mm` in the world). The part is held
//! as the planned regrasp holds it, so TCP→part is `G = regrasp⁻¹·SPP` everywhere: at the pick
//! station (the part's frame at `pick_station_mm`, oriented as at its SPP), at the DDP and at
//! the regrasp.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::{CellConfig, OnCycleFailure};
use softjig_shared::convert::{isometry_to_pose, mm_to_m, pose_to_isometry, vec3};
use softjig_shared::runlog::Record;
use softjig_shared::{
    CavityGrade, CavityPlan, CellState, FrameId, GradeKind, GradeOutcome, GradeRequest,
    GripperAction, GripperCommand, Holding, MotionCommand, MotionKind, MotionState, MotionStatus,
    PlacementGrade, PlanRequest, RobotState, Segment, SupervisorState, Text, VacuumAction,
    VacuumCommand, VacuumFault, VacuumPhase, VacuumState,
};
use softjig_trajgen::moves::{self, MoveSpeeds, Waypoint};
use std::collections::VecDeque;

/// One step of a state's script.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Ask the planner.
    Plan,
    /// Move the TCP.
    Move(Waypoint),
    /// Wait until the gripper holds this (the robot's state).
    Hold(Holding),
    /// A vacuum action, done when the jig reaches its phase.
    Vacuum(VacuumAction),
    /// Grade the next camera frame.
    Grade(GradeKind),
    /// Let the dropped part come to rest, ms.
    Dwell(u64),
}

/// What the supervisor sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// To the planner.
    Plan(PlanRequest),
    /// To the trajectory generator.
    Motion(MotionCommand),
    /// To the vacuum driver.
    Vacuum(VacuumCommand),
    /// To the grader.
    Grade(GradeRequest),
    /// The state entered, for `softjig/supervisor/state` (the driver stamps the time).
    State(SupervisorState),
}

/// A jerk-limited stop of whatever motion runs.
pub fn stop_command(command_id: u64) -> MotionCommand {
    MotionCommand {
        command_id,
        kind: MotionKind::Stop,
        segment: Segment::Transfer,
        target: isometry_to_pose(&Isometry3::identity(), FrameId::World),
        gripper: GripperCommand {
            action: GripperAction::Keep,
            width_m: 0.0,
        },
        velocity_scale: 1.0,
    }
}

/// An input of the machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Time passes (timeouts and dwells), ms since the run started.
    Tick,
    /// The planner answered.
    Plan(CavityPlan),
    /// The trajectory generator's status.
    Motion(MotionStatus),
    /// The robot's measured state.
    Robot(RobotState),
    /// The vacuum driver's state.
    Vacuum(VacuumState),
    /// A cavity grade.
    Cavity(CavityGrade),
    /// A placement grade.
    Placement(PlacementGrade),
}

/// What a state's script ended with.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every step done (a grade passed).
    Done,
    /// A grade failed (measured out of limits, or not measurable).
    GradeFailed(String),
    /// The cycle cannot go on; the next part may.
    CycleFailed(String),
    /// Safe state.
    Unsafe(String),
}

/// What the waiting step expects.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Wait {
    Nothing,
    Plan(u64),
    Motion(u64),
    Hold(Holding),
    Vacuum(u64, VacuumAction),
    Grade(u64, GradeKind),
    Until(u64),
}

/// A next part's plan, requested while the current part cycles.
#[derive(Debug, Clone, Copy)]
struct NextPlan {
    /// The cycle it is for.
    index: usize,
    request_id: u64,
    /// The answer, once it came.
    plan: Option<CavityPlan>,
}

/// The supervisor's cycle over a list of parts.
#[derive(Debug)]
pub struct Cycle {
    cell: CellConfig,
    parts: Vec<String>,
    index: usize,
    /// The state now.
    pub state: CellState,
    script: VecDeque<Step>,
    wait: Wait,
    deadline_ms: u64,
    step_start_ms: u64,
    now_ms: u64,
    next_id: u64,
    plan: Option<CavityPlan>,
    /// Plans requested for the next cycles (`supervisor.plan_lookahead`), in cycle order.
    ahead: VecDeque<NextPlan>,
    /// The part's pose (jig frame) where the grader last saw it, for a re-pick.
    seen: Option<Isometry3<f64>>,
    restamps: u32,
    redrops: u32,
    cycle_start_ms: u64,
    cavity_rmse_mm: Option<f64>,
    placement: Option<(f64, f64)>,
    overruns_at_start: u64,
    last_overruns: u64,
    robot: Option<RobotState>,
    /// Cycles that succeeded.
    pub successes: u32,
    /// Cycles that ended, successful or not.
    pub cycles_done: u32,
    ended: Option<(bool, String)>,
}

fn ms(v: u64) -> f64 {
    v as f64 * 1e-3
}

impl Cycle {
    /// A run over `parts` (cycle `i` is `parts[i]`), starting in `Idle`.
    pub fn new(cell: &CellConfig, parts: Vec<String>) -> Self {
        Self {
            cell: cell.clone(),
            parts,
            index: 0,
            state: CellState::Idle,
            script: VecDeque::new(),
            wait: Wait::Nothing,
            deadline_ms: u64::MAX,
            step_start_ms: 0,
            now_ms: 0,
            next_id: 1,
            plan: None,
            ahead: VecDeque::new(),
            seen: None,
            restamps: 0,
            redrops: 0,
            cycle_start_ms: 0,
            cavity_rmse_mm: None,
            placement: None,
            overruns_at_start: 0,
            last_overruns: 0,
            robot: None,
            successes: 0,
            cycles_done: 0,
            ended: None,
        }
    }

    /// The cycle number (from 0).
    pub fn cycle(&self) -> u32 {
        self.index as u32
    }

    /// The current part.
    pub fn part(&self) -> &str {
        self.parts.get(self.index).map_or("", String::as_str)
    }

    /// Retries in this cycle.
    pub fn attempt(&self) -> u32 {
        self.restamps + self.redrops
    }

    /// `Some((ok, reason))` once the run is over (`Done` or `Safe`).
    pub fn ended(&self) -> Option<&(bool, String)> {
        self.ended.as_ref()
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// A grade's record; `errors` (position mm, angle deg) for a measured placement.
    fn grade_record(
        &self,
        what: &str,
        outcome: GradeOutcome,
        inlier_rmse_m: f64,
        fitness: f64,
        errors: Option<(f64, f64)>,
        reason: &Text<120>,
    ) -> Record {
        Record::Grade {
            t_s: ms(self.now_ms),
            cycle: self.cycle(),
            part: self.part().to_string(),
            what: what.into(),
            outcome: format!("{outcome:?}"),
            inlier_rmse_mm: inlier_rmse_m * 1e3,
            fitness,
            position_error_mm: errors.map(|e| e.0),
            angle_error_deg: errors.map(|e| e.1),
            reason: reason.to_string(),
        }
    }

    fn record_transition(&self, reason: &str) -> Record {
        Record::Transition {
            t_s: ms(self.now_ms),
            mono_ns: 0, // stamped by the driver when written
            cycle: self.cycle(),
            part: self.part().to_string(),
            state: format!("{:?}", self.state),
            attempt: self.attempt(),
            reason: reason.to_string(),
        }
    }

    /// Starts the run: the first cycle's first state.
    pub fn start(&mut self, now_ms: u64, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        self.now_ms = now_ms;
        if self.parts.is_empty() {
            self.enter(CellState::Done, "no parts to run", cmds, recs);
        } else {
            self.begin_cycle(cmds, recs);
        }
    }

    fn begin_cycle(&mut self, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        self.plan = None;
        self.seen = None;
        self.restamps = 0;
        self.redrops = 0;
        self.cavity_rmse_mm = None;
        self.placement = None;
        self.cycle_start_ms = self.now_ms;
        let why = format!(
            "cycle {} of {}: part {}",
            self.index + 1,
            self.parts.len(),
            self.part()
        );
        self.enter(CellState::RequestPlan, &why, cmds, recs);
    }

    /// The one transition function: where `outcome` in `state` leads.
    pub fn next_state(&self, state: CellState, outcome: &Outcome) -> CellState {
        use CellState::*;
        let sv = &self.cell.supervisor;
        match (state, outcome) {
            (_, Outcome::Unsafe(_)) => Safe,
            (_, Outcome::CycleFailed(_)) => Idle,
            (GradeCavity, Outcome::GradeFailed(_)) if self.restamps < sv.max_restamps => {
                ResetMembrane
            }
            (GradePlacement, Outcome::GradeFailed(_))
                if self.redrops < sv.max_redrops && self.seen.is_some() =>
            {
                PickPart
            }
            (_, Outcome::GradeFailed(_)) => Idle,
            (RequestPlan, Outcome::Done) => ResetMembrane,
            (ResetMembrane, Outcome::Done) => PickStamp,
            (PickStamp, Outcome::Done) => Press,
            (Press, Outcome::Done) => Jam,
            (Jam, Outcome::Done) => RetractStamp,
            (RetractStamp, Outcome::Done) => GradeCavity,
            (GradeCavity, Outcome::Done) => PickPart,
            (PickPart, Outcome::Done) => MoveToDdp,
            (MoveToDdp, Outcome::Done) => Release,
            (Release, Outcome::Done) => GradePlacement,
            (GradePlacement, Outcome::Done) => Regrasp,
            (Regrasp, Outcome::Done) => HandOff,
            (HandOff, Outcome::Done) => Idle,
            (Startup | StatusRoundTrip | Idle | Done | Safe, Outcome::Done) => state,
        }
    }

    /// Feeds one event; commands to send and records to log are appended.
    pub fn on(&mut self, ev: &Event, now_ms: u64, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        self.now_ms = now_ms;
        if self.ended.is_some() {
            return;
        }
        if let Event::Robot(r) = ev {
            self.robot = Some(*r);
        }
        if let Event::Motion(m) = ev {
            self.last_overruns = self.last_overruns.max(m.overruns);
        }
        let outcome = match (self.wait, ev) {
            (Wait::Plan(id), Event::Plan(p)) if p.request_id == id => {
                self.accept_plan(p, cmds, recs)
            }
            // A next part's plan, early: kept for its cycle.
            (_, Event::Plan(p)) => {
                if let Some(next) = self.ahead.iter_mut().find(|n| n.request_id == p.request_id) {
                    next.plan = Some(*p);
                }
                return;
            }
            (Wait::Motion(id), Event::Motion(s)) if s.command_id == id => {
                let late = s.overruns.saturating_sub(self.overruns_at_start);
                let cycles = (now_ms.saturating_sub(self.step_start_ms)) as f64
                    * self.cell.motion.rate_hz
                    * 1e-3;
                if late > 250 && late as f64 > self.cell.supervisor.max_overrun_fraction * cycles {
                    Some(Outcome::Unsafe(format!(
                        "overrun flood: {late} of {cycles:.0} control cycles missed their deadline in one motion"
                    )))
                } else {
                    match s.state {
                        MotionState::Failed => {
                            Some(Outcome::Unsafe(format!("motion failed: {}", s.reason)))
                        }
                        MotionState::Done => None,
                        _ => return,
                    }
                }
            }
            (Wait::Hold(want), Event::Robot(r)) => match want {
                _ if r.holding == want => None,
                // Closed all the way without holding anything.
                _ if r.gripper_width_m >= 1e-3 => return,
                Holding::Part => Some(Outcome::CycleFailed("the gripper closed on nothing".into())),
                _ => Some(Outcome::Unsafe(format!(
                    "the gripper closed on nothing, expecting {want:?}"
                ))),
            },
            // A fault in any state (a failed jam, a leak while jammed) is unsafe.
            (_, Event::Vacuum(v))
                if v.phase == VacuumPhase::Fault || v.fault != VacuumFault::None =>
            {
                Some(Outcome::Unsafe(format!(
                    "vacuum fault {:?}: {}",
                    v.fault, v.reason
                )))
            }
            (Wait::Vacuum(id, action), Event::Vacuum(v)) if v.command_id == id => {
                match (action, v.phase) {
                    (VacuumAction::Jam, VacuumPhase::Jammed) if v.jammed => None,
                    (VacuumAction::Reset | VacuumAction::Release, VacuumPhase::Vented) => None,
                    _ => return,
                }
            }
            (Wait::Grade(id, GradeKind::Cavity), Event::Cavity(g)) if g.request_id == id => {
                recs.push(self.grade_record(
                    "cavity",
                    g.outcome,
                    g.inlier_rmse_m,
                    g.fitness,
                    None,
                    &g.reason,
                ));
                if g.outcome != GradeOutcome::Invalid {
                    self.cavity_rmse_mm = Some(g.inlier_rmse_m * 1e3);
                }
                match g.outcome {
                    GradeOutcome::Pass => None,
                    _ => Some(Outcome::GradeFailed(format!(
                        "cavity {:?}: {}",
                        g.outcome, g.reason
                    ))),
                }
            }
            (Wait::Grade(id, GradeKind::Placement), Event::Placement(g)) if g.request_id == id => {
                let measured = g.outcome != GradeOutcome::Invalid;
                let errors =
                    measured.then_some((g.position_error_m * 1e3, g.angle_error_rad.to_degrees()));
                recs.push(self.grade_record(
                    "placement",
                    g.outcome,
                    g.inlier_rmse_m,
                    g.fitness,
                    errors,
                    &g.reason,
                ));
                // Picked again only where the robot can reach it: on the jig.
                let ring = self.cell.jig.ring_radius_mm * 1e-3;
                self.seen = Some(pose_to_isometry(&g.estimated))
                    .filter(|p| measured && p.translation.vector.xy().norm() <= ring);
                if measured {
                    self.placement = errors;
                }
                match g.outcome {
                    GradeOutcome::Pass => None,
                    _ => Some(Outcome::GradeFailed(format!(
                        "placement {:?}: {}",
                        g.outcome, g.reason
                    ))),
                }
            }
            (_, Event::Tick) => {
                if let Wait::Until(t) = self.wait
                    && now_ms >= t
                {
                    None
                } else if now_ms > self.deadline_ms {
                    let what = format!("{:?} timed out waiting for {:?}", self.state, self.wait);
                    Some(match self.wait {
                        Wait::Motion(_) | Wait::Vacuum(..) | Wait::Hold(_) => Outcome::Unsafe(what),
                        _ => Outcome::CycleFailed(what),
                    })
                } else {
                    return;
                }
            }
            _ => return,
        };
        match outcome {
            None => self.advance(cmds, recs),
            Some(o) => self.finish_state(o, cmds, recs),
        }
    }

    /// The cycle's plan has come: recorded, checked, kept; and the next parts' plans are
    /// requested (`supervisor.plan_lookahead`), so that the planner works while this part
    /// cycles.
    fn accept_plan(
        &mut self,
        p: &CavityPlan,
        cmds: &mut Vec<Command>,
        recs: &mut Vec<Record>,
    ) -> Option<Outcome> {
        recs.push(Record::Plan {
            t_s: ms(self.now_ms),
            cycle: self.cycle(),
            part: self.part().to_string(),
            ok: p.ok,
            d_star_mm: p.d_star_m * 1e3,
            drop_height_mm: p.drop_height_m * 1e3,
            margin: p.margin,
            n_grasps: p.n_grasps,
            reason: p.reason.to_string(),
        });
        if !p.ok {
            return Some(Outcome::CycleFailed(format!("no plan: {}", p.reason)));
        }
        if p.regrasp.width_m <= 0.0 {
            return Some(Outcome::CycleFailed("the plan has no free regrasp".into()));
        }
        self.plan = Some(*p);
        let last =
            (self.index + self.cell.supervisor.plan_lookahead as usize).min(self.parts.len() - 1);
        for index in self.index + 1..=last {
            if self.ahead.iter().any(|n| n.index == index) {
                continue;
            }
            let request_id = self.id();
            cmds.push(Command::Plan(PlanRequest {
                request_id,
                part: Text::new(&self.parts[index]),
                lambda: f64::NAN,
                ahead: true,
            }));
            self.ahead.push_back(NextPlan {
                index,
                request_id,
                plan: None,
            });
        }
        None
    }

    /// This cycle's plan if it was requested ahead (those of skipped cycles are dropped).
    fn take_ahead(&mut self) -> Option<NextPlan> {
        while self.ahead.front().is_some_and(|n| n.index < self.index) {
            self.ahead.pop_front();
        }
        self.ahead
            .front()
            .is_some_and(|n| n.index == self.index)
            .then(|| self.ahead.pop_front())
            .flatten()
    }

    /// An external safe-state condition (a lost heartbeat, an E-stop).
    pub fn fault(
        &mut self,
        reason: &str,
        now_ms: u64,
        cmds: &mut Vec<Command>,
        recs: &mut Vec<Record>,
    ) {
        self.now_ms = now_ms;
        if self.ended.is_none() {
            self.finish_state(Outcome::Unsafe(reason.to_string()), cmds, recs);
        }
    }

    /// Runs the next step of the script, or ends the state when none is left.
    fn advance(&mut self, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        let sv = self.cell.supervisor.clone();
        let Some(step) = self.script.pop_front() else {
            self.wait = Wait::Nothing;
            return self.finish_state(Outcome::Done, cmds, recs);
        };
        let (wait, timeout) = match step {
            Step::Plan => match self.take_ahead() {
                // Requested during an earlier cycle: here already, or still being planned.
                Some(next) => match next.plan {
                    Some(p) => {
                        return match self.accept_plan(&p, cmds, recs) {
                            None => self.advance(cmds, recs),
                            Some(o) => self.finish_state(o, cmds, recs),
                        };
                    }
                    None => (Wait::Plan(next.request_id), sv.plan_timeout_ms),
                },
                _ => {
                    let id = self.id();
                    cmds.push(Command::Plan(PlanRequest {
                        request_id: id,
                        part: Text::new(self.part()),
                        lambda: f64::NAN,
                        ahead: false,
                    }));
                    (Wait::Plan(id), sv.plan_timeout_ms)
                }
            },
            Step::Move(w) => {
                let id = self.id();
                self.overruns_at_start = self.last_overruns;
                cmds.push(Command::Motion(MotionCommand {
                    command_id: id,
                    kind: MotionKind::MoveTo,
                    segment: w.segment,
                    target: isometry_to_pose(&w.tcp, FrameId::World),
                    gripper: w.gripper,
                    velocity_scale: w.velocity_scale,
                }));
                (Wait::Motion(id), sv.motion_timeout_ms)
            }
            Step::Hold(h) => {
                if self.robot.is_some_and(|r| r.holding == h) {
                    return self.advance(cmds, recs);
                }
                (Wait::Hold(h), sv.motion_timeout_ms)
            }
            Step::Vacuum(action) => {
                let id = self.id();
                cmds.push(Command::Vacuum(VacuumCommand {
                    command_id: id,
                    action,
                }));
                (Wait::Vacuum(id, action), sv.vacuum_timeout_ms)
            }
            Step::Grade(kind) => {
                let id = self.id();
                let plan = self.plan.map_or(0, |p| p.request_id);
                cmds.push(Command::Grade(GradeRequest {
                    request_id: id,
                    plan_request_id: plan,
                    kind,
                }));
                (Wait::Grade(id, kind), sv.grade_timeout_ms)
            }
            Step::Dwell(d) => (Wait::Until(self.now_ms + d), d + sv.motion_timeout_ms),
        };
        self.wait = wait;
        self.step_start_ms = self.now_ms;
        self.deadline_ms = self.now_ms + timeout;
    }

    fn finish_state(&mut self, outcome: Outcome, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        let next = self.next_state(self.state, &outcome);
        match (&outcome, self.state, next) {
            (Outcome::GradeFailed(why), CellState::GradeCavity, CellState::ResetMembrane) => {
                self.restamps += 1;
                let why = format!(
                    "re-stamp {} of {}: {why}",
                    self.restamps, self.cell.supervisor.max_restamps
                );
                self.enter(next, &why, cmds, recs);
            }
            (Outcome::GradeFailed(why), CellState::GradePlacement, CellState::PickPart) => {
                self.redrops += 1;
                let why = format!(
                    "re-drop {} of {}: {why}",
                    self.redrops, self.cell.supervisor.max_redrops
                );
                self.enter(next, &why, cmds, recs);
            }
            (Outcome::Unsafe(why), _, _) => {
                let why = why.clone();
                self.end_cycle(false, &why, recs);
                self.enter(CellState::Safe, &why, cmds, recs);
            }
            (Outcome::CycleFailed(why) | Outcome::GradeFailed(why), _, _) => {
                let why = why.clone();
                self.end_cycle(false, &why, recs);
                self.next_cycle(&why, cmds, recs);
            }
            (Outcome::Done, CellState::HandOff, _) => {
                self.end_cycle(true, "", recs);
                self.next_cycle("handed off", cmds, recs);
            }
            (Outcome::Done, _, next) => self.enter(next, "", cmds, recs),
        }
    }

    fn end_cycle(&mut self, success: bool, reason: &str, recs: &mut Vec<Record>) {
        if self.index >= self.parts.len() {
            return;
        }
        self.cycles_done += 1;
        self.successes += u32::from(success);
        recs.push(Record::Cycle {
            t_s: ms(self.now_ms),
            cycle: self.cycle(),
            part: self.part().to_string(),
            success,
            restamps: self.restamps,
            redrops: self.redrops,
            cavity_rmse_mm: self.cavity_rmse_mm,
            position_error_mm: self.placement.map(|p| p.0),
            angle_error_deg: self.placement.map(|p| p.1),
            duration_s: ms(self.now_ms - self.cycle_start_ms),
            reason: reason.to_string(),
        });
    }

    fn next_cycle(&mut self, why: &str, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        let failed = self.cycles_done > self.successes;
        self.enter(CellState::Idle, why, cmds, recs);
        self.index += 1;
        if failed && self.cell.supervisor.on_cycle_failure == OnCycleFailure::Stop {
            self.index = self.parts.len();
            return self.enter(
                CellState::Done,
                &format!("stopped after a failed cycle: {why}"),
                cmds,
                recs,
            );
        }
        if self.index >= self.parts.len() {
            self.enter(CellState::Done, "every cycle ran", cmds, recs);
        } else {
            self.begin_cycle(cmds, recs);
        }
    }

    fn enter(
        &mut self,
        state: CellState,
        reason: &str,
        cmds: &mut Vec<Command>,
        recs: &mut Vec<Record>,
    ) {
        self.state = state;
        recs.push(self.record_transition(reason));
        cmds.push(Command::State(SupervisorState {
            stamp_ns: 0,
            state,
            cycle: self.cycle(),
            part: Text::new(self.part()),
            attempt: self.attempt(),
            reason: Text::new(reason),
        }));
        match state {
            CellState::Safe => {
                self.script.clear();
                self.wait = Wait::Nothing;
                self.deadline_ms = u64::MAX;
                let id = self.id();
                cmds.push(Command::Motion(stop_command(id)));
                self.ended = Some((false, reason.to_string()));
            }
            CellState::Done => {
                let ok = self.successes == self.cycles_done
                    || self.cell.supervisor.on_cycle_failure == OnCycleFailure::Continue;
                self.ended = Some((ok, reason.to_string()));
            }
            // Between cycles: the caller moves on.
            CellState::Idle => {}
            _ => match self.script(state) {
                Ok(script) => {
                    self.script = script.into();
                    self.advance(cmds, recs);
                }
                Err(why) => self.finish_state(Outcome::CycleFailed(why), cmds, recs),
            },
        }
    }

    /// The world pose of a jig-frame pose.
    fn world(&self, jig: &Isometry3<f64>) -> Isometry3<f64> {
        Translation3::from(vec3(mm_to_m(self.cell.jig.position_mm))) * jig
    }

    /// A state's steps.
    pub fn script(&self, state: CellState) -> Result<Vec<Step>, String> {
        use CellState::*;
        let sv = &self.cell.supervisor;
        let speeds = MoveSpeeds {
            free: sv.free_speed,
            contact: sv.contact_speed,
        };
        let up = |tcp: &Isometry3<f64>| Translation3::new(0.0, 0.0, sv.clearance_mm * 1e-3) * tcp;
        let mv = |segment, tcp, action, width_m, velocity_scale| {
            Step::Move(Waypoint {
                segment,
                tcp,
                gripper: GripperCommand { action, width_m },
                velocity_scale,
            })
        };
        let keep = GripperAction::Keep;
        let stroke = self.cell.gripper.stroke_mm * 1e-3;
        // Open 10 mm wider than the stamp's handle to take it or let it go.
        let stamp_open = ((self.cell.stamp.handle_width_mm + 10.0) * 1e-3).min(stroke);
        let [r, p, y] = self.cell.robot.home_rpy_deg.map(f64::to_radians);
        let down = UnitQuaternion::from_euler_angles(r, p, y);
        let holder = Isometry3::from_parts(
            Translation3::from(vec3(mm_to_m(self.cell.stamp.holder_position_mm))),
            down,
        );
        // Descend open, close, wait for the grip, leave.
        let grasp = |at: Isometry3<f64>, width: f64, what: Holding| {
            vec![
                mv(
                    Segment::Approach,
                    up(&at),
                    GripperAction::Open,
                    width,
                    speeds.free,
                ),
                mv(Segment::Approach, at, keep, 0.0, speeds.contact),
                mv(
                    Segment::Approach,
                    at,
                    GripperAction::Close,
                    0.0,
                    speeds.contact,
                ),
                Step::Hold(what),
                mv(Segment::Retract, up(&at), keep, 0.0, speeds.contact),
            ]
        };
        if matches!(
            state,
            Idle | Done | Safe | Startup | StatusRoundTrip | RequestPlan
        ) {
            return Ok(if state == RequestPlan {
                vec![Step::Plan]
            } else {
                vec![]
            });
        }
        let plan = self.plan.as_ref().ok_or("no plan")?;
        let regrasp = pose_to_isometry(&plan.regrasp.tcp);
        let spp = pose_to_isometry(&plan.spp);
        // The part in the TCP frame, as the planned regrasp holds it.
        let tcp_to_part = regrasp.inverse() * spp;
        let open = (plan.regrasp.width_m + 0.02).min(stroke);
        let cf = self.world(&pose_to_isometry(&plan.cavity_frame));
        // The stamp's apex `height` along the TCP's z, its axis out of the cavity (TCP z down).
        let tcp_to_apex = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.cell.stamp.height_mm * 1e-3),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let stamp = moves::stamp_sequence(
            &cf,
            &tcp_to_apex,
            plan.d_star_m,
            sv.clearance_mm * 1e-3,
            speeds,
        );
        let ddp = self.world(&pose_to_isometry(&plan.ddp));
        let drop = moves::drop_sequence(&ddp, &tcp_to_part, sv.clearance_mm * 1e-3, open, speeds);
        Ok(match state {
            ResetMembrane => vec![Step::Vacuum(VacuumAction::Reset)],
            PickStamp => grasp(holder, stamp_open, Holding::Stamp),
            Press => vec![Step::Move(stamp[0]), Step::Move(stamp[1])],
            Jam => vec![Step::Vacuum(VacuumAction::Jam)],
            RetractStamp => vec![
                Step::Move(stamp[3]),
                mv(Segment::Transfer, up(&holder), keep, 0.0, speeds.free),
                mv(Segment::Approach, holder, keep, 0.0, speeds.contact),
                mv(
                    Segment::Approach,
                    holder,
                    GripperAction::Open,
                    stroke,
                    speeds.contact,
                ),
                Step::Hold(Holding::Nothing),
                mv(Segment::Retract, up(&holder), keep, 0.0, speeds.free),
            ],
            GradeCavity => vec![Step::Grade(GradeKind::Cavity)],
            PickPart => {
                // Fresh: the feeder holds the part's frame at the pick station, SPP-oriented;
                // a re-pick: where the grader saw it.
                let part = match self.seen {
                    Some(seen) => self.world(&seen),
                    None => Isometry3::from_parts(
                        Translation3::from(vec3(mm_to_m(sv.pick_station_mm))),
                        spp.rotation,
                    ),
                };
                grasp(part * tcp_to_part.inverse(), open, Holding::Part)
            }
            MoveToDdp => vec![Step::Move(drop[0]), Step::Move(drop[1])],
            Release => vec![
                Step::Move(drop[2]),
                Step::Hold(Holding::Nothing),
                mv(Segment::Retract, drop[0].tcp, keep, 0.0, speeds.free),
                Step::Dwell(sv.settle_ms),
            ],
            GradePlacement => vec![Step::Grade(GradeKind::Placement)],
            Regrasp => grasp(self.world(&regrasp), open, Holding::Part),
            HandOff => {
                let at = Isometry3::from_parts(
                    Translation3::from(vec3(mm_to_m(sv.handoff_position_mm))),
                    self.world(&regrasp).rotation,
                );
                vec![
                    mv(Segment::Transfer, at, keep, 0.0, speeds.free),
                    mv(
                        Segment::Transfer,
                        at,
                        GripperAction::Open,
                        open,
                        speeds.free,
                    ),
                    Step::Hold(Holding::Nothing),
                ]
            }
            _ => vec![],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::{Grasp, Pose, StabilityTest};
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
        /// Deadline overruns the control loop reports, added at every motion.
        overruns_per_motion: u64,
        overruns: u64,
        motions: usize,
        stops: usize,
        holding: Holding,
        /// Plan requests: the cycle they were sent in, the part, asked ahead.
        requests: Vec<(u32, String, bool)>,
        /// A planner that answers only once a cycle waits in `RequestPlan`.
        slow_planner: bool,
        pending: Vec<u64>,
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
                overruns: 0,
                motions: 0,
                stops: 0,
                holding: Holding::Nothing,
                requests: Vec::new(),
                slow_planner: false,
                pending: Vec::new(),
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
                for c in cmds.drain(..) {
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
                            self.overruns += self.overruns_per_motion;
                            events.push(Event::Motion(MotionStatus {
                                command_id: m.command_id,
                                state: if failed {
                                    MotionState::Failed
                                } else {
                                    MotionState::Done
                                },
                                progress: 1.0,
                                time_left_s: 0.0,
                                overruns: self.overruns,
                                reason: Text::new(if failed { "workspace" } else { "" }),
                                stamp_ns: 0,
                            }));
                            self.holding = match m.gripper.action {
                                GripperAction::Close if cycle.state == CellState::PickStamp => {
                                    Holding::Stamp
                                }
                                GripperAction::Close => Holding::Part,
                                GripperAction::Open => Holding::Nothing,
                                GripperAction::Keep => self.holding,
                            };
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
                                outcome,
                                transformation: Pose::identity(FrameId::Jig),
                                fitness: 0.9,
                                inlier_rmse_m: 0.001,
                                correspondences: 100,
                                limit_m: 0.0044,
                                reason: Text::empty(),
                            }));
                        }
                        Command::Grade(g) => {
                            let outcome = self.placement.pop_front().unwrap_or(GradeOutcome::Pass);
                            let p = self.plan(0);
                            events.push(Event::Placement(PlacementGrade {
                                request_id: g.request_id,
                                outcome,
                                estimated: p.spp,
                                planned: p.spp,
                                position_error_m: 0.001,
                                angle_error_rad: 0.01,
                                fitness: 0.9,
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
                    cycle.on(&e, self.now, &mut cmds, &mut recs);
                }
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
        let early = [
            (0, "a".into(), false),
            (0, "b".into(), true),
            (0, "c".into(), true),
        ];
        let late = [
            (0, "a".into(), false),
            (1, "b".into(), false),
            (2, "c".into(), false),
        ];
        for (lookahead, requests) in [(2, early), (0, late)] {
            for slow in [false, true] {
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
        // A stall of 100 cycles per motion is tolerated; a flood is not.
        let mut c = machine(&["a"]);
        let mut f = Fake::new();
        f.overruns_per_motion = 100;
        f.run(&mut c);
        assert_eq!(c.successes, 1);
        let mut c = machine(&["a"]);
        let mut f = Fake::new();
        f.overruns_per_motion = 300;
        f.run(&mut c);
        assert_eq!(c.state, Safe);
        assert!(c.ended().unwrap().1.contains("overrun flood"));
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
}
