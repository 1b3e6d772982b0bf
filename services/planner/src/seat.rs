//! Candidate placement poses: orientations, the seat at the lowest COM without penetration,
//! and the contacts of that seat.
//!
//! **Orientations** come from the part's convex hull (its largest faces laid flat on a cavity
//! face, or facing straight down, each turned about that normal in `spins` steps) plus seeded
//! random rotations.
//!
//! **Seat.** For a rotation R the part may only translate. Its lowest-COM seat is found in two
//! steps: (1) against the stamp's faces alone (moved out by the fillet) the lowest position is
//! a 3×3 linear solve (each face touches the part's extreme point along its normal); (2) a
//! compass search over the horizontal position minimises the height at which every surface
//! sample clears the real jammed surface (filleted cavity and membrane) — the part is lowered
//! until it touches. A seat made only of cavity contacts does not depend on D as long as D is
//! deep enough for every contact to lie inside the cavity ([`Seat::valid_from_depth`]); below
//! that, the seat is searched for each depth, and the part may rest on the rim.

use nalgebra::{Matrix3, Point3, Unit, UnitQuaternion, Vector3};
use softjig_model::jig::{Jig, SurfaceKind};
use softjig_model::mesh::Mesh;
use softjig_shared::config::SurfaceSampling;
use softjig_shared::rng::Rng;
use std::collections::HashSet;

/// Points on the part's surface, part frame, about `spacing` apart (`planner.surface_sampling`):
/// `Mesh`, its vertices and a grid in each large triangle, one per cell; `Shape`, its corners,
/// creases and faces, the same for any triangulation of the surface
/// ([`softjig_model::sampling`]).
pub fn surface_samples(mesh: &Mesh, spacing: f64, sampling: SurfaceSampling) -> Vec<Point3<f64>> {
    if sampling == SurfaceSampling::Shape {
        return softjig_model::sampling::surface_points(mesh, spacing)
            .into_iter()
            .map(|s| s.p)
            .collect();
    }
    let mut pts: Vec<Point3<f64>> = mesh.vertices.clone();
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
        let m = (longest / spacing).ceil() as usize;
        if m < 2 {
            continue;
        }
        pts.extend(mesh.triangle_grid(t, m));
    }
    thin(&pts, spacing, sampling)
}

/// One point per cell of edge `cell` (the first in `pts`' order); `Shape` takes the cells of
/// [`softjig_model::sampling::cell`], whose faces round coordinates do not fall on.
pub fn thin(pts: &[Point3<f64>], cell: f64, sampling: SurfaceSampling) -> Vec<Point3<f64>> {
    let mut seen = HashSet::new();
    let key = |p: &Point3<f64>| match sampling {
        SurfaceSampling::Mesh => [0, 1, 2].map(|i| (p[i] / cell).floor() as i64),
        SurfaceSampling::Shape => softjig_model::sampling::cell(p, cell),
    };
    pts.iter()
        .filter(|p| seen.insert(key(p)))
        .copied()
        .collect()
}

/// The orientation candidates of a part (rotations from the part frame to C_f).
pub fn orientations(
    mesh: &Mesh,
    jig: &Jig,
    hull_faces: usize,
    spins: usize,
    random: usize,
    seed: u64,
    sampling: SurfaceSampling,
) -> Vec<UnitQuaternion<f64>> {
    let hull = softjig_model::mesh::convex_hull(&mesh.vertices);
    // Hull facets grouped by normal (within 2°), by area.
    let mut faces: Vec<(Vector3<f64>, f64)> = Vec::new();
    for t in 0..hull.triangles.len() {
        let n2 = hull.scaled_normal(t);
        let area = n2.norm() / 2.0;
        if area <= 0.0 {
            continue;
        }
        let n = n2.normalize();
        match faces
            .iter_mut()
            .find(|(m, _)| m.dot(&n) > 2f64.to_radians().cos())
        {
            Some(f) => f.1 += area,
            None => faces.push((n, area)),
        }
    }
    if sampling == SurfaceSampling::Shape {
        // Largest first; faces of equal area (to 1 ppm: a cube's six, summed from whatever
        // triangles the hull has) by their normals, so the choice is the shape's.
        let largest = faces.iter().map(|f| f.1).fold(0.0, f64::max);
        let key = |(n, area): &(Vector3<f64>, f64)| {
            let q = |x: f64, unit: f64| (x / unit).round() as i64;
            (
                -q(*area, largest * 1e-6),
                [q(n.x, 1e-6), q(n.y, 1e-6), q(n.z, 1e-6)],
            )
        };
        faces.sort_by_key(key);
    } else {
        faces.sort_by(|a, b| b.1.total_cmp(&a.1));
    }
    let targets = [-jig.stamp.normals[0], -Vector3::z()];
    let mut out = Vec::new();
    for (n, _) in faces.iter().take(hull_faces) {
        for target in targets {
            let align = UnitQuaternion::rotation_between(n, &target).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&perpendicular(n), std::f64::consts::PI)
            });
            for k in 0..spins {
                let spin = UnitQuaternion::from_axis_angle(
                    &Unit::new_normalize(target),
                    std::f64::consts::TAU * k as f64 / spins as f64,
                );
                out.push(spin * align);
            }
        }
    }
    let mut rng = Rng::new(seed);
    for _ in 0..random {
        let q = nalgebra::Quaternion::new(rng.normal(), rng.normal(), rng.normal(), rng.normal());
        out.push(UnitQuaternion::from_quaternion(q));
    }
    out
}

