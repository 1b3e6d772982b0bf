//! `[io]`: the I/O module (Modbus TCP address, register map, sensor scale) and the
//! pneumatics' timing and supervision limits.

use super::{ATMOSPHERE_KPA, CellConfig};
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// Where a Modbus value lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegisterKind {
    /// A read-only input register (function code 4).
    Input,
    /// A holding register (function code 3).
    Holding,
}

/// The I/O module and the pneumatics it drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IoConfig {
    /// The I/O module's host (an IP address or a name).
    pub host: String,
    /// The Modbus TCP port.
    pub port: u16,
    /// The Modbus unit id.
    pub unit_id: u8,
    /// Coil address of the vacuum valve (to the pump).
    pub vacuum_valve_coil: u16,
    /// Coil address of the positive-pressure (reset) valve.
    pub reset_valve_coil: u16,
    /// Register address of the pressure sensor.
    pub pressure_register: u16,
    /// Whether the pressure sensor is an input or a holding register.
    pub pressure_register_kind: RegisterKind,
    /// Sensor scale: pressure = raw × scale + offset, kPa per count.
    pub pressure_scale_kpa_per_count: f64,
    /// Sensor offset, kPa.
    pub pressure_offset_kpa: f64,
    /// Lowest plausible reading, kPa gauge; below is a sensor fault.
    pub sensor_min_kpa: f64,
    /// Highest plausible reading, kPa gauge; above is a sensor fault.
    pub sensor_max_kpa: f64,
    /// Length of the positive-pressure reset pulse, ms.
    pub reset_pulse_ms: u64,
    /// Time the pressure must stay at or below the threshold before "jammed", ms.
    pub jam_settle_ms: u64,
    /// Time allowed to reach the threshold, ms.
    pub jam_timeout_ms: u64,
    /// Hysteresis above the threshold before a jammed jig counts as lost, kPa.
    pub jam_hysteresis_kpa: f64,
    /// Pressure rise rate that counts as a leak while jammed, kPa/s.
    pub leak_rate_kpa_s: f64,
    /// State publication rate, Hz.
    pub state_rate_hz: f64,
    /// Vent the jig when the driver exits (SIGINT/SIGTERM).
    pub vent_on_exit: bool,
    /// Timeout of one Modbus request (and of connecting), ms; keep it below
    /// `timing.heartbeat_timeout_ms` so a dead module cannot stall the driver's heartbeat.
    pub request_timeout_ms: u64,
    /// How long the module may leave requests unanswered before it counts as lost, ms. A late
    /// reply (a busy module, a busy host) within it is asked for again and is no fault; a closed
    /// connection is lost at once. Safe for the jig: a module that is only late holds its valves,
    /// so a jammed jig stays jammed; a module that died vents the jig (τ ≈ 0.3 s), which is why
    /// the budget is short and at most 1 s.
    pub stall_budget_ms: u64,
}

impl Default for IoConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 15020,
            unit_id: 1,
            vacuum_valve_coil: 0,
            reset_valve_coil: 1,
            pressure_register: 0,
            pressure_register_kind: RegisterKind::Input,
            pressure_scale_kpa_per_count: 0.01,
            pressure_offset_kpa: -150.0,
            sensor_min_kpa: -101.325,
            sensor_max_kpa: 200.0,
            reset_pulse_ms: 500,
            jam_settle_ms: 500,
            jam_timeout_ms: 5000,
            jam_hysteresis_kpa: 5.0,
            leak_rate_kpa_s: 3.0,
            state_rate_hz: 50.0,
            vent_on_exit: true,
            request_timeout_ms: 100,
            stall_budget_ms: 250,
        }
    }
}

impl IoConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let io = self;
        let j = &cell.jig;
        c.that(
            !io.host.trim().is_empty(),
            "io.host",
            "\"\"",
            "must name a host",
        )?;
        c.that(
            io.port != 0,
            "io.port",
            io.port,
            "must be a TCP port in 1..=65535",
        )?;
        c.that(
            io.vacuum_valve_coil != io.reset_valve_coil,
            "io.reset_valve_coil",
            io.reset_valve_coil,
            "overlaps io.vacuum_valve_coil: each valve needs its own coil",
        )?;
        c.that(
            io.pressure_scale_kpa_per_count.is_finite() && io.pressure_scale_kpa_per_count != 0.0,
            "io.pressure_scale_kpa_per_count",
            io.pressure_scale_kpa_per_count,
            "must be a finite, non-zero scale",
        )?;
        c.finite("io.pressure_offset_kpa", io.pressure_offset_kpa)?;
        c.that(
            io.sensor_min_kpa.is_finite() && io.sensor_min_kpa >= -ATMOSPHERE_KPA,
            "io.sensor_min_kpa",
            io.sensor_min_kpa,
            "must be at or above absolute vacuum (−101.325 kPa gauge)",
        )?;
        c.that(
            io.sensor_max_kpa.is_finite() && io.sensor_max_kpa > io.sensor_min_kpa,
            "io.sensor_max_kpa",
            io.sensor_max_kpa,
            "must be above io.sensor_min_kpa",
        )?;
        c.that(
            j.jam_threshold_kpa > io.sensor_min_kpa,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "lies below the sensor's range (io.sensor_min_kpa) and could never be read",
        )?;
        c.that(
            io.reset_pulse_ms > 0,
            "io.reset_pulse_ms",
            io.reset_pulse_ms,
            "must be above 0",
        )?;
        c.that(
            io.jam_timeout_ms > io.jam_settle_ms,
            "io.jam_timeout_ms",
            io.jam_timeout_ms,
            "must be longer than io.jam_settle_ms",
        )?;
        c.that(
            io.jam_hysteresis_kpa.is_finite() && io.jam_hysteresis_kpa >= 0.0,
            "io.jam_hysteresis_kpa",
            io.jam_hysteresis_kpa,
            "must be a finite number ≥ 0",
        )?;
        c.positive("io.leak_rate_kpa_s", io.leak_rate_kpa_s)?;
        c.positive("io.state_rate_hz", io.state_rate_hz)?;
        c.that(
            io.stall_budget_ms >= io.request_timeout_ms && io.stall_budget_ms <= 1000,
            "io.stall_budget_ms",
            io.stall_budget_ms,
            "must be at least io.request_timeout_ms (one unanswered request) and at most 1000 ms \
             (a dead module vents the jig)",
        )?;
        Ok(())
    }
}
