//! `[grader]`: the camera grader's filters, registration and pass limits.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The camera grader: filters, registration and pass limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraderConfig {
    /// Voxel edge of the downsampling, mm.
    pub voxel_mm: f64,
    /// Correspondence distance of the registration, mm.
    pub max_distance_mm: f64,
    /// A cavity passes when its inlier RMSE is at most this, mm (paper: at most 4.4 mm).
    pub cavity_rmse_limit_mm: f64,
    /// ... and at least this fraction of the observed points has a correspondence.
    pub cavity_min_fitness: f64,
    /// ... and the registration moved the observed cavity at most this far onto the plan, mm.
    pub cavity_offset_limit_mm: f64,
    /// A placement passes within this position error, mm (paper: 5 mm).
    pub placement_position_mm: f64,
    /// ... and this angle error, deg (paper: 5°).
    pub placement_angle_deg: f64,
    /// A placement fit matching less than this fraction of the model's points found no part.
    pub placement_min_fitness: f64,
    /// Locating a part on the pick table: points this close to the table are the table, mm
    /// (above the depth noise there: about 3σ).
    pub pick_table_band_mm: f64,
    /// ... turns about the vertical tried per resting pose in the global step.
    pub pick_yaw_steps: u32,
    /// ... a fit matching less than this fraction of the part's visible model is no part.
    pub pick_min_fitness: f64,
}

impl Default for GraderConfig {
    fn default() -> Self {
        Self {
            voxel_mm: 2.0,
            max_distance_mm: 5.0,
            cavity_rmse_limit_mm: 4.4,
            cavity_min_fitness: 0.5,
            cavity_offset_limit_mm: 3.0,
            placement_position_mm: 5.0,
            placement_angle_deg: 5.0,
            placement_min_fitness: 0.3,
            pick_table_band_mm: 2.5,
            pick_yaw_steps: 12,
            pick_min_fitness: 0.6,
        }
    }
}

impl GraderConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let gr = self;
        c.that(
            gr.voxel_mm.is_finite() && gr.voxel_mm >= 0.0,
            "grader.voxel_mm",
            gr.voxel_mm,
            "must be a finite number ≥ 0 (0: no downsampling)",
        )?;
        c.positive("grader.max_distance_mm", gr.max_distance_mm)?;
        c.positive("grader.cavity_rmse_limit_mm", gr.cavity_rmse_limit_mm)?;
        c.that(
            (0.0..=1.0).contains(&gr.cavity_min_fitness),
            "grader.cavity_min_fitness",
            gr.cavity_min_fitness,
            "must be in [0, 1]",
        )?;
        c.that(
            (0.0..=1.0).contains(&gr.placement_min_fitness),
            "grader.placement_min_fitness",
            gr.placement_min_fitness,
            "must be in [0, 1]",
        )?;
        c.that(
            (0.0..=1.0).contains(&gr.pick_min_fitness),
            "grader.pick_min_fitness",
            gr.pick_min_fitness,
            "must be in [0, 1]",
        )?;
        c.positive("grader.pick_table_band_mm", gr.pick_table_band_mm)?;
        c.that(
            (1..=360).contains(&gr.pick_yaw_steps),
            "grader.pick_yaw_steps",
            gr.pick_yaw_steps,
            "must be 1 to 360",
        )?;
        c.positive("grader.cavity_offset_limit_mm", gr.cavity_offset_limit_mm)?;
        c.positive("grader.placement_position_mm", gr.placement_position_mm)?;
        c.positive("grader.placement_angle_deg", gr.placement_angle_deg)?;
        Ok(())
    }
}