fn perpendicular(n: &Vector3<f64>) -> Unit<Vector3<f64>> {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    Unit::new_normalize(n.cross(&a))
}

/// A contact of a seat, C_f.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeatContact {
    /// Where, m.
    pub point: Point3<f64>,
    /// The jig's surface normal, pointing up into the part.
    pub normal: Vector3<f64>,
    /// The cavity or the membrane.
    pub kind: SurfaceKind,
}

/// A part seated in the jammed jig.
#[derive(Debug, Clone, PartialEq)]
pub struct Seat {
    /// Part frame → C_f rotation.
    pub rotation: UnitQuaternion<f64>,
    /// The part frame's origin in C_f, m.
    pub translation: Vector3<f64>,
    /// The COM in C_f, m.
    pub com: Point3<f64>,
    /// The contacts (at most [`MAX_CONTACTS`]).
    pub contacts: Vec<SeatContact>,
    /// The depth from which this seat holds (every contact inside the cavity), m; for a seat
    /// found at a given depth, that depth.
    pub valid_from_depth: f64,
    /// Whether the part settled into it ([`settle`]); false for a seat held only by friction
    /// (settling without it, the part would slide off the membrane).
    pub settled: bool,
}

/// Contacts kept per seat, spread over the contact patches.
pub const MAX_CONTACTS: usize = 12;

/// What seating needs to know of a part, part frame.
#[derive(Debug, Clone)]
pub struct Seatable {
    /// Surface samples at the planner's spacing.
    pub fine: Vec<Point3<f64>>,
    /// A thinner set for the search's first stage.
    pub coarse: Vec<Point3<f64>>,
    /// A denser set (a quarter of the spacing) for the final settling near the contacts.
    pub dense: Vec<Point3<f64>>,
    /// The COM.
    pub com: Point3<f64>,
    /// Contact tolerance, m.
    pub tolerance: f64,
    /// How far any sample lies from the COM, m.
    pub extent: f64,
    /// The bounding spheres of `fine` and `dense` in runs of [`RUN`] ([`runs`]).
    fine_runs: Vec<Sphere>,
    dense_runs: Vec<Sphere>,
}

/// Samples per run: consecutive samples (mostly of one triangle) share a bounding sphere, and
/// a sphere far enough above the surface excuses its samples' lookups.
const RUN: usize = 16;

/// A bounding sphere, part frame: centre and radius, m.
type Sphere = (Vector3<f64>, f64);

/// The bounding sphere of every [`RUN`] consecutive points of `pts` (their box's centre).
fn runs(pts: &[Point3<f64>]) -> Vec<Sphere> {
    pts.chunks(RUN)
        .map(|run| {
            let (mut lo, mut hi) = (run[0].coords, run[0].coords);
            for p in run {
                lo = lo.inf(&p.coords);
                hi = hi.sup(&p.coords);
            }
            let c = (lo + hi) / 2.0;
            let r = run
                .iter()
                .map(|p| (p.coords - c).norm())
                .fold(0.0, f64::max);
            (c, r)
        })
        .collect()
}

/// Whether every point of the run with bounding sphere `sphere`, placed by (`r`, `t`) in C_f,
/// lies more than `gap` (vertically) above the jig's surface at depth `d`. Its points are
/// within the radius of the centre, and the surface rises at most its slope times that from
/// under the centre ([`Jig::surface_slope`]); one lookup for the run.
fn run_clear(
    jig: &Jig,
    d: f64,
    (c, radius): &Sphere,
    r: &UnitQuaternion<f64>,
    t: &Vector3<f64>,
    gap: f64,
) -> bool {
    let q = r * c + t;
    let low = q.z - radius - gap - 1e-9;
    low > jig.surface_cf_bound(d)
        || low - jig.surface_slope() * radius > jig.surface_cf(d, q.x, q.y).0
}

impl Seatable {
    /// Samples `mesh` at `spacing` (m).
    pub fn new(
        mesh: &Mesh,
        com: Point3<f64>,
        spacing: f64,
        tolerance: f64,
        sampling: SurfaceSampling,
    ) -> Self {
        let fine = surface_samples(mesh, spacing, sampling);
        let coarse = thin(&fine, spacing * 3.0, sampling);
        let dense = surface_samples(mesh, spacing / 4.0, sampling);
        let extent = (fine.iter().chain(&dense))
            .map(|p| (p - com).norm())
            .fold(0.0, f64::max);
        Self {
            extent,
            fine_runs: runs(&fine),
            dense_runs: runs(&dense),
            dense,
            fine,
            coarse,
            com,
            tolerance,
        }
    }

    /// The bounding spheres of every sample, fine and dense ([`runs`]): where the part is, to
    /// within a few millimetres.
    fn outline(&self) -> impl Iterator<Item = &Sphere> {
        self.fine_runs.iter().chain(&self.dense_runs)
    }
}

