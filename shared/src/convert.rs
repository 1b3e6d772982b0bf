//! The one seam between wire types and nalgebra: services compute with nalgebra, and cross a
//! process boundary only through these conversions.

use crate::msg::{FrameId, Pose, TableRests};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// Pose → isometry (the frame is dropped: the caller knows it).
pub fn pose_to_isometry(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.position_m[0], p.position_m[1], p.position_m[2]),
        wxyz_to_rotation(p.orientation_wxyz),
    )
}

/// A wire quaternion (w, x, y, z) → rotation (normalised).
pub fn wxyz_to_rotation([w, x, y, z]: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
}

/// The rotations of a plan's rests on the pick table (part frame → table frame).
pub fn table_rotations(t: &TableRests) -> Vec<UnitQuaternion<f64>> {
    t.filled()
        .iter()
        .map(|r| wxyz_to_rotation(r.rotation_wxyz))
        .collect()
}

/// Isometry → pose expressed in `frame`.
pub fn isometry_to_pose(iso: &Isometry3<f64>, frame: FrameId) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose {
        frame,
        position_m: [t.x, t.y, t.z],
        orientation_wxyz: [q.w, q.i, q.j, q.k],
    }
}

/// `[f64; 3]` → vector.
pub fn vec3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// Millimetres (config) → metres (wire), per component.
pub fn mm_to_m(a: [f64; 3]) -> [f64; 3] {
    a.map(|v| v * 1e-3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trips_through_isometry() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.4, 0.5, -0.6));
        let pose = isometry_to_pose(&iso, FrameId::Jig);
        assert!(pose.is_valid());
        let back = pose_to_isometry(&pose);
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
    }
}
