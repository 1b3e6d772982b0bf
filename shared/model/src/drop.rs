//! The drop: the part falls from its release pose onto the jammed membrane and settles. One
//! model for the planner's drop check and the twin's drops (simcell), so
//! that what the planner trusts is what the twin does, up to the twin's surface noise,
//! springback and grasp uncertainty.
//!
//! **Model.** The part is a rigid body (the planner's mass, COM and inertia about the COM); its
//! surface is sampled into patches of about [`SAMPLE_SPACING_M`] ([`PartSurface`]). The jig is
//! the jammed height field. The 1 mm silicone membrane over the jammed 1 mm beads is a Winkler
//! layer: a patch of area `a` pushed `δ` into it along the surface normal feels
//! `a·k·δ·(1 + c·δ̇)` (Hunt–Crossley: damping grows with the indentation, so the force is
//! continuous at touch-down and never pulls). `k` = `twin.membrane_stiffness_kpa_per_mm`, E/t of
//! the membrane (Dragon Skin FX-Pro, Shore 2A: about 60 kPa per mm of a 1 mm sheet); `c` =
//! 8(1 − e)/(5e·v) (Flores et al. 2011) from the restitution `e` = `twin.restitution` at v = 1 m/s,
//! the speed of a drop from 2·D. Friction is Coulomb with μ = `jig.membrane_friction` (1.97),
//! through a tangential spring per patch (Cundall–Strack: it sticks up to μ·F_n, then slides),
//! so a part held by friction on a face stays put instead of creeping. Gravity −z; semi-implicit
//! Euler on the momentum and the angular momentum, step `twin.physics_step_ms`. The part has
//! settled when its speed stays below 2 mm/s and 0.02 rad/s for 0.2 s (or after 4 s).
//! **What-if remedies** (the paper's Discussion): `lubricated` lowers μ to 0.4; `vibration`
//! shakes the jig (±`twin.vibration_m_s2`, 3 m/s², at 40 Hz in a random direction) for the first
//! 1.5 s after impact; `vibration-recovery` shakes it the same way, but only once a part has come
//! to rest outside its seat ([`shake_from_rest`], the paper's use).
//!
//! Why not an impulse-based engine: a part landing on its seat touches two or three faces at
//! once; an impulse solver stops all those contacts in one step and its answer to that
//! ill-posed rigid impact was a spin of 10–15 rad/s, which threw 7 of the 10 parts out of their
//! cavity even when dropped from 1 mm (rapier3d, with every tolerance and iteration count tried).
//! The membrane's compliance spreads the impact over a few milliseconds, as it does in the cell.
//! A single drop's outcome is chaotic in the step (0.2 and 0.4 ms can end in and out of the
//! seat); drops of the seats were alike from 0.05 to 0.5 ms.
//!
//! **Limits.** The layer does not bottom out (indentations beyond its 1 mm thickness are as soft
//! as within; they reach ~1 mm only at the impact's peak); no bead flow, no permanent nest; the
//! damping is viscous, so a slowly rocking disc sees little rolling resistance (a real membrane's
//! hysteresis gives more); the normal is the height field's, so undercuts cannot be touched;
//! patches are merged samples, so a convex edge is rounded by up to half the spacing.

use crate::jig::Grid;
use crate::part::Part;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use softjig_shared::config::SurfaceSampling;
use softjig_shared::rng::Rng;
use std::collections::HashMap;

/// The paper's remedies, as what-if options of the twin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WhatIf {
    /// As built.
    #[default]
    None,
    /// A lubricated membrane: μ = 0.4.
    Lubricated,
    /// The jig vibrated after impact.
    Vibration,
    /// The jig vibrated as a recovery, as the paper used it: a part that came to rest outside
    /// its seat (stuck midway on the slope, or on the rim) is shaken from where it rests
    /// ([`shake_from_rest`]). The drop itself is as built.
    VibrationRecovery,
}

impl WhatIf {
    /// As the command line and the campaign's JSON name it.
    pub fn label(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Lubricated => "lubricated",
            Self::Vibration => "vibration",
            Self::VibrationRecovery => "vibration-recovery",
        }
    }
}

/// Drop parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropParams {
    /// Friction coefficient.
    pub friction: f64,
    /// Restitution at a 1 m/s impact.
    pub restitution: f64,
    /// Winkler stiffness of the membrane, Pa per m of indentation.
    pub stiffness_pa_per_m: f64,
    /// Time step, s.
    pub dt: f64,
    /// The remedy tried.
    pub what_if: WhatIf,
    /// Stop early, unsettled, once the COM has moved this far sideways from the release, m
    /// (the drop check: the part has missed its seat); infinite for the twin.
    pub give_up_m: f64,
    /// The vibration what-ifs' shake: its peak acceleration, m/s² (`twin.vibration_m_s2`).
    pub shake_m_s2: f64,
}

