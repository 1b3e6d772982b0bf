//! Points on a part's surface that follow its shape, not its triangulation.
//!
//! The planner seats a part on points of its surface, grips it between points of it, and the
//! drop model presses patches of it into the membrane. Points taken from the triangles (their
//! corners, a grid in each) made the same part plan differently when it was exported finer or
//! coarser: a 20 mm cube planned D* 16 mm with 2 free grasps as 12 triangles, 13 mm with 13 as
//! 49 152. Here every point is defined by the surface alone, on a grid fixed in the part frame
//! with cells of edge `spacing`:
//!
//! * **corners**: the vertices where the surface has a point, an angle defect (2π minus the
//!   angles around the vertex; at a boundary vertex, π minus them) above [`CORNER_RAD`]; a
//!   vertex inside a flat face or on a straight crease has none;
//! * **creases**: where an edge whose faces meet at more than [`CREASE_RAD`] (or an edge with
//!   other than two faces) crosses a plane of cell centres normal to the edge's main axis;
//! * **faces**: for every cell centre within half a spacing of the surface, the surface's
//!   closest point to it (one point per spacing² of area on average whatever the face's
//!   orientation; centres beyond a convex edge or corner land on it), with the face's normal.
//!
//! A face split into any number of coplanar triangles, or a crease into collinear pieces, gives
//! the same points (the test splits every triangle of the catalog); they are put on a 1 nm
//! grid, so that the rounding of the two triangulations' arithmetic does not show. The grid is
//! offset from the part frame's origin by irrational fractions of the spacing, so that faces at
//! round coordinates do not pass through cell centres, where the choice would be a tie. A
//! curved surface tessellated finer is a different polyhedron: its points move by up to the
//! chordal error.

use crate::mesh::Mesh;
use crate::part::Part;
use nalgebra::{Point3, Vector3};
use std::collections::{HashMap, HashSet};

/// A vertex is a corner above this angle defect, rad (a cube's corner: π/2; a vertex of a
/// cylinder tessellated into 32 sides: 2π/32 ≈ 0.2 where the side meets a flat end).
pub const CORNER_RAD: f64 = 0.15;

/// An edge is a crease when its two faces' normals differ by more than this, rad (20°).
pub const CREASE_RAD: f64 = 0.35;

/// The grid's offset from the part frame's origin, in spacings (√2 − 1, 1/π, e − 2.5).
const OFFSET: [f64; 3] = [
    std::f64::consts::SQRT_2 - 1.0,
    std::f64::consts::FRAC_1_PI,
    std::f64::consts::E - 2.5,
];

/// One point of the surface, part frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Position, m.
    pub p: Point3<f64>,
    /// The outward unit normal of the face it lies on; `None` on a crease or at a corner.
    pub normal: Option<Vector3<f64>>,
}

/// The surface points of `mesh` at `spacing` (m), in an order that keeps neighbours together
/// (Morton order of their cells), the same for any triangulation of the same surface. The
/// face points of a flat face lie on a lattice.
pub fn surface_points(mesh: &Mesh, spacing: f64) -> Vec<SurfacePoint> {
    points(mesh, spacing, None)
}

/// As [`surface_points`], with each cell's centre moved to a point of its cell drawn from
/// `seed` and the cell (a hash: the same surface, the same points): face points without a
/// lattice, for a contact model that a lattice would make cog as it rolls.
pub fn scattered_points(mesh: &Mesh, spacing: f64, seed: u64) -> Vec<SurfacePoint> {
    points(mesh, spacing, Some(seed))
}

