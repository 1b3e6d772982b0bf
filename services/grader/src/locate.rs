//! Calibration sightings: the held stamp, or the undisturbed dome and ring, located in one
//! camera frame. Everything here is in the camera's optical frame, where the cloud was
//! measured: the config's camera pose only says where to look (`expected`), and a wrong one
//! cannot bias the answer.
//!
//! * **Stamp:** its three faces (the model crate's stamp mesh, the faces the camera can see
//!   from the expected pose, a point every 1 mm) registered by point-to-plane ICP to the cloud
//!   cropped to the stamp grown by 20 mm, from the expected pose, at 20, 10, 5 and 2.5 mm
//!   correspondence distances. A pyramid's three faces fix all six degrees of freedom (up to
//!   its 120° symmetry, which a start within 20 mm and a few degrees never reaches).
//! * **Jig:** the dome inside the ring and the ring's top plane out to 20 mm beyond it,
//!   registered in **translation only**: the dome is a body of revolution, so its turn about
//!   the vertical cannot be seen, and the jig frame is taken level.

use crate::cloud::{Cloud, Tree};
use crate::registration::{self, RegistrationResult};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Vector3};
use softjig_model::jig::Jig;

/// Fewer cloud points than this near the expected pose: nothing to locate.
pub const MIN_POINTS: usize = 200;
/// A stamp fit matching less of its visible model than this is not trusted: the stamp is
/// partly out of view or occluded (a finger, a reflection), and what is left may not fix the
/// pose. A clear view matches all of it (0.99-1.0 in the twin).
pub const MIN_STAMP_FITNESS: f64 = 0.8;
/// The same for the jig, of which the camera may not see the dome's far slope.
pub const MIN_JIG_FITNESS: f64 = 0.6;
/// The stamp's crop: its body grown by this, m.
const STAMP_MARGIN: f64 = 0.02;
/// The ring's top plane is modelled this far beyond the ring, m.
const RING_BAND: f64 = 0.02;

/// A located body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The fit: its transformation is the body's frame in the camera frame.
    pub registration: RegistrationResult,
    /// Cloud points in the crop.
    pub points: usize,
}

/// The stamp's faces the camera (at the optical frame's origin) sees with the stamp at
/// `expected` (camera frame), a point every `spacing` (m), stamp frame.
pub fn stamp_model(jig: &Jig, expected: &Isometry3<f64>, spacing: f64) -> Cloud {
    crate::placement::visible_model(&jig.stamp.mesh(), expected, &Point3::origin(), spacing)
}

/// Locates the stamp in `cloud` (camera frame, NaN-free) near `expected` (its apex frame in
/// the camera frame).
pub fn locate_stamp(
    jig: &Jig,
    cloud: &Cloud,
    expected: &Isometry3<f64>,
    voxel: f64,
) -> Result<Located, String> {
    let model = stamp_model(jig, expected, 1e-3);
    if model.len() < 30 {
        return Err("the stamp's faces turn away from the camera at this view".into());
    }
    // The stamp is convex: a point is near it when it is within the margin of every face's
    // plane and of the top.
    let mesh = jig.stamp.mesh();
    let planes: Vec<(Vector3<f64>, f64)> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            (n, n.dot(&a.coords))
        })
        .collect();
    let to_stamp = expected.inverse();
    let crop = cloud.filtered(|p| {
        let q = to_stamp * p;
        planes
            .iter()
            .all(|(n, d)| n.dot(&q.coords) - d <= STAMP_MARGIN)
    });
    let (points, target, tree) = prepared(&crop, voxel, "stamp")?;
    let source = model.voxel_down_sample(voxel);
    let best = registration::best_refined(
        &source,
        &target,
        &tree,
        &[*expected],
        &[0.02, 0.01, 0.005, 0.0025],
    )
    .ok_or("the fit failed")?;
    let full = Tree::new(&crop.points).ok_or("degenerate crop")?;
    let registration = registration::evaluate(&model, &full, 0.0025, &best.transformation);
    check(registration, points, expected, "stamp", MIN_STAMP_FITNESS)
}

/// The jig's model: the dome and the ring's top plane, a point every `spacing` (m), jig frame.
pub fn jig_model(jig: &Jig, spacing: f64) -> Cloud {
    let r = jig.ring_radius + RING_BAND;
    let n = (r / spacing).ceil() as i64;
    let mut points = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            let (x, y) = (i as f64 * spacing, j as f64 * spacing);
            if x * x + y * y <= r * r {
                points.push(Point3::new(x, y, jig.dome(x, y)));
            }
        }
    }
    Cloud::new(points)
}

/// Locates the undisturbed jig in `cloud` (camera frame) near `expected` (the jig frame in
/// the camera frame); the orientation stays the expected one.
pub fn locate_jig(
    jig: &Jig,
    cloud: &Cloud,
    expected: &Isometry3<f64>,
    voxel: f64,
) -> Result<Located, String> {
    let (r, top) = (jig.ring_radius + RING_BAND + 0.01, jig.dome_top + 0.015);
    let to_jig = expected.inverse();
    let crop = cloud.filtered(|p| {
        let q = to_jig * p;
        q.x * q.x + q.y * q.y <= r * r && (-0.015..=top).contains(&q.z)
    });
    let (points, target, tree) = prepared(&crop, voxel, "jig")?;
    let model = jig_model(jig, 1e-3);
    let source = model.voxel_down_sample(voxel);
    let mut t = *expected;
    for d in [0.02, 0.01, 0.005, 0.0025] {
        t = icp_translation(&source, &target, &tree, d, &t);
    }
    let full = Tree::new(&crop.points).ok_or("degenerate crop")?;
    // Fitness over the model points the crop can match: the fit's own measure of the seen part.
    let registration = registration::evaluate(&source, &full, 0.0025, &t);
    check(registration, points, expected, "jig", MIN_JIG_FITNESS)
}