impl DropParams {
    /// The twin's drop, from the cell's `[jig]` and `[twin]`.
    pub fn from_config(cell: &softjig_shared::config::CellConfig, what_if: WhatIf) -> Self {
        Self {
            friction: cell.jig.membrane_friction,
            restitution: cell.twin.restitution,
            stiffness_pa_per_m: cell.twin.membrane_stiffness_kpa_per_mm * 1e6,
            dt: cell.twin.physics_step_ms * 1e-3,
            what_if,
            give_up_m: f64::INFINITY,
            shake_m_s2: cell.twin.vibration_m_s2,
        }
    }

    /// The Hunt–Crossley damping `c` for the restitution (Flores et al.'s closed form), s/m.
    /// Flores' form approximates the law's own restitution at 1 m/s: for `c` the exact one is
    /// 0.069 at e = 0.1 and 0.47 at e = 0.5 (docs/twin.md, `tests/drop_physics.rs`).
    pub fn damping(&self) -> f64 {
        let e = self.restitution.clamp(0.01, 1.0);
        8.0 * (1.0 - e) / (5.0 * e)
    }
}

/// Where and how the part came to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropResult {
    /// The part frame's final pose in the jig frame.
    pub pose: Isometry3<f64>,
    /// Simulated time until rest, s.
    pub time_s: f64,
    /// False when it still moved after the time limit.
    pub settled: bool,
}

/// How much energy a drop may seem to gain off the membrane before it is an error, as a height
/// of the COM, m: rounding and the rotation update stay far below it (`tests/drop_physics.rs`
/// finds under 10 µm); an unstable step gains tens of mm.
const ENERGY_SLACK_M: f64 = 1e-3;

/// Largest spacing of the surface patches, m.
pub const SAMPLE_SPACING_M: f64 = 1.5e-3;

/// One patch of the part's surface.
#[derive(Debug, Clone, Copy)]
struct Patch {
    /// Position relative to the COM, part frame, m.
    p: Vector3<f64>,
    /// Area, m².
    area: f64,
}

/// Patches per cluster, at most: a cluster whose bounding sphere clears the surface under it
/// skips its patches' lookups.
const CLUSTER: usize = 16;

/// A run of nearby patches, `patches[start..end]`, and the sphere that holds them.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    start: usize,
    end: usize,
    /// The sphere's centre relative to the COM, part frame, m.
    centre: Vector3<f64>,
    /// Its radius, m.
    radius: f64,
}

/// The part's surface as contact patches, built once per part (~10 ms).
#[derive(Debug, Clone)]
pub struct PartSurface {
    /// In cluster order: each cluster is a contiguous run.
    patches: Vec<Patch>,
    clusters: Vec<Cluster>,
    /// Largest distance of a patch from the COM, m.
    radius: f64,
}

impl PartSurface {
    /// Samples `part`'s surface as the planner's `mesh` sampling does ([`Self::sampled`]).
    pub fn new(part: &Part) -> Result<Self, String> {
        Self::sampled(part, SurfaceSampling::Mesh)
    }

    /// Samples `part`'s surface.
    ///
    /// `Mesh`: area-weighted random points (seeded, so the same part gets the same patches),
    /// merged per cube of side [`SAMPLE_SPACING_M`]; a patch is the mean of a cube's points and
    /// carries their share of the area. Statistically independent of the triangulation, but
    /// the points themselves depend on it.
    ///
    /// `Shape`: the points of its faces a third of the spacing apart, scattered in their
    /// cells ([`crate::sampling::scattered_points`]: about nine per spacing², as irregular as
    /// random points but the same for any triangulation of the surface), merged per cube of
    /// three cells. (Points half a spacing apart, in cubes that did not nest their cells, let
    /// a block held by friction on an incline creep 0.6 mm or slide away.)
    pub fn sampled(part: &Part, sampling: SurfaceSampling) -> Result<Self, String> {
        let total: f64 = (0..part.mesh.triangles.len())
            .map(|t| 0.5 * part.mesh.scaled_normal(t).norm())
            .sum();
        if !total.is_finite() || total <= 0.0 {
            return Err(format!("part {}: no surface area", part.id));
        }
        let mut patches = match sampling {
            SurfaceSampling::Mesh => random_patches(part, total),
            SurfaceSampling::Shape => shape_patches(part, total)?,
        };
        let radius = patches.iter().map(|q| q.p.norm()).fold(0.0, f64::max);
        let mut clusters = Vec::new();
        split(&mut patches, 0, &mut clusters, sampling);
        Ok(Self {
            patches,
            clusters,
            radius,
        })
    }

    /// Number of surface patches.
    pub fn len(&self) -> usize {
        self.patches.len()
    }

    /// True when there is no patch (never, for a built part).
    pub fn is_empty(&self) -> bool {
        self.patches.is_empty()
    }
}