fn points(mesh: &Mesh, spacing: f64, jitter: Option<u64>) -> Vec<SurfacePoint> {
    let h = spacing;
    let origin = Vector3::from(OFFSET) * h;
    let tris: Vec<Tri> = (0..mesh.triangles.len())
        .map(|t| {
            let n = mesh.scaled_normal(t);
            let len = n.norm();
            (
                mesh.corners(t),
                (len > 0.0 && len.is_finite()).then(|| n / len),
            )
        })
        .collect();
    let mut edges: Vec<((u32, u32), Vec<usize>)> = edges(mesh).into_iter().collect();
    edges.sort_unstable_by_key(|(e, _)| *e);
    let mut out: Vec<SurfacePoint> = Vec::new();
    corners(mesh, &tris, &edges, &mut out);
    creases(mesh, &tris, &edges, &origin, h, &mut out);
    faces(&tris, &origin, h, jitter, &mut out);
    // On a 1 nm grid: two triangulations compute a point with different rounding (1e-15 m),
    // and the planner's discrete choices (a compass step taken or not) must not see that.
    for q in &mut out {
        q.p = q.p.map(round_nm);
    }
    // One point per position (a corner is also its creases' end and faces' closest point).
    let mut seen: HashSet<[i64; 3]> = HashSet::with_capacity(out.len());
    out.retain(|s| seen.insert(s.p.coords.map(|x| (x / 1e-7).round() as i64).into()));
    let cell = |p: &Point3<f64>| Vector3::from(cell(p, h));
    let lo = out.iter().fold(Vector3::repeat(i64::MAX), |m, s| {
        m.zip_map(&cell(&s.p), i64::min)
    });
    let morton = |p: &Point3<f64>| {
        let c = cell(p) - lo;
        (0..21).fold(0u64, |code, bit| {
            (0..3).fold(code, |code, axis| {
                code | ((((c[axis] as u64) >> bit) & 1) << (3 * bit + axis))
            })
        })
    };
    out.sort_by(|a, b| {
        morton(&a.p)
            .cmp(&morton(&b.p))
            .then_with(|| order(&a.p, &b.p))
    });
    out
}

/// The cell of the grid of edge `spacing` that holds `p` (the grid the points are taken on,
/// offset from the origin so that round coordinates fall inside cells, not on their faces).
pub fn cell(p: &Point3<f64>, spacing: f64) -> [i64; 3] {
    [0, 1, 2].map(|i| ((p[i] - OFFSET[i] * spacing) / spacing).floor() as i64)
}

type Tri = ([Point3<f64>; 3], Option<Vector3<f64>>);

/// The edges of the mesh (vertex pairs, lower index first) with their triangles.
fn edges(mesh: &Mesh) -> HashMap<(u32, u32), Vec<usize>> {
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push(t);
        }
    }
    edges
}

type Edges = [((u32, u32), Vec<usize>)];

fn corners(mesh: &Mesh, tris: &[Tri], edges: &Edges, out: &mut Vec<SurfacePoint>) {
    let mut angle = vec![0.0f64; mesh.vertices.len()];
    for (tri, (p, n)) in mesh.triangles.iter().zip(tris) {
        if n.is_none() {
            continue;
        }
        for k in 0..3 {
            let (u, v) = (p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]);
            angle[tri[k] as usize] += u.cross(&v).norm().atan2(u.dot(&v));
        }
    }
    let mut boundary = vec![false; mesh.vertices.len()];
    for ((a, b), ts) in edges {
        if ts.len() == 1 {
            boundary[*a as usize] = true;
            boundary[*b as usize] = true;
        }
    }
    let mut used = vec![false; mesh.vertices.len()];
    for tri in &mesh.triangles {
        for &v in tri {
            used[v as usize] = true;
        }
    }
    for (v, p) in mesh.vertices.iter().enumerate() {
        let full = if boundary[v] {
            std::f64::consts::PI
        } else {
            std::f64::consts::TAU
        };
        if used[v] && (full - angle[v]).abs() > CORNER_RAD {
            out.push(SurfacePoint {
                p: *p,
                normal: None,
            });
        }
    }
}

