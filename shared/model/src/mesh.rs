//! Triangle meshes: loading (binary and ASCII STL, OBJ), repair and mass properties.
//!
//! Real CAD exports are messy, so loading is followed by a repair that is safe to do blindly:
//! duplicate vertices are welded, degenerate triangles dropped, the winding of every body made
//! consistent and outward, and several bodies taken together. What was repaired goes into the
//! warnings. What cannot be made sense of (non-finite coordinates, no volume, nothing left after
//! repair) is an error naming the file.

use nalgebra::{Matrix3, Point3, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Why a mesh could not be used.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a mesh this loader understands.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 for binary files).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The mesh was read but cannot be a part.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file (or the part id for generated meshes).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// An indexed triangle mesh, metres. Triangles wind counter-clockwise seen from outside once
/// [`repair`] has run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions, m.
    pub vertices: Vec<Point3<f64>>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// The mesh as parry's collision shape (`None` when parry rejects its topology). The one
    /// seam between the model's f64 nalgebra meshes and parry's f32 shapes.
    pub fn trimesh(&self) -> Option<parry3d::shape::TriMesh> {
        let v = self
            .vertices
            .iter()
            .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
            .collect();
        parry3d::shape::TriMesh::new(v, self.triangles.clone()).ok()
    }

    /// The three corners of triangle `t`.
    pub fn corners(&self, t: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Area-weighted normal (length = 2 × area) of triangle `t`.
    pub fn scaled_normal(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(t);
        (b - a).cross(&(c - a))
    }

    /// Points spread over triangle `t` on an `m`-step barycentric grid (the centres of its
    /// m² sub-triangles' lower-left corners, offset by a third): m(m+1)/2 points.
    pub fn triangle_grid(&self, t: usize, m: usize) -> impl Iterator<Item = Point3<f64>> + '_ {
        let [a, b, c] = self.corners(t);
        (0..m).flat_map(move |i| {
            (0..m - i).map(move |j| {
                let (u, v) = (
                    (i as f64 + 1.0 / 3.0) / m as f64,
                    (j as f64 + 1.0 / 3.0) / m as f64,
                );
                a + (b - a) * u + (c - a) * v
            })
        })
    }

    /// The height of the lowest vertex once the mesh is turned by `r` (what must rest on a
    /// table at z = 0), m.
    pub fn lowest(&self, r: &nalgebra::UnitQuaternion<f64>) -> f64 {
        self.vertices
            .iter()
            .map(|v| (r * v).z)
            .fold(f64::INFINITY, f64::min)
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for v in &self.vertices {
            for i in 0..3 {
                lo[i] = lo[i].min(v[i]);
                hi[i] = hi[i].max(v[i]);
            }
        }
        (lo, hi)
    }

    /// Moves every vertex by `d`.
    pub fn translate(&mut self, d: Vector3<f64>) {
        for v in &mut self.vertices {
            *v += d;
        }
    }

    /// A box of `size` (m) centred on the origin, wound outward.
    pub fn cuboid(size: [f64; 3]) -> Self {
        let vertices = (0..8)
            .map(|i| {
                Point3::new(
                    ((i & 1) as f64 - 0.5) * size[0],
                    (((i >> 1) & 1) as f64 - 0.5) * size[1],
                    (((i >> 2) & 1) as f64 - 0.5) * size[2],
                )
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let triangles = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        Self {
            vertices,
            triangles,
        }
    }

    /// A cube of side `s` (m) with a corner at the origin, in the positive octant.
    pub fn cube(s: f64) -> Self {
        let mut m = Self::cuboid([s, s, s]);
        m.translate(Vector3::new(s / 2.0, s / 2.0, s / 2.0));
        m
    }

    /// The mesh as binary STL: an 80-byte header (`header`, cut to fit), f32 coordinates in
    /// the mesh's unit (m), each facet's normal from its winding. What `planner plan --export`
    /// writes for other tools; [`parse_stl`] reads it back.
    pub fn to_binary_stl(&self, header: &str) -> Vec<u8> {
        let mut out = Vec::with_capacity(84 + 50 * self.triangles.len());
        let mut head = [b' '; 80];
        let text = header.as_bytes();
        head[..text.len().min(80)].copy_from_slice(&text[..text.len().min(80)]);
        out.extend_from_slice(&head);
        out.extend_from_slice(&(self.triangles.len() as u32).to_le_bytes());
        for t in 0..self.triangles.len() {
            let n = self.scaled_normal(t);
            let n = if n.norm() > 0.0 { n.normalize() } else { n };
            let corners = self.corners(t);
            for v in std::iter::once(n).chain(corners.iter().map(|c| c.coords)) {
                for c in v.iter() {
                    out.extend_from_slice(&(*c as f32).to_le_bytes());
                }
            }
            out.extend_from_slice(&[0, 0]);
        }
        out
    }

    /// Reverses the winding of triangle `t`.
    fn flip(&mut self, t: usize) {
        self.triangles[t].swap(1, 2);
    }
}

/// Loads an STL (binary or ASCII) or OBJ file, scaling coordinates by `metres_per_unit`.
pub fn load(path: &Path, metres_per_unit: f64) -> Result<Mesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let mut mesh = match ext.as_str() {
        "obj" => parse_obj(path, &bytes)?,
        "stl" => parse_stl(path, &bytes)?,
        other => {
            return Err(MeshError::Parse {
                path: path.to_path_buf(),
                line: 0,
                reason: format!("unknown mesh format {other:?} (expected .stl or .obj)"),
            });
        }
    };
    for v in &mut mesh.vertices {
        *v *= metres_per_unit;
    }
    Ok(mesh)
}