/// The `mesh` sampling's patches ([`PartSurface::sampled`]); `total` is the surface's area.
fn random_patches(part: &Part, total: f64) -> Vec<Patch> {
    let tris: Vec<[Vector3<f64>; 3]> = part
        .mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| part.mesh.vertices[i as usize].coords))
        .collect();
    let areas: Vec<f64> = tris
        .iter()
        .map(|[a, b, c]| 0.5 * (b - a).cross(&(c - a)).norm())
        .collect();
    let s = SAMPLE_SPACING_M;
    let n_raw = ((8.0 * total / (s * s)).ceil() as usize).max(64);
    let mut cells: HashMap<[i64; 3], (Vector3<f64>, usize)> = HashMap::new();
    let mut rng = Rng::new(0x5047_4348);
    let mut cum = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a;
        cum.push(acc);
    }
    for _ in 0..n_raw {
        let pick = rng.uniform() * total;
        let t = cum.partition_point(|&c| c < pick).min(tris.len() - 1);
        let [a, b, c] = tris[t];
        let (mut u, mut v) = (rng.uniform(), rng.uniform());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let p = a + (b - a) * u + (c - a) * v;
        let key = [0, 1, 2].map(|i| (p[i] / s).floor() as i64);
        let e = cells.entry(key).or_insert((Vector3::zeros(), 0));
        e.0 += p;
        e.1 += 1;
    }
    let per_point = total / n_raw as f64;
    let mut keys: Vec<_> = cells.keys().copied().collect();
    keys.sort_unstable(); // a stable order: same part, same simulation
    let patches: Vec<Patch> = keys
        .iter()
        .map(|k| {
            let (sum, n) = cells[k];
            Patch {
                p: sum / n as f64 - part.com.coords,
                area: per_point * n as f64,
            }
        })
        .collect();
    patches
}

/// The `shape` sampling's patches ([`PartSurface::sampled`]).
fn shape_patches(part: &Part, total: f64) -> Result<Vec<Patch>, String> {
    let cell = SAMPLE_SPACING_M / 3.0;
    let mut points = crate::sampling::scattered_points(&part.mesh, cell, 0x5047_4348);
    points.retain(|q| q.normal.is_some());
    if points.is_empty() {
        return Err(format!("part {}: no face to sample", part.id));
    }
    let mut cubes: HashMap<[i64; 3], (Vector3<f64>, usize)> = HashMap::new();
    for q in &points {
        let key = crate::sampling::cell(&q.p, cell).map(|k| k.div_euclid(3));
        let e = cubes.entry(key).or_insert((Vector3::zeros(), 0));
        e.0 += q.p.coords;
        e.1 += 1;
    }
    let per_point = total / points.len() as f64;
    let mut keys: Vec<_> = cubes.keys().copied().collect();
    keys.sort_unstable();
    // Rounded as the points are ([`crate::sampling::round_nm`]): a drop is chaotic.
    use crate::sampling::{round_nm, round_sig9};
    Ok(keys
        .iter()
        .map(|k| {
            let (sum, n) = cubes[k];
            Patch {
                p: (sum / n as f64 - part.com.coords).map(round_nm),
                area: round_sig9(per_point * n as f64),
            }
        })
        .collect())
}

/// Orders `patches` (the run from `offset` of the whole) into clusters of at most [`CLUSTER`]
/// by halving the run at the median of its box's longest side, and records them.
fn split(patches: &mut [Patch], offset: usize, out: &mut Vec<Cluster>, sampling: SurfaceSampling) {
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for q in patches.iter() {
        lo = lo.inf(&q.p);
        hi = hi.sup(&q.p);
    }
    if patches.len() <= CLUSTER {
        let centre = (lo + hi) / 2.0;
        let radius = patches
            .iter()
            .map(|q| (q.p - centre).norm())
            .fold(0.0, f64::max);
        out.push(Cluster {
            start: offset,
            end: offset + patches.len(),
            centre,
            radius,
        });
        return;
    }
    let axis = (hi - lo).imax();
    let mid = patches.len() / 2;
    match sampling {
        SurfaceSampling::Mesh => {
            patches.select_nth_unstable_by(mid, |a, b| a.p[axis].total_cmp(&b.p[axis]))
        }
        // Ordered along the axis, then the others, each to 1 nm: rounding (a surface
        // triangulated otherwise) does not reorder the patches.
        SurfaceSampling::Shape => {
            let key = |q: &Patch| {
                [axis, (axis + 1) % 3, (axis + 2) % 3].map(|i| (q.p[i] * 1e9).round() as i64)
            };
            patches.select_nth_unstable_by_key(mid, key)
        }
    };
    let (a, b) = patches.split_at_mut(mid);
    split(a, offset, out, sampling);
    split(b, offset + mid, out, sampling);
}

/// The highest node of a height field's tiles of `TILE` × `TILE` cells: a bound of the
/// bilinear surface over any rectangle, read from the few tiles it overlaps.
#[derive(Debug)]
struct TileMax {
    /// Tiles per side.
    nt: usize,
    max: Vec<f64>,
}

/// Cells per tile side.
const TILE: usize = 4;

