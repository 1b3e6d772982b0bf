//! The trajectory generator re-simulated from a bag (`trajgen replay BAG`, what
//! `cargo xtask replay --only trajgen` runs): no IPC, no clock. The generator is open loop and
//! deterministic (Ruckig is): the same start, the same commands taken at the same control
//! cycles give the same setpoints, bit for bit. A bag holds the start (the robot's state the
//! loop started from), the commands and every setpoint with its cycle number (`seq`), but not
//! the cycle each command was taken in: a command reaches the loop at its next poll, and the
//! recorder's log time of it is later than that by the recorder's own delay.
//!
//! So each command's cycle is **found**: of the cycles from [`WINDOW`] before its log time to
//! one after, the first at which taking it reproduces the recorded setpoints (and statuses)
//! up to the next command's window. Then every recorded setpoint and status is compared with the
//! re-simulation's, field by field, leaving out the stamps (wall-clock times) and the status's
//! loop counts (how many cycles ran late is the host's, not the generator's). A command that no
//! cycle of its window reproduces is a difference, and the re-simulation goes on from its log
//! time.
//!
//! Not re-simulated: a stop on the supervisor's lost heartbeat (the service's, outside the
//! generator). E-stops are: they are inputs like commands.

use crate::limits::{Limits, Workspace};
use crate::motion::Generator;
use softjig_shared::bag::{BagMessage, decoded, diff};
use softjig_shared::config::CellConfig;
use softjig_shared::convert::pose_to_isometry;
use softjig_shared::topics::{
    EStops, MotionCommands, MotionStatuses, RobotSetpoints, RobotStates, Topic,
};
use softjig_shared::wire::{self, WireLayout};
use softjig_shared::{EStop, MotionCommand, MotionStatus, RobotSetpoint, RobotState};

/// How many cycles before its log time a command may have been taken: the recorder's delay,
/// bounded (2 s at 1 kHz: a recorder late by a loaded host's stall still finds its commands).
pub const WINDOW: u64 = 2000;

/// The topics the re-simulation reads.
pub const TOPICS: [&str; 5] = [
    RobotStates::INFO.name,
    MotionCommands::INFO.name,
    EStops::INFO.name,
    RobotSetpoints::INFO.name,
    MotionStatuses::INFO.name,
];

/// Differences kept with their fields (the rest are counted).
const KEPT: usize = 20;

/// One difference between the bag and the re-simulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// The topic.
    pub topic: String,
    /// The control cycle (`seq`).
    pub cycle: u64,
    /// What differs: `field: old → new`, or why there is nothing to compare.
    pub fields: Vec<String>,
}

/// Where an input was taken.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Taken {
    /// The command's id (0 for an E-stop).
    pub command_id: u64,
    /// The cycle that took it.
    pub cycle: u64,
    /// That cycle's start, ms after the recorder's log time of the command (negative: before).
    pub after_log_ms: f64,
    /// False when no cycle of its window reproduced the setpoints.
    pub found: bool,
}

/// The re-simulation's result.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Commands and E-stops fed.
    pub inputs: Vec<Taken>,
    /// Setpoints compared (the bag's).
    pub setpoints_compared: usize,
    /// Identical in every field but the stamp.
    pub setpoints_identical: usize,
    /// Statuses compared (the bag's).
    pub statuses_compared: usize,
    /// Identical in every field but the stamp and the loop's counts.
    pub statuses_identical: usize,
    /// Statuses of cycles after the bag's last setpoint, not compared (a bag that ends between
    /// a cycle's setpoint and its status).
    pub statuses_after_the_last_setpoint: usize,
    /// Statuses in a run of several cycles whose setpoints the bag lacks (the recorder lost
    /// them), not compared: which cycle sent each is not known. A status with one setpoint
    /// missing around it is that cycle's, and is compared.
    pub statuses_unplaced: usize,
    /// The first differences, with their fields.
    pub differences: Vec<Difference>,
    /// How many differences there are in all.
    pub different: usize,
}