/// STL: binary when the size matches the triangle count in its header, ASCII otherwise.
pub fn parse_stl(path: &Path, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let err = |line: usize, reason: String| MeshError::Parse {
        path: path.to_path_buf(),
        line,
        reason,
    };
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if bytes.len() == 84 + 50 * n {
            let mut mesh = Mesh::default();
            for t in 0..n {
                let rec = &bytes[84 + 50 * t..84 + 50 * t + 50];
                let mut tri = [0u32; 3];
                for (k, slot) in tri.iter_mut().enumerate() {
                    let f = |i: usize| {
                        let o = 12 + 12 * k + 4 * i;
                        f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]) as f64
                    };
                    *slot = mesh.vertices.len() as u32;
                    mesh.vertices.push(Point3::new(f(0), f(1), f(2)));
                }
                mesh.triangles.push(tri);
            }
            return Ok(mesh);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        err(
            0,
            "neither binary STL (size does not match its triangle count) nor ASCII text".into(),
        )
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err(err(1, "ASCII STL must start with `solid`".into()));
    }
    let mut mesh = Mesh::default();
    let mut pending: Vec<u32> = Vec::new();
    let mut ended = false;
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("vertex") => {
                let xyz: Vec<f64> = words
                    .map(|w| w.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| err(i + 1, format!("bad vertex coordinate: {e}")))?;
                if xyz.len() != 3 {
                    return Err(err(
                        i + 1,
                        format!("vertex needs 3 numbers, got {}", xyz.len()),
                    ));
                }
                pending.push(mesh.vertices.len() as u32);
                mesh.vertices.push(Point3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("endfacet") => {
                if pending.len() != 3 {
                    return Err(err(
                        i + 1,
                        format!("facet has {} vertices, expected 3", pending.len()),
                    ));
                }
                mesh.triangles.push([pending[0], pending[1], pending[2]]);
                pending.clear();
            }
            Some("endsolid") => ended = true,
            _ => {}
        }
    }
    // A file cut short would otherwise pass as an open mesh with a warning.
    let lines = text.lines().count();
    if !pending.is_empty() {
        return Err(err(
            lines,
            format!(
                "the file ends inside a facet ({} of its 3 vertices): cut short?",
                pending.len()
            ),
        ));
    }
    if !ended {
        return Err(err(lines, "no `endsolid`: the file is cut short".into()));
    }
    Ok(mesh)
}

