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

/// The points of `model` (part frame) that the part itself does not hide from `camera` (part
/// frame): a ray from each toward the camera that meets the part's own surface is blocked
/// (a terminal block's walls hide the floor between them from an oblique view).
fn unoccluded(model: Cloud, shape: &parry3d::shape::TriMesh, camera: &Point3<f64>) -> Cloud {
    use parry3d::query::{Ray, RayCast};
    let v = |q: Vector3<f64>| parry3d::math::Vector::new(q.x as f32, q.y as f32, q.z as f32);
    let kept = model
        .points
        .into_iter()
        .filter(|p| {
            let to = camera - p;
            let dist = to.norm();
            let dir = to / dist;
            // Start just off the surface, so the point's own face does not block it.
            let ray = Ray::new(v(p.coords + dir * 2e-4), v(dir));
            !shape.intersects_local_ray(&ray, dist as f32)
        })
        .collect();
    Cloud::new(kept)
}

/// The part found: its pose (part frame → table frame), which resting pose it was in, and the
/// fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The registration; its transformation is the part's pose.
    pub registration: RegistrationResult,
    /// The index into the resting poses given.
    pub rest: usize,
    /// The scene's points above the table near the station (after the voxel grid).
    pub points: usize,
    /// The fraction of the scene's points above the table that the fitted model explains
    /// (within the finest distance): a pose that fits its own visible model but leaves part
    /// of what the camera sees unexplained (a block upside down, a bracket turned over) scores
    /// low here.
    pub coverage: f64,
}

impl Located {
    /// `fitness × coverage`: what the fits are ranked by.
    pub fn score(&self) -> f64 {
        self.registration.fitness * self.coverage
    }
}

/// The scene above the table near the station, ready for fits.
struct Prepared {
    crop: Cloud,
    tree: Tree,
    shape: parry3d::shape::TriMesh,
}

impl Prepared {
    fn new(mesh: &Mesh, scene: &Cloud, p: &LocateParams) -> Result<Self, String> {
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
        let shape = mesh
            .trimesh()
            .ok_or("the part's mesh is not a collision shape (no occlusion test)")?;
        let tree = Tree::new(&crop.points).ok_or("the scene's points could not be indexed")?;
        Ok(Self { crop, tree, shape })
    }

    /// The part of the model the camera sees with the part at `at`, part frame.
    fn model(&self, mesh: &Mesh, at: &Isometry3<f64>, p: &LocateParams) -> Cloud {
        unoccluded(
            visible_model(mesh, at, &p.camera, p.voxel),
            &self.shape,
            &(at.inverse() * p.camera),
        )
        .voxel_down_sample(p.voxel)
    }

    /// `fit` refined at 2× and 1× the finest distance and scored both ways.
    fn refine(
        &self,
        model: &Cloud,
        fit: RegistrationResult,
        rest: usize,
        p: &LocateParams,
    ) -> Located {
        let d = p.max_distance;
        let criteria = IcpCriteria::default();
        let fit = [d * 2.0, d].iter().fold(fit, |f, &dist| {
            icp_point_to_plane(
                model,
                &self.crop,
                &self.tree,
                dist,
                &f.transformation,
                &criteria,
            )
        });
        let placed = model.transformed(&fit.transformation);
        let coverage = Tree::new(&placed.points).map_or(0.0, |t| {
            crate::registration::evaluate(&self.crop, &t, d, &Isometry3::identity()).fitness
        });
        Located {
            registration: fit,
            rest,
            points: self.crop.len(),
            coverage,
        }
    }
}

/// Locates `mesh` (part frame, its COM at the origin) in `scene` (table frame) over `rests`
/// (each resting pose's rotation, part frame → table frame, the part on the table at z = 0).
pub fn locate_on_table(
    mesh: &Mesh,
    rests: &[UnitQuaternion<f64>],
    scene: &Cloud,
    p: &LocateParams,
) -> Result<Located, String> {
    let prepared = Prepared::new(mesh, scene, p)?;
    let (crop, tree) = (&prepared.crop, &prepared.tree);
    let centroid = |pts: &[Point3<f64>]| {
        pts.iter().fold(Vector3::zeros(), |a, q| a + q.coords) / pts.len().max(1) as f64
    };
    let seen = centroid(&crop.points);
    let criteria = IcpCriteria::default();
    let d = p.max_distance;
    // The global step: every rest at every yaw, fitted coarsely (4× the finest distance).
    let mut coarse: Vec<(RegistrationResult, usize, Cloud)> = Vec::new();
    for (k, rest) in rests.iter().enumerate() {
        // The lowest point of the part in this rest lies on the table.
        let lowest = mesh.lowest(rest);
        for step in 0..p.yaw_steps.max(1) {
            let yaw = std::f64::consts::TAU * step as f64 / p.yaw_steps.max(1) as f64;
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * rest;
            let at = Isometry3::from_parts(Translation3::new(0.0, 0.0, -lowest), r);
            let model = prepared.model(mesh, &at, p);
            if model.len() < 10 {
                continue;
            }
            // Its visible points' centroid over the scene's, sideways.
            let offset = seen - (at * Point3::from(centroid(&model.points))).coords;
            let start = Isometry3::from_parts(Translation3::new(offset.x, offset.y, -lowest), r);
            let fit = icp_point_to_plane(&model, crop, tree, d * 4.0, &start, &criteria);
            coarse.push((fit, k, model));
        }
    }
    // Then ICP: the most promising few, refined at 2× and 1×, each scored by both directions:
    // the model's points matched (fitness) times the scene's points explained (coverage).
    coarse.sort_by(|a, b| {
        b.0.fitness
            .total_cmp(&a.0.fitness)
            .then(a.0.inlier_rmse.total_cmp(&b.0.inlier_rmse))
    });
    // The highest score wins; of equal scores, the lower RMSE.
    let best = coarse
        .into_iter()
        .take(REFINED)
        .map(|(fit, k, model)| prepared.refine(&model, fit, k, p))
        .min_by(|a, b| {
            b.score().total_cmp(&a.score()).then(
                a.registration
                    .inlier_rmse
                    .total_cmp(&b.registration.inlier_rmse),
            )
        });
    let best = best.ok_or("no resting pose shows enough of the part to the camera")?;
    if best.registration.fitness < p.min_fitness {
        return Err(format!(
            "no fit: the best (resting pose {}) has fitness {:.2}, below {:.2}",
            best.rest, best.registration.fitness, p.min_fitness
        ));
    }
    Ok(best)
}

