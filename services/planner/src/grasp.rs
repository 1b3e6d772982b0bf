//! Antipodal two-finger grasps on the part and their collision checks (parry3d).
//!
//! Sampling follows WRS-style antipodal planning: a surface point p with outward normal n, and
//! the opposite contact q where a finger closing along +n from outside first meets the part
//! (a ray from beyond the stroke back toward p), accepted when q's outward normal is
//! within `antipodal_tolerance_deg` of −n and the width fits the stroke; then approach
//! directions evenly about the grasp axis.
//!
//! **Gripper model** (grasp frame: y along the grasp axis, z the approach direction of travel):
//! two finger boxes (`finger_thickness_mm` along y, `finger_width_mm` along x,
//! `finger_length_mm` along z) standing `finger_clearance_mm` off the contacts, their tips
//! [`TIP_PAST_CONTACT`] past them (the TCP is placed so); behind them a palm box
//! (`palm_width_mm` along y, `palm_depth_mm` along x and z). A grasp-approach pair is free when
//! none of the three boxes meets the part (a parry TriMesh) nor the jammed jig (a parry
//! TriMesh of the surface at depth D on a 2 mm grid, plus a check that no box corner lies under it, which
//! catches a box buried whole).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query;
use parry3d::shape::{CompositeShapeRef, Cuboid, TriMesh};
use softjig_model::jig::Jig;
use softjig_model::mesh::Mesh;
use softjig_shared::config::{GripperConfig, PlannerConfig, SurfaceSampling};
use softjig_shared::rng::Rng;

/// An antipodal grasp in the part frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspCandidate {
    /// First contact, m.
    pub a: Point3<f64>,
    /// Opposite contact, m.
    pub b: Point3<f64>,
    /// Unit approach directions of travel, perpendicular to the axis.
    pub approaches: Vec<Vector3<f64>>,
    /// Whether each approach is free of the part itself.
    pub free_of_part: Vec<bool>,
}

impl GraspCandidate {
    /// The grasp centre.
    pub fn centre(&self) -> Point3<f64> {
        Point3::from((self.a.coords + self.b.coords) / 2.0)
    }

