//! Points on a part's surface that depend on its shape, not on its triangles.
//!
//! A CAD export cuts one face into 2 triangles or 2 million; the planner's seats, grasps and
//! drops must not change with that. So the samples are defined by the surface alone:
//!
//! - **Lattice points**: for every centre c of a cubic lattice of spacing s that lies within
//!   s/2 of the surface, the surface point nearest c, with the outward normal there. On a plane
//!   that is one point per s² on average, at any tilt.
//! - **Sharp edges**: where an edge whose faces meet at more than [`SHARP_EDGE_DEG`] crosses a
//!   lattice plane (x, y or z a multiple of s).
//! - **Corners**: vertices whose angle defect exceeds [`CORNER_DEFECT_RAD`] (a box's corners,
//!   not the vertices of a tessellated curve, whose defects shrink as it is refined).
//!
//! Each is found exactly from the triangles (nearest points, edge-plane intersections), so a
//! refined tessellation of the same surface gives the same points up to rounding, and the
//! points are snapped to a 1 nm grid ([`ROUND_M`]) so that the rounding does not show: the
//! planner's searches would amplify a 1e-17 m difference into another seat. A curved surface
//! tessellated twice is two surfaces: its samples differ by the chord error.

use crate::mesh::Mesh;
use nalgebra::{Point3, Vector3};
use std::collections::{HashMap, HashSet};

/// An edge is sharp where its two faces' normals differ by more than this, degrees.
pub const SHARP_EDGE_DEG: f64 = 30.0;

/// A vertex is a corner where 2π minus the angles of its triangles exceeds this (in absolute
/// value), rad: a box's corner has π/2.
pub const CORNER_DEFECT_RAD: f64 = 0.3;

/// A point on the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The point, mesh frame, m.
    pub point: Point3<f64>,
    /// The outward unit normal there (for an edge or corner, a direction in its normal cone).
    pub normal: Vector3<f64>,
    /// The lattice cell the (rounded) point lies in: an integer name for the sample that is
    /// the same for every tessellation.
    pub cell: [i64; 3],
    /// A lattice point on a face, where the normal is the face's; false for sharp edges and
    /// corners.
    pub on_face: bool,
}

/// The samples of `mesh` (closed, outward-wound) at spacing `s` (m), in Morton order of their
/// cells (neighbours in the list are neighbours on the part), without duplicates.
pub fn samples(mesh: &Mesh, s: f64) -> Vec<Sample> {
    let mut out = lattice(mesh, s);
    out.extend(edges(mesh, s));
    out.extend(corners(mesh));
    canonical(out, s)
}

/// Coordinates a computation would round differently for another triangulation (1e-17 m
/// apart) would steer the planner's searches apart; on this grid they are equal.
pub const ROUND_M: f64 = 1e-9;

/// Rounded to [`ROUND_M`] (points) and 1e-9 (normals), sorted, deduplicated.
fn canonical(mut out: Vec<Sample>, s: f64) -> Vec<Sample> {
    for x in &mut out {
        x.point = round(&x.point);
        x.normal = x.normal.map(|c| (c * 1e9).round() / 1e9).normalize();
        // The cell of the rounded point, not of the centre it came from: a point nearest to
        // two centres would otherwise be named by whichever the triangulation found first.
        x.cell = cell_of(&x.point, s);
    }
    out.sort_by(|a, b| {
        morton(a.cell)
            .cmp(&morton(b.cell))
            .then(a.cell.cmp(&b.cell))
            .then_with(|| {
                let (p, q) = (&a.point, &b.point);
                p.x.total_cmp(&q.x)
                    .then(p.y.total_cmp(&q.y))
                    .then(p.z.total_cmp(&q.z))
            })
            // Of one point found twice, the face's sample (it has the face's normal).
            .then(a.on_face.cmp(&b.on_face).reverse())
    });
    // One sample per point (a corner is nearest to several centres).
    let mut seen = HashSet::new();
    out.retain(|x| seen.insert(x.point.coords.map(|c| (c / ROUND_M).round() as i64)));
    out
}