/// How the cell looks for `part` near `station` (jig frame) from `camera` (jig frame).
fn locate_params(
    cell: &softjig_shared::config::CellConfig,
    part: &softjig_model::part::Part,
    station: Point3<f64>,
    camera: &Point3<f64>,
) -> LocateParams {
    let g = &cell.grader;
    // A part that tips over as it lands moves its COM by up to its own size: the search
    // covers the part twice over beyond the station's spread.
    LocateParams {
        station,
        radius: 2.0 * part.radius_about_com() + cell.supervisor.pick_search_mm * 1e-3,
        table_band: g.pick_table_band_mm * 1e-3,
        yaw_steps: g.pick_yaw_steps as usize,
        voxel: (g.voxel_mm * 1e-3).clamp(1e-3, 2e-3),
        max_distance: (g.voxel_mm * 1e-3).clamp(1e-3, 2e-3),
        min_fitness: g.pick_min_fitness,
        camera: *camera,
    }
}

/// The answer to a `GradeKind::Part` request: `part` (its plan `plan`) located in `scene` (jig
/// frame: the table is its plane z = 0) near the station `r.expected` (world frame) over the
/// plan's resting poses, seen from `camera` (jig frame). The pose is the part frame's in the
/// world; `rest` is the plan's rest nearest the fitted pose. Pure, for the service and the
/// tests.
pub fn part_sighting(
    cell: &softjig_shared::config::CellConfig,
    plan: &softjig_shared::CavityPlan,
    part: &softjig_model::part::Part,
    r: &softjig_shared::GradeRequest,
    scene: &Cloud,
    camera: &Point3<f64>,
) -> softjig_shared::Sighting {
    use softjig_shared::convert::{isometry_to_pose, mm_to_m, pose_to_isometry, vec3};
    use softjig_shared::{FrameId, GradeOutcome, Sighting, Text};
    let jig_in_world = Translation3::from(vec3(mm_to_m(cell.jig_position_mm())));
    let station = jig_in_world.inverse() * pose_to_isometry(&r.expected);
    let station = Point3::new(station.translation.x, station.translation.y, 0.0);
    let rests = softjig_shared::convert::table_rotations(&plan.table);
    let found = if rests.is_empty() {
        Err(format!(
            "the plan of part {} has no resting poses on the table (the planner's \
             supervisor.pick_from is not \"table\")",
            plan.part
        ))
    } else {
        locate_on_table(
            &part.mesh,
            &rests,
            scene,
            &locate_params(cell, part, station, camera),
        )
    };
    match found {
        Ok(mut l) => {
            let t = l.registration.transformation;
            // The rest it lies in is the one nearest the fitted pose (a fit started from one
            // rest may have turned into a neighbouring one).
            if let Some(k) = softjig_model::resting::nearest_rest(part, &rests, &t.rotation) {
                l.rest = k;
            }
            let off = (t.translation.vector.xy() - station.coords.xy()).norm();
            Sighting {
                request_id: r.request_id,
                cloud_seq: 0,
                kind: r.kind,
                outcome: GradeOutcome::Pass,
                estimated: isometry_to_pose(&(jig_in_world * t), FrameId::World),
                rest: l.rest as u32,
                fitness: l.registration.fitness,
                inlier_rmse_m: l.registration.inlier_rmse,
                points: l.points as u32,
                reason: Text::new(&format!(
                    "resting pose {} at {:.1} mm from the station; fitness {:.2}, coverage {:.2}, inlier_rmse {:.2} mm",
                    l.rest,
                    off * 1e3,
                    l.registration.fitness,
                    l.coverage,
                    l.registration.inlier_rmse * 1e3
                )),
            }
        }
        Err(why) => Sighting::invalid(r, &why),
    }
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
