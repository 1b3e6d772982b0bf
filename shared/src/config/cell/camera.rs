//! `[camera]`: the depth camera's intrinsics, pose, rate and range (D455-like), and
//! `[camera.realsense]`: how the camera bridge reaches a real one through librealsense.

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
    /// The camera bridge's librealsense settings (the twin ignores them).
    pub realsense: RealsenseConfig,
}

/// `[camera.realsense]`: the camera bridge (`services/camera`) and librealsense.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealsenseConfig {
    /// librealsense2's shared library, loaded at start: a name the dynamic loader finds
    /// (`librealsense2.so.2`, from Intel's `librealsense2` package) or a path.
    pub library: String,
    /// Shared objects loaded (`RTLD_GLOBAL`) before `library`, for a build that needs them, e.g.
    /// the PyPI `pyrealsense2` wheel's module (libpython3.X and libusb-1.0); empty for Intel's.
    pub preload: Vec<String>,
    /// The device's serial number; empty takes the first device found.
    pub serial: String,
    /// No frame for this long is a lost camera (reported, then reconnected), ms.
    pub frame_timeout_ms: u64,
    /// How often a lost camera is looked for again, ms.
    pub reconnect_period_ms: u64,
    /// librealsense's decimation filter: 1 is off, 2..=8 divides the resolution.
    pub decimation: u32,
    /// librealsense's edge-preserving spatial filter.
    pub spatial_filter: bool,
    /// librealsense's temporal filter (averages a pixel over frames).
    pub temporal_filter: bool,
    /// librealsense's hole filling: "off", "fill_from_left", "farthest" or "nearest" (from
    /// around).
    pub hole_filling: String,
}

impl Default for RealsenseConfig {
    fn default() -> Self {
        Self {
            library: "librealsense2.so.2".into(),
            preload: Vec::new(),
            serial: String::new(),
            frame_timeout_ms: 1000,
            reconnect_period_ms: 1000,
            decimation: 1,
            spatial_filter: false,
            temporal_filter: false,
            hole_filling: "off".into(),
        }
    }
}

/// The hole-filling modes of `camera.realsense.hole_filling`, in librealsense's order
/// (`RS2_OPTION_HOLES_FILL` 0..=2), after "off".
pub const HOLE_FILLING: [&str; 4] = ["off", "fill_from_left", "farthest", "nearest"];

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
            realsense: RealsenseConfig::default(),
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
        let rs = &cam.realsense;
        c.that(
            !rs.library.trim().is_empty(),
            "camera.realsense.library",
            format!("{:?}", rs.library),
            "must name librealsense2's shared library",
        )?;
        c.that(
            rs.frame_timeout_ms >= 100,
            "camera.realsense.frame_timeout_ms",
            rs.frame_timeout_ms,
            "must be at least 100 ms (a D455 at 5 Hz sends a frame every 200 ms)",
        )?;
        c.that(
            rs.reconnect_period_ms >= 100,
            "camera.realsense.reconnect_period_ms",
            rs.reconnect_period_ms,
            "must be at least 100 ms",
        )?;
        c.that(
            (1..=8).contains(&rs.decimation),
            "camera.realsense.decimation",
            rs.decimation,
            "must be in 1..=8 (1 is off)",
        )?;
        c.that(
            HOLE_FILLING.contains(&rs.hole_filling.as_str()),
            "camera.realsense.hole_filling",
            format!("{:?}", rs.hole_filling),
            "must be one of off, fill_from_left, farthest, nearest",
        )?;
        Ok(())
    }

    /// The configured intrinsics as a cloud header carries them.
    pub fn intrinsics(&self) -> crate::CameraIntrinsics {
        crate::CameraIntrinsics {
            width: self.width_px,
            height: self.height_px,
            fx: self.fx_px,
            fy: self.fy_px,
            cx: self.cx_px,
            cy: self.cy_px,
        }
    }

    /// The camera's optical frame (z along the view, x right, y down) in the world, m: at
    /// `position_mm`, looking at `look_at_mm`, its x axis horizontal. The header of every cloud
    /// carries it; the twin renders from it.
    pub fn optical_frame(&self) -> nalgebra::Isometry3<f64> {
        use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
        let mm = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]) * 1e-3;
        let (pos, at) = (mm(self.position_mm), mm(self.look_at_mm));
        let z = (at - pos).normalize();
        let x = z
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let y = z.cross(&x);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Isometry3::from_parts(
            Translation3::from(pos),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}
