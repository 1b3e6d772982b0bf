//! Locating a part on the pick table, where it lies in one of its resting poses at an unknown
//! yaw and position (a tray or a conveyor: the paper's "randomly oriented target part").
//!
//! A global step, then ICP, as the cavity grade does: every resting pose
//! ([`softjig_model::resting`]) turned about the vertical in `yaw_steps`, each centred on what
//! the scene holds above the table near the station, is fitted by point-to-plane ICP at a
//! coarse correspondence distance with the part of the model the camera sees in that pose
//! ([`visible_model`]); the best few are refined at finer distances, and the best fit (highest
//! fitness, then lowest RMSE) is the part's pose. A
//! part it cannot find is an error that says why (nothing above the table, or no fit good
//! enough), never a pose.
//!
//! Not yet in the cell: the camera's view of the pick table and the supervisor's request; this
//! is the grader's side, tested on synthetic scenes.

use crate::cloud::{Cloud, Tree};
use crate::placement::visible_model;
use crate::registration::{IcpCriteria, RegistrationResult, icp_point_to_plane};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use softjig_model::mesh::Mesh;

/// The coarse fits refined to the finest distance.
const REFINED: usize = 8;

/// How [`locate_on_table`] searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocateParams {
    /// Where the part should be, table frame (the table is z = 0), m.
    pub station: Point3<f64>,
    /// How far from the station it may lie, m.
    pub radius: f64,
    /// Points this close to the table are the table, m.
    pub table_band: f64,
    /// Turns about the vertical tried per resting pose.
    pub yaw_steps: usize,
    /// Model spacing and voxel of both clouds, m.
    pub voxel: f64,
    /// The finest correspondence distance, m (the schedule is 4×, 2×, 1×).
    pub max_distance: f64,
    /// A fit below this fitness is no part.
    pub min_fitness: f64,
    /// The camera's position, table frame (what the model keeps of each pose).
    pub camera: Point3<f64>,
}

/// The part found: its pose (part frame → table frame), which resting pose it was in, and the
/// fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The registration; its transformation is the part's pose.
    pub registration: RegistrationResult,
    /// The index into the resting poses given.
    pub rest: usize,
}

