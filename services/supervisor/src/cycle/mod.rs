//! The regrasp cycle as one explicit state machine, without IPC: events in, commands and
//! records out. [`Cycle::next_state`] is the one transition function (drawn in ARCHITECTURE.md);
//! every state runs a short script of [`Step`]s built by [`Cycle::script`], each with a timeout.
//!
//! Per part: `RequestPlan → ResetMembrane → PickStamp → Press → Jam → RetractStamp → GradeCavity
//! → PickPart → MoveToDdp → Release → GradePlacement → Regrasp → HandOff → (next part)`.
//! Retries: a failed cavity grade resets and re-stamps (`max_restamps`); a failed placement
//! picks the part where the grader saw it and drops it again (`max_redrops`); a part the camera
//! does not find on the pick table, or finds in a rest no pick takes to the DDP, is presented
//! again by the feeder (`Refeed`, `max_refeeds`) and looked for again. A failed plan,
//! grade or pick ends the cycle with its reason (the run goes on or stops per
//! `on_cycle_failure`). A motion failure, a vacuum fault, a timeout of a motion or a vacuum
//! action, a lost heartbeat, an E-stop or an overrun flood is a **safe-state** condition:
//! motion stopped, the jig left as it is, the reason reported, the run ended.
//!
//! Geometry: the plan is in the jig frame (`jig.position_mm` in the world). The part is held
//! as the planned regrasp holds it, so TCP→part is `G = regrasp⁻¹·SPP` everywhere: at the pick
//! station (the part's frame at `pick_station_mm`, oriented as at its SPP), at the DDP and at
//! the regrasp.

use crate::calibration::{self, CameraFit, Observation, View};
use crate::moves::Waypoint;
use nalgebra::Isometry3;
use softjig_shared::config::{CellConfig, OnCycleFailure, PickFrom};
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::runlog::Record;
use softjig_shared::{
    CavityGrade, CavityPlan, CellState, EStop, FrameId, GradeKind, GradeOutcome, GradeRequest,
    GripperCommand, Holding, LoopCount, MotionCommand, MotionKind, MotionState, MotionStatus,
    PlacementGrade, PlanRequest, Pose, RobotState, Segment, Sighting, SupervisorState, Text,
    VacuumAction, VacuumCommand, VacuumFault, VacuumPhase, VacuumState,
};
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
    /// Grade the next camera frame; a calibration sighting (stamp, jig) looks near the pose
    /// (identity for a grade).
    Grade(GradeKind, Pose),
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
        gripper: GripperCommand::KEEP,
        velocity_scale: 1.0,
    }
}

/// An input of the machine.
// A plan (2.5 KB with its table rests) is the large one; events are handed on by reference,
// and boxing would allocate in the driver's loop for the one rare message.
#[allow(clippy::large_enum_variant)]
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
    /// A calibration sighting.
    Sighting(Sighting),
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

/// A calibration's progress (`supervisor --mode calibrate`).
#[derive(Debug, Clone)]
pub struct CalibrationRun {
    /// `calibrate check`: measure and compare, write nothing.
    pub check: bool,
    /// Where the arm shows the stamp.
    pub views: Vec<View>,
    /// What each view saw.
    pub observations: Vec<Observation>,
    /// The TCP measured when the pending sighting was asked for.
    pending_tcp: Option<Isometry3<f64>>,
    /// The camera fit, once every view is made.
    pub fit: Option<CameraFit>,
    /// The result: the calibration, or why there is none.
    pub result: Option<Result<softjig_shared::config::Calibration, String>>,
}