impl Comparison {
    /// True when every setpoint and status was identical and every input's cycle was found.
    pub fn identical(&self) -> bool {
        self.different == 0
    }

    fn differ(&mut self, topic: &str, cycle: u64, fields: Vec<String>) {
        self.different += 1;
        if self.differences.len() < KEPT {
            self.differences.push(Difference {
                topic: topic.into(),
                cycle,
                fields,
            });
        }
    }
}

/// An input of the loop, as its poll delivers it.
#[derive(Debug, Clone, Copy)]
enum Input {
    Command(MotionCommand),
    EStop,
}

impl Input {
    fn apply(&self, g: &mut Generator) {
        match self {
            // A refused command is reported in the status, as in the service.
            Self::Command(c) => {
                let _ = g.command(c);
            }
            Self::EStop => g.stop("E-stop engaged"),
        }
    }
}

/// The recorded loop: setpoints by cycle, statuses by the cycle they were sent in.
struct Recorded {
    /// `setpoints[k - 1]` is cycle k's, if recorded.
    setpoints: Vec<Option<RobotSetpoint>>,
    statuses: Vec<Option<MotionStatus>>,
}

impl Recorded {
    fn last(&self) -> u64 {
        self.setpoints.len() as u64
    }

    /// The first cycle that started at or after `ns` (one past the last if none did).
    fn cycle_at(&self, ns: u64) -> u64 {
        self.setpoints
            .iter()
            .position(|s| s.is_some_and(|s| s.stamp_ns >= ns))
            .map_or(self.last() + 1, |i| i as u64 + 1)
    }

    /// Whether cycle k's outputs of `g` (already stepped to k) agree with the recording.
    fn agrees(&self, k: u64, sp: &RobotSetpoint, g: &Generator) -> bool {
        let i = (k - 1) as usize;
        let sp_ok = self.setpoints[i].is_none_or(|r| {
            *sp == RobotSetpoint {
                stamp_ns: sp.stamp_ns,
                ..r
            }
        });
        sp_ok && self.statuses[i].is_none_or(|r| same_status(&r, &g.status(&r.control, r.stamp_ns)))
    }
}

fn same_status(a: &MotionStatus, b: &MotionStatus) -> bool {
    *a == MotionStatus {
        stamp_ns: a.stamp_ns,
        control: a.control,
        ..*b
    }
}

