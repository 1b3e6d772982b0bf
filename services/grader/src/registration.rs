//! Registration with Open3D's vocabulary and definitions.
//!
//! * **correspondences**: for each source point (after the transformation), its nearest target
//!   point, kept when closer than `max_correspondence_distance`;
//! * **fitness** = correspondences / source points;
//! * **inlier_rmse** = RMS distance over the correspondences (0 when there are none);
//! * **transformation** maps the source onto the target.
//!
//! [`icp_point_to_plane`] is Open3D's point-to-plane ICP (target normals; linearised rotation,
//! a 6×6 normal-equation step per iteration). [`register`] is the whole pipeline the grader and
//! `grader register` use: a global step that tries a set of initial hypotheses (the given one,
//! and the principal-axes alignments of the two clouds), each refined by coarse-to-fine ICP, and
//! keeps the best fitness, then RMSE.

use crate::cloud::{Cloud, Tree};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion,
    Vector3, Vector6,
};

/// A registration's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationResult {
    /// Maps the source onto the target.
    pub transformation: Isometry3<f64>,
    /// Correspondences / source points.
    pub fitness: f64,
    /// RMS distance over the correspondences, m.
    pub inlier_rmse: f64,
    /// Number of correspondences.
    pub correspondences: usize,
}

/// Open3D's `evaluate_registration`.
pub fn evaluate(
    source: &Cloud,
    target: &Tree,
    max_distance: f64,
    transformation: &Isometry3<f64>,
) -> RegistrationResult {
    let max2 = max_distance * max_distance;
    let (mut n, mut sum2) = (0usize, 0.0);
    for p in &source.points {
        let (_, d2) = target.nearest(&(transformation * p));
        if d2 <= max2 {
            n += 1;
            sum2 += d2;
        }
    }
    RegistrationResult {
        transformation: *transformation,
        fitness: if source.is_empty() {
            0.0
        } else {
            n as f64 / source.len() as f64
        },
        inlier_rmse: if n == 0 {
            0.0
        } else {
            (sum2 / n as f64).sqrt()
        },
        correspondences: n,
    }
}

/// When ICP stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpCriteria {
    /// At most this many iterations.
    pub max_iterations: usize,
    /// Stop when the fitness changes less than this (relative).
    pub relative_fitness: f64,
    /// Stop when the RMSE changes less than this (relative).
    pub relative_rmse: f64,
}

impl Default for IcpCriteria {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
        }
    }
}

/// The point-to-plane correspondences of `source` moved by `t`: each moved point with its
/// nearest `target` point and that point's normal, within `max_distance` (`target` needs
/// normals).
pub fn plane_pairs<'a>(
    source: &'a Cloud,
    target: &'a Cloud,
    tree: &'a Tree,
    max_distance: f64,
    t: Isometry3<f64>,
) -> impl Iterator<Item = (Point3<f64>, Point3<f64>, Vector3<f64>)> + 'a {
    let normals = target.normals.as_deref().unwrap_or(&[]);
    let max2 = max_distance * max_distance;
    source.points.iter().filter_map(move |p| {
        let q = t * p;
        let (j, d2) = tree.nearest(&q);
        (d2 <= max2 && j < normals.len()).then(|| (q, target.points[j], normals[j]))
    })
}

/// Point-to-plane ICP of `source` onto `target` (which needs normals), from `init`.
pub fn icp_point_to_plane(
    source: &Cloud,
    target: &Cloud,
    tree: &Tree,
    max_distance: f64,
    init: &Isometry3<f64>,
    criteria: &IcpCriteria,
) -> RegistrationResult {
    let mut t = *init;
    let mut last = evaluate(source, tree, max_distance, &t);
    for _ in 0..criteria.max_iterations {
        let mut a = Matrix6::zeros();
        let mut b = Vector6::zeros();
        let mut n = 0;
        for (q, on, nrm) in plane_pairs(source, target, tree, max_distance, t) {
            let c = q.coords.cross(&nrm);
            let row = Vector6::new(c.x, c.y, c.z, nrm.x, nrm.y, nrm.z);
            let r = (on - q).dot(&nrm);
            a += row * row.transpose();
            b += row * r;
            n += 1;
        }
        if n < 6 {
            break;
        }
        let Some(x) = a.cholesky().map(|c| c.solve(&b)) else {
            break;
        };
        let step = Isometry3::from_parts(
            Translation3::new(x[3], x[4], x[5]),
            UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2])),
        );
        t = step * t;
        let now = evaluate(source, tree, max_distance, &t);
        let df = (now.fitness - last.fitness).abs() / last.fitness.max(1e-12);
        let dr = (now.inlier_rmse - last.inlier_rmse).abs() / last.inlier_rmse.max(1e-12);
        last = now;
        if df < criteria.relative_fitness && dr < criteria.relative_rmse {
            break;
        }
    }
    last
}

/// The cloud's spread along its principal axes (standard deviations, m, largest first).
pub fn spread(c: &Cloud) -> [f64; 3] {
    let m = c.centroid();
    let cov = c.points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - m;
        a + d * d.transpose()
    }) / c.len().max(1) as f64;
    let mut e: Vec<f64> = SymmetricEigen::new(cov)
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    [e[0], e[1], e[2]]
}

