//! `[stamp]`: the filleted triangular-pyramid stamp, its depth scan and its holder.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The stamp: a triangular pyramid with filleted edges, pressed apex-first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StampConfig {
    /// Angle between any two of the pyramid's three edges at the apex, deg. 90° is the cube
    /// corner (three mutually orthogonal faces, the cube's diagonal vertical, each face at 54.7°
    /// to the horizontal); see the planner's docs for why not the paper's "45°".
    pub corner_angle_deg: f64,
    /// Fillet radius of the pyramid's edges and apex, mm.
    pub fillet_radius_mm: f64,
    /// Height of the pyramid from apex to base, mm (designed to match the jig's thickness).
    pub height_mm: f64,
    /// The smallest stamping depth the planner scans, mm.
    pub depth_min_mm: f64,
    /// The largest stamping depth the planner scans, mm.
    pub depth_max_mm: f64,
    /// The planner's depth step, mm.
    pub depth_step_mm: f64,
    /// Where the stamp waits between uses: the TCP grasps its handle there, world frame, mm.
    pub holder_position_mm: [f64; 3],
    /// Width of the stamp's handle between the gripper's fingers, mm.
    pub handle_width_mm: f64,
}

impl Default for StampConfig {
    fn default() -> Self {
        Self {
            corner_angle_deg: 90.0,
            fillet_radius_mm: 3.0,
            height_mm: 45.0,
            depth_min_mm: 8.0,
            depth_max_mm: 30.0,
            depth_step_mm: 1.0,
            holder_position_mm: [300.0, -200.0, 60.0],
            handle_width_mm: 20.0,
        }
    }
}

impl StampConfig {
    /// The held stamp's apex frame (C_f's convention: origin at the apex, z along the axis
    /// toward the handle) in the TCP frame: the TCP grasps the stamp at its top, `height_mm`
    /// above the apex along the TCP's z, the stamp's axis pointing back at the TCP.
    pub fn tcp_to_apex(&self) -> nalgebra::Isometry3<f64> {
        use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.height_mm * 1e-3),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        )
    }

    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let s = self;
        let j = &cell.jig;
        c.that(
            s.corner_angle_deg.is_finite()
                && s.corner_angle_deg > 20.0
                && s.corner_angle_deg < 119.0,
            "stamp.corner_angle_deg",
            s.corner_angle_deg,
            "must be in (20, 119) deg: three faces meet at an apex only below 120 deg",
        )?;
        c.that(
            s.fillet_radius_mm.is_finite() && s.fillet_radius_mm >= 0.0,
            "stamp.fillet_radius_mm",
            s.fillet_radius_mm,
            "must be a finite number ≥ 0",
        )?;
        c.positive("stamp.height_mm", s.height_mm)?;
        c.positive("stamp.depth_min_mm", s.depth_min_mm)?;
        c.positive("stamp.depth_step_mm", s.depth_step_mm)?;
        c.that(
            s.depth_max_mm.is_finite() && s.depth_max_mm > s.depth_min_mm,
            "stamp.depth_max_mm",
            s.depth_max_mm,
            "must be above stamp.depth_min_mm",
        )?;
        c.that(
            s.depth_max_mm <= s.height_mm.min(j.bed_thickness_mm),
            "stamp.depth_max_mm",
            s.depth_max_mm,
            "must not exceed the stamp's height nor the jig's bed thickness",
        )?;
        c.finite_all("stamp.holder_position_mm", &s.holder_position_mm)?;
        c.positive("stamp.handle_width_mm", s.handle_width_mm)?;
        c.that(
            s.handle_width_mm < cell.gripper.stroke_mm,
            "stamp.handle_width_mm",
            s.handle_width_mm,
            "must be narrower than gripper.stroke_mm",
        )?;
        Ok(())
    }
}
