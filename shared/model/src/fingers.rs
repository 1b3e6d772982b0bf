//! Where a parallel gripper's fingers stop when they close on a part: the twin grasps with it,
//! and the planner checks with it that a pick still closes on the part when the camera has
//! located the part a little off.
//!
//! Each finger closes along the TCP's y axis until it meets the part's surface: a ray cast on
//! the part's mesh along 5 × 5 lines through the fingers' footprint (x within half a finger
//! width, z over a finger length behind the tips). The widest crossing of those lines is where
//! the fingers stop. Limits: rigid fingers and part, no contact mechanics, no finger thickness
//! (a line, not a slab), the footprint sampled, not swept.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;

/// The fingers, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fingers {
    /// Across a finger, along the TCP's x.
    pub width: f64,
    /// From the tip back, along the TCP's -z.
    pub length: f64,
    /// The widest opening.
    pub stroke: f64,
}

impl Fingers {
    /// From the cell's `[gripper]` (mm).
    pub fn from_config(g: &softjig_shared::config::GripperConfig) -> Self {
        Self {
            width: g.finger_width_mm * 1e-3,
            length: g.finger_length_mm * 1e-3,
            stroke: g.stroke_mm * 1e-3,
        }
    }
}

/// The opening at which the fingers stop on `part` (its collision shape, part frame) with the
/// TCP at `tcp_in_part`; `None` when no line crosses the part (they close on nothing).
pub fn closing_width(
    part: &TriMesh,
    fingers: &Fingers,
    tcp_in_part: &Isometry3<f64>,
) -> Option<f64> {
    let (half, len, reach) = (fingers.width * 0.5, fingers.length, fingers.stroke);
    let dir = tcp_in_part.rotation * Vector3::y();
    let ray = |from: Point3<f64>, d: Vector3<f64>| {
        let r = Ray::new(
            parry3d::math::Vector::new(from.x as f32, from.y as f32, from.z as f32),
            parry3d::math::Vector::new(d.x as f32, d.y as f32, d.z as f32),
        );
        part.cast_local_ray(&r, 2.0 * reach as f32, true)
            .map(f64::from)
    };
    let mut width: Option<f64> = None;
    for i in 0..5 {
        for k in 0..5 {
            let (dx, dz) = (half * (i as f64 / 2.0 - 1.0), -len * k as f64 / 4.0);
            let c = tcp_in_part * Point3::new(dx, 0.0, dz);
            if let (Some(t1), Some(t2)) = (ray(c + dir * reach, -dir), ray(c - dir * reach, dir)) {
                let w = 2.0 * reach - t1 - t2;
                if w > 0.0 && width.is_none_or(|m| w > m) {
                    width = Some(w);
                }
            }
        }
    }
    width
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;

    /// A 20 mm cube (part frame at its centre), closed on from above.
    #[test]
    fn fingers_stop_at_a_cubes_width_and_close_on_nothing_beside_it() {
        let cube = Mesh::cuboid([0.02, 0.02, 0.02]).trimesh().expect("shape");
        let fingers = Fingers {
            width: 0.02,
            length: 0.045,
            stroke: 0.085,
        };
        // TCP z down, tips 5 mm above the bottom face.
        let down =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let at =
            |x: f64, z: f64| Isometry3::from_parts(nalgebra::Translation3::new(x, 0.0, z), down);
        let w = closing_width(&cube, &fingers, &at(0.0, -0.005)).expect("closes on the cube");
        assert!((w - 0.02).abs() < 1e-6, "{w}");
        // Beside it, the footprint misses: nothing between the fingers.
        assert_eq!(closing_width(&cube, &fingers, &at(0.031, -0.005)), None);
        // Half a finger over the edge: still the cube's width.
        let w = closing_width(&cube, &fingers, &at(0.015, -0.005)).expect("an edge");
        assert!((w - 0.02).abs() < 1e-6, "{w}");
    }
}