/// `p` on the [`ROUND_M`] grid.
pub fn round(p: &Point3<f64>) -> Point3<f64> {
    // + 0.0 turns −0 into +0, which sorts the same.
    p.map(|c| (c / ROUND_M).round() * ROUND_M + 0.0)
}

fn cell_of(p: &Point3<f64>, s: f64) -> [i64; 3] {
    [0, 1, 2].map(|i| (p[i] / s).floor() as i64)
}

/// Interleaves the low 21 bits of each coordinate (offset to be positive).
fn morton(c: [i64; 3]) -> u64 {
    let spread = |v: i64| {
        let mut x = (v + (1 << 20)) as u64 & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        (x | x << 2) & 0x1249249249249249
    };
    spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
}

/// The nearest point to `p` of triangle `abc`.
/// Ericson, Real-Time Collision Detection, 5.1.5.
fn nearest_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

fn lex_less(p: &Point3<f64>, q: &Point3<f64>) -> bool {
    (p.x, p.y, p.z) < (q.x, q.y, q.z)
}

/// The lattice points: every triangle offers the centres within s/2 of its plane over its
/// box (a slab at most three cells thick along its normal's dominant axis), and each centre
/// keeps the nearest point any triangle offers.
fn lattice(mesh: &Mesh, s: f64) -> Vec<Sample> {
    let r = s / 2.0;
    // Centre cell → (squared distance, nearest point, its triangle).
    let mut best: HashMap<[i64; 3], (f64, Point3<f64>, u32)> = HashMap::new();
    let centre = |k: i64| (k as f64 + 0.5) * s;
    // The cell keys whose centres lie in [lo, hi].
    let keys = |lo: f64, hi: f64| ((lo / s - 0.5).ceil() as i64)..=((hi / s - 0.5).floor() as i64);
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        let n = mesh.scaled_normal(t);
        let len = n.norm();
        if len <= 0.0 || !len.is_finite() {
            continue;
        }
        let n = n / len;
        let lo = a.coords.inf(&b.coords).inf(&c.coords).add_scalar(-r);
        let hi = a.coords.sup(&b.coords).sup(&c.coords).add_scalar(r);
        let k = n.iamax();
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let offset = n.dot(&a.coords);
        for ki in keys(lo[i], hi[i]) {
            for kj in keys(lo[j], hi[j]) {
                let (ci, cj) = (centre(ki), centre(kj));
                // The plane's height over this column along axis k, and the slab around it.
                let mid = (offset - n[i] * ci - n[j] * cj) / n[k];
                let half = r / n[k].abs();
                for kk in keys((mid - half).max(lo[k]), (mid + half).min(hi[k])) {
                    let mut key = [0; 3];
                    let mut p = Point3::origin();
                    (key[i], key[j], key[k]) = (ki, kj, kk);
                    (p[i], p[j], p[k]) = (ci, cj, centre(kk));
                    let q = nearest_on_triangle(&p, &a, &b, &c);
                    let d2 = (q - p).norm_squared();
                    if d2 > r * r {
                        continue;
                    }
                    let e = best.entry(key).or_insert((f64::INFINITY, q, t as u32));
                    // A centre equidistant from two faces (by symmetry) takes the smaller
                    // point, not the one whose triangle came first.
                    let tie = (d2 - e.0).abs() <= 1e-9 * r * r;
                    if (d2 < e.0 && !tie) || (tie && lex_less(&q, &e.1)) {
                        *e = (d2, q, t as u32);
                    }
                }
            }
        }
    }
    best.into_iter()
        .map(|(key, (_, q, t))| {
            let face = mesh.scaled_normal(t as usize).normalize();
            let p = Point3::new(centre(key[0]), centre(key[1]), centre(key[2]));
            // On a face (also where the nearest triangle's edge is inside a flat region), the
            // centre lies along the face's normal; off it, at a sharp edge or a vertex, the
            // direction from the nearest point to the centre is in the edge's cone of normals.
            let d = (p - q).try_normalize(1e-6 * s);
            let on_face = d.is_none_or(|d| d.dot(&face).abs() > 1.0 - 1e-9);
            let normal = match d {
                Some(d) if !on_face => {
                    if d.dot(&face) < 0.0 {
                        -d
                    } else {
                        d
                    }
                }
                _ => face,
            };
            Sample {
                point: q,
                normal,
                cell: key,
                on_face,
            }
        })
        .collect()
}

