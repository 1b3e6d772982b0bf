//! Point clouds for grading: a list of points (m) with optional normals, and the filters the
//! grader runs before registering (crop, voxel downsampling, statistical outlier removal,
//! normal estimation). Names follow Open3D's (`voxel_down_sample`, `estimate_normals`,
//! `remove_statistical_outlier`).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};
use softjig_shared::CloudPoint;
use std::collections::HashMap;
use std::num::NonZero;

/// The unit eigenvector of a covariance's smallest eigenvalue: a fitted plane's normal.
pub fn smallest_eigenvector(cov: Matrix3<f64>) -> Vector3<f64> {
    let eig = SymmetricEigen::new(cov);
    let imin = (0..3)
        .min_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]))
        .unwrap_or(0);
    eig.eigenvectors.column(imin).into_owned()
}

/// A point cloud, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// The points.
    pub points: Vec<Point3<f64>>,
    /// Unit normals, one per point, when estimated or loaded.
    pub normals: Option<Vec<Vector3<f64>>>,
}

/// A static KD-tree over a cloud's points.
pub struct Tree(ImmutableKdTree<f64, 3>);

impl core::fmt::Debug for Tree {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Tree")
    }
}

impl Tree {
    /// Builds the tree (`None` for an empty cloud).
    pub fn new(points: &[Point3<f64>]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let raw: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        ImmutableKdTree::new_from_slice(&raw).ok().map(Tree)
    }