/// Seats a part with rotation `r`; `depth` = None seats it against the cavity alone.
/// `start` warm-starts the horizontal search (e.g. from the seat at a neighbouring depth).
pub fn seat(
    jig: &Jig,
    depth: Option<f64>,
    r: &UnitQuaternion<f64>,
    part: &Seatable,
    start: Option<Vector3<f64>>,
) -> Seat {
    let (fine, coarse) = (&part.fine, &part.coarse);
    let d = depth.unwrap_or(f64::INFINITY);
    let rc = by_height(coarse.iter().map(|p| r * p.coords).collect());
    let rf = by_height(fine.iter().map(|p| r * p.coords).collect());
    let lift = |pts: &[Vector3<f64>], tx: f64, ty: f64| lift_clear(jig, d, pts, tx, ty);
    let (mut tx, mut ty, step) = match start {
        Some(t) => (t.x, t.y, 0.5e-3),
        None => {
            let t = face_seat(jig, &rc);
            (t.x, t.y, 2e-3)
        }
    };
    // Compass search: coarse samples first; then the fine samples near the surface (a move of
    // a fraction of a millimetre cannot bring a point 2 mm above it into contact).
    let compass =
        |pts: &[Vector3<f64>], (mut tx, mut ty): (f64, f64), mut step: f64, floor: f64| {
            let mut best = lift(pts, tx, ty);
            while step > floor {
                let mut moved = false;
                for (dx, dy) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                    let f = lift(pts, tx + dx, ty + dy);
                    if f < best - 1e-12 {
                        (best, tx, ty, moved) = (f, tx + dx, ty + dy, true);
                        break;
                    }
                }
                if !moved {
                    step *= 0.5;
                }
            }
            (tx, ty)
        };
    (tx, ty) = compass(&rc, (tx, ty), step, 0.05e-3);
    let tz0 = lift(&rc, tx, ty).max(lift(&rf, tx, ty));
    // No point lies above the surface's bound: what is 2 mm above it is not near (no lookup).
    let top = jig.surface_cf_bound(d);
    let near: Vec<Vector3<f64>> = rf
        .iter()
        .filter(|p| {
            p.z + tz0 < top + 2e-3 && p.z + tz0 - jig.surface_cf(d, p.x + tx, p.y + ty).0 < 2e-3
        })
        .copied()
        .collect();
    (tx, ty) = compass(&near, (tx, ty), 0.1e-3, 0.002e-3);
    let tz = lift(&rf, tx, ty);
    // The part settles from there: it may roll or tilt into a lower pose. Then again on the
    // dense samples near the surface (sharp edges cut in between the fine ones), and it is
    // lifted clear of them. A part that would slide off the membrane without friction is
    // held by it in the cell (μ = 1.97): it keeps its unsettled seat, for the wrench test to
    // judge.
    let near = |r: &UnitQuaternion<f64>, t: &Vector3<f64>| -> Vec<Point3<f64>> {
        let runs = part.dense.chunks(RUN).zip(&part.dense_runs);
        runs.filter(|(_, sphere)| !run_clear(jig, d, sphere, r, t, 1.5e-3))
            .flat_map(|(run, _)| run.iter())
            .filter(|p| {
                let q = r * p.coords + t;
                q.z < top + 1.5e-3 && q.z - jig.surface_cf(d, q.x, q.y).0 < 1.5e-3
            })
            .copied()
            .collect()
    };
    let unsettled = Vector3::new(tx, ty, tz);
    let settled = settle(jig, d, fine, part, r, &unsettled)
        .and_then(|(rs, ts)| settle(jig, d, &near(&rs, &ts), part, &rs, &ts))
        .map(|(rs, ts)| finish(jig, depth, part, rs, &ts, &near(&rs, &ts), true))
        .filter(|s| s.rests_in(jig));
    settled.unwrap_or_else(|| {
        finish(
            jig,
            depth,
            part,
            *r,
            &unsettled,
            &near(r, &unsettled),
            false,
        )
    })
}

/// The height at which the rotated points `pts`, shifted by (`tx`, `ty`), just clear the
/// jig's surface at depth `d`: the part's vertical translation when it rests on it. `pts` are
/// sorted by z, lowest first: once a point's height above the surface's bound exceeds the
/// best lift so far, no later point can lift more, and the rest are not looked up.
fn lift_clear(jig: &Jig, d: f64, pts: &[Vector3<f64>], tx: f64, ty: f64) -> f64 {
    let top = jig.surface_cf_bound(d);
    let mut best = f64::NEG_INFINITY;
    for p in pts {
        if top - p.z <= best {
            break;
        }
        best = best.max(jig.surface_cf(d, p.x + tx, p.y + ty).0 - p.z);
    }
    best
}

/// Points sorted by z, lowest first (what [`lift_clear`] takes).
fn by_height(mut pts: Vec<Vector3<f64>>) -> Vec<Vector3<f64>> {
    pts.sort_by(|a, b| a.z.total_cmp(&b.z));
    pts
}

