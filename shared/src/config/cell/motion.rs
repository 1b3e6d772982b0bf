//! `[motion]`: the control loop's rate and the Cartesian TCP limits and workspace.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// Cartesian TCP limits (linear for x, y, z; angular for the rotation vector) and the loop rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Control-loop rate, Hz.
    pub rate_hz: f64,
    /// Motion-status publication rate, Hz.
    pub status_rate_hz: f64,
    /// Linear velocity limit, mm/s.
    pub max_linear_velocity_mm_s: f64,
    /// Linear acceleration limit, mm/s².
    pub max_linear_acceleration_mm_s2: f64,
    /// Linear jerk limit, mm/s³.
    pub max_linear_jerk_mm_s3: f64,
    /// Angular velocity limit, deg/s.
    pub max_angular_velocity_deg_s: f64,
    /// Angular acceleration limit, deg/s².
    pub max_angular_acceleration_deg_s2: f64,
    /// Angular jerk limit, deg/s³.
    pub max_angular_jerk_deg_s3: f64,
    /// Lower corner of the TCP's workspace box, world frame, mm.
    pub workspace_min_mm: [f64; 3],
    /// Upper corner of the TCP's workspace box, world frame, mm.
    pub workspace_max_mm: [f64; 3],
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            status_rate_hz: 50.0,
            max_linear_velocity_mm_s: 500.0,
            max_linear_acceleration_mm_s2: 2000.0,
            max_linear_jerk_mm_s3: 20000.0,
            max_angular_velocity_deg_s: 180.0,
            max_angular_acceleration_deg_s2: 720.0,
            max_angular_jerk_deg_s3: 7200.0,
            workspace_min_mm: [100.0, -400.0, -50.0],
            workspace_max_mm: [800.0, 400.0, 600.0],
        }
    }
}

impl MotionConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let m = self;
        c.positive("motion.rate_hz", m.rate_hz)?;
        c.that(
            m.status_rate_hz.is_finite() && m.status_rate_hz > 0.0 && m.status_rate_hz <= m.rate_hz,
            "motion.status_rate_hz",
            m.status_rate_hz,
            "must be above 0 and at most motion.rate_hz",
        )?;
        c.positive(
            "motion.max_linear_velocity_mm_s",
            m.max_linear_velocity_mm_s,
        )?;
        c.positive(
            "motion.max_linear_acceleration_mm_s2",
            m.max_linear_acceleration_mm_s2,
        )?;
        c.positive("motion.max_linear_jerk_mm_s3", m.max_linear_jerk_mm_s3)?;
        c.positive(
            "motion.max_angular_velocity_deg_s",
            m.max_angular_velocity_deg_s,
        )?;
        c.positive(
            "motion.max_angular_acceleration_deg_s2",
            m.max_angular_acceleration_deg_s2,
        )?;
        c.positive("motion.max_angular_jerk_deg_s3", m.max_angular_jerk_deg_s3)?;
        c.finite_all("motion.workspace_min_mm", &m.workspace_min_mm)?;
        c.finite_all("motion.workspace_max_mm", &m.workspace_max_mm)?;
        for i in 0..3 {
            c.that(
                m.workspace_max_mm[i] > m.workspace_min_mm[i],
                &format!("motion.workspace_max_mm[{i}]"),
                m.workspace_max_mm[i],
                "must be above motion.workspace_min_mm on every axis",
            )?;
        }
        Ok(())
    }
}
