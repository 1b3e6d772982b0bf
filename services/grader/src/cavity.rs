//! The planned cavity and its grade.
//!
//! **Model.** The stamp is a triangular pyramid pressed apex-first along C_f's z axis (pointing
//! out of the cavity). Its three edges meet at the apex at `corner_angle` to each other
//! (90°: the cube corner), each at β from the axis with sin²β = ⅔·(1 − cos corner_angle). The
//! imprint at depth D is the three faces up to height D above the apex. [`CavityModel::sample`]
//! samples them on a grid; the stamp's fillets are not modelled, so a real imprint differs from
//! the model by up to the fillet radius near the edges and the apex.
//!
//! **Global step: three planes, not FPFH.** The observed cavity is three planar faces: FPFH
//! features are degenerate on planes (every point of a face has the same histogram), so feature
//! correspondences would be ambiguous. Instead RANSAC fits the three dominant planes of the crop;
//! their normals and their common point (the apex) give the observed C_f up to the three cyclic
//! orderings of the faces, each aligned to the model by Kabsch on the normals; the best-fitting
//! one seeds point-to-plane ICP.

use crate::cloud::{Cloud, Tree};
use crate::registration::{self, RegistrationResult};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The planned cavity in its own frame C_f (apex at the origin, z out of the cavity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CavityModel {
    /// Angle between the pyramid's edges at the apex, rad.
    pub corner_angle: f64,
    /// Stamping depth D, m.
    pub depth: f64,
}

impl CavityModel {
    /// The three edge directions, unit vectors, from the apex.
    pub fn edges(&self) -> [Vector3<f64>; 3] {
        self.stamp().edges
    }

    /// The faces' unit normals, pointing out of the cavity (+z side).
    pub fn normals(&self) -> [Vector3<f64>; 3] {
        self.stamp().normals
    }

    /// The planner's (sharp) stamp of this corner angle: one definition of the pyramid.
    fn stamp(&self) -> softjig_model::jig::Stamp {
        softjig_model::jig::Stamp::new(self.corner_angle, 0.0, 0.0)
    }

    /// How many points [`sample`](Self::sample) makes at `spacing` (m), as a float: what a
    /// caller bounds before asking for them.
    pub fn sample_count(&self, spacing: f64) -> f64 {
        let n = self.steps(spacing);
        3.0 * (n + 1.0) * (n + 2.0) / 2.0
    }

    /// Steps along an edge at `spacing`: along an edge the height grows with cos β; a face
    /// point s·e_k + u·e_{k+1} is at height (s + u)·cos β ≤ D.
    fn steps(&self, spacing: f64) -> f64 {
        (self.depth / self.edges()[0].z / spacing).ceil().max(1.0)
    }

    /// Points on the three faces every `spacing` (m), with their normals.
    pub fn sample(&self, spacing: f64) -> Cloud {
        let e = self.edges();
        let normals = self.normals();
        let len = self.depth / e[0].z;
        let n = self.steps(spacing) as usize;
        let mut cloud = Cloud::default();
        let mut ns = Vec::new();
        for k in 0..3 {
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (s, u) = (len * i as f64 / n as f64, len * j as f64 / n as f64);
                    cloud
                        .points
                        .push(Point3::from(e[k] * s + e[(k + 1) % 3] * u));
                    ns.push(normals[k]);
                }
            }
        }
        cloud.normals = Some(ns);
        cloud
    }

    /// The radius of the cavity's rim around its axis, m.
    pub fn rim_radius(&self) -> f64 {
        let e = self.edges()[0];
        self.depth / e.z * (e.x * e.x + e.y * e.y).sqrt()
    }
}

/// The observed points that can belong to the cavity planned at `cf` (same frame as the cloud):
/// inside a cylinder around C_f's axis of 1.2 × the rim radius, from 5 mm below the apex up to
/// 1 mm below the rim, so a flat membrane around the cavity (at the rim's height) stays out.
/// With `membrane` (the undisturbed surface's height at (x, y), cloud frame) only points at
/// least 1 mm below it are kept: on a dome the membrane around the cavity falls away below the
/// rim's height and would otherwise be taken for cavity.
pub fn crop_to_cavity(
    cloud: &Cloud,
    model: &CavityModel,
    cf: &Isometry3<f64>,
    membrane: Option<&dyn Fn(f64, f64) -> f64>,
) -> Cloud {
    let axis = cf.rotation * Vector3::z();
    let radius = model.rim_radius() * 1.2;
    cloud.filtered(|p| {
        let d = p.coords - cf.translation.vector;
        let along = d.dot(&axis);
        (-0.005..=model.depth - 0.001).contains(&along)
            && (d - axis * along).norm() <= radius
            && membrane.is_none_or(|m| p.z < m(p.x, p.y) - 0.001)
    })
}

pub use softjig_shared::rng::Rng;

/// A plane n·x + d = 0 with its inliers.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// Offset.
    pub d: f64,
    /// Indices of its inliers in the cloud it was fitted to.
    pub inliers: Vec<usize>,
}

