//! The cell's world frame ↔ the robot's base frame. softjig's poses are world-frame
//! quaternions (`softjig_shared::Pose`); UR's are base-frame `x, y, z` (m) and an axis-angle
//! rotation vector (rad). The base's pose in the world is `robot.base_position_mm` and
//! `robot.base_rpy_deg` (identity until the calibration issue measures it).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::RobotConfig;
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::{FrameId, Pose};

/// The base's pose in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseFrame {
    /// World ← base.
    pub world_from_base: Isometry3<f64>,
}

impl BaseFrame {
    /// From `[robot]`.
    pub fn from_config(cfg: &RobotConfig) -> Self {
        let [r, p, y] = cfg.base_rpy_deg.map(f64::to_radians);
        Self {
            world_from_base: Isometry3::from_parts(
                Translation3::from(Vector3::from(cfg.base_position_mm.map(|v| v * 1e-3))),
                UnitQuaternion::from_euler_angles(r, p, y),
            ),
        }
    }

    /// A world-frame pose → UR's base-frame `[x, y, z, rx, ry, rz]`.
    pub fn to_base(&self, world: &Pose) -> [f64; 6] {
        to_ur(&(self.world_from_base.inverse() * pose_to_isometry(world)))
    }

    /// UR's base-frame `[x, y, z, rx, ry, rz]` → a world-frame pose.
    pub fn to_world(&self, base: &[f64; 6]) -> Pose {
        isometry_to_pose(&(self.world_from_base * from_ur(base)), FrameId::World)
    }
}

/// An isometry as UR's `[x, y, z, rx, ry, rz]`.
pub fn to_ur(iso: &Isometry3<f64>) -> [f64; 6] {
    let t = iso.translation.vector;
    let r = iso.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// UR's `[x, y, z, rx, ry, rz]` as an isometry.
pub fn from_ur(p: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(p[3], p[4], p[5])),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_and_base_round_trip_through_a_rotated_base() {
        let cfg = RobotConfig {
            base_position_mm: [100.0, -200.0, 30.0],
            base_rpy_deg: [0.0, 0.0, 90.0],
            ..Default::default()
        };
        let f = BaseFrame::from_config(&cfg);
        let world = isometry_to_pose(
            &Isometry3::from_parts(
                Translation3::new(0.45, 0.05, 0.25),
                UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.1, -0.3),
            ),
            FrameId::World,
        );
        let base = f.to_base(&world);
        // The base turned 90° about z: world x is base -y.
        assert!((base[0] - (0.05 + 0.2)).abs() < 1e-12, "{base:?}");
        assert!((base[1] - -(0.45 - 0.1)).abs() < 1e-12, "{base:?}");
        assert!((base[2] - 0.22).abs() < 1e-12);
        let back = f.to_world(&base);
        for i in 0..3 {
            assert!((back.position_m[i] - world.position_m[i]).abs() < 1e-12);
        }
        let (a, b) = (
            pose_to_isometry(&back).rotation,
            pose_to_isometry(&world).rotation,
        );
        assert!(a.angle_to(&b) < 1e-12);
    }
}
