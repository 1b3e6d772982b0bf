//! The jig and the stamp: the membrane's free surface and the cavity a stamp leaves in it.
//!
//! **Frames.** The jig frame J has its origin at the centre of the rigid ring's top plane, z up.
//! The undisturbed membrane is a spherical cap of curvature radius R (`jig.dome_radius_mm`)
//! inside the ring of radius a, rising to `dome_top` = R − √(R² − a²) above the ring at its
//! centre. The stamp is pressed vertically at the centre to depth D, measured from the dome's
//! top down to the lowest point of the stamp's (rounded) apex. The cavity frame C_f sits at
//! that point: origin at (0, 0, dome_top − D) in J, z along the pyramid's axis (up), x toward
//! the first edge.
//!
//! **Our reading of the paper's C_f.** The paper says all three axes of C_f form 45° with the
//! horizontal; three orthogonal axes cannot (equal angles give 35.26°, the cube corner with its
//! space diagonal vertical). The stamp here is a regular triangular pyramid with a configurable
//! corner angle α between its edges (`stamp.corner_angle_deg`, default 90° = the cube corner):
//! each edge rises at φ above the horizontal with cos²φ = ⅔(1 − cos α), so 35.26° for 90°,
//! and each face is inclined at atan(2 tan φ) (54.74° for the cube corner).
//!
//! **Fillets.** The stamp's edges and apex are rounded with radius r_f: the stamp is the sharp
//! pyramid K′ grown by a ball of r_f (K′ ⊕ B), so its faces are those of K′ moved out by r_f and
//! its valleys are cylinders. Its lower surface is tabulated on a grid once (bisection on the
//! exact distance to K′) and read back by bilinear interpolation.

use nalgebra::{Point3, Vector3};
use softjig_shared::config::CellConfig;
use softjig_shared::rng::Rng;

/// A regular triangular pyramid with rounded edges, apex down, in C_f.
#[derive(Debug, Clone)]
pub struct Stamp {
    /// Unit edge directions from the apex, rising.
    pub edges: [Vector3<f64>; 3],
    /// Unit face normals, pointing into the stamp (up and inward).
    pub normals: [Vector3<f64>; 3],
    /// Fillet radius, m.
    pub fillet: f64,
    /// Height of the stamp's body above its apex, m.
    pub height: f64,
}

impl Stamp {
    /// From the corner angle α (rad, in (0, 120°)), fillet and height (m).
    pub fn new(corner_angle: f64, fillet: f64, height: f64) -> Self {
        let cos2phi = (2.0 / 3.0) * (1.0 - corner_angle.cos());
        let (cphi, sphi) = (cos2phi.sqrt(), (1.0 - cos2phi).max(0.0).sqrt());
        let edges = [0, 1, 2].map(|k| {
            let th = std::f64::consts::TAU * k as f64 / 3.0;
            Vector3::new(cphi * th.cos(), cphi * th.sin(), sphi)
        });
        let normals = [0, 1, 2].map(|k| {
            let n = edges[k].cross(&edges[(k + 1) % 3]).normalize();
            if n.z < 0.0 { -n } else { n }
        });
        Self {
            edges,
            normals,
            fillet,
            height,
        }
    }

    /// The face inclination from the horizontal, rad.
    pub fn face_inclination(&self) -> f64 {
        self.normals[0].z.acos()
    }

    /// Distance from `p` (C_f) to the sharp pyramid K′ whose apex sits r_f above the origin.
    pub fn distance_to_core(&self, p: &Point3<f64>) -> f64 {
        let y = p.coords - Vector3::new(0.0, 0.0, self.fillet);
        if self.normals.iter().all(|n| n.dot(&y) >= 0.0) {
            return 0.0;
        }
        let mut best = y.norm(); // the apex
        for k in 0..3 {
            let e = self.edges[k];
            let t = y.dot(&e);
            if t > 0.0 {
                best = best.min((y - e * t).norm());
            }
            // The face spanned by edges k and k+1: its plane's projection, if inside the face.
            let (e1, e2, n) = (e, self.edges[(k + 1) % 3], self.normals[k]);
            let yp = y - n * n.dot(&y);
            let (g11, g12, g22) = (e1.dot(&e1), e1.dot(&e2), e2.dot(&e2));
            let (b1, b2) = (e1.dot(&yp), e2.dot(&yp));
            let det = g11 * g22 - g12 * g12;
            let a1 = (b1 * g22 - b2 * g12) / det;
            let a2 = (b2 * g11 - b1 * g12) / det;
            if a1 >= 0.0 && a2 >= 0.0 {
                best = best.min(n.dot(&y).abs());
            }
        }
        best
    }

