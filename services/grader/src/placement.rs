//! The placement grade (the paper's Experiment 2) without markers: the part's model (points on
//! its surface, part frame) is registered to the scene (jig frame) near the planned SPP; the
//! estimated pose is compared with the SPP. Success within the configured position and angle
//! errors (5 mm and 5° by default, the paper's criterion).
//!
//! Hypotheses: the planned SPP and the SPP turned by 90°, 180° and 270° about the vertical (a part
//! that settled rotated in the cavity), each refined by point-to-plane ICP on the scene cropped
//! to a sphere around the SPP.

use crate::cloud::{Cloud, Tree};
use crate::registration::{self, RegistrationResult};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

/// A placement grade's numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// The registration of the model onto the scene; its transformation is the part's
    /// estimated pose (jig frame).
    pub registration: RegistrationResult,
    /// Distance between the estimated and the planned position, m.
    pub position_error: f64,
    /// Angle of the rotation between the estimated and the planned orientation, rad.
    pub angle_error: f64,
}

/// The model the camera can see: points every `spacing` (m) on the part's surface (part
/// frame), keeping those whose face looks toward `camera` (jig frame) when the part sits at
/// `planned`. The underside rests on the jig and would otherwise pull the fit onto it; self-
/// occlusion is not modelled.
pub fn visible_model(
    mesh: &softjig_model::mesh::Mesh,
    planned: &Isometry3<f64>,
    camera: &Point3<f64>,
    spacing: f64,
) -> Cloud {
    let mut points = Vec::new();
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        let n2 = mesh.scaled_normal(t);
        let area = n2.norm() / 2.0;
        if area <= 0.0 {
            continue;
        }
        let n = n2 / (2.0 * area);
        let centre = Point3::from((a.coords + b.coords + c.coords) / 3.0);
        let world_n = planned.rotation * n;
        if world_n.dot(&(camera - planned * centre)) <= 0.0 {
            continue;
        }
        let m = ((area / (spacing * spacing)).sqrt().ceil() as usize).max(1);
        points.extend(mesh.triangle_grid(t, m));
    }
    Cloud::new(points)
}

/// Estimates the part's pose in `scene` near `planned` and compares. `None` when the crop
/// around the SPP is too small to register.
pub fn grade_placement(
    model: &Cloud,
    scene: &Cloud,
    planned: &Isometry3<f64>,
    voxel: f64,
    max_distance: f64,
    symmetry_axis: Option<Vector3<f64>>,
) -> Option<Placement> {
    let radius = model
        .points
        .iter()
        .map(|p| p.coords.norm())
        .fold(0.0, f64::max)
        * 1.5
        + max_distance;
    let centre = Point3::from(planned.translation.vector);
    let mut crop = scene
        .filtered(|p| (p - centre).norm() <= radius)
        .voxel_down_sample(voxel);
    if crop.len() < 30 {
        return None;
    }
    let viewpoint = Point3::from(centre.coords + Vector3::new(0.0, 0.0, 1.0));
    crop.estimate_normals(16, &viewpoint);
    let tree = Tree::new(&crop.points)?;
    let source = model.voxel_down_sample(voxel);
    // Four turns about the vertical, each at the SPP and centred on what the crop holds (a part
    // that landed off its seat is found there).
    let centroid = |pts: &[Point3<f64>]| {
        pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len().max(1) as f64
    };
    let (scene_c, model_c) = (centroid(&crop.points), centroid(&source.points));
    let hypotheses: Vec<Isometry3<f64>> = (0..4)
        .flat_map(|k| {
            let turn = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                k as f64 * std::f64::consts::FRAC_PI_2,
            );
            let r = turn * planned.rotation;
            [
                Isometry3::from_parts(planned.translation, r),
                Isometry3::from_parts((scene_c - r * model_c).into(), r),
            ]
        })
        .collect();
    let d = max_distance;
    let best =
        registration::best_refined(&source, &crop, &tree, &hypotheses, &[d * 4.0, d * 2.0, d])?;
    // A fit that wandered out of the crop found no part there.
    if (best.transformation.translation.vector - planned.translation.vector).norm() > radius {
        return None;
    }
    let delta = planned.inverse() * best.transformation;
    Some(Placement {
        registration: best,
        position_error: (best.transformation.translation.vector - planned.translation.vector)
            .norm(),
        angle_error: match symmetry_axis {
            // A turn about the part's own symmetry axis changes nothing and cannot be seen.
            Some(a) => (planned.rotation * a).angle(&(best.transformation.rotation * a)),
            None => delta.rotation.angle(),
        },
    })
}