/// Loop statuses kept for the flood's window: 5 s of trajgen's 50 Hz statuses.
const LOOP_HISTORY: usize = 256;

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
    /// The part on the pick table as the grader located it (`supervisor.pick_from = "table"`):
    /// its pose (world frame) and which of the plan's rests it lies in.
    on_table: Option<(Isometry3<f64>, usize)>,
    restamps: u32,
    redrops: u32,
    refeeds: u32,
    cycle_start_ms: u64,
    cavity_rmse_mm: Option<f64>,
    placement: Option<(f64, f64)>,
    /// The control loop's counters of its last statuses, oldest first (a few seconds' worth:
    /// the flood is judged over the last second of cycles).
    loop_history: VecDeque<LoopCount>,
    /// The control loop's counters at its first status (its last is `loop_history`'s).
    control_start: Option<LoopCount>,
    /// The largest fraction of late control cycles over a second of the loop's cycles while a
    /// motion ran (what `supervisor.max_overrun_fraction` is compared with).
    worst_motion_late: f64,
    robot: Option<RobotState>,
    /// Cycles that succeeded.
    pub successes: u32,
    /// Cycles that ended, successful or not.
    pub cycles_done: u32,
    ended: Option<(bool, String)>,
    /// A calibration instead of regrasp cycles.
    pub calibration: Option<CalibrationRun>,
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
            on_table: None,
            restamps: 0,
            redrops: 0,
            refeeds: 0,
            cycle_start_ms: 0,
            cavity_rmse_mm: None,
            placement: None,
            loop_history: VecDeque::with_capacity(LOOP_HISTORY),
            control_start: None,
            worst_motion_late: 0.0,
            robot: None,
            successes: 0,
            cycles_done: 0,
            ended: None,
            calibration: None,
        }
    }

    /// A calibration run (`check`: compare only) instead of cycles; fails when the cell
    /// leaves no room for the views.
    pub fn calibrate(cell: &CellConfig, check: bool) -> Result<Self, String> {
        let mut c = Self::new(cell, Vec::new());
        c.calibration = Some(CalibrationRun {
            check,
            views: calibration::views(cell)?,
            observations: Vec::new(),
            pending_tcp: None,
            fit: None,
            result: None,
        });
        Ok(c)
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
        self.restamps + self.redrops + self.refeeds
    }

    /// The control loop's counters over the run (from trajgen's statuses).
    pub fn control_loop(&self) -> LoopCount {
        match (self.control_start, self.loop_history.back()) {
            (Some(first), Some(last)) => last.since(&first),
            _ => LoopCount::default(),
        }
    }

    /// The control loop's counts over its last second of cycles (at least `motion.rate_hz`
    /// cycles) up to `status`; `None` before it has run that long.
    fn loop_window(&self, status: &MotionStatus) -> Option<LoopCount> {
        let now = status.control;
        let span = self.cell.motion.rate_hz.round().max(1.0) as u64;
        self.loop_history
            .iter()
            .rev()
            .find(|old| now.cycles >= old.cycles + span)
            .map(|old| now.since(old))
    }

    /// The largest fraction of late control cycles seen over a second of the loop's cycles
    /// while a motion ran.
    pub fn worst_motion_late(&self) -> f64 {
        self.worst_motion_late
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
        if let Some(cal) = &self.calibration {
            let why = format!(
                "calibration{}: {} views of the stamp, then the jig",
                if cal.check { " check" } else { "" },
                cal.views.len()
            );
            self.enter(CellState::ResetMembrane, &why, cmds, recs);
        } else if self.parts.is_empty() {
            self.enter(CellState::Done, "no parts to run", cmds, recs);
        } else {
            self.begin_cycle(cmds, recs);
        }
    }

    fn begin_cycle(&mut self, cmds: &mut Vec<Command>, recs: &mut Vec<Record>) {
        self.plan = None;
        self.seen = None;
        self.on_table = None;
        self.restamps = 0;
        self.redrops = 0;
        self.refeeds = 0;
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
            // A calibration is not retried: it ends, with what failed in its result.
            (_, Outcome::CycleFailed(_) | Outcome::GradeFailed(_))
                if self.calibration.is_some() =>
            {
                Done
            }
            (_, Outcome::CycleFailed(_)) => Idle,
            (GradeCavity, Outcome::GradeFailed(_)) if self.restamps < sv.max_restamps => {
                ResetMembrane
            }
            (GradePlacement, Outcome::GradeFailed(_))
                if self.redrops < sv.max_redrops && self.seen.is_some() =>
            {
                PickPart
            }
            (LocatePart, Outcome::GradeFailed(_))
                if sv.pick_from == PickFrom::Table && self.refeeds < sv.max_refeeds =>
            {
                Refeed
            }
            (Refeed, Outcome::Done) => LocatePart,
            (_, Outcome::GradeFailed(_)) => Idle,
            (RequestPlan, Outcome::Done) => ResetMembrane,
            (ResetMembrane, Outcome::Done) => PickStamp,
            (PickStamp, Outcome::Done) if self.calibration.is_some() => ShowStamp,
            (ShowStamp, Outcome::Done) => ReturnStamp,
            (ReturnStamp, Outcome::Done) => LocateJig,
            (LocateJig, Outcome::Done) => Done,
            (PickStamp, Outcome::Done) => Press,
            (Press, Outcome::Done) => Jam,
            (Jam, Outcome::Done) => RetractStamp,
            (RetractStamp, Outcome::Done) => GradeCavity,
            (GradeCavity, Outcome::Done) if sv.pick_from == PickFrom::Table => LocatePart,
            (GradeCavity | LocatePart, Outcome::Done) => PickPart,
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
            let now = m.control;
            if self
                .loop_history
                .back()
                .is_none_or(|b| now.cycles > b.cycles)
            {
                if self.loop_history.len() == LOOP_HISTORY {
                    self.loop_history.pop_front();
                }
                self.loop_history.push_back(now);
            }
            self.control_start.get_or_insert(now);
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
                // Late cycles of the cycles run, not missed deadlines of the time passed: a
                // loop that cannot keep up runs late cycle after cycle; one stall of the whole
                // host (a VM's CPU taken away) is one late cycle, however long. Over the last
                // second of cycles, not the motion's: a short motion that meets a burst of the
                // host's is not a loop that cannot keep up.
                let window = self.loop_window(s);
                let fraction = window.map_or(0.0, |d| d.late_cycles as f64 / d.cycles as f64);
                self.worst_motion_late = self.worst_motion_late.max(fraction);
                if let Some(d) = window
                    && fraction > self.cell.supervisor.max_overrun_fraction
                {
                    Some(Outcome::Unsafe(format!(
                        "overrun flood: {} of the control loop's last {} cycles ran late ({} deadlines missed)",
                        d.late_cycles, d.cycles, d.overruns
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
                // Picked again only where the robot can reach it (on the jig), and where the
                // camera's fit says the part is.
                let ring = self.cell.jig.ring_radius_mm * 1e-3;
                let seen = pose_to_isometry(&g.estimated);
                let min = self.cell.supervisor.repick_min_fitness;
                // (A passing grade's fit is the regrasp's, however loose.)
                let not_again = match () {
                    _ if !measured => None,
                    _ if seen.translation.vector.xy().norm() > ring => Some("off the jig".into()),
                    _ if g.outcome != GradeOutcome::Pass && g.fitness < min => Some(format!(
                        "the fit (fitness {:.2}, below supervisor.repick_min_fitness {min:.2}) \
                         is no pose to pick it by",
                        g.fitness
                    )),
                    _ => None,
                };
                self.seen = (measured && not_again.is_none()).then_some(seen);
                if measured {
                    self.placement = errors;
                }
                match g.outcome {
                    GradeOutcome::Pass => None,
                    _ => Some(Outcome::GradeFailed(format!(
                        "placement {:?}: {}{}",
                        g.outcome,
                        g.reason,
                        not_again.map_or(String::new(), |w| format!("; not picked again: {w}"))
                    ))),
                }
            }
            (Wait::Grade(id, GradeKind::Part), Event::Sighting(g)) if g.request_id == id => {
                recs.push(self.grade_record(
                    "part on the table",
                    g.outcome,
                    g.inlier_rmse_m,
                    g.fitness,
                    None,
                    &g.reason,
                ));
                self.on_part_sighted(g)
            }
            (Wait::Grade(id, kind), Event::Sighting(g)) if g.request_id == id => {
                recs.push(self.grade_record(
                    if kind == GradeKind::Stamp {
                        "stamp view"
                    } else {
                        "jig"
                    },
                    g.outcome,
                    g.inlier_rmse_m,
                    g.fitness,
                    None,
                    &g.reason,
                ));
                let Some(cal) = self.calibration.as_mut() else {
                    return;
                };
                let seen = match g.outcome {
                    GradeOutcome::Pass => Ok(pose_to_isometry(&g.estimated)),
                    _ => Err(g.reason.to_string()),
                };
                match kind {
                    GradeKind::Stamp => {
                        let tcp = cal.pending_tcp.take();
                        cal.observations.push(Observation {
                            tcp,
                            seen: if tcp.is_some() {
                                seen
                            } else {
                                Err("no robot state when the frame was asked for".into())
                            },
                        });
                        None
                    }
                    _ => match (seen, cal.fit.as_ref()) {
                        (Ok(jig), Some(fit)) => {
                            let made = calibration::calibration(
                                fit,
                                &jig,
                                g.inlier_rmse_m,
                                &cal.observations,
                                softjig_shared::time::unix_secs(),
                            );
                            let k = &self.cell.calibration;
                            cal.result = Some(if made.jig_rmse_mm > k.max_jig_rmse_mm {
                                Err(format!(
                                    "refused: the jig fit's inlier RMSE {:.2} mm is above calibration.max_jig_rmse_mm {}",
                                    made.jig_rmse_mm, k.max_jig_rmse_mm
                                ))
                            } else {
                                Ok(made)
                            });
                            None
                        }
                        (Err(why), _) => Some(Outcome::CycleFailed(format!(
                            "the jig was not located: {why}"
                        ))),
                        (Ok(_), None) => Some(Outcome::CycleFailed("no camera fit".into())),
                    },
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

    /// The part located on the pick table: kept when its rest has a pick; else (not found, or
    /// lying where no grasp takes it to the DDP) a failed grade, which the feeder answers by
    /// presenting the part again while `max_refeeds` allows, and which then fails the cycle
    /// saying why.
    fn on_part_sighted(&mut self, g: &Sighting) -> Option<Outcome> {
        // The last word says how often the feeder tried (a re-feed's own transition counts).
        let after = match self.refeeds {
            n if n < self.cell.supervisor.max_refeeds || n == 0 => String::new(),
            1 => " (after 1 re-feed)".to_string(),
            n => format!(" (after {n} re-feeds)"),
        };
        if g.outcome != GradeOutcome::Pass {
            return Some(Outcome::GradeFailed(format!(
                "the part was not found on the pick table: {}{after}",
                g.reason
            )));
        }
        let rest = g.rest as usize;
        let row = self.plan.as_ref().and_then(|p| p.table.filled().get(rest));
        match row {
            Some(r) if r.pickable => {
                self.on_table = Some((pose_to_isometry(&g.estimated), rest));
                None
            }
            Some(r) => Some(Outcome::GradeFailed(format!(
                "part {} lies in its resting pose {rest}, which no pick takes to the DDP: {} \
                 (turning a part over is not done){after}",
                self.part(),
                r.reason
            ))),
            None => Some(Outcome::CycleFailed(format!(
                "the grader's resting pose {rest} is not in the plan"
            ))),
        }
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

    /// An E-stop's message: engaged, it is the safe state; released, nothing (the run that
    /// stopped stays stopped).
    pub fn on_estop(
        &mut self,
        e: &EStop,
        now_ms: u64,
        cmds: &mut Vec<Command>,
        recs: &mut Vec<Record>,
    ) {
        if e.engaged {
            self.fault(
                &format!("E-stop engaged by {}", e.source),
                now_ms,
                cmds,
                recs,
            );
        }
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
                    None => {
                        // Still being planned, behind the cell at a low priority: the cell
                        // waits for it now, so it is asked again as urgent (same id; the
                        // planner answers it once, from whichever worker finishes first).
                        cmds.push(Command::Plan(PlanRequest {
                            request_id: next.request_id,
                            part: Text::new(self.part()),
                            lambda: f64::NAN,
                            ahead: false,
                        }));
                        (Wait::Plan(next.request_id), sv.plan_timeout_ms)
                    }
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
            Step::Grade(kind, expected) => {
                let id = self.id();
                // A sighting keeps the arm's pose it was asked at.
                let tcp = self.robot.map(|r| pose_to_isometry(&r.tcp));
                if let Some(cal) = self.calibration.as_mut() {
                    cal.pending_tcp = tcp;
                }
                cmds.push(Command::Grade(GradeRequest {
                    // Stamped as it is sent (the driver): the cycle has no clock of its own.
                    stamp_ns: 0,
                    request_id: id,
                    plan_request_id: self.plan.map_or(0, |p| p.request_id),
                    kind,
                    expected,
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
        if self.calibration.is_some() && !matches!(outcome, Outcome::Unsafe(_)) {
            return self.finish_calibration_state(outcome, cmds, recs);
        }
        let next = self.next_state(self.state, &outcome);
        // A failed grade that `next_state` retries: its counter, and the retry named.
        let sv = &self.cell.supervisor;
        let retry = match (self.state, next) {
            (CellState::GradeCavity, CellState::ResetMembrane) => {
                Some(("re-stamp", &mut self.restamps, sv.max_restamps))
            }
            (CellState::LocatePart, CellState::Refeed) => {
                Some(("re-feed", &mut self.refeeds, sv.max_refeeds))
            }
            (CellState::GradePlacement, CellState::PickPart) => {
                Some(("re-drop", &mut self.redrops, sv.max_redrops))
            }
            _ => None,
        };
        if let (Outcome::GradeFailed(why), Some((what, count, max))) = (&outcome, retry) {
            *count += 1;
            let why = format!("{what} {count} of {max}: {why}");
            return self.enter(next, &why, cmds, recs);
        }
        match (&outcome, self.state, next) {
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

    /// A calibration's state ends: its results are kept (the camera fit once every view is
    /// made, before the jig is looked for with it; the summary at the end), a failure or a
    /// refused fit ends the routine, and [`next_state`](Self::next_state) says where it goes.
    fn finish_calibration_state(
        &mut self,
        outcome: Outcome,
        cmds: &mut Vec<Command>,
        recs: &mut Vec<Record>,
    ) {
        let state = self.state;
        let Some(cal) = self.calibration.as_mut() else {
            return;
        };
        let (outcome, why) = match (outcome, state) {
            (Outcome::CycleFailed(why) | Outcome::GradeFailed(why), _) => {
                let why = format!("calibration failed in {state:?}: {why}");
                cal.result = Some(Err(why.clone()));
                (Outcome::CycleFailed(why.clone()), why)
            }
            (Outcome::Done, CellState::ReturnStamp) => {
                let limit = self.cell.calibration.max_camera_rmse_mm;
                match calibration::fit_camera(&self.cell, &cal.observations) {
                    Ok(fit) if fit.rmse * 1e3 > limit => {
                        let why = format!(
                            "calibration refused: the camera fit's RMS residual {:.2} mm is above calibration.max_camera_rmse_mm {limit}",
                            fit.rmse * 1e3,
                        );
                        cal.result = Some(Err(why.clone()));
                        (Outcome::CycleFailed(why.clone()), why)
                    }
                    Ok(fit) => {
                        cal.fit = Some(fit);
                        (Outcome::Done, String::new())
                    }
                    Err(why) => {
                        let why = format!("calibration failed: {why}");
                        cal.result = Some(Err(why.clone()));
                        (Outcome::CycleFailed(why.clone()), why)
                    }
                }
            }
            (Outcome::Done, CellState::LocateJig) => {
                let why = match &cal.result {
                    Some(Ok(c)) => format!(
                        "calibration{}: camera fit over {} of {} views, RMS residual {:.2} mm; jig at {:.1?} mm (inlier RMSE {:.2} mm)",
                        if cal.check { " check" } else { "" },
                        c.views_used,
                        c.views_made,
                        c.camera_rmse_mm,
                        c.jig_position_mm,
                        c.jig_rmse_mm
                    ),
                    Some(Err(e)) => e.clone(),
                    None => "calibration: no result".into(),
                };
                (Outcome::Done, why)
            }
            (outcome, _) => (outcome, String::new()),
        };
        let next = self.next_state(state, &outcome);
        self.enter(next, &why, cmds, recs);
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
            refeeds: self.refeeds,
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
                let ok = match &self.calibration {
                    Some(cal) => matches!(cal.result, Some(Ok(_))),
                    None => {
                        self.successes == self.cycles_done
                            || self.cell.supervisor.on_cycle_failure == OnCycleFailure::Continue
                    }
                };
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
}

mod script;
#[cfg(test)]
mod tests;