/// The seat at pose (`r`, `t`) lifted clear of the fine and the `extra` samples, its contacts
/// and the depth from which it holds.
fn finish(
    jig: &Jig,
    depth: Option<f64>,
    part: &Seatable,
    r: UnitQuaternion<f64>,
    t: &Vector3<f64>,
    extra: &[Point3<f64>],
    settled: bool,
) -> Seat {
    let d = depth.unwrap_or(f64::INFINITY);
    let rf: Vec<Vector3<f64>> = part
        .fine
        .iter()
        .chain(extra)
        .map(|p| r * p.coords)
        .collect();
    let t = Vector3::new(
        t.x,
        t.y,
        lift_clear(jig, d, &by_height(rf.clone()), t.x, t.y),
    );
    let tolerance = part.tolerance;
    let top = jig.surface_cf_bound(d);
    // The fine samples' runs that clear the surface by the contact band touch nowhere.
    let fine = (part.fine.chunks(RUN).zip(&part.fine_runs))
        .filter(|(_, sphere)| !run_clear(jig, d, sphere, &r, &t, tolerance * 3.0))
        .flat_map(|(run, _)| run.iter());
    let mut touching: Vec<SeatContact> = fine
        .chain(extra)
        .filter_map(|p| {
            let q = r * p.coords + t;
            if q.z - top > tolerance * 3.0 {
                return None; // above the whole surface: no lookup
            }
            let (h, kind) = jig.surface_cf(d, q.x, q.y);
            // The gap along the surface normal, not the vertical (faces are steep).
            if q.z - h > tolerance * 3.0 {
                return None;
            }
            let normal = jig.normal_cf(d, q.x, q.y);
            ((q.z - h) * normal.z < tolerance).then_some(SeatContact {
                point: Point3::new(q.x, q.y, h),
                normal,
                kind,
            })
        })
        .collect();
    let contacts = spread(&mut touching);
    let valid_from_depth = match depth {
        Some(d) => d,
        None => contacts
            .iter()
            .map(|c| c.point.z - jig.dome(c.point.x, c.point.y) + jig.dome_top)
            .fold(0.0, f64::max),
    };
    Seat {
        rotation: r,
        translation: t,
        com: Point3::from(r * part.com.coords + t),
        contacts,
        valid_from_depth,
        settled,
    }
}

impl Seat {
    /// Whether the part rests in the jig: some contact in the cavity, none beyond the ring
    /// (on the ring's plane, off the membrane).
    pub fn rests_in(&self, jig: &Jig) -> bool {
        self.contacts.iter().any(|c| c.kind == SurfaceKind::Cavity)
            && self
                .contacts
                .iter()
                .all(|c| c.point.x.hypot(c.point.y) < jig.ring_radius)
    }
}

/// Stiffness of the settling penalty: one sample carrying the part's whole weight sinks this
/// far into the surface, m.
const SETTLE_SINK: f64 = 0.02e-3;

