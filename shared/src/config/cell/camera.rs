//! `[camera]`: the depth camera's intrinsics, pose, rate and range (D455-like).

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The depth camera (D455-like by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Depth image width, pixels (at most 848).
    pub width_px: u32,
    /// Depth image height, pixels (at most 480).
    pub height_px: u32,
    /// Focal length x, pixels.
    pub fx_px: f64,
    /// Focal length y, pixels.
    pub fy_px: f64,
    /// Principal point x, pixels.
    pub cx_px: f64,
    /// Principal point y, pixels.
    pub cy_px: f64,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// The optical centre in the world frame, mm.
    pub position_mm: [f64; 3],
    /// The point the optical axis passes through, world frame, mm.
    pub look_at_mm: [f64; 3],
    /// Nearest valid depth, mm.
    pub min_depth_mm: f64,
    /// Farthest valid depth, mm.
    pub max_depth_mm: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 848,
            height_px: 480,
            fx_px: 428.0,
            fy_px: 428.0,
            cx_px: 424.0,
            cy_px: 240.0,
            rate_hz: 30.0,
            position_mm: [450.0, -200.0, 500.0],
            look_at_mm: [450.0, 0.0, 0.0],
            min_depth_mm: 400.0,
            max_depth_mm: 6000.0,
        }
    }
}

impl CameraConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let cam = self;
        c.that(
            (1..=crate::DEPTH_WIDTH).contains(&cam.width_px),
            "camera.width_px",
            cam.width_px,
            "must be in 1..=848 (one D455 depth frame)",
        )?;
        c.that(
            (1..=crate::DEPTH_HEIGHT).contains(&cam.height_px),
            "camera.height_px",
            cam.height_px,
            "must be in 1..=480 (one D455 depth frame)",
        )?;
        c.positive("camera.fx_px", cam.fx_px)?;
        c.positive("camera.fy_px", cam.fy_px)?;
        c.finite("camera.cx_px", cam.cx_px)?;
        c.finite("camera.cy_px", cam.cy_px)?;
        c.positive("camera.rate_hz", cam.rate_hz)?;
        c.finite_all("camera.position_mm", &cam.position_mm)?;
        c.finite_all("camera.look_at_mm", &cam.look_at_mm)?;
        c.that(
            cam.position_mm != cam.look_at_mm,
            "camera.look_at_mm",
            format!("{:?}", cam.look_at_mm),
            "must differ from camera.position_mm",
        )?;
        c.positive("camera.min_depth_mm", cam.min_depth_mm)?;
        c.that(
            cam.max_depth_mm > cam.min_depth_mm,
            "camera.max_depth_mm",
            cam.max_depth_mm,
            "must be above camera.min_depth_mm",
        )?;
        Ok(())
    }
}