    /// The stamp as a closed mesh in C_f, for what sees it from outside (the twin's camera,
    /// the grader's calibration locator): its three faces on their true planes (the sharp
    /// pyramid's faces moved out by the fillet) up to the stamp's height, and the flat top.
    /// The fillets are left out: the faces' common apex lies r_f (1/cos θ − 1) below the
    /// rounded one (θ the angle between a face normal and the axis), 2.2 mm for the default.
    pub fn mesh(&self) -> crate::mesh::Mesh {
        let nz = self.normals[0].z;
        let apex = Point3::new(0.0, 0.0, self.fillet * (1.0 - 1.0 / nz));
        let top = |k: usize| apex + self.edges[k] * ((self.height - apex.z) / self.edges[k].z);
        let vertices = vec![apex, top(0), top(1), top(2)];
        // Faces k = (apex, edge k, edge k+1) and the top, wound outward.
        let mut triangles = vec![[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]];
        let centre = Point3::new(0.0, 0.0, 0.5 * (apex.z + self.height));
        for t in &mut triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let n = (b - a).cross(&(c - a));
            if n.dot(&(a - centre)) < 0.0 {
                t.swap(1, 2);
            }
        }
        crate::mesh::Mesh {
            vertices,
            triangles,
        }
    }

    /// Height of the stamp's lower surface above the apex at (x, y) in C_f, m (capped at the
    /// stamp's height).
    pub fn lower_surface(&self, x: f64, y: f64) -> f64 {
        let (mut lo, mut hi) = (-self.fillet, self.height);
        if self.distance_to_core(&Point3::new(x, y, hi)) > self.fillet {
            return self.height;
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.distance_to_core(&Point3::new(x, y, mid)) > self.fillet {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    }
}

/// A square grid of heights over [−half, half]², bilinear in between, clamped outside.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Half the side, m.
    pub half: f64,
    /// Spacing, m.
    pub step: f64,
    /// Nodes per side.
    pub n: usize,
    /// Heights, row-major (row = y index, column = x index), m.
    pub z: Vec<f64>,
}

