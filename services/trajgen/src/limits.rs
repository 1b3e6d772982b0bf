//! Kinematic limits and the workspace box, in SI units (m, rad, s).
//!
//! The six degrees of freedom are the TCP position (x, y, z, m) and its orientation as a
//! rotation vector (rx, ry, rz, rad; see [`crate::motion`]). Limits are per DoF, as in Ruckig:
//! the angular limits bound each rotation-vector component.

use serde::{Deserialize, Serialize};
use softjig_shared::config::MotionConfig;

/// Number of degrees of freedom: x, y, z, rx, ry, rz.
pub const DOF: usize = 6;

/// One value per DoF.
pub type Vec6 = [f64; DOF];

/// Velocity, acceleration and jerk limits per DoF (m/s, m/s², m/s³ for x, y, z; rad/s,
/// rad/s², rad/s³ for rx, ry, rz).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Velocity limits.
    pub max_velocity: Vec6,
    /// Acceleration limits.
    pub max_acceleration: Vec6,
    /// Jerk limits.
    pub max_jerk: Vec6,
}

impl Limits {
    /// The limits of `cell.toml`'s `[motion]` section, converted from mm and deg.
    pub fn from_config(m: &MotionConfig) -> Self {
        let lin = |v: f64| v * 1e-3;
        let ang = |v: f64| v.to_radians();
        let six = |l: f64, a: f64| [lin(l), lin(l), lin(l), ang(a), ang(a), ang(a)];
        Self {
            max_velocity: six(m.max_linear_velocity_mm_s, m.max_angular_velocity_deg_s),
            max_acceleration: six(
                m.max_linear_acceleration_mm_s2,
                m.max_angular_acceleration_deg_s2,
            ),
            max_jerk: six(m.max_linear_jerk_mm_s3, m.max_angular_jerk_deg_s3),
        }
    }

    /// Every limit must be finite and above zero; the error names the field and the DoF.
    pub fn validate(&self) -> Result<(), String> {
        for (name, values) in [
            ("max_velocity", &self.max_velocity),
            ("max_acceleration", &self.max_acceleration),
            ("max_jerk", &self.max_jerk),
        ] {
            for (i, v) in values.iter().enumerate() {
                if !(v.is_finite() && *v > 0.0) {
                    return Err(format!(
                        "limits: {name}[{i}] = {v}: must be a finite number above 0"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The limits with velocities scaled by `scale` ∈ (0, 1].
    pub fn with_velocity_scale(&self, scale: f64) -> Self {
        let mut l = *self;
        for v in &mut l.max_velocity {
            *v *= scale;
        }
        l
    }
}

/// The box the TCP position must stay in, world frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    /// Lower corner.
    pub min_m: [f64; 3],
    /// Upper corner.
    pub max_m: [f64; 3],
}

impl Workspace {
    /// The workspace of `cell.toml`'s `[motion]` section.
    pub fn from_config(m: &MotionConfig) -> Self {
        Self {
            min_m: m.workspace_min_mm.map(|v| v * 1e-3),
            max_m: m.workspace_max_mm.map(|v| v * 1e-3),
        }
    }

    /// An unbounded workspace (offline planning).
    pub fn unbounded() -> Self {
        Self {
            min_m: [f64::NEG_INFINITY; 3],
            max_m: [f64::INFINITY; 3],
        }
    }

    /// The first axis on which `p` lies outside, as (axis, value, min, max).
    pub fn violation(&self, p: &[f64; 3]) -> Option<(usize, f64, f64, f64)> {
        (0..3)
            .find(|&i| !(self.min_m[i]..=self.max_m[i]).contains(&p[i]))
            .map(|i| (i, p[i], self.min_m[i], self.max_m[i]))
    }
}