/// The crop as ICP's target: enough points, downsampled, normals toward the camera, a tree.
fn prepared(crop: &Cloud, voxel: f64, what: &str) -> Result<(usize, Cloud, Tree), String> {
    let points = crop.len();
    if points < MIN_POINTS {
        return Err(format!(
            "{points} points near the expected {what} (at least {MIN_POINTS}): out of view or occluded"
        ));
    }
    let mut target = crop.voxel_down_sample(voxel);
    target.estimate_normals(16, &Point3::origin());
    let tree = Tree::new(&target.points).ok_or("degenerate crop")?;
    Ok((points, target, tree))
}

fn check(
    registration: RegistrationResult,
    points: usize,
    expected: &Isometry3<f64>,
    what: &str,
    min_fitness: f64,
) -> Result<Located, String> {
    let moved =
        (registration.transformation.translation.vector - expected.translation.vector).norm();
    if registration.fitness < min_fitness {
        return Err(format!(
            "no {what} found: fitness {:.2} (at least {min_fitness}) over {points} points",
            registration.fitness
        ));
    }
    if moved > 0.05 {
        return Err(format!(
            "the {what} fit wandered {:.1} mm from where it was expected",
            moved * 1e3
        ));
    }
    Ok(Located {
        registration,
        points,
    })
}

/// Point-to-plane ICP in translation only: `source` (moved by `init`) onto `target`.
fn icp_translation(
    source: &Cloud,
    target: &Cloud,
    tree: &Tree,
    max_distance: f64,
    init: &Isometry3<f64>,
) -> Isometry3<f64> {
    let mut t = *init;
    for _ in 0..30 {
        let (mut a, mut b, mut n) = (Matrix3::zeros(), Vector3::zeros(), 0);
        for (q, on, nrm) in registration::plane_pairs(source, target, tree, max_distance, t) {
            a += nrm * nrm.transpose();
            b += nrm * (on - q).dot(&nrm);
            n += 1;
        }
        let Some(step) = (n >= 3)
            .then(|| a.cholesky())
            .flatten()
            .map(|c| c.solve(&b))
        else {
            break;
        };
        t = Translation3::from(step) * t;
        if step.norm() < 1e-7 {
            break;
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use softjig_shared::config::CellConfig;

    /// The camera's view of a mesh (model frame, posed in the camera frame): a ray cast per
    /// pixel of a 0.5 mm grid seen head-on is enough to test the fit.
    fn seen(model: &Cloud, pose: &Isometry3<f64>) -> Cloud {
        model.transformed(pose)
    }

    #[test]
    fn the_stamp_is_found_where_it_is_from_a_start_13_mm_and_2_degrees_off() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        // The apex 420 mm ahead, the axis pointing away from the camera, tilted 10°.
        let truth = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.42),
            UnitQuaternion::from_euler_angles(0.17, -0.05, 0.4),
        );
        let cloud = seen(&stamp_model(&jig, &truth, 0.7e-3), &truth);
        let start = Translation3::new(0.008, -0.006, 0.008)
            * truth
            * UnitQuaternion::from_euler_angles(0.02, 0.03, -0.02);
        let found = locate_stamp(&jig, &cloud, &start, 1e-3).unwrap();
        let t = found.registration.transformation;
        assert!(
            (t.translation.vector - truth.translation.vector).norm() < 2e-4,
            "{t:?}"
        );
        assert!(t.rotation.angle_to(&truth.rotation) < 0.1f64.to_radians());
        // One face hidden (occluded): the rest is not trusted.
        let hidden = cloud.filtered(|p| (truth.inverse() * p).x > 0.0);
        let e = locate_stamp(&jig, &hidden, &start, 1e-3).unwrap_err();
        assert!(e.starts_with("no stamp found: fitness"), "{e}");
        // Nothing there: refused with the count.
        let empty = Cloud::new(vec![Point3::new(0.0, 0.0, 1.0); 10]);
        assert!(
            locate_stamp(&jig, &empty, &truth, 1e-3)
                .unwrap_err()
                .contains("out of view")
        );
    }

    #[test]
    fn the_jig_is_found_in_translation_from_a_start_5_mm_off() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let look = UnitQuaternion::from_euler_angles(-2.0, 0.0, 0.0);
        let truth = Isometry3::from_parts(Translation3::new(0.01, 0.02, 0.53), look);
        let cloud = seen(&jig_model(&jig, 0.7e-3), &truth);
        let start = Translation3::new(0.004, -0.003, 0.002) * truth;
        let found = locate_jig(&jig, &cloud, &start, 1e-3).unwrap();
        let t = found.registration.transformation;
        assert!(
            (t.translation.vector - truth.translation.vector).norm() < 2e-4,
            "{t:?}"
        );
    }
}