impl TileMax {
    fn new(grid: &Grid) -> Self {
        let cells = grid.n.saturating_sub(1).max(1);
        let nt = cells.div_ceil(TILE);
        let mut max = vec![f64::NEG_INFINITY; nt * nt];
        for i in 0..grid.n {
            for j in 0..grid.n {
                let z = grid.z[i * grid.n + j];
                // A node bounds every cell it is a corner of, so every tile of those cells.
                for ti in tiles_of_node(i, cells) {
                    for tj in tiles_of_node(j, cells) {
                        let m = &mut max[ti * nt + tj];
                        *m = m.max(z);
                    }
                }
            }
        }
        Self { nt, max }
    }

    /// The highest the surface gets over [x0, x1] × [y0, y1] (clamped to the grid, as
    /// [`Grid::at`] is).
    fn over(&self, grid: &Grid, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let tile = |v: f64| {
            let f = ((v + grid.half) / grid.step).clamp(0.0, (grid.n - 1) as f64);
            ((f as usize).min(grid.n.saturating_sub(2)) / TILE).min(self.nt - 1)
        };
        let (j0, j1, i0, i1) = (tile(x0), tile(x1), tile(y0), tile(y1));
        let mut m = f64::NEG_INFINITY;
        for i in i0..=i1 {
            for j in j0..=j1 {
                m = m.max(self.max[i * self.nt + j]);
            }
        }
        m
    }
}

/// How far a cluster's centre may move sideways, m, before its [`Clearance`] is taken again.
const CLEARANCE_SLACK_M: f64 = 1e-3;

/// Steps before a cluster whose widened window was not clear tries one again.
const CLEARANCE_RETRY: u32 = 16;

/// A cluster's standing proof that it is clear of the surface, so that most steps of a fall or
/// of a part at rest skip its [`TileMax::over`]: the highest the surface gets over the
/// cluster's window widened by [`CLEARANCE_SLACK_M`] around where its centre was. While the
/// centre stays within the slack its window lies inside the widened one (the tiles a window
/// overlaps grow with it), so a cluster lower point above `max` is above everything its own
/// window reads: the exact test would say clear, and the drop's steps are the same bits.
#[derive(Debug, Clone, Copy)]
struct Clearance {
    x: f64,
    y: f64,
    max: f64,
    /// The step from which a widened window is tried again (after one that was not clear).
    retry: u32,
}

impl Clearance {
    /// No proof.
    const NONE: Self = Self {
        x: f64::NAN,
        y: f64::NAN,
        max: f64::INFINITY,
        retry: 0,
    };

    /// Whether the cluster centred at (`x`, `y`) with its lowest point at `low` is proven
    /// clear.
    #[inline]
    fn holds(&self, x: f64, y: f64, low: f64) -> bool {
        low > self.max
            && (x - self.x).abs() <= CLEARANCE_SLACK_M
            && (y - self.y).abs() <= CLEARANCE_SLACK_M
    }

    /// `low > tiles.over(window)` for the cluster centred at `c` (x, y) with a window `w` either
    /// way of it, at drop step `step`: from the proof while it holds, else from a new one over
    /// the widened window, else (not clear there, nor tried again for [`CLEARANCE_RETRY`]
    /// steps) from the window itself.
    #[inline]
    fn clear(
        &mut self,
        tiles: &TileMax,
        grid: &Grid,
        c: (f64, f64),
        w: f64,
        low: f64,
        step: u32,
    ) -> bool {
        let (x, y) = c;
        if self.holds(x, y, low) {
            return true;
        }
        if step >= self.retry {
            let wide = w + CLEARANCE_SLACK_M + 1e-9;
            let max = tiles.over(grid, x - wide, x + wide, y - wide, y + wide);
            if low > max {
                *self = Self {
                    x,
                    y,
                    max,
                    retry: 0,
                };
                return true;
            }
            *self = Self {
                retry: step + CLEARANCE_RETRY,
                ..Self::NONE
            };
        }
        low > tiles.over(grid, x - w, x + w, y - w, y + w)
    }
}

/// The tiles (along one side) of the cells node `i` is a corner of.
fn tiles_of_node(i: usize, cells: usize) -> impl Iterator<Item = usize> {
    let first = i.saturating_sub(1).min(cells - 1) / TILE;
    let last = i.min(cells - 1) / TILE;
    first..=last
}

/// `pose` with a release error: a position error of σ = `sigma_m` along each axis and a turn
/// of σ = `sigma_rad` about a random axis (the grasp uncertainty at release).
pub fn perturbed(
    pose: &Isometry3<f64>,
    sigma_m: f64,
    sigma_rad: f64,
    rng: &mut Rng,
) -> Isometry3<f64> {
    let dp = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_m;
    let axis = Unit::new_normalize(Vector3::new(rng.normal(), rng.normal(), rng.normal()));
    let turn = UnitQuaternion::from_axis_angle(&axis, sigma_rad * rng.normal());
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dp),
        turn * pose.rotation,
    )
}

