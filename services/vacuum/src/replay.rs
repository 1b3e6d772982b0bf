//! The vacuum driver's decisions re-simulated from a bag (`vacuum replay BAG`, what
//! `cargo xtask replay --only vacuum` runs): no network, no clock. The driver's inputs are its
//! commands and the I/O module's pressure readings, which a bag does not hold as such; but each
//! state the driver published carries the reading it had just taken (`pressure_pa`) and is
//! stamped with the time it took it. So the re-simulation steps the same [`Driver`] once per
//! recorded state, at its stamp: the commands it had taken by then (the state's `command_id`
//! names the last), then that reading, then a lost connection, a re-asserted valve or a
//! survived stall where the state says one happened. What it decides (phase, fault and reason,
//! the valves it wants, `jammed`) is compared with the recorded state, field by field.
//!
//! Not re-simulated: a sensor reading out of range (the state keeps the last good reading, so
//! the bad one is not in the bag); it shows as a difference at that state.
//!
//! What this checks is the driver's logic and thresholds against a recorded pressure trace
//! ("would the new leak rate have faulted last night's jam?"), not the module: the pressure,
//! the counters and the connection come from the recording. A step whose exchange failed
//! without a fault (within a stall's budget) is indistinguishable from a reading equal to the
//! last, and is taken as one.

use crate::driver::{Driver, DriverConfig};
use softjig_shared::bag::{BagMessage, decoded, diff};
use softjig_shared::config::CellConfig;
use softjig_shared::topics::{Topic, VacuumCommands, VacuumStates};
use softjig_shared::wire;
use softjig_shared::{VacuumCommand, VacuumFault, VacuumState};

/// The topics the re-simulation reads.
pub const TOPICS: [&str; 2] = [VacuumCommands::INFO.name, VacuumStates::INFO.name];

/// Differences kept with their fields (the rest are counted).
const KEPT: usize = 20;

/// One difference between the bag and the re-simulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// Which recorded state, from 0.
    pub index: usize,
    /// Its stamp, ms after the first.
    pub t_ms: f64,
    /// What differs: `field: old → new`.
    pub fields: Vec<String>,
}

/// The re-simulation's result.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Commands taken.
    pub commands: usize,
    /// States compared (the bag's).
    pub compared: usize,
    /// Identical in every field.
    pub identical: usize,
    /// The first differences, with their fields.
    pub differences: Vec<Difference>,
    /// How many differences there are in all.
    pub different: usize,
}

impl Comparison {
    /// True when every state was identical.
    pub fn identical(&self) -> bool {
        self.different == 0
    }
}

/// Re-simulates the driver recorded in `bag` (its messages, any order) with `cell`'s
/// thresholds: see the module. An error is a bag without the driver's states, or undecodable
/// bytes.
pub fn resimulate(cell: &CellConfig, bag: &[BagMessage]) -> Result<Comparison, String> {
    let mut commands: Vec<(u64, VacuumCommand)> = Vec::new();
    let mut states: Vec<VacuumState> = Vec::new();
    for m in bag {
        if m.topic == VacuumCommands::INFO.name {
            commands.push((m.log_ns, m.value()?));
        } else if m.topic == VacuumStates::INFO.name {
            states.push(m.value()?);
        }
    }
    commands.sort_by_key(|c| c.0);
    states.sort_by_key(|s| s.stamp_ns);
    let Some(t0) = states.first().map(|s| s.stamp_ns) else {
        return Err("the bag holds no vacuum state: recorded without the vacuum driver".into());
    };
    let mut driver = Driver::new(DriverConfig::from_cell(cell));
    let mut c = Comparison::default();
    let mut taken = 0;
    let (mut reasserts, mut stalls) = (0, 0);
    for (i, s) in states.iter().enumerate() {
        let now = s.stamp_ns;
        // The commands it had taken: up to the one the state names (in the order sent).
        if let Some(last) = commands[taken..]
            .iter()
            .position(|(_, cmd)| cmd.command_id == s.command_id)
        {
            for (_, cmd) in &commands[taken..=taken + last] {
                driver.command(cmd, now);
            }
            taken += last + 1;
        }
        if s.fault == VacuumFault::ConnectionLost {
            let why = s.reason.to_string();
            let why = why
                .strip_prefix("I/O module connection lost: ")
                .unwrap_or(&why);
            driver.connection_lost(why, now);
        }
        // In the fault phase a reading only updates the pressure: the same whether the step
        // that lost the connection read one or not.
        driver.update(s.pressure_pa, now);
        if s.valve_reasserts > reasserts {
            driver.valves_reasserted();
        }
        if s.stalls_survived > stalls {
            driver.stall_survived();
        }
        reasserts = s.valve_reasserts;
        stalls = s.stalls_survived;
        let again = driver.state(now, None);
        c.compared += 1;
        if again == *s {
            c.identical += 1;
            continue;
        }
        c.different += 1;
        if c.differences.len() < KEPT {
            let json = |v: &VacuumState| {
                let mut data = Vec::new();
                wire::encode_into(v, &mut data);
                decoded(VacuumStates::INFO.name, &data, &[]).unwrap_or_default()
            };
            let mut fields = Vec::new();
            diff("", &json(s), &json(&again), &mut fields);
            c.differences.push(Difference {
                index: i,
                t_ms: (now - t0) as f64 * 1e-6,
                fields,
            });
        }
    }
    c.commands = taken;
    Ok(c)
}