/// Re-simulates the loop recorded in `bag` (its messages, any order) with `cell`'s limits and
/// workspace: see the module. An error is a bag the re-simulation cannot start from (no
/// setpoints, not from the loop's first cycle, no robot state that gives the first setpoint,
/// undecodable bytes).
pub fn resimulate(cell: &CellConfig, bag: &[BagMessage]) -> Result<Comparison, String> {
    let mut msgs: Vec<&BagMessage> = bag
        .iter()
        .filter(|m| TOPICS.contains(&m.topic.as_str()))
        .collect();
    msgs.sort_by_key(|m| (m.log_ns, m.publish_ns));
    let of = |topic: &'static str| msgs.iter().copied().filter(move |m| m.topic == topic);
    let sps: Vec<RobotSetpoint> = of(RobotSetpoints::INFO.name)
        .map(BagMessage::value)
        .collect::<Result<_, _>>()?;
    let last = sps.iter().map(|s| s.seq).max().ok_or(
        "the bag holds no setpoint: recorded without the trajectory generator, or with its setpoints off",
    )?;
    if !sps.iter().any(|s| s.seq == 1) {
        return Err(format!(
            "the bag's setpoints start after cycle 1 (at {}): the loop's start is not in it",
            sps.iter().map(|s| s.seq).min().unwrap_or(0)
        ));
    }
    if last > 100_000_000 {
        return Err(format!("setpoint cycle {last}: not a recorded run's"));
    }
    let mut rec = Recorded {
        setpoints: vec![None; last as usize],
        statuses: vec![None; last as usize],
    };
    for s in &sps {
        if s.seq >= 1 {
            rec.setpoints[(s.seq - 1) as usize] = Some(*s);
        }
    }
    // A status is sent in the cycle whose start it is stamped with.
    let cycle_of_stamp: std::collections::HashMap<u64, usize> = rec
        .setpoints
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|s| (s.stamp_ns, i)))
        .collect();
    let last_stamp = rec.setpoints[last as usize - 1].map_or(u64::MAX, |s| s.stamp_ns);
    // The recorded cycles by start time, to place a status whose own setpoint the bag lacks.
    let starts: Vec<(u64, u64)> = rec
        .setpoints
        .iter()
        .flatten()
        .map(|s| (s.stamp_ns, s.seq))
        .collect();
    let (mut after_last, mut unplaced) = (0, 0);
    for m in of(MotionStatuses::INFO.name) {
        let s: MotionStatus = m.value()?;
        match cycle_of_stamp.get(&s.stamp_ns) {
            Some(&i) => rec.statuses[i] = Some(s),
            // The bag ended between a cycle's setpoint and its status (the recorder took the
            // setpoints, then the loop sent both, then it took the statuses and stopped).
            None if s.stamp_ns > last_stamp => after_last += 1,
            None => {
                // A setpoint the recorder lost: the status is that cycle's when exactly one
                // cycle is missing between the recorded ones around it.
                let next = starts.partition_point(|(t, _)| *t < s.stamp_ns);
                match (next.checked_sub(1).map(|i| starts[i].1), starts.get(next)) {
                    (Some(before), Some(&(_, after))) if after == before + 2 => {
                        rec.statuses[before as usize] = Some(s)
                    }
                    _ => unplaced += 1,
                }
            }
        }
    }

    let limits = Limits::from_config(&cell.motion);
    let workspace = Workspace::from_config(&cell.motion);
    let dt = 1.0 / cell.motion.rate_hz;
    let first = rec.setpoints[0].ok_or("cycle 1 is not recorded")?;
    // The loop started from the first robot state it read: the one whose first cycle is the
    // recorded one. Those stamped before that cycle first; a recorder that subscribed after
    // the loop had started takes the state the loop read later than the loop did (its log
    // time after the cycle: a CI run on 2026-12-24), or only later ones, which an arm at rest
    // reports alike. The first cycle's setpoint and status, bit for bit, are the test of each.
    let states = of(RobotStates::INFO.name);
    let (before, after): (Vec<&BagMessage>, Vec<&BagMessage>) =
        states.partition(|m| m.publish_ns <= first.stamp_ns);
    let mut start = None;
    for m in before.into_iter().chain(after) {
        let s: RobotState = m.value()?;
        let mut g = Generator::new(pose_to_isometry(&s.tcp), limits, workspace, dt)?;
        let sp = g.step(first.stamp_ns);
        if rec.agrees(1, &sp, &g) {
            start = Some(s);
            break;
        }
    }
    let start = start.ok_or("no robot state in the bag gives the loop's first setpoint")?;

    let mut inputs: Vec<(u64, u64, Input)> = Vec::new();
    for m in &msgs {
        if m.topic == MotionCommands::INFO.name {
            let c: MotionCommand = m.value()?;
            inputs.push((m.log_ns, c.command_id, Input::Command(c)));
        } else if m.topic == EStops::INFO.name {
            let e: EStop = m.value()?;
            if e.engaged {
                inputs.push((m.log_ns, 0, Input::EStop));
            }
        }
    }

    let mut c = Comparison {
        statuses_after_the_last_setpoint: after_last,
        statuses_unplaced: unplaced,
        ..Comparison::default()
    };
    let mut g = Generator::new(pose_to_isometry(&start.tcp), limits, workspace, dt)?;
    // `g` has run `done` cycles; its outputs are compared as they come.
    let mut done = 0u64;
    let step = |g: &mut Generator, done: &mut u64, c: &mut Comparison| {
        *done += 1;
        let k = *done;
        let i = (k - 1) as usize;
        let stamp = rec.setpoints[i].map_or(0, |s| s.stamp_ns);
        let sp = g.step(stamp);
        if let Some(r) = rec.setpoints[i] {
            c.setpoints_compared += 1;
            if sp
                == (RobotSetpoint {
                    stamp_ns: stamp,
                    ..r
                })
            {
                c.setpoints_identical += 1;
            } else {
                c.differ(
                    RobotSetpoints::INFO.name,
                    k,
                    fields(RobotSetpoints::INFO.name, &r, &sp),
                );
            }
        }
        if let Some(r) = rec.statuses[i] {
            c.statuses_compared += 1;
            let s = g.status(&r.control, r.stamp_ns);
            if same_status(&r, &s) {
                c.statuses_identical += 1;
            } else {
                c.differ(
                    MotionStatuses::INFO.name,
                    k,
                    fields(MotionStatuses::INFO.name, &r, &s),
                );
            }
        }
    };
    for (n, (log_ns, id, input)) in inputs.iter().enumerate() {
        let at = rec.cycle_at(*log_ns).min(last);
        let lo = (done + 1).max(at.saturating_sub(WINDOW)).min(last);
        let hi = (at + 1).min(last).max(lo);
        // Checked up to where the next input may have been taken.
        let until = inputs
            .get(n + 1)
            .map_or(last, |(ns, _, _)| {
                rec.cycle_at(*ns).saturating_sub(WINDOW + 1)
            })
            .clamp(hi, last);
        while done + 1 < lo {
            step(&mut g, &mut done, &mut c);
        }
        // Each candidate from a generator that has run to just before it without the input
        // (one step more per candidate); once that generator leaves the recording, the input
        // was taken by then.
        let stamp = |j: u64| rec.setpoints[(j - 1) as usize].map_or(0, |s| s.stamp_ns);
        let mut base = g.clone();
        let mut found = None;
        for k in lo..=hi {
            let mut t = base.clone();
            input.apply(&mut t);
            let reproduces = (k..=until).all(|j| {
                let sp = t.step(stamp(j));
                rec.agrees(j, &sp, &t)
            });
            if reproduces {
                found = Some(k);
                break;
            }
            let sp = base.step(stamp(k));
            if !rec.agrees(k, &sp, &base) {
                break;
            }
        }
        let k = found.unwrap_or(at.max(lo));
        while done + 1 < k {
            step(&mut g, &mut done, &mut c);
        }
        input.apply(&mut g);
        let woke = rec.setpoints[(k - 1) as usize].map_or(*log_ns, |s| s.stamp_ns);
        c.inputs.push(Taken {
            command_id: *id,
            cycle: k,
            after_log_ms: (woke as f64 - *log_ns as f64) * 1e-6,
            found: found.is_some(),
        });
        if found.is_none() {
            c.differ(
                MotionCommands::INFO.name,
                k,
                vec![format!(
                    "command {id}: no cycle from {lo} to {hi} reproduces the recorded setpoints; taken at {k}"
                )],
            );
        }
    }
    while done < last {
        step(&mut g, &mut done, &mut c);
    }
    Ok(c)
}

/// The fields where `b` differs from the recorded `a`, stamps and loop counts left out.
fn fields<T: WireLayout>(topic: &str, a: &T, b: &T) -> Vec<String> {
    let json = |v: &T| {
        let mut data = Vec::new();
        wire::encode_into(v, &mut data);
        decoded(topic, &data, &["stamp_ns", "control"]).unwrap_or_default()
    };
    let mut out = Vec::new();
    diff("", &json(a), &json(b), &mut out);
    if out.is_empty() {
        out.push("the bytes differ (equal values)".into());
    }
    out
}
