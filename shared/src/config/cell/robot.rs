//! `[robot]`: the arm as the cell knows it: its home pose, how the robot bridge reaches its
//! controller (a Universal Robots arm over RTDE, its Robotiq gripper, its dashboard), the
//! control program's servo and watchdog, and the twin's tracking model.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The arm's controller family: it sets the RTDE rate the controller can stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Controller {
    /// An e-Series controller (RTDE up to 500 Hz, a 2 ms servo cycle).
    ESeries,
    /// A CB3 controller (RTDE up to 125 Hz, an 8 ms servo cycle).
    Cb3,
}

impl Controller {
    /// The highest RTDE output rate, Hz.
    pub fn max_rtde_hz(self) -> f64 {
        match self {
            Self::ESeries => 500.0,
            Self::Cb3 => 125.0,
        }
    }
}

/// The robot arm as the cell knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The TCP's home position (the twin starts there), world frame, mm.
    pub home_position_mm: [f64; 3],
    /// The TCP's home orientation as roll, pitch, yaw (about x, y, z of the world), deg.
    pub home_rpy_deg: [f64; 3],
    /// The twin's tracking lag: a first-order time constant from its controller's target to
    /// the measured pose, ms.
    pub tracking_lag_ms: f64,
    /// Gripper finger speed, mm/s.
    pub gripper_speed_mm_s: f64,
    /// The arm controller's host (an IP address or a name); the twin serves on loopback.
    pub host: String,
    /// The controller family.
    pub controller: Controller,
    /// RTDE port.
    pub rtde_port: u16,
    /// The script interface the control program is sent to (30002 primary, 30003 secondary).
    pub script_port: u16,
    /// The dashboard server's port.
    pub dashboard_port: u16,
    /// The Robotiq URCap's gripper socket.
    pub gripper_port: u16,
    /// Connecting, and every reply, within this, ms.
    pub connect_timeout_ms: u64,
    /// The RTDE output rate the bridge asks for, Hz (at most 500 e-Series, 125 CB3).
    pub rtde_frequency_hz: f64,
    /// `servoj`'s lookahead time, s (UR: 0.03 to 0.2): smooths, and lags, the motion.
    pub servo_lookahead_s: f64,
    /// `servoj`'s proportional gain (UR: 100 to 2000).
    pub servo_gain: f64,
    /// Controller cycles without a new target before the control program stops the arm.
    pub watchdog_cycles: u32,
    /// The control program's `stopl` deceleration, m/s².
    pub stop_deceleration_m_s2: f64,
    /// RTDE periods without a data package before the bridge reports the controller lost.
    pub stale_periods: u32,
    /// The robot's base in the world frame: position, mm.
    pub base_position_mm: [f64; 3],
    /// The robot's base in the world frame: roll, pitch, yaw (about x, y, z), deg.
    pub base_rpy_deg: [f64; 3],
    /// Robotiq speed (`SPE`, 0 to 255).
    pub gripper_speed: u8,
    /// Robotiq force (`FOR`, 0 to 255).
    pub gripper_force: u8,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            home_position_mm: [450.0, 0.0, 250.0],
            home_rpy_deg: [180.0, 0.0, 0.0],
            tracking_lag_ms: 5.0,
            gripper_speed_mm_s: 100.0,
            host: "127.0.0.1".into(),
            controller: Controller::ESeries,
            rtde_port: 30004,
            script_port: 30002,
            dashboard_port: 29999,
            gripper_port: 63352,
            connect_timeout_ms: 1000,
            rtde_frequency_hz: 500.0,
            servo_lookahead_s: 0.03,
            servo_gain: 1000.0,
            watchdog_cycles: 10,
            stop_deceleration_m_s2: 3.0,
            stale_periods: 3,
            base_position_mm: [0.0; 3],
            base_rpy_deg: [0.0; 3],
            gripper_speed: 255,
            gripper_force: 100,
        }
    }
}

impl RobotConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let r = self;
        let m = &cell.motion;
        c.finite_all("robot.home_position_mm", &r.home_position_mm)?;
        c.finite_all("robot.home_rpy_deg", &r.home_rpy_deg)?;
        for i in 0..3 {
            c.that(
                (m.workspace_min_mm[i]..=m.workspace_max_mm[i]).contains(&r.home_position_mm[i]),
                &format!("robot.home_position_mm[{i}]"),
                r.home_position_mm[i],
                "must lie inside the motion workspace",
            )?;
        }
        c.positive("robot.tracking_lag_ms", r.tracking_lag_ms)?;
        c.positive("robot.gripper_speed_mm_s", r.gripper_speed_mm_s)?;
        c.that(
            !r.host.trim().is_empty(),
            "robot.host",
            &r.host,
            "must name a host",
        )?;
        for (field, port) in [
            ("robot.rtde_port", r.rtde_port),
            ("robot.script_port", r.script_port),
            ("robot.dashboard_port", r.dashboard_port),
            ("robot.gripper_port", r.gripper_port),
        ] {
            c.that(port != 0, field, port, "must be a port (1 to 65535)")?;
        }
        c.that(
            (1..=60_000).contains(&r.connect_timeout_ms),
            "robot.connect_timeout_ms",
            r.connect_timeout_ms,
            "must be 1 to 60000 ms",
        )?;
        c.positive("robot.rtde_frequency_hz", r.rtde_frequency_hz)?;
        c.that(
            r.rtde_frequency_hz <= r.controller.max_rtde_hz(),
            "robot.rtde_frequency_hz",
            r.rtde_frequency_hz,
            &format!(
                "must be at most {} Hz for a {:?} controller",
                r.controller.max_rtde_hz(),
                r.controller
            ),
        )?;
        c.that(
            (0.03..=0.2).contains(&r.servo_lookahead_s),
            "robot.servo_lookahead_s",
            r.servo_lookahead_s,
            "must be 0.03 to 0.2 s (servoj's range)",
        )?;
        c.that(
            (100.0..=2000.0).contains(&r.servo_gain),
            "robot.servo_gain",
            r.servo_gain,
            "must be 100 to 2000 (servoj's range)",
        )?;
        c.that(
            (1..=500).contains(&r.watchdog_cycles),
            "robot.watchdog_cycles",
            r.watchdog_cycles,
            "must be 1 to 500 controller cycles",
        )?;
        c.positive("robot.stop_deceleration_m_s2", r.stop_deceleration_m_s2)?;
        c.that(
            (1..=100).contains(&r.stale_periods),
            "robot.stale_periods",
            r.stale_periods,
            "must be 1 to 100 RTDE periods",
        )?;
        c.finite_all("robot.base_position_mm", &r.base_position_mm)?;
        c.finite_all("robot.base_rpy_deg", &r.base_rpy_deg)?;
        Ok(())
    }
}