/// Quasi-static settling from pose (`r`, `t`): the nearest pose at a local minimum of the
/// part's potential energy on the jammed surface, without friction.
///
/// Why: the seat of a fixed rotation only touches the surface; it need not be at rest. A part
/// balanced on one point, or a roller on a slope, passes a friction-cone test yet tips or rolls
/// away once dropped. A local minimum of the energy is stable for any friction, rolling
/// included. The surface is a penalty on the samples' penetration pᵢ along the normal: the
/// energy U = z_com + Σ pᵢ² / (2 s), in units of the weight with s = `SETTLE_SINK`, is
/// minimised by Levenberg–Marquardt over the six rigid-body motions about the COM, each step at
/// most 1 mm, until a step it takes is shorter than [`SETTLE_TOLERANCE`].
///
/// `pts` are some of `part`'s samples (the fine ones, or the dense ones near the surface).
///
/// None once the part has slid out of the cavity's reach: every sample of it (its
/// `Seatable::outline`) farther from the axis than any point of the cavity
/// ([`Jig::cavity_bound`]). No seat there touches the cavity, so none rests in the jig, and the
/// part, off the cavity on the dome's downward slope, would not come back: the settle need not
/// follow it off the jig (where a frictionless part creeps on the ring's plane for the rest of
/// its iterations).
pub fn settle(
    jig: &Jig,
    d: f64,
    pts: &[Point3<f64>],
    part: &Seatable,
    r: &UnitQuaternion<f64>,
    t: &Vector3<f64>,
) -> Option<(UnitQuaternion<f64>, Vector3<f64>)> {
    let com = &part.com;
    let mut energy = Energy::new(jig, d, pts, com);
    let rho = energy.rho;
    let bound = jig.cavity_bound(d);
    // Every sample beyond the bound: the COM's distance settles it either way when the part
    // is wholly out or wholly in; in between, its spheres.
    let beyond = |r: &UnitQuaternion<f64>, t: &Vector3<f64>| {
        let c = r * com.coords + t;
        let reach = c.x.hypot(c.y);
        reach - part.extent > bound
            || (reach + part.extent > bound
                && part.outline().all(|(o, radius)| {
                    let q = r * o + t;
                    q.x.hypot(q.y) - radius > bound
                }))
    };
    let (mut r, mut t) = (*r, *t);
    let (mut u0, mut g, mut h) = energy.eval(&r, &t);
    let mut damping = 1.0;
    for _ in 0..400 {
        let mut accepted = false;
        while damping < 1e12 {
            let a = h + nalgebra::Matrix6::identity() * damping;
            let Some(mut step) = a.cholesky().map(|c| -c.solve(&g)) else {
                damping *= 10.0;
                continue;
            };
            let len = step.norm();
            if len > 1e-3 {
                step *= 1e-3 / len;
            }
            let c = r * com.coords + t;
            let w = Vector3::new(step[3], step[4], step[5]) / rho;
            let r1 = UnitQuaternion::from_scaled_axis(w) * r;
            let t1 = c + Vector3::new(step[0], step[1], step[2]) - r1 * com.coords;
            // A trial's gradient and Hessian are the next iteration's when it is accepted.
            let (u1, g1, h1) = energy.eval(&r1, &t1);
            if u1 < u0 {
                (r, t, u0, g, h, accepted) = (r1, t1, u1, g1, h1, true);
                damping = (damping * 0.3).max(1e-6);
                if step.norm() < SETTLE_TOLERANCE {
                    return Some((r, t));
                }
                if beyond(&r, &t) {
                    return None;
                }
                break;
            }
            damping *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    Some((r, t))
}

/// The settle has converged when a step it took was shorter than this, m (translation and
/// rotation at `rho`). Why so small, when the crawl down to it is a third of the seats' time:
/// ending it sooner moves seats along their flat directions (a roller's roll), and the plans
/// with them. Ending at 0.1 µm, or also at a refused step that short, sped the seats up 40 %
/// but seated the o2ac shaft where 11 of 20 drops rolled away (20 of 20 land from this one).
const SETTLE_TOLERANCE: f64 = 1e-8;

/// How far the part may move from where [`Energy`]'s active set was taken before it is taken
/// again, m.
const ACTIVE_BUDGET: f64 = 1.5e-3;

/// The settle's energy U = z_com + Σ κ pᵢ² / 2 over the samples `pts`, with its gradient and
/// Gauss–Newton Hessian in the six motions about the COM (rotations scaled by `rho`, so all six
/// are in metres).
///
/// Only the samples that can touch are looked up: where the active set was taken (the
/// reference pose), every sample farther above the surface than `(1 + slope)·ACTIVE_BUDGET`
/// stays clear of it for any pose whose points have moved at most `ACTIVE_BUDGET` (the
/// surface's slope bounds how much its height changes under a moving point; the COM's move
/// plus the turn's chord at `rho` bounds how far any point moves). Beyond that the set is
/// taken again. Within the budget a sample is not even placed while its gap at the reference
/// exceeds `(1 + slope)` times how far the points have moved since: most evaluations of a
/// settle are steps of micrometres, and most of the active set cannot have touched. The sums
/// run over the samples in their order either way, and a sample that does not touch adds
/// nothing, so U and its derivatives are bit for bit those of the full sum.
struct Energy<'a> {
    jig: &'a Jig,
    d: f64,
    pts: &'a [Point3<f64>],
    com: Point3<f64>,
    /// The largest distance of a sample from the COM (at least 1 mm), m.
    rho: f64,
    kappa: f64,
    /// The surface's bound at `d` ([`Jig::surface_cf_bound`]).
    top: f64,
    /// The gap beyond which a sample is not in the active set, m.
    band: f64,
    /// The reference pose: rotation and COM; None before the first evaluation.
    reference: Option<(UnitQuaternion<f64>, Vector3<f64>)>,
    /// Indices of the samples that may touch while the pose stays within the budget ...
    active: Vec<u32>,
    /// ... and their vertical gaps to the surface at the reference (a lower bound, over the
    /// surface's bound), m.
    gaps: Vec<f64>,
    /// `1 + slope` of the surface: a point moved by δ changes its gap by at most this times δ.
    reach: f64,
    /// The samples' bounding spheres in runs ([`runs`]): a run clear of the band is skipped
    /// whole when the set is taken.
    runs: Vec<Sphere>,
}

type Derivatives = (f64, nalgebra::Vector6<f64>, nalgebra::Matrix6<f64>);

impl<'a> Energy<'a> {
    fn new(jig: &'a Jig, d: f64, pts: &'a [Point3<f64>], com: &Point3<f64>) -> Self {
        Self {
            jig,
            d,
            pts,
            com: *com,
            rho: pts.iter().map(|p| (p - com).norm()).fold(1e-3, f64::max),
            kappa: 1.0 / SETTLE_SINK,
            top: jig.surface_cf_bound(d),
            band: (1.0 + jig.surface_slope()) * ACTIVE_BUDGET + 1e-9,
            reference: None,
            active: Vec::with_capacity(pts.len()),
            gaps: Vec::with_capacity(pts.len()),
            reach: 1.0 + jig.surface_slope(),
            runs: runs(pts),
        }
    }

    /// U, its gradient and its Hessian at the pose (`r`, `t`).
    fn eval(&mut self, r: &UnitQuaternion<f64>, t: &Vector3<f64>) -> Derivatives {
        let c = r * self.com.coords + t;
        // How far any sample may have moved since the reference.
        let moved = self.reference.map(|(r0, c0)| {
            let chord = 2.0 * (0.5 * r.angle_to(&r0)).sin() * self.rho;
            (c - c0).norm() + chord
        });
        let within = moved.filter(|m| *m <= ACTIVE_BUDGET);
        let mut out = (
            c.z,
            nalgebra::Vector6::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0),
            nalgebra::Matrix6::<f64>::zeros(),
        );
        if let Some(moved) = within {
            let closing = self.reach * moved + 1e-12;
            for (&i, &gap) in self.active.iter().zip(&self.gaps) {
                if gap > closing {
                    continue; // still clear of the surface: it adds nothing
                }
                let p = self.pts[i as usize];
                let q = r * p.coords + t;
                if q.z < self.top {
                    let h = self.jig.surface_cf(self.d, q.x, q.y).0;
                    self.add(&mut out, &q, &c, h);
                }
            }
        } else {
            self.active.clear();
            self.gaps.clear();
            self.reference = Some((*r, c));
            let samples = self.pts.chunks(RUN).zip(&self.runs).enumerate();
            let near = samples
                .filter(|(_, (_, sphere))| !run_clear(self.jig, self.d, sphere, r, t, self.band));
            let indexed = near.flat_map(|(k, (run, _))| (k * RUN..).zip(run));
            for (i, p) in indexed {
                let q = r * p.coords + t;
                // Above every point of the surface (the part's upper side): no lookup.
                if q.z >= self.top {
                    if q.z - self.top <= self.band {
                        self.active.push(i as u32);
                        self.gaps.push(q.z - self.top);
                    }
                    continue;
                }
                let h = self.jig.surface_cf(self.d, q.x, q.y).0;
                if q.z - h <= self.band {
                    self.active.push(i as u32);
                    self.gaps.push(q.z - h);
                }
                self.add(&mut out, &q, &c, h);
            }
        }
        let hess = &mut out.2;
        for b in 0..6 {
            for a in b + 1..6 {
                hess[(a, b)] = hess[(b, a)];
            }
        }
        out
    }

    /// Adds the penalty of the sample at `q` (C_f) over the surface's height `h` there.
    #[inline]
    fn add(&self, (u, g, hess): &mut Derivatives, q: &Vector3<f64>, c: &Vector3<f64>, h: f64) {
        let gap = q.z - h;
        if gap >= 0.0 {
            return;
        }
        let n = self.jig.normal_cf(self.d, q.x, q.y);
        let pen = -gap * n.z;
        *u += 0.5 * self.kappa * pen * pen;
        let arm = (q - c).cross(&n) / self.rho;
        let j = nalgebra::Vector6::new(n.x, n.y, n.z, arm.x, arm.y, arm.z);
        *g -= j * (self.kappa * pen);
        // The upper triangle only (eval mirrors it): j_a·j_b is j_b·j_a, bit for bit.
        for b in 0..6 {
            for a in 0..=b {
                hess[(a, b)] += j[a] * j[b] * self.kappa;
            }
        }
    }
}