/// OBJ: `v x y z` and `f a b c …` (polygons fanned; `a/b/c` and negative indices accepted).
pub fn parse_obj(path: &Path, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let err = |line: usize, reason: String| MeshError::Parse {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let text = std::str::from_utf8(bytes).map_err(|_| err(0, "OBJ is not UTF-8 text".into()))?;
    let mut mesh = Mesh::default();
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let xyz: Vec<f64> = words
                    .take(3)
                    .map(|w| w.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| err(i + 1, format!("bad vertex coordinate: {e}")))?;
                if xyz.len() != 3 {
                    return Err(err(i + 1, "vertex needs 3 numbers".into()));
                }
                mesh.vertices.push(Point3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("f") => {
                let n = mesh.vertices.len() as i64;
                let idx: Vec<u32> =
                    words
                        .map(|w| {
                            let k: i64 =
                                w.split('/').next().unwrap_or("").parse().map_err(|e| {
                                    err(i + 1, format!("bad face index {w:?}: {e}"))
                                })?;
                            let k = if k < 0 { n + k } else { k - 1 };
                            if (0..n).contains(&k) {
                                Ok(k as u32)
                            } else {
                                Err(err(i + 1, format!("face index {w} out of range (1..={n})")))
                            }
                        })
                        .collect::<Result<_, _>>()?;
                if idx.len() < 3 {
                    return Err(err(i + 1, "a face needs at least 3 vertices".into()));
                }
                for k in 1..idx.len() - 1 {
                    mesh.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(mesh)
}

/// What [`repair`] found and did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RepairReport {
    /// Separate bodies (connected components), taken together.
    pub bodies: usize,
    /// Vertices merged into others.
    pub welded_vertices: usize,
    /// Degenerate (zero-area or repeated-index) triangles dropped.
    pub dropped_triangles: usize,
    /// Triangles whose winding was reversed to agree with their neighbours or face outward.
    pub flipped_triangles: usize,
    /// Bodies with boundary or non-manifold edges (not watertight).
    pub open_bodies: usize,
}

impl RepairReport {
    /// One line per repair, for the part's warnings.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.welded_vertices > 0 {
            w.push(format!(
                "welded {} duplicate vertices",
                self.welded_vertices
            ));
        }
        if self.dropped_triangles > 0 {
            w.push(format!(
                "dropped {} degenerate triangles",
                self.dropped_triangles
            ));
        }
        if self.flipped_triangles > 0 {
            w.push(format!(
                "reversed the winding of {} triangles (inconsistent or inward)",
                self.flipped_triangles
            ));
        }
        if self.bodies > 1 {
            w.push(format!(
                "{} bodies, taken together as one part",
                self.bodies
            ));
        }
        if self.open_bodies > 0 {
            w.push(format!(
                "{} of {} bodies not watertight: their mass properties come from their convex hulls",
                self.open_bodies, self.bodies
            ));
        }
        w
    }
}

/// One body: its triangle indices and whether it is closed (watertight).
pub type Body = (Vec<usize>, bool);

/// Welds vertices closer than `weld_m`, drops degenerate triangles, makes every body's winding
/// consistent and outward. Returns the bodies (triangle index lists) and whether each is closed.
pub fn repair(
    mesh: &mut Mesh,
    weld_m: f64,
    name: &Path,
) -> Result<(RepairReport, Vec<Body>), MeshError> {
    let invalid = |reason: String| MeshError::Invalid {
        path: name.to_path_buf(),
        reason,
    };
    if let Some(v) = mesh
        .vertices
        .iter()
        .find(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(invalid(format!("non-finite vertex coordinate {v:?}")));
    }
    let mut report = RepairReport::default();

    // Weld on a grid of `weld_m` cells.
    let mut cell: HashMap<[i64; 3], u32> = HashMap::new();
    let mut remap = Vec::with_capacity(mesh.vertices.len());
    let mut welded = Vec::new();
    for v in &mesh.vertices {
        let key = [0, 1, 2].map(|i| (v[i] / weld_m).round() as i64);
        let id = *cell.entry(key).or_insert_with(|| {
            welded.push(*v);
            (welded.len() - 1) as u32
        });
        remap.push(id);
    }
    report.welded_vertices = mesh.vertices.len() - welded.len();
    mesh.vertices = welded;
    let before = mesh.triangles.len();
    let mut triangles: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|[a, b, c]| a != b && b != c && a != c)
        .collect();
    mesh.triangles = std::mem::take(&mut triangles);
    let area_floor = (weld_m * weld_m) * 1e-6;
    mesh.triangles = (0..mesh.triangles.len())
        .filter(|&t| mesh.scaled_normal(t).norm() > area_floor)
        .map(|t| mesh.triangles[t])
        .collect();
    report.dropped_triangles = before - mesh.triangles.len();
    if mesh.triangles.is_empty() {
        return Err(invalid("no triangle with a non-zero area".into()));
    }

    // Edge → triangles.
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push(t);
        }
    }
    // Bodies by flood fill over shared edges, fixing the winding against each neighbour.
    let n = mesh.triangles.len();
    let mut body_of = vec![usize::MAX; n];
    let mut bodies: Vec<Body> = Vec::new();
    for seed in 0..n {
        if body_of[seed] != usize::MAX {
            continue;
        }
        let id = bodies.len();
        let mut members = vec![seed];
        let mut closed = true;
        body_of[seed] = id;
        let mut i = 0;
        while i < members.len() {
            let t = members[i];
            i += 1;
            let tri = mesh.triangles[t];
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let shared = &edges[&(a.min(b), a.max(b))];
                if shared.len() != 2 {
                    closed = false;
                }
                if shared.len() > 2 {
                    continue; // non-manifold: do not propagate a winding across it
                }
                for &u in shared {
                    if u == t || body_of[u] != usize::MAX {
                        continue;
                    }
                    // Consistent neighbours traverse the shared edge in opposite directions.
                    let ut = mesh.triangles[u];
                    let same_direction = (0..3).any(|j| ut[j] == a && ut[(j + 1) % 3] == b);
                    if same_direction {
                        mesh.flip(u);
                        report.flipped_triangles += 1;
                    }
                    body_of[u] = id;
                    members.push(u);
                }
            }
        }
        bodies.push((members, closed));
    }
    // Outward: a closed body's signed volume must be positive.
    for (members, _) in &bodies {
        let v: f64 = members.iter().map(|&t| signed_tet_volume(mesh, t)).sum();
        if v < 0.0 {
            for &t in members {
                mesh.flip(t);
            }
            report.flipped_triangles += members.len();
        }
    }
    report.bodies = bodies.len();
    report.open_bodies = bodies.iter().filter(|(_, closed)| !closed).count();
    Ok((report, bodies))
}