impl Grid {
    /// Tabulates `f(x, y)`.
    pub fn tabulate(half: f64, step: f64, f: impl Fn(f64, f64) -> f64) -> Self {
        let n = (2.0 * half / step).round() as usize + 1;
        let step = 2.0 * half / (n - 1) as f64;
        let mut z = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                z.push(f(-half + j as f64 * step, -half + i as f64 * step));
            }
        }
        Self { half, step, n, z }
    }

    /// The x (or y) of node `j`.
    pub fn coord(&self, j: usize) -> f64 {
        -self.half + j as f64 * self.step
    }

    /// This surface with correlated Gaussian noise of σ `sigma` (m) added at its nodes
    /// ([`correlated_noise`], over `correlation` m): a jammed surface as the cell makes it.
    pub fn with_noise(&self, sigma: f64, correlation: f64, rng: &mut Rng) -> Self {
        let mut noisy = self.clone();
        let noise = correlated_noise(self.n, correlation / self.step, rng);
        for (z, e) in noisy.z.iter_mut().zip(noise) {
            *z += sigma * e;
        }
        noisy
    }

    /// Bilinear interpolation.
    #[inline]
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let last = (self.n - 1) as f64;
        let fx = ((x + self.half) / self.step).clamp(0.0, last);
        let fy = ((y + self.half) / self.step).clamp(0.0, last);
        let (j, i) = ((fx as usize).min(self.n - 2), (fy as usize).min(self.n - 2));
        let (u, v) = (fx - j as f64, fy - i as f64);
        let z = |i: usize, j: usize| self.z[i * self.n + j];
        (1.0 - v) * ((1.0 - u) * z(i, j) + u * z(i, j + 1))
            + v * ((1.0 - u) * z(i + 1, j) + u * z(i + 1, j + 1))
    }

    /// The height field as a triangle mesh, two triangles per cell wound up (+z), m: the
    /// surface the bilinear [`Grid::at`] interpolates, up to each cell's twist.
    pub fn to_mesh(&self) -> crate::mesh::Mesh {
        let vertices = (0..self.n * self.n)
            .map(|k| Point3::new(self.coord(k % self.n), self.coord(k / self.n), self.z[k]))
            .collect();
        crate::mesh::Mesh {
            vertices,
            triangles: grid_triangles(self.n),
        }
    }

    /// A Lipschitz constant of [`Grid::at`]: the largest gradient of any cell's bilinear
    /// patch (each partial derivative is a blend of the cell's two edge differences), 0 for a
    /// grid too small to have a cell. Outside the grid the clamped surface is flatter.
    pub fn slope(&self) -> f64 {
        let z = |i: usize, j: usize| self.z[i * self.n + j];
        let mut worst: f64 = 0.0;
        for i in 0..self.n.saturating_sub(1) {
            for j in 0..self.n - 1 {
                let dx = (z(i, j + 1) - z(i, j))
                    .abs()
                    .max((z(i + 1, j + 1) - z(i + 1, j)).abs());
                let dy = (z(i + 1, j) - z(i, j))
                    .abs()
                    .max((z(i + 1, j + 1) - z(i, j + 1)).abs());
                worst = worst.max(dx.hypot(dy) / self.step);
            }
        }
        worst
    }
}

/// `grid`'s nodes by the depth from which they may be cavity, with the farthest reach of each
/// and the nodes before it ([`Jig::cavity_bound`]); a node on the border reaches infinitely
/// far. A cavity point at radius r lies at most as high as the membrane there, d − sag(r),
/// with sag(r) = R − √(R² − r²) ≥ min(r, a)² / (2R) for a dome of radius R over a ring of
/// radius a; and its cell's lowest node, at most a cell's diagonal away, is no higher.
fn nodes_by_depth(grid: &Grid, dome_radius: f64, ring_radius: f64) -> Vec<(f64, f64)> {
    let n = grid.n;
    let diagonal = grid.step * std::f64::consts::SQRT_2;
    let sag = |r: f64| match dome_radius >= ring_radius {
        true => r.min(ring_radius).powi(2) / (2.0 * dome_radius),
        false => 0.0,
    };
    let mut nodes: Vec<(f64, f64)> = (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            let r = grid.coord(j).hypot(grid.coord(i));
            let from = grid.z[k] + sag((r - diagonal).max(0.0));
            let border = i == 0 || j == 0 || i == n - 1 || j == n - 1;
            (from, if border { f64::INFINITY } else { r })
        })
        .collect();
    nodes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut farthest = 0.0f64;
    for node in &mut nodes {
        farthest = farthest.max(node.1);
        node.1 = farthest;
    }
    nodes
}

/// The triangles (wound up, +z) of an `n` × `n` grid of vertices stored row by row.
pub fn grid_triangles(n: usize) -> Vec<[u32; 3]> {
    let mut t = Vec::with_capacity(2 * n.saturating_sub(1).pow(2));
    for i in 0..n.saturating_sub(1) {
        for j in 0..n - 1 {
            let (a, b) = ((i * n + j) as u32, (i * n + j + 1) as u32);
            let (c, e) = (((i + 1) * n + j + 1) as u32, ((i + 1) * n + j) as u32);
            t.push([a, b, c]);
            t.push([a, c, e]);
        }
    }
    t
}

/// Which surface a point of the jammed jig belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceKind {
    /// The stamped cavity.
    Cavity,
    /// The membrane around it (or the ring).
    Membrane,
}

