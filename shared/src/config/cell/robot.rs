//! `[robot]`: the arm as the cell knows it (home pose; the twin's tracking model).

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The robot arm as the cell knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The TCP's home position (the twin starts there), world frame, mm.
    pub home_position_mm: [f64; 3],
    /// The TCP's home orientation as roll, pitch, yaw (about x, y, z of the world), deg.
    pub home_rpy_deg: [f64; 3],
    /// The twin's tracking lag: a first-order time constant from setpoint to measured pose, ms.
    pub tracking_lag_ms: f64,
    /// Robot-state publication rate, Hz.
    pub state_rate_hz: f64,
    /// Gripper finger speed, mm/s.
    pub gripper_speed_mm_s: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            home_position_mm: [450.0, 0.0, 250.0],
            home_rpy_deg: [180.0, 0.0, 0.0],
            tracking_lag_ms: 5.0,
            state_rate_hz: 500.0,
            gripper_speed_mm_s: 100.0,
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
        c.positive("robot.state_rate_hz", r.state_rate_hz)?;
        c.positive("robot.gripper_speed_mm_s", r.gripper_speed_mm_s)?;
        Ok(())
    }
}
