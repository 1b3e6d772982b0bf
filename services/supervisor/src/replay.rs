//! The supervisor re-simulated from a bag (`supervisor --mode replay --bag BAG`, what
//! `cargo xtask replay --only supervisor` runs): no IPC and no other process. The supervisor
//! answers streams, not requests, and its decisions hang on time (dwells, timeouts), so a live
//! replay at the wall clock would not be deterministic. Here the bag's inputs of the cycle
//! (plans, motion statuses, robot and vacuum states, grades, sightings, E-stops) go to the same
//! [`Cycle`] the live supervisor runs, in recorded order, with **the bag's log time as its
//! clock** and the driver's tick every [`TICK_MS`] on that clock; what it sends (plan, motion,
//! vacuum and grade requests, its states) is compared with what the bag holds, message by
//! message per topic, field by field.
//!
//! Not re-simulated: what the driver decides outside the machine (a lost heartbeat, a dead
//! node), and the stamps it puts on its messages at send time (`stamp_ns`, left out of the
//! comparison). The times of the answers are reported, not compared: the live supervisor woke
//! when its inputs came, the re-simulation at the recorder's log time of each (ties, within one
//! pass of the recorder, by publish time).

use crate::cycle::{Command, Cycle, Event};
use softjig_shared::bag::{BagMessage, decoded, diff};
use softjig_shared::config::CellConfig;
use softjig_shared::topics::{
    CavityGrades, EStops, GradeRequests, MotionCommands, MotionStatuses, PlacementGrades,
    PlanRequests, Plans, RobotStates, Sightings, SupervisorStates, Topic, VacuumCommands,
    VacuumStates,
};
use softjig_shared::wire;
use softjig_shared::{CellState, EStop, PlanRequest, SupervisorState};

/// The driver's tick, ms: timeouts and dwells are decided on it.
pub const TICK_MS: u64 = 20;

/// The topics the supervisor consumes that the machine sees (heartbeats are the driver's).
pub const INPUTS: [&str; 8] = [
    Plans::INFO.name,
    MotionStatuses::INFO.name,
    RobotStates::INFO.name,
    VacuumStates::INFO.name,
    CavityGrades::INFO.name,
    PlacementGrades::INFO.name,
    Sightings::INFO.name,
    EStops::INFO.name,
];

/// The topics the supervisor publishes that the re-simulation compares.
pub const OUTPUTS: [&str; 5] = [
    PlanRequests::INFO.name,
    MotionCommands::INFO.name,
    VacuumCommands::INFO.name,
    GradeRequests::INFO.name,
    SupervisorStates::INFO.name,
];

/// One difference between the bag and the re-simulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// The topic.
    pub topic: String,
    /// Which of the topic's messages, from 0 (in the bag's order).
    pub index: usize,
    /// What differs: `field: old → new` per field, or that one side has no such message.
    pub fields: Vec<String>,
}

/// The re-simulation's result.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// The parts of the recorded run, in cycle order, as its states and plan requests name them.
    pub parts: Vec<String>,
    /// Inputs fed to the machine.
    pub inputs: usize,
    /// The supervisor's messages compared (the bag's).
    pub compared: usize,
    /// Identical in every field but the send-time stamps.
    pub identical: usize,
    /// Every difference.
    pub differences: Vec<Difference>,
    /// Per topic, of the messages that agree: how much later the live supervisor sent each
    /// than the re-simulation did.
    pub lags: Vec<Lag>,
}

/// How much later the live supervisor sent a topic's messages than the re-simulation did, by
/// each message's stamp where it has one, else by the recorder's log time (which adds the
/// recorder's own delay).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Lag {
    /// The topic.
    pub topic: String,
    /// The largest, ms (negative: earlier).
    pub worst_ms: f64,
    /// The mean, ms.
    pub mean_ms: f64,
}

impl Comparison {
    /// True when every message was identical and none was missing or extra.
    pub fn identical(&self) -> bool {
        self.differences.is_empty()
    }
}