/// The jig with its stamp: the jammed surface for any depth.
#[derive(Debug, Clone)]
pub struct Jig {
    /// Curvature radius of the membrane, m.
    pub dome_radius: f64,
    /// Inner radius of the ring, m.
    pub ring_radius: f64,
    /// Height of the dome's top above the ring plane, m.
    pub dome_top: f64,
    /// Friction coefficient of the membrane.
    pub friction: f64,
    /// The stamp.
    pub stamp: Stamp,
    /// The stamp's lower surface in C_f, tabulated.
    pub stamp_grid: Grid,
    /// The highest node of `stamp_grid`, m: with `d`, the bound of [`Jig::surface_cf`].
    stamp_top: f64,
    /// A Lipschitz constant of [`Jig::surface_cf`] over (x, y) at any depth (see
    /// [`Jig::surface_slope`]).
    slope: f64,
    /// 1 / (R + √(R² − a²)): the membrane lies at most r² times this below the dome's top.
    dome_sag: f64,
    /// `stamp_grid`'s nodes by the depth from which they may be cavity, and the farthest
    /// reach from the axis of each and the nodes before it ([`Jig::cavity_bound`]).
    nodes_by_depth: Vec<(f64, f64)>,
}

impl Jig {
    /// From the cell's `[jig]` and `[stamp]` and the grid spacing (m).
    pub fn from_config(cell: &CellConfig, grid_step: f64) -> Self {
        let (j, s) = (&cell.jig, &cell.stamp);
        let (rd, ra) = (j.dome_radius_mm * 1e-3, j.ring_radius_mm * 1e-3);
        let stamp = Stamp::new(
            s.corner_angle_deg.to_radians(),
            s.fillet_radius_mm * 1e-3,
            s.height_mm * 1e-3,
        );
        let half = ra + 5e-3;
        let stamp_grid = Grid::tabulate(half, grid_step, |x, y| stamp.lower_surface(x, y));
        let stamp_top = stamp_grid.z.iter().copied().fold(f64::MIN, f64::max);
        let nodes_by_depth = nodes_by_depth(&stamp_grid, rd, ra);
        // The membrane is steepest at the ring: |∇| = a / √(R² − a²); the cavity's bilinear
        // patches at most their steepest cell.
        let membrane_slope = match rd * rd - ra * ra {
            s if s > 0.0 => ra / s.sqrt(),
            _ => f64::INFINITY,
        };
        Self {
            stamp_top,
            nodes_by_depth,
            slope: stamp_grid.slope().max(membrane_slope),
            dome_sag: 1.0 / (rd + (rd * rd - ra * ra).max(0.0).sqrt()),
            dome_radius: rd,
            ring_radius: ra,
            dome_top: rd - (rd * rd - ra * ra).max(0.0).sqrt(),
            friction: j.membrane_friction,
            stamp,
            stamp_grid,
        }
    }

    /// The undisturbed membrane (or the ring plane outside it), jig frame, m.
    #[inline]
    pub fn dome(&self, x: f64, y: f64) -> f64 {
        let r2 = x * x + y * y;
        if r2 >= self.ring_radius * self.ring_radius {
            return 0.0;
        }
        (self.dome_radius * self.dome_radius - r2).sqrt() - (self.dome_radius - self.dome_top)
    }