/// RANSAC: the plane with the most points within `threshold` (m), from `iterations` samples.
pub fn ransac_plane(
    points: &[Point3<f64>],
    threshold: f64,
    iterations: usize,
    rng: &mut Rng,
) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let mut best: Option<Plane> = None;
    for _ in 0..iterations {
        let (a, b, c) = (
            points[rng.below(points.len())],
            points[rng.below(points.len())],
            points[rng.below(points.len())],
        );
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let d = -n.dot(&a.coords);
        let count = points
            .iter()
            .filter(|p| (n.dot(&p.coords) + d).abs() <= threshold)
            .count();
        if best.as_ref().is_none_or(|b| count > b.inliers.len()) {
            let inliers = (0..points.len())
                .filter(|&i| (n.dot(&points[i].coords) + d).abs() <= threshold)
                .collect();
            best = Some(Plane {
                normal: n,
                d,
                inliers,
            });
        }
    }
    // Refine by least squares on the inliers.
    let mut plane = best?;
    let sel: Vec<Point3<f64>> = plane.inliers.iter().map(|&i| points[i]).collect();
    let m = sel.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / sel.len() as f64;
    let cov = sel.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - m;
        a + d * d.transpose()
    });
    let n = crate::cloud::smallest_eigenvector(cov);
    plane.normal = n;
    plane.d = -n.dot(&m);
    Some(plane)
}

/// Kabsch: the rotation taking the unit vectors `from` onto `to` (least squares).
fn kabsch(from: &[Vector3<f64>; 3], to: &[Vector3<f64>; 3]) -> Rotation3<f64> {
    let h = (0..3).fold(Matrix3::zeros(), |a, k| a + from[k] * to[k].transpose());
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Rotation3::identity();
    };
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Rotation3::from_matrix_unchecked(vt.transpose() * d * u.transpose())
}

/// Candidate poses of the model's C_f in the observed cloud's frame, from its three dominant
/// planes (normals turned towards +z, the camera side). Empty when three planes are not found.
pub fn three_plane_hypotheses(
    observed: &Cloud,
    model: &CavityModel,
    threshold: f64,
    seed: u64,
) -> Vec<Isometry3<f64>> {
    let mut rng = Rng::new(seed);
    let mut rest: Vec<Point3<f64>> = observed.points.clone();
    let mut planes = Vec::new();
    for _ in 0..3 {
        let Some(p) = ransac_plane(&rest, threshold, 300, &mut rng) else {
            return Vec::new();
        };
        if p.inliers.len() < 10 {
            return Vec::new();
        }
        let keep: std::collections::HashSet<usize> = p.inliers.iter().copied().collect();
        rest = rest
            .iter()
            .enumerate()
            .filter(|(i, _)| !keep.contains(i))
            .map(|(_, q)| *q)
            .collect();
        let (n, d) = if p.normal.z < 0.0 {
            (-p.normal, -p.d)
        } else {
            (p.normal, p.d)
        };
        planes.push((n, d));
    }
    let a = Matrix3::from_rows(&[
        planes[0].0.transpose(),
        planes[1].0.transpose(),
        planes[2].0.transpose(),
    ]);
    let Some(apex) = a
        .try_inverse()
        .map(|inv| inv * Vector3::new(-planes[0].1, -planes[1].1, -planes[2].1))
    else {
        return Vec::new();
    };
    let observed_normals = [planes[0].0, planes[1].0, planes[2].0];
    let m = model.normals();
    // Every assignment of the model's faces to the observed planes; Kabsch keeps it proper.
    let orders = [
        [0, 1, 2],
        [1, 2, 0],
        [2, 0, 1],
        [0, 2, 1],
        [2, 1, 0],
        [1, 0, 2],
    ];
    orders
        .iter()
        .map(|o| {
            let r = kabsch(
                &m,
                &[
                    observed_normals[o[0]],
                    observed_normals[o[1]],
                    observed_normals[o[2]],
                ],
            );
            Isometry3::from_parts(
                Translation3::from(apex),
                UnitQuaternion::from_rotation_matrix(&r),
            )
        })
        .collect()
}

/// Registers the observed cavity (jig frame) onto the planned surface (sampled from `model`
/// placed at `planned_cf`): three-plane hypotheses and the planned pose itself, refined by
/// point-to-plane ICP; the result maps observed points onto the planned surface.
pub fn grade_cavity(
    observed: &Cloud,
    model: &CavityModel,
    planned_cf: &Isometry3<f64>,
    spacing: f64,
    max_distance: f64,
) -> Option<RegistrationResult> {
    if observed.len() < 30 {
        return None;
    }
    let target = model.sample(spacing).transformed(planned_cf);
    let tree = Tree::new(&target.points)?;
    let mut inits = vec![Isometry3::identity()];
    // A hypothesis is the observed C_f; it maps the observed cloud onto the plan by
    // planned · observed⁻¹.
    for h in three_plane_hypotheses(observed, model, max_distance * 0.5, 7) {
        inits.push(planned_cf * h.inverse());
    }
    registration::best_refined(
        observed,
        &target,
        &tree,
        &inits,
        &[max_distance * 4.0, max_distance],
    )
}
