//! The jig's pneumatics as one state machine: commands and pressure readings in, valve states
//! and the published [`VacuumState`] out. Pure logic (time is passed in), unit-tested without a
//! network.
//!
//! | phase | valves (vacuum, reset) | leaves when |
//! |---|---|---|
//! | `Vented` | off, off | a command |
//! | `Resetting` | off, on | the pulse (`reset_pulse_ms`) is over → `Vented` |
//! | `Evacuating` | on, off | p ≤ threshold → `Settling`; not within `jam_timeout_ms` → fault |
//! | `Settling` | on, off | p ≤ threshold + hysteresis for `jam_settle_ms` → `Jammed`; p above → `Evacuating` |
//! | `Jammed` | on, off | p rises faster than `leak_rate_kpa_s`, or above threshold + hysteresis → leak fault |
//! | `Fault` | as they were (the I/O module keeps its outputs) | only a new command |
//!
//! A sensor reading outside `[sensor_min_kpa, sensor_max_kpa]` and a lost connection are faults
//! at once; `jammed` is true only in `Jammed` with no fault, so a lost connection never claims a
//! jammed jig. `Release` vents (both valves off: the 3/2 vacuum valve vents when off); `Hold`
//! keeps the valves and the phase.

use softjig_shared::config::CellConfig;
use softjig_shared::{
    Reason, Text, VacuumAction, VacuumCommand, VacuumFault, VacuumPhase, VacuumState,
};

/// The driver's thresholds and times, in Pa and ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverConfig {
    /// Jammed at or below this gauge pressure, Pa.
    pub threshold_pa: f64,
    /// A jammed jig counts as lost above threshold + hysteresis, Pa.
    pub hysteresis_pa: f64,
    /// Time at or below the threshold before "jammed", ns.
    pub settle_ns: u64,
    /// Time allowed to reach the threshold, ns.
    pub timeout_ns: u64,
    /// The reset pulse, ns.
    pub reset_pulse_ns: u64,
    /// Pressure rise rate that counts as a leak while jammed, Pa/s.
    pub leak_rate_pa_s: f64,
    /// Window over which the leak rate is measured, ns.
    pub leak_window_ns: u64,
    /// Lowest plausible reading, Pa.
    pub sensor_min_pa: f64,
    /// Highest plausible reading, Pa.
    pub sensor_max_pa: f64,
}

impl DriverConfig {
    /// From `cell.toml` (kPa and ms → Pa and ns).
    pub fn from_cell(cell: &CellConfig) -> Self {
        let io = &cell.io;
        Self {
            threshold_pa: cell.jig.jam_threshold_kpa * 1e3,
            hysteresis_pa: io.jam_hysteresis_kpa * 1e3,
            settle_ns: io.jam_settle_ms * 1_000_000,
            timeout_ns: io.jam_timeout_ms * 1_000_000,
            reset_pulse_ns: io.reset_pulse_ms * 1_000_000,
            leak_rate_pa_s: io.leak_rate_kpa_s * 1e3,
            leak_window_ns: 250_000_000,
            sensor_min_pa: io.sensor_min_kpa * 1e3,
            sensor_max_pa: io.sensor_max_kpa * 1e3,
        }
    }
}

/// Valve outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Valves {
    /// To the pump when on, vented when off.
    pub vacuum: bool,
    /// Positive pressure when on.
    pub reset: bool,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Driver {
    cfg: DriverConfig,
    phase: VacuumPhase,
    fault: VacuumFault,
    reason: Reason,
    command_id: u64,
    valves: Valves,
    phase_since_ns: u64,
    command_at_ns: u64,
    leak_ref: Option<(u64, f64)>,
    pressure_pa: f64,
    reasserts: u32,
    stalls_survived: u32,
}

impl Driver {
    /// A driver that believes the jig vented (it writes that at start).
    pub fn new(cfg: DriverConfig) -> Self {
        Self {
            cfg,
            phase: VacuumPhase::Vented,
            fault: VacuumFault::None,
            reason: Text::empty(),
            command_id: 0,
            valves: Valves::default(),
            phase_since_ns: 0,
            command_at_ns: 0,
            leak_ref: None,
            pressure_pa: 0.0,
            reasserts: 0,
            stalls_survived: 0,
        }
    }

    fn enter(&mut self, phase: VacuumPhase, now_ns: u64) {
        self.phase = phase;
        self.phase_since_ns = now_ns;
        self.leak_ref = None;
    }

    fn fault(&mut self, fault: VacuumFault, reason: String, now_ns: u64) {
        if self.fault == VacuumFault::None {
            self.fault = fault;
            self.reason = Text::new(&reason);
            self.enter(VacuumPhase::Fault, now_ns);
        }
    }

    /// Takes a command; any command clears a fault (the only way out of one).
    pub fn command(&mut self, cmd: &VacuumCommand, now_ns: u64) {
        self.command_id = cmd.command_id;
        self.command_at_ns = now_ns;
        if cmd.action != VacuumAction::Hold || self.phase == VacuumPhase::Fault {
            self.fault = VacuumFault::None;
            self.reason = Text::empty();
        }
        match cmd.action {
            VacuumAction::Reset => {
                self.valves = Valves {
                    vacuum: false,
                    reset: true,
                };
                self.enter(VacuumPhase::Resetting, now_ns);
            }
            VacuumAction::Jam => {
                self.valves = Valves {
                    vacuum: true,
                    reset: false,
                };
                self.enter(VacuumPhase::Evacuating, now_ns);
            }
            VacuumAction::Release => {
                self.valves = Valves::default();
                self.enter(VacuumPhase::Vented, now_ns);
            }
            VacuumAction::Hold => {
                if self.phase == VacuumPhase::Fault {
                    // Holding after a fault: keep the valves, leave the fault phase.
                    let phase = if self.valves.vacuum {
                        VacuumPhase::Evacuating
                    } else {
                        VacuumPhase::Vented
                    };
                    self.enter(phase, now_ns);
                }
            }
        }
    }