    /// C_f's origin in the jig frame for depth `d` (m).
    pub fn apex(&self, d: f64) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.dome_top - d)
    }

    /// The jammed surface after stamping to depth `d`, in C_f coordinates, and which surface
    /// it is. `d = ∞` gives the stamp's own lower surface.
    #[inline]
    pub fn surface_cf(&self, d: f64, x: f64, y: f64) -> (f64, SurfaceKind) {
        let cavity = self.stamp_grid.at(x, y);
        // The membrane's sag below the dome's top, R − √(R² − r²) = r² / (R + √(R² − r²)), is
        // at most r² / (R + √(R² − a²)) (and that at the ring and beyond): a cavity lower than
        // that bound is the surface without the square root.
        let r2 = (x * x + y * y).min(self.ring_radius * self.ring_radius);
        if cavity < d - r2 * self.dome_sag - 1e-12 {
            return (cavity, SurfaceKind::Cavity);
        }
        let membrane = self.dome(x, y) - self.dome_top + d;
        if cavity <= membrane {
            (cavity, SurfaceKind::Cavity)
        } else {
            (membrane, SurfaceKind::Membrane)
        }
    }

    /// No point of the jammed surface at depth `d` (C_f) lies higher than this, m: the membrane
    /// is at most `d` above C_f (the dome's top), the cavity at most the stamp grid's top (and
    /// a nanometre for rounding). A point above it needs no lookup.
    #[inline]
    pub fn surface_cf_bound(&self, d: f64) -> f64 {
        d.min(self.stamp_top) + 1e-9
    }

    /// No point of the cavity at depth `d` (of kind [`SurfaceKind::Cavity`]) lies farther than
    /// this from the axis, m: a cheap, safe bound on [`Jig::cavity_reach`]. A point is cavity
    /// where the stamp's grid lies no higher than the membrane, which sags below `d` away from
    /// the axis; a bilinear cell is no lower than its lowest node. Infinite once a node on the
    /// grid's border qualifies (beyond the grid the surface is its border's, clamped).
    pub fn cavity_bound(&self, d: f64) -> f64 {
        let k = self.nodes_by_depth.partition_point(|&(z, _)| z <= d);
        match k {
            0 => 0.0,
            k => self.nodes_by_depth[k - 1].1 + self.stamp_grid.step * std::f64::consts::SQRT_2,
        }
    }

    /// No two points of the jammed surface at any depth (C_f) differ in height by more than
    /// this times their horizontal distance: a point that moves by δ changes its gap to the
    /// surface by at most (1 + slope)·δ, so one farther than that from it cannot touch it
    /// (what the settle's active set relies on). Infinite for a dome flatter than its ring.
    #[inline]
    pub fn surface_slope(&self) -> f64 {
        self.slope
    }

    /// The jammed surface after an ideal stamping to depth `d`, jig frame, m, on the stamp
    /// grid's nodes: what the drop check drops parts onto (the twin's jammed surface adds
    /// springback and noise to the same press).
    pub fn jammed(&self, d: f64) -> Grid {
        let g = &self.stamp_grid;
        let z0 = self.apex(d).z;
        Grid::tabulate(g.half, g.step, |x, y| z0 + self.surface_cf(d, x, y).0)
    }

    /// The surface's upward unit normal at (x, y) in C_f (central differences).
    #[inline]
    pub fn normal_cf(&self, d: f64, x: f64, y: f64) -> Vector3<f64> {
        let e = 0.25e-3;
        let dx = (self.surface_cf(d, x + e, y).0 - self.surface_cf(d, x - e, y).0) / (2.0 * e);
        let dy = (self.surface_cf(d, x, y + e).0 - self.surface_cf(d, x, y - e).0) / (2.0 * e);
        Vector3::new(-dx, -dy, 1.0).normalize()
    }

    /// The cavity's opening: how far the cavity reaches from the axis at depth `d`, m.
    pub fn cavity_reach(&self, d: f64) -> f64 {
        let mut r = 0.0;
        for k in 0..72 {
            let th = std::f64::consts::TAU * k as f64 / 72.0;
            let mut lo = 0.0;
            let mut hi = self.ring_radius;
            for _ in 0..30 {
                let mid = 0.5 * (lo + hi);
                let (_, kind) = self.surface_cf(d, mid * th.cos(), mid * th.sin());
                if kind == SurfaceKind::Cavity {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            r = f64::max(r, lo);
        }
        r
    }
}

/// Unit-variance noise over an n × n grid, correlated over `sigma_nodes` nodes: white noise
/// smoothed by a separable Gaussian of that σ and rescaled to unit RMS (a membrane over beads
/// cannot wrinkle node by node). Independent per node below a third of a node.
pub fn correlated_noise(n: usize, sigma_nodes: f64, rng: &mut Rng) -> Vec<f64> {
    let mut e: Vec<f64> = (0..n * n).map(|_| rng.normal()).collect();
    let sigma = sigma_nodes;
    if sigma < 0.3 {
        return e;
    }
    let reach = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-reach..=reach)
        .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
        .collect();
    let mut tmp = vec![0.0; n * n];
    let blur = |src: &[f64], dst: &mut [f64], stride: usize, step: usize| {
        for line in 0..n {
            for i in 0..n {
                let (mut acc, mut wsum) = (0.0, 0.0);
                for (k, w) in kernel.iter().enumerate() {
                    let j = i as isize + k as isize - reach;
                    if (0..n as isize).contains(&j) {
                        acc += w * src[line * stride + j as usize * step];
                        wsum += w;
                    }
                }
                dst[line * stride + i * step] = acc / wsum;
            }
        }
    };
    blur(&e, &mut tmp, n, 1); // along x (rows)
    blur(&tmp, &mut e, 1, n); // along y (columns)
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / (n * n) as f64).sqrt();
    if rms > 0.0 {
        e.iter_mut().for_each(|v| *v /= rms);
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The noise is what its parameters say: σ at the nodes, neighbours alike where it is
    /// correlated over several nodes and unlike where it is white, and repeatable by seed.
    #[test]
    fn a_noisy_surface_has_its_sigma_and_its_correlation() {
        let flat = Grid::tabulate(0.06, 1e-3, |_, _| 0.01);
        let lag1 = |g: &Grid| {
            let d: Vec<f64> = g.z.iter().map(|z| z - 0.01).collect();
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..g.n {
                for j in 0..g.n - 1 {
                    num += d[i * g.n + j] * d[i * g.n + j + 1];
                    den += d[i * g.n + j] * d[i * g.n + j];
                }
            }
            num / den
        };
        let rms = |g: &Grid| {
            (g.z.iter().map(|z| (z - 0.01).powi(2)).sum::<f64>() / g.z.len() as f64).sqrt()
        };
        let smooth = flat.with_noise(0.2e-3, 3e-3, &mut Rng::new(5));
        assert!((rms(&smooth) - 0.2e-3).abs() < 1e-9, "{}", rms(&smooth));
        assert!(lag1(&smooth) > 0.9, "3 mm correlation: {}", lag1(&smooth));
        let white = flat.with_noise(0.2e-3, 0.0, &mut Rng::new(5));
        assert!((rms(&white) - 0.2e-3).abs() < 0.02e-3, "{}", rms(&white));
        assert!(lag1(&white).abs() < 0.05, "white: {}", lag1(&white));
        assert_eq!(smooth.z, flat.with_noise(0.2e-3, 3e-3, &mut Rng::new(5)).z);
        assert_ne!(smooth.z, flat.with_noise(0.2e-3, 3e-3, &mut Rng::new(6)).z);
    }

    #[test]
    fn cube_corner_geometry() {
        let s = Stamp::new(90f64.to_radians(), 0.0, 0.05);
        for k in 0..3 {
            let (a, b) = (s.edges[k], s.edges[(k + 1) % 3]);
            assert!(a.dot(&b).abs() < 1e-12, "edges orthogonal");
            assert!((a.z.asin().to_degrees() - 35.264).abs() < 1e-3);
            assert!(s.normals[k].dot(&a).abs() < 1e-12);
        }
        assert!((s.face_inclination().to_degrees() - 54.7356).abs() < 1e-3);
        // Sharp: on the axis the surface is the apex; on a face it is the plane.
        assert!(s.lower_surface(0.0, 0.0).abs() < 1e-9);
        let n = s.normals[0];
        let (x, y) = (-0.01 * n.x, -0.01 * n.y); // under face 0 (its inward normal points to the axis)
        let z = s.lower_surface(x, y);
        assert!((n.x * x + n.y * y + n.z * z).abs() < 1e-9);
    }

    #[test]
    fn fillet_rounds_the_apex_and_offsets_the_faces() {
        let r = 0.003;
        let s = Stamp::new(90f64.to_radians(), r, 0.05);
        assert!(
            s.lower_surface(0.0, 0.0).abs() < 1e-9,
            "C_f at the rounded apex"
        );
        // Far out on a face, the surface is the sharp face moved out by r.
        let n = s.normals[0];
        let (x, y) = (-0.02 * n.x / n.xy().norm(), -0.02 * n.y / n.xy().norm());
        let z = s.lower_surface(x, y);
        let offset = n.dot(&(Vector3::new(x, y, z) - Vector3::new(0.0, 0.0, r)));
        assert!((offset + r).abs() < 1e-9, "{offset}");
    }

    /// The square root skipped where the cavity is provably lower changes no answer, and no
    /// two points of the surface differ by more than its slope allows.
    #[test]
    fn the_surface_shortcut_is_exact_and_its_slope_bounds_it() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let mut rng = softjig_shared::rng::Rng::new(7);
        let mut points = Vec::new();
        for d in [0.005, 0.015, 0.03, f64::INFINITY] {
            for _ in 0..20_000 {
                let (x, y) = (0.13 * (rng.uniform() - 0.5), 0.13 * (rng.uniform() - 0.5));
                let cavity = jig.stamp_grid.at(x, y);
                let membrane = jig.dome(x, y) - jig.dome_top + d;
                let brute = if cavity <= membrane {
                    (cavity, SurfaceKind::Cavity)
                } else {
                    (membrane, SurfaceKind::Membrane)
                };
                assert_eq!(jig.surface_cf(d, x, y), brute, "d {d} at ({x}, {y})");
                points.push((d, x, y, brute.0));
            }
        }
        let slope = jig.surface_slope();
        assert!(slope.is_finite() && slope > 1.4, "{slope}");
        // Neighbours 0–2 mm apart (steep faces, the rim, the ring's edge).
        for (d, x0, y0, z0) in points.into_iter().filter(|p| p.0.is_finite()) {
            let (x1, y1) = (
                x0 + 0.002 * (rng.uniform() - 0.5),
                y0 + 0.002 * (rng.uniform() - 0.5),
            );
            let z1 = jig.surface_cf(d, x1, y1).0;
            assert!((z1 - z0).abs() <= slope * (x1 - x0).hypot(y1 - y0) + 1e-12);
        }
    }

    #[test]
    fn jig_surface_is_the_dome_outside_the_cavity() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        assert!((jig.dome(0.0, 0.0) - jig.dome_top).abs() < 1e-12);
        assert!(jig.dome(jig.ring_radius, 0.0).abs() < 1e-9);
        let d = 0.015;
        let (z, kind) = jig.surface_cf(d, 0.0, 0.0);
        assert_eq!(kind, SurfaceKind::Cavity);
        assert!(z.abs() < 1e-4);
        let (z, kind) = jig.surface_cf(d, 0.045, 0.0);
        assert_eq!(kind, SurfaceKind::Membrane);
        assert!((z - (jig.dome(0.045, 0.0) - jig.dome_top + d)).abs() < 1e-12);
        assert!(jig.cavity_reach(0.025) > jig.cavity_reach(0.01));
    }

    #[test]
    fn no_cavity_point_lies_beyond_the_cavity_bound() {
        let jig = Jig::from_config(&CellConfig::default(), 1e-3);
        let mut rng = softjig_shared::rng::Rng::new(7);
        let mut coord = || 0.16 * rng.uniform() - 0.08;
        for d in [0.004, 0.008, 0.015, 0.022, 0.03, 0.04] {
            let bound = jig.cavity_bound(d);
            // Close to the opening the rays find, not a loose guess.
            let reach = jig.cavity_reach(d);
            assert!(
                bound >= reach && bound < reach + 3e-3,
                "d {d}: {bound} vs {reach}"
            );
            for _ in 0..20_000 {
                let (x, y) = (coord(), coord());
                if jig.surface_cf(d, x, y).1 == SurfaceKind::Cavity {
                    assert!(
                        x.hypot(y) <= bound,
                        "d {d}: cavity at ({x}, {y}) beyond {bound}"
                    );
                }
            }
        }
        // The stamp's own surface (no membrane) is cavity everywhere.
        assert_eq!(jig.cavity_bound(f64::INFINITY), f64::INFINITY);
        assert_eq!(jig.cavity_bound(-1.0), 0.0);
    }
}
