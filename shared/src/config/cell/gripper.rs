//! `[gripper]`: the two-finger parallel gripper's geometry.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The two-finger parallel gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GripperConfig {
    /// Largest opening between the fingers, mm.
    pub stroke_mm: f64,
    /// Finger width across the grasp axis, mm.
    pub finger_width_mm: f64,
    /// Finger thickness along the grasp axis, mm.
    pub finger_thickness_mm: f64,
    /// Finger length from palm to tip, mm.
    pub finger_length_mm: f64,
    /// Palm width (along the grasp axis), mm.
    pub palm_width_mm: f64,
    /// Palm depth (across the grasp axis), mm.
    pub palm_depth_mm: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            stroke_mm: 85.0,
            finger_width_mm: 20.0,
            finger_thickness_mm: 8.0,
            finger_length_mm: 45.0,
            palm_width_mm: 110.0,
            palm_depth_mm: 40.0,
        }
    }
}

impl GripperConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let g = self;
        c.positive("gripper.stroke_mm", g.stroke_mm)?;
        c.positive("gripper.finger_width_mm", g.finger_width_mm)?;
        c.positive("gripper.finger_thickness_mm", g.finger_thickness_mm)?;
        c.positive("gripper.finger_length_mm", g.finger_length_mm)?;
        c.positive("gripper.palm_width_mm", g.palm_width_mm)?;
        c.positive("gripper.palm_depth_mm", g.palm_depth_mm)?;
        Ok(())
    }
}