fn creases(
    mesh: &Mesh,
    tris: &[Tri],
    edges: &Edges,
    origin: &Vector3<f64>,
    h: f64,
    out: &mut Vec<SurfacePoint>,
) {
    for ((a, b), ts) in edges {
        let (a, b) = (*a, *b);
        let crease = match ts.as_slice() {
            [s, t] => match (tris[*s].1, tris[*t].1) {
                (Some(m), Some(n)) => m.angle(&n) > CREASE_RAD,
                _ => false,
            },
            _ => true,
        };
        if !crease {
            continue;
        }
        let (pa, pb) = (mesh.vertices[a as usize], mesh.vertices[b as usize]);
        let d = pb - pa;
        // The main axis; a tie (within rounding) goes to the lower axis, so that the pieces of
        // one straight crease agree.
        let mut axis = 0;
        for i in 1..3 {
            if d[i].abs() > d[axis].abs() * (1.0 + 1e-9) {
                axis = i;
            }
        }
        if d[axis] == 0.0 {
            continue;
        }
        let (lo, hi) = (pa[axis].min(pb[axis]), pa[axis].max(pb[axis]));
        let first = ((lo - origin[axis]) / h - 0.5).ceil() as i64;
        let last = ((hi - origin[axis]) / h - 0.5).floor() as i64;
        for k in first..=last {
            let c = origin[axis] + (k as f64 + 0.5) * h;
            let t = (c - pa[axis]) / d[axis];
            if (0.0..=1.0).contains(&t) {
                out.push(SurfacePoint {
                    p: pa + d * t,
                    normal: None,
                });
            }
        }
    }
}

/// The face points: each cell's centre (moved within its cell by `jitter`'s hash of the
/// cell, when given) projected onto the surface when it lies within half a spacing of it.
fn faces(
    tris: &[Tri],
    origin: &Vector3<f64>,
    h: f64,
    jitter: Option<u64>,
    out: &mut Vec<SurfacePoint>,
) {
    let r = 0.5 * h;
    // How far a centre may sit from its cell's middle, along each axis.
    let spread = if jitter.is_some() { 0.5 * h } else { 0.0 };
    // Per cell: the squared distance of its centre to the surface, and the closest point.
    let mut best: HashMap<[i64; 3], (f64, SurfacePoint)> = HashMap::new();
    let middle = |k: i64, axis: usize| origin[axis] + (k as f64 + 0.5) * h;
    let centre = |key: [i64; 3]| {
        let mut c = Point3::from(key.map(|k| k as f64 + 0.5)).coords * h + origin;
        if let Some(seed) = jitter {
            let mut z = seed;
            for k in key {
                z = splitmix(z ^ k as u64);
            }
            for c in c.iter_mut() {
                z = splitmix(z);
                *c += ((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * h;
            }
        }
        Point3::from(c)
    };
    let range = |lo: f64, hi: f64, axis: usize| {
        (
            ((lo - spread - origin[axis]) / h - 0.5).ceil() as i64,
            ((hi + spread - origin[axis]) / h - 0.5).floor() as i64,
        )
    };
    for (p, n) in tris {
        let Some(n) = n else { continue };
        let axis = (0..3)
            .max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs()))
            .unwrap_or(2);
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let lo = p[0].coords.inf(&p[1].coords).inf(&p[2].coords);
        let hi = p[0].coords.sup(&p[1].coords).sup(&p[2].coords);
        let (u0, u1) = range(lo[u] - r, hi[u] + r, u);
        let (v0, v1) = range(lo[v] - r, hi[v] + r, v);
        // Along the main axis: within half a spacing of the plane, plus how far a centre's
        // spread moves the plane's height under it.
        let slab = (r + spread * (1.0 + n[u].abs() + n[v].abs())) / n[axis].abs();
        for ku in u0..=u1 {
            for kv in v0..=v1 {
                let (cu, cv) = (middle(ku, u), middle(kv, v));
                // The plane's height along the main axis over this column.
                let z = p[0][axis] - (n[u] * (cu - p[0][u]) + n[v] * (cv - p[0][v])) / n[axis];
                let (w0, w1) = range(
                    (z - slab).max(lo[axis] - r),
                    (z + slab).min(hi[axis] + r),
                    axis,
                );
                for kw in w0..=w1 {
                    let mut key = [0i64; 3];
                    (key[u], key[v], key[axis]) = (ku, kv, kw);
                    let c = centre(key);
                    let q = closest_on_triangle(&c, p);
                    let off = c - q;
                    let d2 = off.norm_squared();
                    if d2 > r * r {
                        continue;
                    }
                    // On the face (not on its edge or corner beyond it): the offset is along
                    // the normal.
                    let along = off.dot(n);
                    let normal = ((off - n * along).norm() <= 1e-6 * h).then_some(*n);
                    let candidate = SurfacePoint { p: q, normal };
                    best.entry(key)
                        .and_modify(|(bd, bs)| {
                            // Ties (within rounding) go to the lower point, whatever the order
                            // the triangles came in.
                            let tie = (d2 - *bd).abs() <= 1e-12 * h * h;
                            if (!tie && d2 < *bd) || (tie && order(&q, &bs.p).is_lt()) {
                                (*bd, *bs) = (d2, candidate);
                            }
                        })
                        .or_insert((d2, candidate));
                }
            }
        }
    }
    let mut cells: Vec<_> = best.into_iter().collect();
    cells.sort_unstable_by_key(|(k, _)| *k);
    out.extend(cells.into_iter().map(|(_, (_, s))| s));
}