/// How far the COM may end from the seat's for the part to count as back in it, m.
const RETURN_TOLERANCE: f64 = 1e-3;

/// Whether `seat` sits at the bottom of a well at least `tilt` (rad) wide: tilted by `tilt`
/// about each of six horizontal axes through its COM, lifted clear and settled again
/// ([`settle`], frictionless), the part comes back (its COM within 1 mm of the seat's).
///
/// Why: a drop never releases the part exactly at its DDP. A seat that is an energy minimum but
/// a shallow one, a tall part standing in the cavity, tips out under the grasp's few degrees.
pub fn returns_after_tilt(
    jig: &Jig,
    depth: Option<f64>,
    part: &Seatable,
    seat: &Seat,
    tilt: f64,
) -> bool {
    let d = depth.unwrap_or(f64::INFINITY);
    let top = jig.surface_cf_bound(d);
    (0..6).all(|k| {
        let th = std::f64::consts::TAU * k as f64 / 6.0;
        let axis = Unit::new_normalize(Vector3::new(th.cos(), th.sin(), 0.0));
        let r = UnitQuaternion::from_axis_angle(&axis, tilt) * seat.rotation;
        let mut t = seat.com.coords - r * part.com.coords;
        let lift = part
            .fine
            .iter()
            .map(|p| {
                let q = r * p.coords + t;
                // Above the whole surface: it lifts nothing (no lookup).
                if q.z >= top {
                    0.0
                } else {
                    jig.surface_cf(d, q.x, q.y).0 - q.z
                }
            })
            .fold(0.0, f64::max);
        t.z += lift;
        settle(jig, d, &part.fine, part, &r, &t).is_some_and(|(r, t)| {
            (r * part.com.coords + t - seat.com.coords).norm() < RETURN_TOLERANCE
        })
    })
}

/// The lowest position against the three stamp faces (moved out by the fillet).
fn face_seat(jig: &Jig, pts: &[Vector3<f64>]) -> Vector3<f64> {
    let s = &jig.stamp;
    let n = Matrix3::from_rows(&[
        s.normals[0].transpose(),
        s.normals[1].transpose(),
        s.normals[2].transpose(),
    ]);
    let b = Vector3::from_fn(|k, _| {
        let nk = s.normals[k];
        let lowest = pts.iter().map(|p| nk.dot(p)).fold(f64::INFINITY, f64::min);
        s.fillet * (nk.z - 1.0) - lowest
    });
    n.try_inverse().map(|inv| inv * b).unwrap_or_default()
}