/// The recorded run's parts by cycle: cycle 0's from its first plan request, each later one
/// from the plan asked ahead for it (ahead requests go out once per cycle, in cycle order), and
/// every cycle a state names (which must agree).
fn parts(states: &[SupervisorState], requests: &[PlanRequest]) -> Result<Vec<String>, String> {
    let mut parts: Vec<Option<String>> = Vec::new();
    let mut set = |i: usize, part: String| -> Result<(), String> {
        if parts.len() <= i {
            parts.resize(i + 1, None);
        }
        match &parts[i] {
            Some(p) if *p != part => Err(format!(
                "the bag names two parts for cycle {i}: {p} and {part}"
            )),
            _ => {
                parts[i] = Some(part);
                Ok(())
            }
        }
    };
    for s in states {
        if matches!(s.state, CellState::LocateJig | CellState::ShowStamp) {
            return Err(
                "a calibration run: the re-simulation replays the cycle (supervisor --mode cycle)"
                    .into(),
            );
        }
        if !s.part.is_empty() && !matches!(s.state, CellState::Done | CellState::Safe) {
            set(s.cycle as usize, s.part.to_string())?;
        }
    }
    if let Some(first) = requests.iter().find(|r| !r.ahead) {
        set(0, first.part.to_string())?;
    }
    let mut seen = Vec::new();
    for r in requests.iter().filter(|r| r.ahead) {
        if !seen.contains(&r.request_id) {
            seen.push(r.request_id);
            set(seen.len(), r.part.to_string())?;
        }
    }
    if parts.is_empty() {
        return Err("the bag names no part: its cycle never started".into());
    }
    parts
        .into_iter()
        .enumerate()
        .map(|(i, p)| p.ok_or_else(|| format!("the bag names no part for cycle {i}")))
        .collect()
}