/// Locates `mesh` (part frame, its COM at the origin) in `scene` (table frame) over `rests`
/// (each resting pose's rotation, part frame → table frame, the part on the table at z = 0).
pub fn locate_on_table(
    mesh: &Mesh,
    rests: &[UnitQuaternion<f64>],
    scene: &Cloud,
    p: &LocateParams,
) -> Result<Located, String> {
    let above =
        scene.filtered(|q| q.z > p.table_band && (q.xy() - p.station.xy()).norm() <= p.radius);
    let mut crop = above.voxel_down_sample(p.voxel);
    if crop.len() < 30 {
        return Err(format!(
            "nothing on the pick table within {:.0} mm of the station: {} points above it",
            p.radius * 1e3,
            crop.len()
        ));
    }
    crop.estimate_normals(16, &p.camera);
    let tree = Tree::new(&crop.points).ok_or("the scene's points could not be indexed")?;
    let centroid = |pts: &[Point3<f64>]| {
        pts.iter().fold(Vector3::zeros(), |a, q| a + q.coords) / pts.len().max(1) as f64
    };
    let seen = centroid(&crop.points);
    let criteria = IcpCriteria::default();
    let d = p.max_distance;
    let better = |a: &RegistrationResult, b: &RegistrationResult| {
        a.fitness > b.fitness || (a.fitness == b.fitness && a.inlier_rmse < b.inlier_rmse)
    };
    // The global step: every rest at every yaw, fitted coarsely (4× the finest distance).
    let mut coarse: Vec<(RegistrationResult, usize, Cloud)> = Vec::new();
    for (k, rest) in rests.iter().enumerate() {
        // The lowest point of the part in this rest lies on the table.
        let lowest = mesh.lowest(rest);
        for step in 0..p.yaw_steps.max(1) {
            let yaw = std::f64::consts::TAU * step as f64 / p.yaw_steps.max(1) as f64;
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * rest;
            let at = Isometry3::from_parts(Translation3::new(0.0, 0.0, -lowest), r);
            let model = visible_model(mesh, &at, &p.camera, p.voxel).voxel_down_sample(p.voxel);
            if model.len() < 10 {
                continue;
            }
            // Its visible points' centroid over the scene's, sideways.
            let offset = seen - (at * Point3::from(centroid(&model.points))).coords;
            let start = Isometry3::from_parts(Translation3::new(offset.x, offset.y, -lowest), r);
            let fit = icp_point_to_plane(&model, &crop, &tree, d * 4.0, &start, &criteria);
            coarse.push((fit, k, model));
        }
    }
    // Then ICP: the most promising few, refined at 2× and 1×.
    coarse.sort_by(|a, b| {
        b.0.fitness
            .total_cmp(&a.0.fitness)
            .then(a.0.inlier_rmse.total_cmp(&b.0.inlier_rmse))
    });
    let mut best: Option<Located> = None;
    for (fit, k, model) in coarse.into_iter().take(REFINED) {
        let fit = [d * 2.0, d].iter().fold(fit, |f, &dist| {
            icp_point_to_plane(&model, &crop, &tree, dist, &f.transformation, &criteria)
        });
        if best.is_none_or(|b| better(&fit, &b.registration)) {
            best = Some(Located {
                registration: fit,
                rest: k,
            });
        }
    }
    let best = best.ok_or("no resting pose shows enough of the part to the camera")?;
    if best.registration.fitness < p.min_fitness {
        return Err(format!(
            "no fit: the best (resting pose {}) has fitness {:.2}, below {:.2}",
            best.rest, best.registration.fitness, p.min_fitness
        ));
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_model::part::Part;
    use softjig_shared::rng::Rng;

    fn bracket() -> Part {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/parts");
        let catalog = softjig_shared::config::PartCatalog::load_dir(&dir).unwrap();
        let mut part = Part::build(catalog.get("e").unwrap(), 0.2).unwrap();
        // Part frame at the COM, as the resting poses and the locator take it.
        let com = part.com.coords;
        part.mesh.translate(-com);
        part.com = Point3::origin();
        part
    }

    /// The rotations that lay each of the part's hull faces on the table (its candidate rests).
    fn face_rests(mesh: &Mesh) -> Vec<UnitQuaternion<f64>> {
        let hull = softjig_model::mesh::convex_hull(&mesh.vertices);
        let mut normals: Vec<Vector3<f64>> = Vec::new();
        for t in 0..hull.triangles.len() {
            let n = hull.scaled_normal(t);
            if n.norm() < 1e-12 {
                continue;
            }
            let n = n.normalize();
            if !normals.iter().any(|m| m.dot(&n) > 0.999) {
                normals.push(n);
            }
        }
        normals
            .iter()
            .map(|n| {
                UnitQuaternion::rotation_between(n, &-Vector3::z()).unwrap_or_else(|| {
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                })
            })
            .collect()
    }

    /// The scene: the part at `truth` as the camera sees it, the table around it, noise.
    fn scene(part: &Part, truth: &Isometry3<f64>, camera: &Point3<f64>, rng: &mut Rng) -> Cloud {
        let seen = visible_model(&part.mesh, truth, camera, 1e-3).transformed(truth);
        let mut pts: Vec<Point3<f64>> = seen.points.clone();
        for i in -60..=60 {
            for j in -60..=60 {
                pts.push(Point3::new(i as f64 * 1e-3, j as f64 * 1e-3, 0.0));
            }
        }
        Cloud::new(
            pts.into_iter()
                .map(|q| q + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.2e-3)
                .collect(),
        )
    }

    #[test]
    fn a_bracket_lying_at_random_on_the_table_is_found_in_its_rest_and_yaw() {
        let part = bracket();
        let rests = face_rests(&part.mesh);
        let camera = Point3::new(0.0, 0.0, 0.5);
        let params = LocateParams {
            station: Point3::origin(),
            radius: 0.05,
            table_band: 1e-3,
            yaw_steps: 12,
            voxel: 1.5e-3,
            max_distance: 1.5e-3,
            min_fitness: 0.6,
            camera,
        };
        let mut rng = Rng::new(11);
        for (rest, yaw, x, y) in [(0, 37.0, 0.006, -0.004), (2, 200.0, -0.01, 0.008)] {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), f64::to_radians(yaw))
                * rests[rest];
            let lowest = part.mesh.lowest(&r);
            let truth = Isometry3::from_parts(Translation3::new(x, y, -lowest), r);
            let found = locate_on_table(
                &part.mesh,
                &rests,
                &scene(&part, &truth, &camera, &mut rng),
                &params,
            )
            .expect("the bracket is found");
            let pose = found.registration.transformation;
            let moved = (pose * Point3::origin() - truth * Point3::origin()).norm();
            let turned = (pose.rotation.inverse() * truth.rotation).angle();
            assert!(
                moved < 1e-3 && turned < 2f64.to_radians(),
                "rest {rest} at {yaw}°: found {:.2} mm and {:.2}° off (rest {}, fitness {:.2})",
                moved * 1e3,
                turned.to_degrees(),
                found.rest,
                found.registration.fitness
            );
        }
        // An empty table is an error that says so, not a pose.
        let empty = scene(
            &part,
            &Isometry3::translation(1.0, 1.0, 0.0),
            &camera,
            &mut rng,
        );
        let err = locate_on_table(&part.mesh, &rests, &empty, &params).unwrap_err();
        assert!(err.contains("nothing on the pick table"), "{err}");
    }
}