/// Each triangle's neighbour across each edge, by the edge's vertex pair.
fn edge_faces(mesh: &Mesh) -> HashMap<(u32, u32), Vec<usize>> {
    let mut faces: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (tri[e], tri[(e + 1) % 3]);
            faces.entry((a.min(b), a.max(b))).or_default().push(t);
        }
    }
    faces
}

/// Where the sharp edges cross the lattice's planes.
fn edges(mesh: &Mesh, s: f64) -> Vec<Sample> {
    let cos_sharp = SHARP_EDGE_DEG.to_radians().cos();
    let mut out = Vec::new();
    let mut pairs: Vec<_> = edge_faces(mesh).into_iter().collect();
    pairs.sort_unstable_by_key(|(e, _)| *e);
    for ((a, b), faces) in pairs {
        let [f, g] = faces[..] else { continue };
        let (nf, ng) = (mesh.scaled_normal(f), mesh.scaled_normal(g));
        if nf.norm() <= 0.0 || ng.norm() <= 0.0 {
            continue;
        }
        let (nf, ng) = (nf.normalize(), ng.normalize());
        if nf.dot(&ng) > cos_sharp {
            continue;
        }
        let normal = (nf + ng).try_normalize(1e-12).unwrap_or(nf);
        let (pa, pb) = (mesh.vertices[a as usize], mesh.vertices[b as usize]);
        for axis in 0..3 {
            let (u, v) = (pa[axis] / s, pb[axis] / s);
            let (lo, hi) = (u.min(v), u.max(v));
            // The planes the edge crosses or ends on (a point on a shared vertex comes twice,
            // and is deduplicated).
            for k in (lo.ceil() as i64)..=(hi.floor() as i64) {
                if u == v {
                    break;
                }
                let w = (k as f64 - u) / (v - u);
                let point = pa + (pb - pa) * w;
                out.push(Sample {
                    point,
                    normal,
                    cell: [0; 3], // placed by `canonical`
                    on_face: false,
                });
            }
        }
    }
    out
}

/// Each vertex's angle defect (2π minus the angles of its triangles there), rad, and its
/// angle-weighted normal: zero for a vertex inside a flat face or on a straight edge, which
/// only a finer triangulation has.
pub fn vertex_defects(mesh: &Mesh) -> Vec<(f64, Vector3<f64>)> {
    let n = mesh.vertices.len();
    let mut angle = vec![0.0; n];
    let mut normal = vec![Vector3::zeros(); n];
    for t in 0..mesh.triangles.len() {
        let tri = mesh.triangles[t];
        let p = mesh.corners(t);
        let face = mesh
            .scaled_normal(t)
            .try_normalize(1e-30)
            .unwrap_or_default();
        for e in 0..3 {
            let (u, v) = (p[(e + 1) % 3] - p[e], p[(e + 2) % 3] - p[e]);
            let a = u.angle(&v);
            if a.is_finite() {
                angle[tri[e] as usize] += a;
                normal[tri[e] as usize] += face * a;
            }
        }
    }
    angle
        .into_iter()
        .zip(normal)
        .map(|(a, n)| {
            let defect = if a > 0.0 {
                std::f64::consts::TAU - a
            } else {
                0.0
            };
            (defect, n.try_normalize(1e-30).unwrap_or_else(Vector3::z))
        })
        .collect()
}

/// The vertices with a large angle defect.
fn corners(mesh: &Mesh) -> Vec<Sample> {
    vertex_defects(mesh)
        .into_iter()
        .enumerate()
        .filter(|(_, (defect, _))| defect.abs() > CORNER_DEFECT_RAD)
        .map(|(v, (_, normal))| Sample {
            point: mesh.vertices[v],
            normal,
            cell: [0; 3], // placed by `canonical`
            on_face: false,
        })
        .collect()
}