    /// The nearest point: (index, squared distance).
    pub fn nearest(&self, p: &Point3<f64>) -> (usize, f64) {
        let r = self
            .0
            .query(&[p.x, p.y, p.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        (r.item as usize, r.distance)
    }

    /// The `k` nearest points' indices (nearest first).
    pub fn nearest_k(&self, p: &Point3<f64>, k: usize) -> Vec<(usize, f64)> {
        let Some(k) = NonZero::new(k) else {
            return Vec::new();
        };
        self.0
            .query(&[p.x, p.y, p.z])
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute()
            .into_iter()
            .map(|r| (r.item as usize, r.distance))
            .collect()
    }
}

impl Cloud {
    /// From points.
    pub fn new(points: Vec<Point3<f64>>) -> Self {
        Self {
            points,
            normals: None,
        }
    }

    /// From wire points: NaN (dropped pixels) and zero-depth points are ignored.
    pub fn from_wire(points: &[CloudPoint]) -> Self {
        Self::new(
            points
                .iter()
                .filter(|p| p.xyz_m.iter().all(|v| v.is_finite()) && p.xyz_m[2] != 0.0)
                .map(|p| Point3::new(p.xyz_m[0] as f64, p.xyz_m[1] as f64, p.xyz_m[2] as f64))
                .collect(),
        )
    }

    /// From wire points read in place (an iceoryx2 sample): each valid point is moved by `to`
    /// and kept only when `keep` holds there, so only the crop is widened to f64 and stored.
    pub fn from_wire_within(
        points: &[CloudPoint],
        to: &Isometry3<f64>,
        keep: impl Fn(&Point3<f64>) -> bool,
    ) -> Self {
        let mut out = Vec::new();
        for p in points {
            if !(p.xyz_m.iter().all(|v| v.is_finite()) && p.xyz_m[2] != 0.0) {
                continue;
            }
            let q = to * Point3::new(p.xyz_m[0] as f64, p.xyz_m[1] as f64, p.xyz_m[2] as f64);
            if keep(&q) {
                out.push(q);
            }
        }
        Self::new(out)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The cloud moved by `iso` (normals rotated).
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Cloud {
        Cloud {
            points: self.points.iter().map(|p| iso * p).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| n.iter().map(|v| iso.rotation * v).collect()),
        }
    }

    /// The points for which `keep` holds.
    pub fn filtered(&self, mut keep: impl FnMut(&Point3<f64>) -> bool) -> Cloud {
        let mut out = Cloud::default();
        let mut normals = self.normals.as_ref().map(|_| Vec::new());
        for (i, p) in self.points.iter().enumerate() {
            if keep(p) {
                out.points.push(*p);
                if let (Some(dst), Some(src)) = (normals.as_mut(), self.normals.as_ref()) {
                    dst.push(src[i]);
                }
            }
        }
        out.normals = normals;
        out
    }

    /// One point per occupied voxel of edge `voxel` m: the mean of its points (and of their
    /// normals, re-normalised).
    pub fn voxel_down_sample(&self, voxel: f64) -> Cloud {
        if voxel <= 0.0 || self.is_empty() {
            return self.clone();
        }
        // Per voxel: sum of points, sum of normals, count.
        type Cell = (Vector3<f64>, Vector3<f64>, usize);
        let mut cells: HashMap<(i64, i64, i64), Cell> = HashMap::new();
        let mut order = Vec::new();
        for (i, p) in self.points.iter().enumerate() {
            let key = (
                (p.x / voxel).floor() as i64,
                (p.y / voxel).floor() as i64,
                (p.z / voxel).floor() as i64,
            );
            let n = self.normals.as_ref().map_or(Vector3::zeros(), |n| n[i]);
            let e = cells.entry(key).or_insert_with(|| {
                order.push(key);
                (Vector3::zeros(), Vector3::zeros(), 0)
            });
            e.0 += p.coords;
            e.1 += n;
            e.2 += 1;
        }
        let mut out = Cloud::default();
        let mut normals = Vec::with_capacity(order.len());
        for key in order {
            let (sum, nsum, count) = cells[&key];
            out.points.push(Point3::from(sum / count as f64));
            normals.push(nsum.try_normalize(1e-12).unwrap_or(Vector3::z()));
        }
        if self.normals.is_some() {
            out.normals = Some(normals);
        }
        out
    }

    /// Normals by PCA of each point's `k` nearest neighbours, oriented towards `viewpoint`
    /// (the camera), as Open3D's `estimate_normals` + `orient_normals_towards_camera_location`.
    pub fn estimate_normals(&mut self, k: usize, viewpoint: &Point3<f64>) {
        let Some(tree) = Tree::new(&self.points) else {
            self.normals = Some(Vec::new());
            return;
        };
        let k = k.clamp(3, self.len().max(3));
        let normals = self
            .points
            .iter()
            .map(|p| {
                let nb = tree.nearest_k(p, k);
                let mean = nb
                    .iter()
                    .fold(Vector3::zeros(), |a, (i, _)| a + self.points[*i].coords)
                    / nb.len() as f64;
                let cov = nb.iter().fold(Matrix3::zeros(), |a, (i, _)| {
                    let d = self.points[*i].coords - mean;
                    a + d * d.transpose()
                });
                let n = smallest_eigenvector(cov);
                if n.dot(&(viewpoint - p)) < 0.0 { -n } else { n }
            })
            .collect();
        self.normals = Some(normals);
    }

    /// Removes points whose mean distance to their `k` neighbours is more than `std_ratio`
    /// standard deviations above the cloud's mean (Open3D's `remove_statistical_outlier`).
    pub fn remove_statistical_outlier(&self, k: usize, std_ratio: f64) -> Cloud {
        let Some(tree) = Tree::new(&self.points) else {
            return self.clone();
        };
        let mean_d: Vec<f64> = self
            .points
            .iter()
            .map(|p| {
                let nb = tree.nearest_k(p, k + 1);
                let d: f64 = nb.iter().skip(1).map(|(_, d2)| d2.sqrt()).sum();
                d / (nb.len().saturating_sub(1)).max(1) as f64
            })
            .collect();
        let n = mean_d.len() as f64;
        let mu = mean_d.iter().sum::<f64>() / n;
        let sigma = (mean_d.iter().map(|d| (d - mu).powi(2)).sum::<f64>() / n).sqrt();
        let limit = mu + std_ratio * sigma;
        let mut i = 0;
        self.filtered(|_| {
            let keep = mean_d[i] <= limit;
            i += 1;
            keep
        })
    }

    /// The centroid.
    pub fn centroid(&self) -> Point3<f64> {
        Point3::from(
            self.points
                .iter()
                .fold(Vector3::zeros(), |a, p| a + p.coords)
                / self.len().max(1) as f64,
        )
    }
}