    /// The distance between the contacts, m.
    pub fn width(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// The grasp frame (part frame) for approach `k`: y along a→b, z the approach.
    pub fn frame(&self, k: usize) -> Isometry3<f64> {
        let y = (self.b - self.a).normalize();
        let z = self.approaches[k];
        let x = y.cross(&z);
        let r = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        Isometry3::from_parts(
            Translation3::from(self.centre().coords),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}

/// How far the fingertips reach past the contacts along the approach, m.
pub const TIP_PAST_CONTACT: f64 = 3e-3;

/// The gripper's boxes in the grasp frame: (centre, half extents), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gripper {
    /// Finger half extents (x, y, z).
    pub finger: Vector3<f64>,
    /// Palm half extents.
    pub palm: Vector3<f64>,
    /// Finger length, m.
    pub finger_length: f64,
    /// Stand-off from the part, m.
    pub clearance: f64,
    /// Largest opening, m.
    pub stroke: f64,
}

impl Gripper {
    /// From the cell's `[gripper]` and the planner's clearance.
    pub fn from_config(g: &GripperConfig, p: &PlannerConfig) -> Self {
        let mm = 1e-3;
        Self {
            finger: Vector3::new(g.finger_width_mm, g.finger_thickness_mm, g.finger_length_mm)
                * (0.5 * mm),
            palm: Vector3::new(g.palm_depth_mm, g.palm_width_mm, g.palm_depth_mm) * (0.5 * mm),
            finger_length: g.finger_length_mm * mm,
            clearance: p.finger_clearance_mm * mm,
            stroke: g.stroke_mm * mm,
        }
    }

    /// The fingers as they close on a part ([`softjig_model::fingers`]).
    pub fn fingers(&self) -> softjig_model::fingers::Fingers {
        softjig_model::fingers::Fingers {
            width: self.finger.x * 2.0,
            length: self.finger_length,
            stroke: self.stroke,
        }
    }

    /// The three boxes for a grasp of `width`, grasp frame: (centre, half extents).
    pub fn boxes(&self, width: f64) -> [(Vector3<f64>, Vector3<f64>); 3] {
        let tip = TIP_PAST_CONTACT;
        let zc = tip - self.finger.z;
        let off = width / 2.0 + self.clearance + self.finger.y;
        let palm_z = tip - self.finger_length - self.palm.z;
        [
            (Vector3::new(0.0, -off, zc), self.finger),
            (Vector3::new(0.0, off, zc), self.finger),
            (Vector3::new(0.0, 0.0, palm_z), self.palm),
        ]
    }
}

fn pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

fn cuboid(half: &Vector3<f64>) -> Cuboid {
    Cuboid::new(Vector::new(half.x as f32, half.y as f32, half.z as f32))
}

/// Spacing of the points a grasp's first contact is drawn from with the `shape` sampling, m:
/// more than the 1 mm within which two grasps are one, so that two neighbours of the lattice
/// are not told apart by rounding.
const GRASP_SPACING_M: f64 = 1.5e-3;

/// Where a grasp's first contact is drawn from (`planner.surface_sampling`).
enum FirstContacts {
    /// An area-weighted triangle (the triangles' areas and their sum), then a uniform point
    /// in it.
    Triangles(Vec<f64>, f64),
    /// One of the faces' points, uniformly (they are one per spacing² of area).
    Points(Vec<(Point3<f64>, Vector3<f64>)>),
}

impl FirstContacts {
    fn new(mesh: &Mesh, sampling: SurfaceSampling) -> Self {
        match sampling {
            SurfaceSampling::Mesh => {
                let areas: Vec<f64> = (0..mesh.triangles.len())
                    .map(|t| mesh.scaled_normal(t).norm() / 2.0)
                    .collect();
                let total = areas.iter().sum();
                Self::Triangles(areas, total)
            }
            SurfaceSampling::Shape => Self::Points(
                softjig_model::sampling::surface_points(mesh, GRASP_SPACING_M)
                    .into_iter()
                    .filter_map(|s| Some((s.p, s.normal?)))
                    .collect(),
            ),
        }
    }

    fn is_empty(&self) -> bool {
        match self {
            Self::Triangles(_, total) => *total <= 0.0,
            Self::Points(points) => points.is_empty(),
        }
    }

    /// A point of the surface and its outward normal.
    fn draw(&self, mesh: &Mesh, rng: &mut Rng) -> (Point3<f64>, Vector3<f64>) {
        match self {
            Self::Triangles(areas, total) => {
                let mut x = rng.uniform() * total;
                let t = areas
                    .iter()
                    .position(|a| {
                        x -= a;
                        x <= 0.0
                    })
                    .unwrap_or(areas.len() - 1);
                let [p0, p1, p2] = mesh.corners(t);
                let (mut u, mut v) = (rng.uniform(), rng.uniform());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                (
                    p0 + (p1 - p0) * u + (p2 - p0) * v,
                    mesh.scaled_normal(t).normalize(),
                )
            }
            Self::Points(points) => {
                let k = ((rng.uniform() * points.len() as f64) as usize).min(points.len() - 1);
                points[k]
            }
        }
    }
}

/// Samples up to `cfg.grasp_candidates` antipodal grasps (part frame), and checks each approach
/// against the part.
pub fn sample(
    mesh: &Mesh,
    shape: &TriMesh,
    gripper: &Gripper,
    cfg: &PlannerConfig,
) -> Vec<GraspCandidate> {
    let mut rng = Rng::new(cfg.seed ^ 0x6AA5);
    let first = FirstContacts::new(mesh, cfg.surface_sampling);
    if first.is_empty() {
        return Vec::new();
    }
    let cos_tol = cfg.antipodal_tolerance_deg.to_radians().cos();
    let want = cfg.grasp_candidates as usize;
    let mut out: Vec<GraspCandidate> = Vec::new();
    for _ in 0..want * 40 {
        if out.len() >= want {
            break;
        }
        let (a, n) = first.draw(mesh, &mut rng);
        // The opposite finger closes from outside: the outermost surface along −n, found by a
        // ray from beyond the stroke back toward p.
        let origin = a - n * gripper.stroke;
        let ray = query::Ray::new(
            Vector::new(origin.x as f32, origin.y as f32, origin.z as f32),
            Vector::new(n.x as f32, n.y as f32, n.z as f32),
        );
        let Some((tri, hit)) = CompositeShapeRef(shape).cast_local_ray_and_get_normal(
            &ray,
            gripper.stroke as f32,
            false,
        ) else {
            continue;
        };
        let nb = mesh.scaled_normal(tri as usize).normalize();
        if nb.dot(&-n) < cos_tol {
            continue;
        }
        let b = match cfg.surface_sampling {
            SurfaceSampling::Mesh => origin + n * hit.time_of_impact as f64,
            // The hit on the triangle's plane in f64 (parry's is f32, and its rounding
            // differs from triangle to triangle of one face), on the samples' 1 nm grid.
            SurfaceSampling::Shape => {
                let p0 = mesh.corners(tri as usize)[0];
                let t = (p0 - origin).dot(&nb) / n.dot(&nb);
                (origin + n * t).map(softjig_model::sampling::round_nm)
            }
        };
        let width = (b - a).norm();
        if width < 1e-3 || width + 2.0 * gripper.clearance > gripper.stroke {
            continue;
        }
        if out
            .iter()
            .any(|g| (g.centre() - Point3::from((a.coords + b.coords) / 2.0)).norm() < 1e-3)
        {
            continue;
        }
        let axis = (b - a) / width;
        let base = perpendicular(&axis);
        let k = cfg.approach_directions as usize;
        let approaches: Vec<Vector3<f64>> = (0..k)
            .map(|j| {
                let r = UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_normalize(axis),
                    std::f64::consts::TAU * j as f64 / k as f64,
                );
                r * base
            })
            .collect();
        let mut g = GraspCandidate {
            a,
            b,
            approaches,
            free_of_part: Vec::new(),
        };
        g.free_of_part = (0..k)
            .map(|j| {
                let frame = g.frame(j);
                gripper.boxes(width).iter().all(|(c, half)| {
                    let iso = frame * Translation3::from(*c);
                    !intersects(&pose(&iso), &cuboid(half), &Pose::IDENTITY, shape)
                })
            })
            .collect();
        out.push(g);
    }
    out
}

fn intersects(p1: &Pose, s1: &Cuboid, p2: &Pose, s2: &dyn parry3d::shape::Shape) -> bool {
    // Cuboid against TriMesh / HeightField is supported by parry's default dispatcher; an
    // unsupported pair would be a programming error, so count it as a collision (safe side).
    query::intersection_test(p1, s1, p2, s2)
        .map(|r| r.intersecting)
        .unwrap_or(true)
}

fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    n.cross(&a).normalize()
}