/// The vertices that shape the surface: those a refinement does not add (a nonzero angle
/// defect), e.g. for a convex hull that must not depend on the triangulation.
pub fn shape_vertices(mesh: &Mesh) -> Vec<Point3<f64>> {
    let defects = vertex_defects(mesh);
    let pts: Vec<Point3<f64>> = (mesh.vertices.iter().zip(&defects))
        .filter(|(_, (d, _))| d.abs() > 1e-9)
        .map(|(p, _)| *p)
        .collect();
    if pts.len() < 4 {
        mesh.vertices.clone()
    } else {
        pts
    }
}

/// The surface cut by a cubic lattice of spacing `s` (cells `[k s, (k+1) s)`): each cell the
/// surface passes through, with the area of the surface inside it (m²) and that area's
/// centroid (m, inside the solid for a curved or edged patch). Each triangle is clipped to each
/// cell exactly, so another triangulation of the same surface gives the same patches (rounded
/// to [`ROUND_M`] and 1e-15 m²); sorted by cell.
pub fn cell_patches(mesh: &Mesh, s: f64) -> Vec<(Point3<f64>, f64)> {
    let mut cells: HashMap<[i64; 3], (Vector3<f64>, f64)> = HashMap::new();
    let key = |v: f64| (v / s).floor() as i64;
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        let n = mesh.scaled_normal(t);
        let len = n.norm();
        if len <= 0.0 || !len.is_finite() {
            continue;
        }
        let lo = a.coords.inf(&b.coords).inf(&c.coords);
        let hi = a.coords.sup(&b.coords).sup(&c.coords);
        let k = n.iamax();
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let offset = n.dot(&a.coords);
        // The plane's height along axis k over a point of axes i, j.
        let height = |u: f64, v: f64| (offset - n[i] * u - n[j] * v) / n[k];
        for ki in key(lo[i])..=key(hi[i]) {
            for kj in key(lo[j])..=key(hi[j]) {
                let (u0, v0) = (ki as f64 * s, kj as f64 * s);
                let corners = [
                    height(u0, v0),
                    height(u0 + s, v0),
                    height(u0, v0 + s),
                    height(u0 + s, v0 + s),
                ];
                let zlo = corners
                    .iter()
                    .copied()
                    .fold(f64::INFINITY, f64::min)
                    .max(lo[k]);
                let zhi = corners
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max)
                    .min(hi[k]);
                for kk in key(zlo)..=key(zhi) {
                    let mut cell = [0; 3];
                    (cell[i], cell[j], cell[k]) = (ki, kj, kk);
                    let box_lo = Vector3::new(cell[0] as f64, cell[1] as f64, cell[2] as f64) * s;
                    let poly = clip(&[a.coords, b.coords, c.coords], &box_lo, s);
                    let (area, moment) = polygon_area(&poly);
                    if area > 0.0 {
                        let e = cells.entry(cell).or_insert((Vector3::zeros(), 0.0));
                        e.0 += moment;
                        e.1 += area;
                    }
                }
            }
        }
    }
    let mut keys: Vec<[i64; 3]> = cells.keys().copied().collect();
    keys.sort_unstable();
    keys.into_iter()
        .filter_map(|k| {
            let (moment, area) = cells[&k];
            let area = (area * 1e15).round() / 1e15;
            (area > 0.0).then(|| (round(&Point3::from(moment / cells[&k].1)), area))
        })
        .collect()
}

/// `poly` clipped to the cube `[lo, lo + s]` (Sutherland–Hodgman, one axis-aligned plane at
/// a time).
fn clip(poly: &[Vector3<f64>], lo: &Vector3<f64>, s: f64) -> Vec<Vector3<f64>> {
    let mut out: Vec<Vector3<f64>> = poly.to_vec();
    for axis in 0..3 {
        for (bound, keep_below) in [(lo[axis], false), (lo[axis] + s, true)] {
            if out.is_empty() {
                return out;
            }
            let inside = |p: &Vector3<f64>| {
                if keep_below {
                    p[axis] <= bound
                } else {
                    p[axis] >= bound
                }
            };
            let input = std::mem::take(&mut out);
            for (m, p) in input.iter().enumerate() {
                let q = &input[(m + 1) % input.len()];
                let (pin, qin) = (inside(p), inside(q));
                if pin {
                    out.push(*p);
                }
                if pin != qin {
                    let w = (bound - p[axis]) / (q[axis] - p[axis]);
                    let mut x = p + (q - p) * w;
                    x[axis] = bound;
                    out.push(x);
                }
            }
        }
    }
    out
}