fn signed_tet_volume(mesh: &Mesh, t: usize) -> f64 {
    let [a, b, c] = mesh.corners(t);
    a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
}

/// Volume, centroid and second moments of a solid of unit density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeMoments {
    /// Volume, m³.
    pub volume: f64,
    /// First moment ∫x dV, m⁴.
    pub first: Vector3<f64>,
    /// Second moment ∫x xᵀ dV, m⁵.
    pub second: Matrix3<f64>,
}

impl VolumeMoments {
    /// Nothing.
    pub fn zero() -> Self {
        Self {
            volume: 0.0,
            first: Vector3::zeros(),
            second: Matrix3::zeros(),
        }
    }

    /// The moments of the closed, outward-wound triangles `tris` (divergence theorem over
    /// tetrahedra from the origin).
    pub fn of_triangles(mesh: &Mesh, tris: impl IntoIterator<Item = usize>) -> Self {
        let canonical = Matrix3::new(2.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 2.0) / 120.0;
        let mut m = Self::zero();
        for t in tris {
            let [a, b, c] = mesh.corners(t);
            let basis = Matrix3::from_columns(&[a.coords, b.coords, c.coords]);
            let det = basis.determinant();
            m.volume += det / 6.0;
            m.first += det / 24.0 * (a.coords + b.coords + c.coords);
            m.second += det * basis * canonical * basis.transpose();
        }
        m
    }

    /// Sum of two bodies' moments.
    pub fn plus(self, o: Self) -> Self {
        Self {
            volume: self.volume + o.volume,
            first: self.first + o.first,
            second: self.second + o.second,
        }
    }

    /// The centroid, m.
    pub fn centroid(&self) -> Point3<f64> {
        Point3::from(self.first / self.volume)
    }

    /// The inertia tensor about the centroid for a total `mass_kg`, kg m².
    pub fn inertia_about_centroid(&self, mass_kg: f64) -> Matrix3<f64> {
        let c = self.first / self.volume;
        let central = self.second / self.volume - c * c.transpose();
        mass_kg * (Matrix3::identity() * central.trace() - central)
    }
}