/// Groups contacts by normal (15°) and keeps the farthest-spread points of each group.
fn spread(all: &mut [SeatContact]) -> Vec<SeatContact> {
    let mut groups: Vec<Vec<SeatContact>> = Vec::new();
    for c in all.iter() {
        match groups
            .iter_mut()
            .find(|g| g[0].normal.dot(&c.normal) > 15f64.to_radians().cos())
        {
            Some(g) => g.push(*c),
            None => groups.push(vec![*c]),
        }
    }
    // The largest patches first, up to four points each.
    groups.sort_by_key(|g| std::cmp::Reverse(g.len()));
    let per = 4;
    let mut out = Vec::new();
    for g in &groups {
        // Farthest-point sampling from the group's centroid outward.
        let centroid = g.iter().map(|c| c.point.coords).sum::<Vector3<f64>>() / g.len() as f64;
        let mut picked: Vec<SeatContact> = Vec::new();
        while picked.len() < per.min(g.len()) {
            let next = g
                .iter()
                .max_by(|a, b| {
                    let da = far(a, &picked, &centroid);
                    let db = far(b, &picked, &centroid);
                    da.total_cmp(&db)
                })
                .copied();
            match next {
                Some(c) if far(&c, &picked, &centroid) > 1e-4 || picked.is_empty() => {
                    picked.push(c)
                }
                _ => break,
            }
        }
        out.extend(picked);
    }
    out.truncate(MAX_CONTACTS);
    out
}

