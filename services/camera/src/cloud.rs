//! A depth frame → the cell's organized cloud, one point per pixel, written straight into the
//! loaned sample: point = depth × ray, the ray of each pixel being librealsense's own
//! deprojection at depth 1 (its distortion model included), computed once per stream
//! configuration, not per frame. No IPC and no librealsense here: unit-tested with any
//! deprojection.

use crate::rs2::{DepthView, Intrinsics};
use softjig_shared::msg::{CameraIntrinsics, CloudPoint};

/// A dropped pixel.
pub const NO_POINT: CloudPoint = CloudPoint {
    xyz_m: [f32::NAN; 3],
};

/// The rays of one stream configuration's pixels, row-major.
#[derive(Debug, Clone, Default)]
pub struct Rays {
    intrinsics: Intrinsics,
    rays: Vec<[f32; 3]>,
}

impl Rays {
    /// The rays of `intrinsics`' pixels, `deproject(u, v)` giving the point at depth 1 (m).
    pub fn new(intrinsics: Intrinsics, deproject: impl Fn(f32, f32) -> [f32; 3]) -> Self {
        let (w, h) = (
            intrinsics.width.max(0) as usize,
            intrinsics.height.max(0) as usize,
        );
        let mut rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                rays.push(deproject(u as f32, v as f32));
            }
        }
        Self { intrinsics, rays }
    }

    /// True when these are the rays of `intrinsics` (a decimation filter or a new stream
    /// changes them).
    pub fn matches(&self, intrinsics: &Intrinsics) -> bool {
        self.intrinsics == *intrinsics && !self.rays.is_empty()
    }

    /// The number of pixels (points per cloud).
    pub fn len(&self) -> usize {
        self.rays.len()
    }

    /// True before the first stream.
    pub fn is_empty(&self) -> bool {
        self.rays.is_empty()
    }

    /// The point of pixel `i` (row-major) of `frame`: NaN where the depth is 0 (no data) or
    /// outside `range_m`.
    #[inline]
    pub fn point(&self, frame: &DepthView<'_>, range_m: (f32, f32), i: usize) -> CloudPoint {
        let (u, v) = (i % frame.width, i / frame.width);
        self.point_of(frame.data[v * frame.stride + u], frame.units_m, range_m, i)
    }

    /// The point of pixel `i` whose raw depth is `raw`.
    #[inline]
    fn point_of(&self, raw: u16, units_m: f32, range_m: (f32, f32), i: usize) -> CloudPoint {
        let z = f32::from(raw) * units_m;
        if raw == 0 || z < range_m.0 || z > range_m.1 {
            return NO_POINT;
        }
        let r = self.rays[i];
        CloudPoint {
            xyz_m: [r[0] * z, r[1] * z, r[2] * z],
        }
    }

    /// The points of `frame` in pixel order, for a writer that asks for them in that order
    /// (`publish_with` does): the row and column are carried along, no division per pixel.
    pub fn points<'a>(
        &'a self,
        frame: &'a DepthView<'a>,
        range_m: (f32, f32),
    ) -> impl FnMut(usize) -> CloudPoint + 'a {
        let (mut u, mut row) = (0usize, 0usize);
        move |i| {
            let p = self.point_of(frame.data[row + u], frame.units_m, range_m, i);
            u += 1;
            if u == frame.width {
                (u, row) = (0, row + frame.stride);
            }
            p
        }
    }

    /// The intrinsics for the cloud's header (librealsense's floats widened).
    pub fn header_intrinsics(&self) -> CameraIntrinsics {
        let k = &self.intrinsics;
        CameraIntrinsics {
            width: k.width.max(0) as u32,
            height: k.height.max(0) as u32,
            fx: f64::from(k.fx),
            fy: f64::from(k.fy),
            cx: f64::from(k.ppx),
            cy: f64::from(k.ppy),
        }
    }
}

/// Frame-counter gaps: the frames the camera numbered but the bridge never received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Drops {
    last: Option<u64>,
    /// Frames received.
    pub received: u64,
    /// Frames missed.
    pub dropped: u64,
}

impl Drops {
    /// Counts frame `number`; a counter that goes back (a restarted stream) starts afresh.
    pub fn frame(&mut self, number: u64) {
        if let Some(last) = self.last
            && number > last
        {
            self.dropped += number - last - 1;
        }
        self.last = Some(number);
        self.received += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pinhole(k: Intrinsics) -> impl Fn(f32, f32) -> [f32; 3] {
        move |u, v| [(u - k.ppx) / k.fx, (v - k.ppy) / k.fy, 1.0]
    }

    fn intrinsics(w: i32, h: i32) -> Intrinsics {
        Intrinsics {
            width: w,
            height: h,
            ppx: w as f32 / 2.0,
            ppy: h as f32 / 2.0,
            fx: 400.0,
            fy: 410.0,
            ..Default::default()
        }
    }

    #[test]
    fn a_pixel_is_its_depth_along_its_ray_and_no_depth_is_nan() {
        let k = intrinsics(4, 3);
        let rays = Rays::new(k, pinhole(k));
        // A padded row (stride 6 for width 4): the padding must never be read as a pixel.
        let mut data = vec![9999u16; 6 * 3];
        data[6 + 3] = 5000; // (u 3, v 1) at 0.5 m with 0.1 mm units
        data[2 * 6] = 0; // (u 0, v 2): no depth
        data[2 * 6 + 1] = 65000; // 6.5 m: beyond the range
        let view = DepthView {
            data: &data,
            width: 4,
            height: 3,
            stride: 6,
            units_m: 1e-4,
            intrinsics: k,
            number: 1,
            timestamp_ms: 0.0,
        };
        let p = rays.point(&view, (0.1, 6.0), 4 + 3);
        let z = 0.5f32;
        let want = [(3.0 - 2.0) / 400.0 * z, (1.0 - 1.5) / 410.0 * z, z];
        for (a, b) in p.xyz_m.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{:?} vs {want:?}", p.xyz_m);
        }
        assert!(rays.point(&view, (0.1, 6.0), 8).xyz_m[2].is_nan());
        // In order, the carried row and column give the same points.
        let mut next = rays.points(&view, (0.1, 6.0));
        for i in 0..12 {
            let (a, b) = (next(i), rays.point(&view, (0.1, 6.0), i));
            assert_eq!(
                a.xyz_m.map(f32::to_bits),
                b.xyz_m.map(f32::to_bits),
                "pixel {i}"
            );
        }
        assert!(rays.point(&view, (0.1, 6.0), 9).xyz_m[2].is_nan());
        assert_eq!(rays.len(), 12);
        assert!(rays.matches(&k));
        assert!(!rays.matches(&intrinsics(2, 2)));
    }

    #[test]
    fn drops_are_the_gaps_in_the_frame_counter() {
        let mut d = Drops::default();
        for n in [10, 11, 14, 15, 3, 4] {
            d.frame(n);
        }
        assert_eq!((d.received, d.dropped), (6, 2));
    }
}