/// Grid spacing of the jig's collision mesh, m (coarser than the surface model: collision
/// checks dominate the planner's time, and a finger is 8 mm thick).
pub const COLLISION_GRID: f64 = 2e-3;

/// The eight corners of a box (pose, half extents): a convex box is on one side of a surface
/// that no point of it crosses, and its corners say which.
pub fn corners<'a>(
    iso: &'a Isometry3<f64>,
    half: &'a Vector3<f64>,
) -> impl Iterator<Item = Point3<f64>> + 'a {
    (0..8).map(move |k| {
        let c = Vector3::new(
            if k & 1 == 0 { -half.x } else { half.x },
            if k & 2 == 0 { -half.y } else { half.y },
            if k & 4 == 0 { -half.z } else { half.z },
        );
        iso * Point3::from(c)
    })
}

/// The jammed jig at one depth as a collision shape, in C_f.
#[derive(Debug)]
pub struct JigShape {
    depth: f64,
    mesh: TriMesh,
}

impl JigShape {
    /// Triangulates the surface at depth `d` (m) on a grid of [`COLLISION_GRID`].
    pub fn new(jig: &Jig, d: f64) -> Self {
        let half = jig.stamp_grid.half;
        let n = (2.0 * half / COLLISION_GRID).round() as usize + 1;
        let step = 2.0 * half / (n - 1) as f64;
        let mut vertices = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (-half + j as f64 * step, -half + i as f64 * step);
                let z = jig.surface_cf(d, x, y).0;
                vertices.push(Vector::new(x as f32, y as f32, z as f32));
            }
        }
        let triangles = softjig_model::jig::grid_triangles(n);
        let mesh = TriMesh::new(vertices, triangles).expect("a grid of at least 2 x 2 nodes");
        Self { depth: d, mesh }
    }

    /// The depth this shape is for, m.
    pub fn depth(&self) -> f64 {
        self.depth
    }

    /// Whether a box (pose in C_f, half extents) meets the jig (`jig` is the model this
    /// shape was made from).
    pub fn hits(&self, jig: &Jig, iso: &Isometry3<f64>, half: &Vector3<f64>) -> bool {
        if corners(iso, half).any(|p| p.z < jig.surface_cf(self.depth, p.x, p.y).0) {
            return true;
        }
        intersects(&pose(iso), &cuboid(half), &Pose::IDENTITY, &self.mesh)
    }
}