fn far(c: &SeatContact, picked: &[SeatContact], centroid: &Vector3<f64>) -> f64 {
    if picked.is_empty() {
        (c.point.coords - centroid).norm()
    } else {
        picked
            .iter()
            .map(|p| (p.point - c.point).norm())
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::config::CellConfig;

    fn cube_part(s: f64) -> Seatable {
        let mut m = Mesh::cube(s);
        m.translate(Vector3::new(-s / 2.0, -s / 2.0, -s / 2.0));
        Seatable::new(&m, Point3::origin(), 1e-3, 0.3e-3, SurfaceSampling::Mesh)
    }

    /// A jig with a 0.5 mm fillet, a 20 mm cube and the rotation that lays the cube's axes
    /// onto the stamp's face normals: its three lower faces on the cavity's faces (its outward
    /// normals −eᵢ against the faces' nᵢ).
    fn cube_in_corner() -> (Jig, Seatable, UnitQuaternion<f64>) {
        let mut cell = CellConfig::default();
        cell.stamp.fillet_radius_mm = 0.5;
        let jig = Jig::from_config(&cell, 0.5e-3);
        let n = jig.stamp.normals;
        let mut m = nalgebra::Matrix3::from_columns(&[n[0], n[1], n[2]]);
        if m.determinant() < 0.0 {
            m = nalgebra::Matrix3::from_columns(&[n[0], n[2], n[1]]);
        }
        (jig, cube_part(0.02), UnitQuaternion::from_matrix(&m))
    }

    #[test]
    fn cube_seats_in_the_cube_corner_with_three_face_contacts() {
        let (jig, part, best) = cube_in_corner();
        let seat = seat(&jig, None, &best, &part, None);
        // The COM sits on the axis, half a diagonal above the (sharp) corner.
        assert!(seat.com.x.hypot(seat.com.y) < 0.3e-3, "{:?}", seat.com);
        let kinds: Vec<_> = seat.contacts.iter().map(|c| c.kind).collect();
        assert!(kinds.iter().all(|k| *k == SurfaceKind::Cavity));
        let normals: Vec<Vector3<f64>> = jig.stamp.normals.to_vec();
        for n in normals {
            assert!(
                seat.contacts.iter().any(|c| c.normal.dot(&n) > 0.99),
                "a contact on every face"
            );
        }
        assert!(seat.valid_from_depth > 0.0 && seat.valid_from_depth < 0.04);
    }

    #[test]
    fn a_part_that_slides_off_the_cavity_is_not_followed_off_the_jig() {
        let (jig, part, _) = cube_in_corner();
        let d = 0.006;
        let bound = jig.cavity_bound(d);
        let r = UnitQuaternion::identity();
        let at = |x: f64| {
            let rf = by_height(part.fine.iter().map(|p| r * p.coords).collect());
            Vector3::new(x, 0.0, lift_clear(&jig, d, &rf, x, 0.0))
        };
        // Flat on the dome, wholly beyond the cavity: it slides down the dome, off the jig.
        let outside = at(bound + part.extent + 2e-3);
        let settled = settle(&jig, d, &part.fine, &part, &r, &outside);
        assert_eq!(settled, None);
        // Over the cavity it stays: the settle ends with the part in reach of it.
        let (r1, t1) = settle(&jig, d, &part.fine, &part, &r, &at(0.0))
            .expect("a part over the cavity settles");
        let com = r1 * part.com.coords + t1;
        assert!(com.x.hypot(com.y) < bound + part.extent, "{com:?}");
    }

    #[test]
    fn a_tilted_cube_settles_into_the_corner() {
        let (jig, part, best) = cube_in_corner();
        // Tilted 15° about a horizontal axis: lowered without turning, it would rest on an
        // edge and a corner, above the corner seat.
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 15f64.to_radians());
        let start = tilt * best;
        let rf: Vec<Vector3<f64>> = part.fine.iter().map(|p| start * p.coords).collect();
        let t0 = face_seat(&jig, &rf);
        let lowered = rf
            .iter()
            .map(|p| jig.surface_cf(f64::INFINITY, p.x + t0.x, p.y + t0.y).0 - p.z - t0.z)
            .fold(f64::NEG_INFINITY, f64::max);
        let settled = seat(&jig, None, &start, &part, None);
        let upright = seat(&jig, None, &best, &part, None);
        assert!(
            settled.com.z < t0.z + lowered - 1e-3,
            "it turned and sank: {} vs {}",
            settled.com.z,
            t0.z + lowered
        );
        assert!(
            (settled.com - upright.com).norm() < 0.3e-3,
            "{:?}",
            settled.com
        );
        for n in jig.stamp.normals {
            assert!(
                settled.contacts.iter().any(|c| c.normal.dot(&n) > 0.99),
                "a contact on every face"
            );
        }
        assert!(settled.rotation.angle_to(&best) < 1f64.to_radians());
    }

    #[test]
    fn a_tall_box_returns_from_a_tilt_short_of_its_tipping_angle_only() {
        // Beyond the stamp's footprint its model is flat (capped at its height): a 10 × 10 ×
        // 40 mm box standing there tips over at atan(5 / 20) = 14.0°: back from 13°, not 15°.
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let mut m = Mesh::cube(1.0);
        for v in &mut m.vertices {
            *v = Point3::new(v.x * 0.01 - 0.005, v.y * 0.01 - 0.005, v.z * 0.04 - 0.02);
        }
        let part = Seatable::new(&m, Point3::origin(), 1e-3, 0.3e-3, SurfaceSampling::Mesh);
        let start = Vector3::new(-0.12, 0.0, 0.0);
        let upright = seat(&jig, None, &UnitQuaternion::identity(), &part, Some(start));
        assert!((upright.com.z - jig.stamp.height - 0.02).abs() < 0.1e-3);
        assert!(
            upright.rotation.angle() < 1e-4,
            "it stands: {:?}",
            upright.rotation
        );
        assert!(returns_after_tilt(
            &jig,
            None,
            &part,
            &upright,
            13f64.to_radians()
        ));
        assert!(!returns_after_tilt(
            &jig,
            None,
            &part,
            &upright,
            15f64.to_radians()
        ));
    }

    /// The energy over its active set is bit for bit the full sum, for poses within the
    /// budget of the reference and beyond it.
    #[test]
    fn the_active_set_energy_is_the_full_energy() {
        let (jig, part, best) = cube_in_corner();
        let seat = seat(&jig, None, &best, &part, None);
        let mut rng = softjig_shared::rng::Rng::new(5);
        for d in [f64::INFINITY, 0.012] {
            let mut energy = Energy::new(&jig, d, &part.fine, &part.com);
            let mut pose = (seat.rotation, seat.translation);
            let mut reused = 0;
            for _ in 0..200 {
                let turn = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 2e-3;
                let shift = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.3e-3;
                pose = (
                    UnitQuaternion::from_scaled_axis(turn) * pose.0,
                    pose.1 + shift,
                );
                let before = energy.active.len();
                let fast = energy.eval(&pose.0, &pose.1);
                reused += usize::from(energy.active.len() == before);
                let full = Energy::new(&jig, d, &part.fine, &part.com).eval(&pose.0, &pose.1);
                assert_eq!(fast, full);
            }
            assert!(reused > 50, "the active set was reused {reused} times");
            assert!(energy.active.len() < part.fine.len());
        }
    }

    #[test]
    fn flat_plate_on_a_shallow_cavity_rests_on_the_membrane() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let mut plate = Mesh::cube(1.0);
        for v in &mut plate.vertices {
            *v = Point3::new(v.x * 0.06 - 0.03, v.y * 0.06 - 0.03, v.z * 0.004 - 0.002);
        }
        let part = Seatable::new(
            &plate,
            Point3::origin(),
            2e-3,
            0.5e-3,
            SurfaceSampling::Mesh,
        );
        let pts = part.fine.clone();
        let s = seat(&jig, Some(0.005), &UnitQuaternion::identity(), &part, None);
        assert!(s.contacts.iter().any(|c| c.kind == SurfaceKind::Membrane));
        // It rests on the dome's top, 5 mm above the apex: no penetration anywhere.
        for p in &pts {
            let q = p.coords + s.translation;
            assert!(q.z >= jig.surface_cf(0.005, q.x, q.y).0 - 1e-9);
        }
    }

    #[test]
    fn the_bounded_lift_is_the_brute_force_one_and_the_bound_holds() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let mut rng = softjig_shared::rng::Rng::new(3);
        for d in [0.008, 0.02, f64::INFINITY] {
            let top = jig.surface_cf_bound(d);
            let pts: Vec<Vector3<f64>> = (0..400)
                .map(|_| {
                    Vector3::new(
                        0.05 * (rng.uniform() - 0.5),
                        0.05 * (rng.uniform() - 0.5),
                        0.06 * rng.uniform() - 0.01,
                    )
                })
                .collect();
            for (tx, ty) in [(0.0, 0.0), (0.004, -0.002), (0.03, 0.01)] {
                let brute = pts
                    .iter()
                    .map(|p| jig.surface_cf(d, p.x + tx, p.y + ty).0 - p.z)
                    .fold(f64::NEG_INFINITY, f64::max);
                assert_eq!(lift_clear(&jig, d, &by_height(pts.clone()), tx, ty), brute);
                for p in &pts {
                    assert!(jig.surface_cf(d, p.x + tx, p.y + ty).0 <= top);
                }
            }
        }
    }
}