/// `x` (m) on a 1 nm grid.
pub fn round_nm(x: f64) -> f64 {
    (x * 1e9).round() * 1e-9
}

/// `x` to nine significant digits.
pub fn round_sig9(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(8 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// `part` with its mass properties rounded (the COM to 1 nm, the volume and the inertia to
/// nine significant digits): summed over two triangulations of one surface they differ in
/// the last bits, which a simulated drop (chaotic) or a search's discrete choices amplify.
pub fn canonical(part: &Part) -> Part {
    let mut p = part.clone();
    p.com = p.com.map(round_nm);
    p.volume_m3 = round_sig9(p.volume_m3);
    p.inertia = p.inertia.map(round_sig9);
    p
}

/// SplitMix64's finaliser: a well-mixed hash of `z`.
fn splitmix(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Lexicographic order of two points, each coordinate compared to 0.1 µm (rounding does not
/// reorder the points of two triangulations).
fn order(a: &Point3<f64>, b: &Point3<f64>) -> std::cmp::Ordering {
    (0..3)
        .find(|&i| (a[i] - b[i]).abs() > 1e-7)
        .map_or(std::cmp::Ordering::Equal, |i| a[i].total_cmp(&b[i]))
}

/// The point of triangle `t` closest to `p` (Ericson, *Real-Time Collision Detection*, 5.1.5).
fn closest_on_triangle(p: &Point3<f64>, t: &[Point3<f64>; 3]) -> Point3<f64> {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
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

/// `mesh` with every triangle split into four at its edges' midpoints (shared midpoints
/// welded): the same surface, four times the triangles. For tests of triangulation
/// independence.
pub fn subdivide(mesh: &Mesh) -> Mesh {
    let mut vertices = mesh.vertices.clone();
    let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
    let mut midpoint = |a: u32, b: u32, vertices: &mut Vec<Point3<f64>>| {
        *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
            let m = nalgebra::center(&vertices[a as usize], &vertices[b as usize]);
            vertices.push(m);
            (vertices.len() - 1) as u32
        })
    };
    let mut triangles = Vec::with_capacity(mesh.triangles.len() * 4);
    for &[a, b, c] in &mesh.triangles {
        let (ab, bc, ca) = (
            midpoint(a, b, &mut vertices),
            midpoint(b, c, &mut vertices),
            midpoint(c, a, &mut vertices),
        );
        triangles.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    Mesh {
        vertices,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same(a: &[SurfacePoint], b: &[SurfacePoint]) {
        assert_eq!(a.len(), b.len(), "as many points");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x.p - y.p).norm() < 1e-9,
                "point {i}: {} against {}",
                x.p,
                y.p
            );
            assert_eq!(x.normal.is_some(), y.normal.is_some(), "point {i}'s kind");
        }
    }

    #[test]
    fn a_cube_gives_its_corners_its_edges_and_one_point_per_cell_of_its_faces() {
        let s = 1e-3;
        let cube = Mesh::cube(0.02);
        let pts = surface_points(&cube, s);
        let (lo, hi) = cube.bounds();
        let on = |p: &Point3<f64>| {
            (0..3).any(|i| (p[i] - lo[i]).abs() < 1e-12 || (p[i] - hi[i]).abs() < 1e-12)
                && (0..3).all(|i| p[i] >= lo[i] - 1e-12 && p[i] <= hi[i] + 1e-12)
        };
        assert!(pts.iter().all(|q| on(&q.p)), "every point on the surface");
        let at = |p: Point3<f64>| pts.iter().any(|q| (q.p - p).norm() < 1e-12);
        assert!(at(lo) && at(hi), "the corners are points");
        let faces = pts.iter().filter(|q| q.normal.is_some()).count();
        // 6 faces of 20 x 20 cells; a cell near an edge is within half a cell of both faces
        // and gives one point, on the nearer.
        assert!(
            (6 * 20 * 20 - 12 * 20..=6 * 20 * 20).contains(&faces),
            "one point per cell of face area: {faces}"
        );
        let edge = pts
            .iter()
            .filter(|q| (0..3).filter(|&i| (q.p[i] - lo[i]).abs() < 1e-12).count() == 2)
            .count();
        assert!(
            edge >= 3 * 20,
            "the three edges through the lowest corner sampled per cell, {edge}"
        );
        for q in &pts {
            if let Some(n) = q.normal {
                let i = n.iamax();
                let side = if n[i] > 0.0 { hi[i] } else { lo[i] };
                assert!((q.p[i] - side).abs() < 1e-12, "the normal is its face's");
            }
        }
    }

    #[test]
    fn the_same_surface_split_finer_gives_the_same_points() {
        let cube = Mesh::cube(0.02);
        let once = subdivide(&cube);
        let thrice = subdivide(&subdivide(&once));
        assert_eq!(thrice.triangles.len(), 12 * 64);
        // The same points, and in the same order: the order is the surface's.
        same(&surface_points(&cube, 1e-3), &surface_points(&thrice, 1e-3));
    }

    /// Every triangle split into three at a seeded random point inside it.
    fn fan(mesh: &Mesh, seed: u64) -> Mesh {
        let mut rng = softjig_shared::rng::Rng::new(seed);
        let mut out = Mesh {
            vertices: mesh.vertices.clone(),
            triangles: Vec::new(),
        };
        for (t, &[a, b, c]) in mesh.triangles.iter().enumerate() {
            let [pa, pb, pc] = mesh.corners(t);
            let (u, v) = (0.1 + 0.4 * rng.uniform(), 0.1 + 0.4 * rng.uniform());
            out.vertices.push(pa + (pb - pa) * u + (pc - pa) * v);
            let m = (out.vertices.len() - 1) as u32;
            out.triangles.extend([[a, b, m], [b, c, m], [c, a, m]]);
        }
        out
    }

    #[test]
    fn every_catalog_part_split_two_ways_gives_the_same_points() {
        for cfg in crate::part::tests::catalog() {
            let part = crate::part::Part::build(&cfg, 0.2).expect("a catalog part builds");
            let want = surface_points(&part.mesh, 2e-3);
            assert!(want.len() > 50, "part {}: {} points", part.id, want.len());
            for (how, mesh) in [
                ("subdivided", subdivide(&part.mesh)),
                ("fanned", fan(&part.mesh, 7)),
            ] {
                let got = surface_points(&mesh, 2e-3);
                assert_eq!(
                    got.len(),
                    want.len(),
                    "part {} {how}: as many points",
                    part.id
                );
                for (x, y) in want.iter().zip(&got) {
                    assert!(
                        (x.p - y.p).norm() < 1e-9 && x.normal.is_some() == y.normal.is_some(),
                        "part {} {how}: {} against {}",
                        part.id,
                        x.p,
                        y.p
                    );
                }
            }
        }
    }
}