/// Why a rigid registration of `c` is not determined, if it is not: all its points in one
/// place or on one line (the rotation about that line is free). `what` names the cloud.
pub fn undetermined(what: &str, c: &Cloud) -> Option<String> {
    let s = spread(c);
    let mm = |v: f64| v * 1e3;
    if s[0] <= 1e-9 {
        return Some(format!("the {what} cloud's points all coincide"));
    }
    (s[1] < 1e-3 * s[0]).then(|| {
        format!(
            "the {what} cloud is a line (spread {:.3} x {:.3} x {:.3} mm along its axes): the \
             rotation about it is not determined",
            mm(s[0]),
            mm(s[1]),
            mm(s[2])
        )
    })
}

/// Principal axes of a cloud (columns, by decreasing variance) as a proper rotation.
fn principal_axes(c: &Cloud) -> Rotation3<f64> {
    let m = c.centroid();
    let cov = c.points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - m;
        a + d * d.transpose()
    });
    let eig = SymmetricEigen::new(cov);
    let mut idx = [0, 1, 2];
    idx.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let mut r = Matrix3::from_columns(&[
        eig.eigenvectors.column(idx[0]).into_owned(),
        eig.eigenvectors.column(idx[1]).into_owned(),
        eig.eigenvectors.column(idx[2]).into_owned(),
    ]);
    if r.determinant() < 0.0 {
        r.set_column(2, &(-r.column(2)));
    }
    Rotation3::from_matrix_unchecked(r)
}

/// The principal-axes alignments of `source` to `target`: centroids matched, axes matched up to
/// the four proper sign flips.
pub fn principal_axes_hypotheses(source: &Cloud, target: &Cloud) -> Vec<Isometry3<f64>> {
    let (rs, rt) = (principal_axes(source), principal_axes(target));
    let (cs, ct) = (source.centroid(), target.centroid());
    [
        [1.0, 1.0, 1.0],
        [-1.0, -1.0, 1.0],
        [-1.0, 1.0, -1.0],
        [1.0, -1.0, -1.0],
    ]
    .iter()
    .map(|s| {
        let flip = Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(
            s[0], s[1], s[2],
        )));
        let r = UnitQuaternion::from_rotation_matrix(&(rt * flip * rs.inverse()));
        Isometry3::from_parts(Translation3::from(ct.coords - r * cs.coords), r)
    })
    .collect()
}

/// Refines every hypothesis by point-to-plane ICP through the `schedule` of correspondence
/// distances (coarse to fine) and returns the best result: highest fitness, then lowest RMSE.
pub fn best_refined(
    source: &Cloud,
    target: &Cloud,
    tree: &Tree,
    hypotheses: &[Isometry3<f64>],
    schedule: &[f64],
) -> Option<RegistrationResult> {
    let criteria = IcpCriteria::default();
    hypotheses
        .iter()
        .filter_map(|h| {
            schedule
                .iter()
                .fold(None, |r: Option<RegistrationResult>, &d| {
                    let init = r.map_or(*h, |r| r.transformation);
                    Some(icp_point_to_plane(
                        source, target, tree, d, &init, &criteria,
                    ))
                })
        })
        .max_by(|a, b| {
            a.fitness
                .total_cmp(&b.fitness)
                .then(b.inlier_rmse.total_cmp(&a.inlier_rmse))
        })
}

/// How [`register`] runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegisterParams {
    /// Voxel edge for downsampling both clouds, m (0: none).
    pub voxel: f64,
    /// Correspondence distance of the final ICP stage and of the reported figures, m.
    pub max_distance: f64,
    /// Also try the principal-axes hypotheses (a global step for large initial errors).
    pub global: bool,
}

/// Registers `source` onto `target` from `init`: hypotheses (init, and the principal-axes
/// alignments when `global`), each refined by point-to-plane ICP at 5×, 2× and 1× the max
/// distance; the best fitness (then RMSE) wins. Figures are evaluated on the full-resolution
/// clouds at `max_distance`. `None` when a cloud is empty or degenerate.
pub fn register(
    source: &Cloud,
    target: &Cloud,
    init: &Isometry3<f64>,
    params: &RegisterParams,
) -> Option<RegistrationResult> {
    if source.len() < 3 || target.len() < 3 {
        return None;
    }
    let viewpoint = Point3::from(target.centroid().coords + Vector3::new(0.0, 0.0, 10.0));
    let src = source.voxel_down_sample(params.voxel);
    let mut tgt = target.voxel_down_sample(params.voxel);
    if tgt.normals.is_none() {
        tgt.estimate_normals(20, &viewpoint);
    }
    let tree = Tree::new(&tgt.points)?;
    let mut hypotheses = vec![*init];
    if params.global {
        hypotheses.extend(principal_axes_hypotheses(&src, &tgt));
    }
    let d = params.max_distance;
    let best = best_refined(&src, &tgt, &tree, &hypotheses, &[d * 5.0, d * 2.0, d])?;
    let full = Tree::new(&target.points)?;
    Some(evaluate(
        source,
        &full,
        params.max_distance,
        &best.transformation,
    ))
}