/// A planar polygon's area and its first moment (area × centroid).
fn polygon_area(poly: &[Vector3<f64>]) -> (f64, Vector3<f64>) {
    let (mut area, mut moment) = (0.0, Vector3::zeros());
    for m in 1..poly.len().saturating_sub(1) {
        let (a, b, c) = (poly[0], poly[m], poly[m + 1]);
        let t = 0.5 * (b - a).cross(&(c - a)).norm();
        area += t;
        moment += (a + b + c) * (t / 3.0);
    }
    (area, moment)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted_points(v: &[Sample]) -> Vec<[i64; 3]> {
        let mut k: Vec<_> = v
            .iter()
            .map(|x| x.point.coords.map(|c| (c * 1e7).round() as i64).into())
            .collect::<Vec<[i64; 3]>>();
        k.sort_unstable();
        k
    }

    #[test]
    fn a_refined_or_fanned_cube_has_the_same_samples() {
        let cube = Mesh::cube(0.02);
        let want = samples(&cube, 0.002);
        for other in [
            cube.subdivided().subdivided(),
            cube.subdivided().subdivided().subdivided(),
            cube.fanned().fanned(),
        ] {
            let got = samples(&other, 0.002);
            assert_eq!(sorted_points(&got), sorted_points(&want));
        }
        // A face of 20 × 20 mm at 2 mm: 100 lattice points, and each has the face's normal.
        let bottom: Vec<_> = want
            .iter()
            .filter(|x| x.on_face && x.point.z == 0.0)
            .collect();
        assert_eq!(bottom.len(), 100);
        assert!(bottom.iter().all(|x| x.normal == -Vector3::z()));
        // The 8 corners, and 12 edges crossing 9 inner planes each plus their ends.
        let corners = want
            .iter()
            .filter(|x| x.point.coords.iter().all(|&c| c == 0.0 || c == 0.02))
            .count();
        assert_eq!(corners, 8);
    }

    #[test]
    fn cell_patches_hold_the_area_and_do_not_depend_on_the_triangulation() {
        let mut cube = Mesh::cube(0.02);
        let r = nalgebra::Rotation3::from_euler_angles(0.3, 0.5, 0.7);
        for v in &mut cube.vertices {
            *v = r * *v;
        }
        let want = cell_patches(&cube, 0.0015);
        let total: f64 = want.iter().map(|p| p.1).sum();
        assert!((total - 6.0 * 0.02 * 0.02).abs() < 1e-12, "area {total}");
        for other in [cube.subdivided().subdivided(), cube.fanned().fanned()] {
            let got = cell_patches(&other, 0.0015);
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g.0 - w.0).norm() < 2e-9 && (g.1 - w.1).abs() < 2e-15,
                    "{g:?} {w:?}"
                );
            }
        }
    }

    #[test]
    fn a_tilted_plane_is_sampled_at_one_point_per_cell_area() {
        let mut cube = Mesh::cube(0.05);
        let r = nalgebra::Rotation3::from_euler_angles(0.3, 0.5, 0.7);
        for v in &mut cube.vertices {
            *v = r * *v;
        }
        let area = 6.0 * 0.05 * 0.05;
        let s = 0.002;
        let on_face = samples(&cube, s).iter().filter(|x| x.on_face).count() as f64;
        let per_cell = on_face * s * s / area;
        assert!(
            (0.85..1.15).contains(&per_cell),
            "{per_cell} samples per s²"
        );
    }

    #[test]
    fn the_normal_points_out_and_the_point_is_on_the_surface() {
        let cube = Mesh::cube(0.02);
        for x in samples(&cube, 0.0015) {
            let p = x.point.coords;
            assert!(p.iter().all(|&c| (-1e-12..=0.02 + 1e-12).contains(&c)));
            assert!(
                p.iter()
                    .any(|&c| c.abs() < 1e-12 || (c - 0.02).abs() < 1e-12)
            );
            let centre = Vector3::repeat(0.01);
            assert!(x.normal.dot(&(p - centre)) > 0.0, "{x:?}");
        }
    }
}