    /// The module's valves were found other than the driver had set them (`found`) and have
    /// been written again. Counted in the state; returns the count. The pressure transient while they were wrong
    /// is explained, so the leak-rate window starts afresh; the absolute limit (threshold +
    /// hysteresis) still guards the jam.
    pub fn valves_reasserted(&mut self) -> u32 {
        self.reasserts += 1;
        self.leak_ref = None;
        self.reasserts
    }

    /// The module answered again after a stall shorter than the stall budget; returns the
    /// count.
    pub fn stall_survived(&mut self) -> u32 {
        self.stalls_survived += 1;
        self.stalls_survived
    }

    /// The connection to the I/O module was lost: a fault at once, never "jammed".
    pub fn connection_lost(&mut self, why: &str, now_ns: u64) {
        self.fault(
            VacuumFault::ConnectionLost,
            format!("I/O module connection lost: {why}"),
            now_ns,
        );
    }

    /// Takes a pressure reading (gauge, Pa) and advances the phases; returns the valves the
    /// I/O module must have.
    pub fn update(&mut self, pressure_pa: f64, now_ns: u64) -> Valves {
        let c = self.cfg;
        if !(pressure_pa.is_finite() && (c.sensor_min_pa..=c.sensor_max_pa).contains(&pressure_pa))
        {
            self.fault(
                VacuumFault::SensorOutOfRange,
                format!(
                    "pressure sensor reads {:.1} kPa, outside [{:.1}, {:.1}] kPa",
                    pressure_pa * 1e-3,
                    c.sensor_min_pa * 1e-3,
                    c.sensor_max_pa * 1e-3
                ),
                now_ns,
            );
            return self.valves;
        }
        self.pressure_pa = pressure_pa;
        let in_phase = now_ns.saturating_sub(self.phase_since_ns);
        match self.phase {
            VacuumPhase::Vented | VacuumPhase::Fault => {}
            VacuumPhase::Resetting => {
                if in_phase >= c.reset_pulse_ns {
                    self.valves = Valves::default();
                    self.enter(VacuumPhase::Vented, now_ns);
                }
            }
            VacuumPhase::Evacuating => {
                if pressure_pa <= c.threshold_pa {
                    self.enter(VacuumPhase::Settling, now_ns);
                } else if now_ns.saturating_sub(self.command_at_ns) > c.timeout_ns {
                    self.fault(
                        VacuumFault::ThresholdTimeout,
                        format!(
                            "{:.1} kPa after {} ms: the threshold {:.1} kPa was not reached",
                            pressure_pa * 1e-3,
                            c.timeout_ns / 1_000_000,
                            c.threshold_pa * 1e-3
                        ),
                        now_ns,
                    );
                }
            }
            VacuumPhase::Settling => {
                if pressure_pa > c.threshold_pa + c.hysteresis_pa {
                    self.enter(VacuumPhase::Evacuating, now_ns);
                } else if in_phase >= c.settle_ns {
                    self.enter(VacuumPhase::Jammed, now_ns);
                }
            }
            VacuumPhase::Jammed => self.supervise_jammed(pressure_pa, now_ns),
        }
        self.valves
    }

    fn supervise_jammed(&mut self, pressure_pa: f64, now_ns: u64) {
        let c = self.cfg;
        if pressure_pa > c.threshold_pa + c.hysteresis_pa {
            self.fault(
                VacuumFault::Leak,
                format!(
                    "jam lost: {:.1} kPa is above the threshold {:.1} kPa + {:.1} kPa hysteresis",
                    pressure_pa * 1e-3,
                    c.threshold_pa * 1e-3,
                    c.hysteresis_pa * 1e-3
                ),
                now_ns,
            );
            return;
        }
        match self.leak_ref {
            None => self.leak_ref = Some((now_ns, pressure_pa)),
            Some((t0, p0)) if now_ns - t0 >= c.leak_window_ns => {
                let rate = (pressure_pa - p0) / ((now_ns - t0) as f64 * 1e-9);
                if rate > c.leak_rate_pa_s {
                    self.fault(
                        VacuumFault::Leak,
                        format!(
                            "leak: pressure rising {:.2} kPa/s while jammed (limit {:.2} kPa/s)",
                            rate * 1e-3,
                            c.leak_rate_pa_s * 1e-3
                        ),
                        now_ns,
                    );
                } else {
                    self.leak_ref = Some((now_ns, pressure_pa));
                }
            }
            Some(_) => {}
        }
    }

    /// The valves the driver wants now.
    pub fn valves(&self) -> Valves {
        self.valves
    }

    /// The state to publish. `measured` are the valves read back from the module (None when
    /// unknown); `pressure_pa` is the last good reading.
    pub fn state(&self, stamp_ns: u64, measured: Option<Valves>) -> VacuumState {
        let v = measured.unwrap_or(self.valves);
        VacuumState {
            stamp_ns,
            command_id: self.command_id,
            pressure_pa: self.pressure_pa,
            vacuum_valve: v.vacuum,
            reset_valve: v.reset,
            phase: self.phase,
            jammed: self.phase == VacuumPhase::Jammed && self.fault == VacuumFault::None,
            fault: self.fault,
            reason: self.reason,
            valve_reasserts: self.reasserts,
            stalls_survived: self.stalls_survived,
        }
    }

    /// The phase.
    pub fn phase(&self) -> VacuumPhase {
        self.phase
    }
}