/// `pose` (the part's, any frame) after it slipped in closing fingers: a shift of σ =
/// `sigma_m` along each axis and a turn of σ = `sigma_rad` about a random axis through its COM
/// (the fingers push the part about, not about its frame's origin).
pub fn slipped(
    part: &Part,
    pose: &Isometry3<f64>,
    sigma_m: f64,
    sigma_rad: f64,
    rng: &mut Rng,
) -> Isometry3<f64> {
    let com = Translation3::from(part.com.coords);
    perturbed(&(pose * com), sigma_m, sigma_rad, rng) * com.inverse()
}

/// The rigid part's state: COM position, orientation, momentum, angular momentum.
#[derive(Debug, Clone, Copy)]
struct Body {
    x: Vector3<f64>,
    q: UnitQuaternion<f64>,
    p: Vector3<f64>,
    l: Vector3<f64>,
}

/// The height field's upward unit normal at (x, y) (central differences).
fn normal_at(grid: &Grid, x: f64, y: f64) -> Vector3<f64> {
    let e = 0.5 * grid.step;
    let hx = (grid.at(x + e, y) - grid.at(x - e, y)) / (2.0 * e);
    let hy = (grid.at(x, y + e) - grid.at(x, y - e)) / (2.0 * e);
    Vector3::new(-hx, -hy, 1.0).normalize()
}

/// The body after one step of a drop, for an observer of [`drop_part_observed`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropState {
    /// Simulated time, s.
    pub t: f64,
    /// The COM, jig frame, m.
    pub com: Vector3<f64>,
    /// The part frame's orientation in the jig frame.
    pub rotation: UnitQuaternion<f64>,
    /// The COM's velocity, m/s.
    pub velocity: Vector3<f64>,
    /// The angular velocity, jig frame, rad/s.
    pub angular_velocity: Vector3<f64>,
    /// Whether any patch was in the membrane during the step.
    pub touching: bool,
}

/// A flat table: the plane z = 0 as a height field `half` (m) either way of the origin, in
/// 2 mm cells (the drop's contact law on it is the membrane's).
pub fn table(half: f64) -> Grid {
    Grid::tabulate(half, 0.002, |_, _| 0.0)
}

/// Drops `part` (its patches `surface`, from [`PartSurface::new`]) at rest from `release` (part
/// frame → jig frame) onto the jammed height field `grid` (jig frame, m).
pub fn drop_part(
    grid: &Grid,
    part: &Part,
    surface: &PartSurface,
    release: &Isometry3<f64>,
    params: &DropParams,
    rng: &mut Rng,
) -> Result<DropResult, String> {
    drop_part_observed(grid, part, surface, release, params, rng, |_| {})
}

/// The paper's recovery step: the jig vibrated under a part at rest at `rest` (part frame →
/// jig frame) as [`WhatIf::Vibration`] shakes it after an impact (±`shake_m_s2` at 40 Hz in a
/// random direction, 1.5 s), and the part left to settle again. A part resting on the slope
/// is shaken loose wherever the shake's pseudo-force tips the friction cone; one held by more
/// margin than the shake stays (the paper: a part that stopped midway was recovered, one that
/// never engaged the cavity mostly not).
pub fn shake_from_rest(
    grid: &Grid,
    part: &Part,
    surface: &PartSurface,
    rest: &Isometry3<f64>,
    params: &DropParams,
    rng: &mut Rng,
) -> Result<DropResult, String> {
    let shaken = DropParams {
        what_if: WhatIf::Vibration,
        ..*params
    };
    drop_part(grid, part, surface, rest, &shaken, rng)
}

/// [`drop_part`], showing `observe` the body after every step: the physics checks
/// (`shared/model/tests/drop_physics.rs`) follow a slide, a roll or a rebound with it. The
/// steps are the same as without an observer.
pub fn drop_part_observed(
    grid: &Grid,
    part: &Part,
    surface: &PartSurface,
    release: &Isometry3<f64>,
    params: &DropParams,
    rng: &mut Rng,
    mut observe: impl FnMut(&DropState),
) -> Result<DropResult, String> {
    drop_part_while(grid, part, surface, release, params, rng, |s| {
        observe(s);
        true
    })
}