/// Re-simulates the recorded run `bag` (its messages, any order) with `cell`: see the module.
/// An error is a bag the re-simulation cannot start from (no supervisor state, a calibration
/// run, undecodable bytes); a run that goes another way is a [`Comparison`] with differences.
pub fn resimulate(cell: &CellConfig, bag: &[BagMessage]) -> Result<Comparison, String> {
    let mut msgs: Vec<&BagMessage> = bag
        .iter()
        .filter(|m| INPUTS.contains(&m.topic.as_str()) || OUTPUTS.contains(&m.topic.as_str()))
        .collect();
    // Within one of the recorder's passes (one log time), by publish time: a cause before its
    // effect where both are stamped.
    msgs.sort_by_key(|m| (m.log_ns, m.publish_ns));
    // The states of the status round trip before the cycle are not the machine's.
    let before_cycle = |m: &BagMessage| {
        m.topic == SupervisorStates::INFO.name
            && wire::read::<SupervisorState>(&m.data)
                .is_ok_and(|s| matches!(s.state, CellState::Startup | CellState::StatusRoundTrip))
    };
    let Some(start) = msgs
        .iter()
        .position(|m| m.topic == SupervisorStates::INFO.name && !before_cycle(m))
    else {
        return Err(
            "the bag holds no state of the cycle: recorded without a supervisor in cycle mode"
                .into(),
        );
    };
    let mut i = 0;
    msgs.retain(|m| {
        i += 1;
        i > start || !before_cycle(m)
    });
    let of = |topic: &'static str| msgs.iter().copied().filter(move |m| m.topic == topic);
    let states: Vec<SupervisorState> = of(SupervisorStates::INFO.name)
        .map(BagMessage::value)
        .collect::<Result<_, _>>()?;
    let requests: Vec<PlanRequest> = of(PlanRequests::INFO.name)
        .map(BagMessage::value)
        .collect::<Result<_, _>>()?;
    let first = states[0];
    let parts = parts(&states, &requests)?;
    // The cycle started just before it published its first state (the driver stamps states
    // as it sends them).
    let t0 = first.stamp_ns.min(
        of(SupervisorStates::INFO.name)
            .next()
            .map_or(0, |m| m.log_ns),
    );
    let ms = |ns: u64| ns.saturating_sub(t0) / 1_000_000;

    let mut cycle = Cycle::new(cell, parts.clone());
    let (mut cmds, mut recs) = (Vec::new(), Vec::new());
    let mut sent: Vec<(&'static str, u64, Vec<u8>)> = Vec::new();
    let mut take = |cmds: &mut Vec<Command>, now: u64| {
        for c in cmds.drain(..) {
            let mut data = Vec::new();
            let topic = match c {
                Command::Plan(r) => {
                    wire::encode_into(&r, &mut data);
                    PlanRequests::INFO.name
                }
                Command::Motion(m) => {
                    wire::encode_into(&m, &mut data);
                    MotionCommands::INFO.name
                }
                Command::Vacuum(v) => {
                    wire::encode_into(&v, &mut data);
                    VacuumCommands::INFO.name
                }
                Command::Grade(g) => {
                    wire::encode_into(&g, &mut data);
                    GradeRequests::INFO.name
                }
                Command::State(s) => {
                    wire::encode_into(&s, &mut data);
                    SupervisorStates::INFO.name
                }
            };
            sent.push((topic, now, data));
        }
    };
    cycle.start(0, &mut cmds, &mut recs);
    take(&mut cmds, 0);
    let mut tick = TICK_MS;
    let mut inputs = 0;
    let end = msgs.last().map_or(0, |m| ms(m.log_ns));
    for m in msgs.iter().filter(|m| INPUTS.contains(&m.topic.as_str())) {
        let now = ms(m.log_ns);
        while tick <= now {
            cycle.on(&Event::Tick, tick, &mut cmds, &mut recs);
            take(&mut cmds, tick);
            tick += TICK_MS;
        }
        let ev = match m.topic.as_str() {
            t if t == Plans::INFO.name => Event::Plan(m.value()?),
            t if t == MotionStatuses::INFO.name => Event::Motion(m.value()?),
            t if t == RobotStates::INFO.name => Event::Robot(m.value()?),
            t if t == VacuumStates::INFO.name => Event::Vacuum(m.value()?),
            t if t == CavityGrades::INFO.name => Event::Cavity(m.value()?),
            t if t == PlacementGrades::INFO.name => Event::Placement(m.value()?),
            t if t == Sightings::INFO.name => Event::Sighting(m.value()?),
            _ => {
                let e: EStop = m.value()?;
                cycle.on_estop(&e, now, &mut cmds, &mut recs);
                take(&mut cmds, now);
                inputs += 1;
                continue;
            }
        };
        cycle.on(&ev, now, &mut cmds, &mut recs);
        take(&mut cmds, now);
        inputs += 1;
    }
    // The ticks to the bag's end: a dwell or a timeout after the last input.
    while tick <= end {
        cycle.on(&Event::Tick, tick, &mut cmds, &mut recs);
        take(&mut cmds, tick);
        tick += TICK_MS;
    }

    let mut c = Comparison {
        parts,
        inputs,
        ..Comparison::default()
    };
    for topic in OUTPUTS {
        let mut lags = Vec::new();
        let recorded: Vec<&&BagMessage> = msgs.iter().filter(|m| m.topic == topic).collect();
        let replayed: Vec<&(&str, u64, Vec<u8>)> = sent.iter().filter(|s| s.0 == topic).collect();
        for i in 0..recorded.len().max(replayed.len()) {
            let fields = match (recorded.get(i), replayed.get(i)) {
                (Some(r), Some((_, at, data))) => {
                    c.compared += 1;
                    let mut fields = Vec::new();
                    diff(
                        "",
                        &decoded(topic, &r.data, &["stamp_ns"])?,
                        &decoded(topic, data, &["stamp_ns"])?,
                        &mut fields,
                    );
                    if fields.is_empty() {
                        c.identical += 1;
                        lags.push(ms(r.publish_ns) as f64 - *at as f64);
                        continue;
                    }
                    fields
                }
                (Some(_), None) => {
                    c.compared += 1;
                    vec!["not sent in the re-simulation".into()]
                }
                (None, _) => vec!["sent in the re-simulation, not in the bag".into()],
            };
            c.differences.push(Difference {
                topic: topic.into(),
                index: i,
                fields,
            });
        }
        if !lags.is_empty() {
            c.lags.push(Lag {
                topic: topic.into(),
                worst_ms: lags.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                mean_ms: lags.iter().sum::<f64>() / lags.len() as f64,
            });
        }
    }
    Ok(c)
}
