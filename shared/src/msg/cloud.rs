//! Point clouds from the depth camera: a fixed header plus a slice of points, zero-copy.
//!
//! On the wire a cloud is an iceoryx2 slice sample `[CloudPoint]` whose user header is a
//! [`CloudHeader`]. The slice is sized per frame (0 up to [`MAX_CLOUD_POINTS`], one full
//! 848x480 depth frame, 4.9 MB), so a cropped cloud costs only what it holds.

use super::{FrameId, Pose};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// Width of a full depth frame, pixels (Intel RealSense D455 at 848x480).
pub const DEPTH_WIDTH: u32 = 848;
/// Height of a full depth frame, pixels.
pub const DEPTH_HEIGHT: u32 = 480;
/// The most points one cloud may carry: one full frame.
pub const MAX_CLOUD_POINTS: usize = (DEPTH_WIDTH * DEPTH_HEIGHT) as usize;

/// One 3-D point, in the frame the header names, m. f32 keeps a full frame at 4.9 MB; its
/// resolution (~0.1 µm at 1 m) is far below the camera's noise.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct CloudPoint {
    /// x, y, z in metres. A dropped pixel (no depth) is NaN.
    pub xyz_m: [f32; 3],
}

/// Pinhole intrinsics of the depth image the cloud came from.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct CameraIntrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

/// The header of a cloud sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct CloudHeader {
    /// Exposure time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// Frame counter from the camera's start.
    pub seq: u64,
    /// The frame the points are expressed in (normally `Camera`).
    pub frame: FrameId,
    /// The camera's optical frame in the world frame at capture.
    pub camera_pose: Pose,
    /// The intrinsics of the depth image.
    pub intrinsics: CameraIntrinsics,
    /// Points in the slice (equals the slice length; kept for readers of raw dumps).
    pub num_points: u32,
}

impl Default for CloudHeader {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            frame: FrameId::Camera,
            camera_pose: Pose::identity(FrameId::World),
            intrinsics: CameraIntrinsics {
                width: DEPTH_WIDTH,
                height: DEPTH_HEIGHT,
                fx: 0.0,
                fy: 0.0,
                cx: 0.0,
                cy: 0.0,
            },
            num_points: 0,
        }
    }
}