/// The convex hull of `points` as a mesh (parry's quickhull, in f32 at this seam).
pub fn convex_hull(points: &[Point3<f64>]) -> Mesh {
    let pts: Vec<parry3d::math::Vector> = points
        .iter()
        .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let (v, t) = parry3d::transformation::convex_hull(&pts);
    Mesh {
        vertices: v
            .iter()
            .map(|p| Point3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect(),
        triangles: t,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_mass_properties_are_analytic() {
        let mut m = Mesh::cube(0.02);
        let (report, bodies) = repair(&mut m, 1e-7, Path::new("cube")).unwrap();
        assert_eq!(report.flipped_triangles, 0);
        assert_eq!(bodies.len(), 1);
        assert!(bodies[0].1, "closed");
        let mom = VolumeMoments::of_triangles(&m, 0..m.triangles.len());
        assert!((mom.volume - 8e-6).abs() < 1e-12);
        assert!((mom.centroid() - Point3::new(0.01, 0.01, 0.01)).norm() < 1e-12);
        let i = mom.inertia_about_centroid(1.0);
        let expected = 1.0 * (0.02f64 * 0.02 * 2.0) / 12.0;
        assert!((i[(0, 0)] - expected).abs() < 1e-12 && i[(0, 1)].abs() < 1e-12);
    }

    #[test]
    fn repair_welds_splits_and_reorients() {
        // An unindexed "STL soup" of a cube with two triangles reversed, plus a second cube.
        let c = Mesh::cube(0.01);
        let mut soup = Mesh::default();
        for (k, t) in c.triangles.iter().enumerate() {
            let mut t = *t;
            if k == 3 || k == 7 {
                t.swap(1, 2);
            }
            for i in t {
                soup.vertices.push(c.vertices[i as usize]);
            }
            let n = soup.vertices.len() as u32;
            soup.triangles.push([n - 3, n - 2, n - 1]);
        }
        let mut other = Mesh::cube(0.01);
        other.translate(Vector3::new(0.05, 0.0, 0.0));
        let base = soup.vertices.len() as u32;
        soup.vertices.extend(other.vertices);
        soup.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
        let (report, bodies) = repair(&mut soup, 1e-7, Path::new("soup")).unwrap();
        assert_eq!(report.bodies, 2);
        assert_eq!(report.welded_vertices, 36 - 8);
        assert!(report.flipped_triangles >= 2);
        assert!(bodies.iter().all(|b| b.1));
        let mom = VolumeMoments::of_triangles(&soup, 0..soup.triangles.len());
        assert!((mom.volume - 2e-6).abs() < 1e-12, "{}", mom.volume);
    }

    #[test]
    fn ascii_and_binary_stl_and_obj_agree_and_bad_input_is_named() {
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        let a = parse_stl(Path::new("t.stl"), ascii.as_bytes()).unwrap();
        let mut bin = vec![0u8; 80];
        bin.extend(1u32.to_le_bytes());
        bin.extend([0f32; 3].iter().flat_map(|f| f.to_le_bytes()));
        for v in [[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.]] {
            bin.extend(v.iter().flat_map(|f| f.to_le_bytes()));
        }
        bin.extend([0u8; 2]);
        let b = parse_stl(Path::new("t.stl"), &bin).unwrap();
        assert_eq!(a, b);
        // What we write reads back, with the facet's normal from its winding.
        let written = a.to_binary_stl("softjig test");
        assert!(written.starts_with(b"softjig test "));
        let normal: Vec<u8> = [0f32, 0., 1.]
            .iter()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        assert_eq!(&written[84..96], &normal[..]);
        assert_eq!(parse_stl(Path::new("t.stl"), &written).unwrap(), a);
        let o = parse_obj(Path::new("t.obj"), b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        assert_eq!(a, o);
        let e = parse_stl(Path::new("bad.stl"), b"solid x\nvertex 0 zero 0\n").unwrap_err();
        assert!(e.to_string().contains("bad.stl:2"), "{e}");
        let e = parse_obj(Path::new("bad.obj"), b"v 0 0 0\nf 1 2 3\n").unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
        let mut nan = a.clone();
        nan.vertices[0].x = f64::NAN;
        assert!(repair(&mut nan, 1e-7, Path::new("nan")).is_err());
    }
}