/// For each grasp, the first approach free of the part and of the jig, with the part placed
/// by `part_to_cf`.
pub fn feasible(
    grasps: &[GraspCandidate],
    gripper: &Gripper,
    jig: &Jig,
    shape: &JigShape,
    part_to_cf: &Isometry3<f64>,
) -> Vec<Option<usize>> {
    grasps
        .iter()
        .map(|g| {
            (0..g.approaches.len()).find(|&k| {
                g.free_of_part[k] && {
                    let frame = part_to_cf * g.frame(k);
                    gripper
                        .boxes(g.width())
                        .iter()
                        .all(|(c, half)| !shape.hits(jig, &(frame * Translation3::from(*c)), half))
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_model::part::Part;
    use softjig_shared::config::CellConfig;

    fn pulley() -> Part {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/parts");
        let catalog = softjig_shared::config::PartCatalog::load_dir(&dir).unwrap();
        let cfg = catalog.get("f").unwrap();
        Part::build(cfg, 0.11).unwrap()
    }

    #[test]
    fn sampled_grasps_are_antipodal_and_fit_the_stroke() {
        let cell = CellConfig::default();
        let part = pulley();
        let shape = part.mesh.trimesh().unwrap();
        let gripper = Gripper::from_config(&cell.gripper, &cell.planner);
        let grasps = sample(&part.mesh, &shape, &gripper, &cell.planner);
        assert!(grasps.len() >= 20, "{}", grasps.len());
        for g in &grasps {
            assert!(g.width() + 2.0 * gripper.clearance <= gripper.stroke);
            assert_eq!(
                g.approaches.len(),
                cell.planner.approach_directions as usize
            );
            for a in &g.approaches {
                assert!(a.dot(&(g.b - g.a)).abs() < 1e-9);
            }
        }
        assert!(grasps.iter().any(|g| g.free_of_part.iter().any(|f| *f)));
    }

    #[test]
    fn grasps_never_grow_with_depth_for_a_fixed_seat() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let part = pulley();
        let shape = part.mesh.trimesh().unwrap();
        let gripper = Gripper::from_config(&cell.gripper, &cell.planner);
        let grasps = sample(&part.mesh, &shape, &gripper, &cell.planner);
        // The pulley lying flat, its lowest point 2 mm above the apex.
        let (lo, _) = part.mesh.bounds();
        let place = Isometry3::translation(0.0, 0.0, 0.002 - lo.z);
        let mut last = usize::MAX;
        let mut counts = Vec::new();
        for d in [0.0, 0.004, 0.008, 0.012, 0.02, 0.03] {
            let n = feasible(&grasps, &gripper, &jig, &JigShape::new(&jig, d), &place)
                .iter()
                .filter(|f| f.is_some())
                .count();
            assert!(n <= last, "N_g grew with depth: {counts:?} then {n}");
            counts.push(n);
            last = n;
        }
        assert!(
            counts[0] > counts[counts.len() - 1],
            "depth matters: {counts:?}"
        );
    }
}