/// [`drop_part_observed`] with an observer that may end the drop: the drop stops, not
/// settled, after the first step `go_on` refuses. Why: the planner's drop check runs drops
/// ahead of knowing it needs them, and stops those it turns out not to.
pub fn drop_part_while(
    grid: &Grid,
    part: &Part,
    surface: &PartSurface,
    release: &Isometry3<f64>,
    params: &DropParams,
    rng: &mut Rng,
    mut go_on: impl FnMut(&DropState) -> bool,
) -> Result<DropResult, String> {
    let friction = match params.what_if {
        WhatIf::Lubricated => 0.4,
        _ => params.friction,
    };
    let m = part.mass_kg;
    if !m.is_finite() || m <= 0.0 {
        return Err(format!("part {}: mass {m} kg", part.id));
    }
    let i_inv_body = part
        .inertia
        .try_inverse()
        .ok_or_else(|| format!("part {}: singular inertia", part.id))?;
    let (k, c, dt) = (params.stiffness_pa_per_m, params.damping(), params.dt);
    let shake_dir = Vector3::new(rng.normal(), rng.normal(), 0.5 * rng.normal()).normalize();
    let phase = rng.uniform() * std::f64::consts::TAU;
    let shake = |since: f64| -> Option<Vector3<f64>> {
        (params.what_if == WhatIf::Vibration && since < 1.5).then(|| {
            let wave = (std::f64::consts::TAU * 40.0 * since + phase).sin();
            shake_dir * (params.shake_m_s2 * wave)
        })
    };
    let start = (release * part.com).coords;
    let mut b = Body {
        x: start,
        q: release.rotation,
        p: Vector3::zeros(),
        l: Vector3::zeros(),
    };
    // The tangential spring of each patch (its stick displacement), reset when it lifts off.
    let mut stick = vec![Vector3::<f64>::zeros(); surface.patches.len()];
    // Whether a cluster's springs may be other than zero.
    let mut sticky = vec![false; surface.clusters.len()];
    let tiles = TileMax::new(grid);
    let mut certs = vec![Clearance::NONE; surface.clusters.len()];
    let mut step = 0u32;
    let weight = Vector3::new(0.0, 0.0, -9.81 * m);
    let top = grid.z.iter().copied().fold(f64::MIN, f64::max);
    let max_time = 4.0;
    let released = m * 9.81 * start.z;
    let (mut t, mut calm, mut impact) = (0.0, 0.0, None::<f64>);
    let mut settled = false;
    while t < max_time {
        let r = b.q.to_rotation_matrix();
        let i_inv: Matrix3<f64> = r * i_inv_body * r.transpose();
        let v = b.p / m;
        let w = i_inv * b.l;
        let mut f = weight;
        if let Some(a) = impact.and_then(|t0| shake(t - t0)) {
            f -= a * m; // the jig's acceleration, as a pseudo-force in its frame
        }
        let mut tau = Vector3::zeros();
        let mut touching = false;
        if b.x.z - surface.radius < top {
            let rz = r.matrix().row(2).transpose();
            let clusters = surface.clusters.iter().zip(sticky.iter_mut());
            for ((cl, sticky), cert) in clusters.zip(certs.iter_mut()) {
                // A cluster whose sphere lies above the highest node under it: its patches are
                // all above the surface (each would find so, with its lookup).
                let low = b.x.z + rz.dot(&cl.centre) - cl.radius - 1e-9;
                let clear = low >= top || {
                    let c = b.x + r * cl.centre;
                    let w = cl.radius + 1e-9;
                    cert.clear(&tiles, grid, (c.x, c.y), w, low, step)
                };
                let patches = surface.patches[cl.start..cl.end].iter();
                let springs = &mut stick[cl.start..cl.end];
                if clear {
                    if std::mem::take(sticky) {
                        springs.fill(Vector3::zeros());
                    }
                    continue;
                }
                *sticky = true;
                for (patch, s) in patches.zip(springs.iter_mut()) {
                    // Above the jig's highest point (the part's upper side): no lookup, no normal.
                    if b.x.z + rz.dot(&patch.p) >= top {
                        *s = Vector3::zeros();
                        continue;
                    }
                    let rp = r * patch.p;
                    let pw = b.x + rp;
                    // Above the surface (most patches, most steps): no normal needed.
                    let h = grid.at(pw.x, pw.y);
                    if pw.z >= h {
                        *s = Vector3::zeros();
                        continue;
                    }
                    let n = normal_at(grid, pw.x, pw.y);
                    let depth = (h - pw.z) * n.z;
                    touching = true;
                    let vp = v + w.cross(&rp);
                    let vn = vp.dot(&n);
                    let ka = patch.area * k;
                    let normal = (ka * depth * (1.0 - c * vn)).max(0.0);
                    let vt = vp - n * vn;
                    let mut spring = *s + vt * dt;
                    spring -= n * spring.dot(&n);
                    let mut ft = -(spring + vt * (c * depth)) * ka;
                    let limit = friction * normal;
                    let ft_norm = ft.norm();
                    if ft_norm > limit {
                        ft *= limit / ft_norm;
                        spring = -ft / ka; // slides: the spring keeps what friction holds
                    }
                    *s = spring;
                    let fp = n * normal + ft;
                    f += fp;
                    tau += rp.cross(&fp);
                }
            }
        }
        if touching && impact.is_none() {
            impact = Some(t);
        }
        step += 1;
        b.p += f * dt;
        b.l += tau * dt;
        let (v, w) = (b.p / m, i_inv * b.l);
        b.x += v * dt;
        b.q = UnitQuaternion::from_scaled_axis(w * dt) * b.q;
        t += dt;
        // Off the membrane, with nothing shaking it, the part's energy can only have been lost:
        // more than its release's means the step is too coarse for this part on this membrane
        // (a light part hitting fast), and the outcome is numerical, not physical.
        if !touching && params.what_if != WhatIf::Vibration {
            let energy = 0.5 * (b.p.dot(&v) + b.l.dot(&w)) + m * 9.81 * b.x.z;
            if energy > released + m * 9.81 * ENERGY_SLACK_M {
                return Err(format!(
                    "part {}: the drop gained {:.3} mJ after {:.1} ms: a step of {} ms is too \
                     coarse for a {:.1} g part on this membrane (twin.physics_step_ms)",
                    part.id,
                    (energy - released) * 1e3,
                    t * 1e3,
                    dt * 1e3,
                    m * 1e3
                ));
            }
        }
        if !go_on(&DropState {
            t,
            com: b.x,
            rotation: b.q,
            velocity: v,
            angular_velocity: w,
            touching,
        }) {
            break;
        }
        let restless = impact.is_none_or(|t0| shake(t - t0).is_some()); // falling or shaken
        if !restless && v.norm() < 2e-3 && w.norm() < 0.02 {
            calm += dt;
            if calm >= 0.2 {
                settled = true;
                break;
            }
        } else {
            calm = 0.0;
        }
        if !b.x.iter().all(|x| x.is_finite()) || b.x.z < -0.5 {
            break; // fell off the table (or blew up): reported as not settled
        }
        if (b.x.xy() - start.xy()).norm() > params.give_up_m {
            break;
        }
    }
    let origin = Point3::from(b.x) - b.q * part.com.coords;
    Ok(DropResult {
        pose: Isometry3::from_parts(Translation3::from(origin.coords), b.q),
        time_s: t,
        settled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jig::Jig;
    use crate::mesh::Mesh;
    use nalgebra::{Matrix3, Point3};
    use softjig_shared::config::CellConfig;

    fn box_part(sx: f64, sy: f64, sz: f64, mass: f64) -> Part {
        let inertia = Matrix3::from_diagonal(&Vector3::new(
            mass * (sy * sy + sz * sz) / 12.0,
            mass * (sx * sx + sz * sz) / 12.0,
            mass * (sx * sx + sy * sy) / 12.0,
        ));
        Part {
            id: "box".into(),
            name: "box".into(),
            mesh: Mesh::cuboid([sx, sy, sz]),
            mass_kg: mass,
            volume_m3: sx * sy * sz,
            com: Point3::origin(),
            inertia,
            warnings: vec![],
        }
    }

    #[test]
    fn the_patches_are_the_surface_s_not_the_triangles() {
        let part = box_part(0.03, 0.02, 0.01, 0.05);
        let mut split = part.clone();
        split.mesh = crate::sampling::subdivide(&crate::sampling::subdivide(&part.mesh));
        let (a, b) = (
            PartSurface::sampled(&part, SurfaceSampling::Shape).expect("patches"),
            PartSurface::sampled(&split, SurfaceSampling::Shape).expect("patches"),
        );
        assert_eq!(a.len(), b.len());
        let area: f64 = a.patches.iter().map(|q| q.area).sum();
        assert!((area - 2.0 * (0.03 * 0.02 + 0.03 * 0.01 + 0.02 * 0.01)).abs() < 1e-12);
        for (x, y) in a.patches.iter().zip(&b.patches) {
            assert!((x.p - y.p).norm() < 1e-9 && (x.area - y.area).abs() < 1e-12);
        }
    }

    fn params() -> DropParams {
        DropParams {
            friction: 1.97,
            restitution: 0.1,
            stiffness_pa_per_m: 60e6,
            dt: 0.0002,
            what_if: WhatIf::None,
            give_up_m: f64::INFINITY,
            shake_m_s2: 3.0,
        }
    }

    /// The tiles bound the bilinear surface over any rectangle, also beyond the grid, and
    /// every patch lies in its cluster's sphere.
    #[test]
    fn tiles_bound_the_surface_and_clusters_hold_their_patches() {
        let cell = CellConfig::default();
        let jig = Jig::from_config(&cell, 1e-3);
        let grid = jig.jammed(0.02);
        let tiles = TileMax::new(&grid);
        let mut rng = Rng::new(11);
        for _ in 0..2000 {
            let (x, y) = (0.16 * (rng.uniform() - 0.5), 0.16 * (rng.uniform() - 0.5));
            let (w, h) = (0.01 * rng.uniform(), 0.01 * rng.uniform());
            let bound = tiles.over(&grid, x, x + w, y, y + h);
            for k in 0..25 {
                let (u, v) = ((k % 5) as f64 / 4.0, (k / 5) as f64 / 4.0);
                assert!(grid.at(x + u * w, y + v * h) <= bound);
            }
        }
        // A cluster's standing proof answers as the exact test does, at every step of a walk
        // over the cavity's slopes and the membrane, near the surface and far above it.
        let (mut proof, mut proven) = (Clearance::NONE, 0);
        let (mut x, mut y, mut low) = (0.0, 0.0, 0.03);
        let bottom = grid.z.iter().copied().fold(f64::INFINITY, f64::min);
        for step in 0..20_000 {
            let w = 0.004;
            let exact = low > tiles.over(&grid, x - w, x + w, y - w, y + w);
            let before = proof;
            assert_eq!(
                proof.clear(&tiles, &grid, (x, y), w, low, step),
                exact,
                "step {step}"
            );
            proven += usize::from(before.holds(x, y, low));
            let jump = if rng.uniform() < 0.01 { 0.02 } else { 4e-4 };
            x = (x + jump * (rng.uniform() - 0.5)).clamp(-0.07, 0.07);
            y = (y + jump * (rng.uniform() - 0.5)).clamp(-0.07, 0.07);
            low = (low + 2e-3 * (rng.uniform() - 0.5)).clamp(bottom, 0.05);
        }
        assert!(
            proven > 5_000,
            "the proof is what answers most steps: {proven}"
        );

        let part = box_part(0.03, 0.02, 0.01, 0.05);
        let surface = PartSurface::new(&part).unwrap();
        assert!(surface.clusters.len() > 1);
        let mut next = 0;
        for c in &surface.clusters {
            assert_eq!(c.start, next, "the clusters tile the patches in order");
            assert!(c.end - c.start <= CLUSTER && c.end > c.start);
            next = c.end;
            for q in &surface.patches[c.start..c.end] {
                assert!((q.p - c.centre).norm() <= c.radius + 1e-12);
            }
        }
        assert_eq!(next, surface.len());
    }

    #[test]
    fn flat_plate_dropped_on_a_flat_surface_rests_flat() {
        let flat = Grid::tabulate(0.1, 0.002, |_, _| 0.0);
        let plate = box_part(0.04, 0.04, 0.004, 0.05);
        // Released 30 mm up, tilted 3°.
        let release = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.032),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians()),
        );
        let patches = PartSurface::new(&plate).unwrap();
        let r = drop_part(
            &flat,
            &plate,
            &patches,
            &release,
            &params(),
            &mut Rng::new(1),
        )
        .unwrap();
        assert!(r.settled, "{r:?}");
        let up = r.pose.rotation * Vector3::z();
        assert!(
            up.z.acos().to_degrees() < 0.5,
            "tilt {}",
            up.z.acos().to_degrees()
        );
        assert!(
            (r.pose.translation.vector.z - 0.002).abs() < 0.3e-3,
            "{r:?}"
        );
    }

    #[test]
    fn cube_dropped_into_a_cube_corner_cavity_seats_in_the_corner() {
        let mut cell = CellConfig::default();
        cell.twin.surface_noise_mm = 0.0;
        cell.twin.springback_fraction = 0.0;
        cell.stamp.fillet_radius_mm = 1.0;
        let jig = Jig::from_config(&cell, 1e-3);
        let d = 0.025;
        let apex = jig.apex(d);
        let surface = jig.jammed(d);
        let s = 0.02;
        let cube = box_part(s, s, s, 0.06);
        let patches = PartSurface::new(&cube).unwrap();
        // The cube's axes onto the stamp's face normals (its diagonal vertical), released 2·D
        // above its seat.
        let n = jig.stamp.normals;
        let mut m = Matrix3::from_columns(&[n[0], n[1], n[2]]);
        if m.determinant() < 0.0 {
            m = Matrix3::from_columns(&[n[0], n[2], n[1]]);
        }
        let r = UnitQuaternion::from_matrix(&m);
        let seat_z = apex.z + s * 3f64.sqrt() / 2.0;
        // (a) With the membrane's friction, set down 3 mm above its seat and 0.5 mm off the
        // axis: it seats. (b) From the DDP height 2·D, 2 mm off, with a friction low enough to
        // slide on the 54.7° faces (tan 54.7° = 1.41): it slides into the corner; the impact
        // leaves it within a looser bound (it tumbles a little on the 1 m/s impact).
        for (offset, lift, mu, tol_m, tol_deg) in [
            ((0.0005, 0.0), 0.003, 1.97, 1.5e-3, 6.0),
            ((0.002, -0.001), 2.0 * d, 0.5, 2.5e-3, 10.0),
        ] {
            let release =
                Isometry3::from_parts(Translation3::new(offset.0, offset.1, seat_z + lift), r);
            let mut p = params();
            p.friction = mu;
            let out = drop_part(&surface, &cube, &patches, &release, &p, &mut Rng::new(2)).unwrap();
            assert!(out.settled, "{out:?}");
            let c = out.pose.translation.vector;
            assert!(c.x.hypot(c.y) < tol_m, "mu {mu}: off the axis: {c:?}");
            // Its corner in the (rounded) apex: the COM half a diagonal up.
            assert!(
                (c.z - seat_z).abs() < tol_m,
                "mu {mu}: {} vs {}",
                c.z,
                seat_z
            );
            let turn = (r.inverse() * out.pose.rotation).angle().to_degrees();
            assert!(turn < tol_deg, "mu {mu}: turned {turn}°");
        }
    }
}
