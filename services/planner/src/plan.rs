//! The depth scan and the plan: D* = argmax λ·N̂_g(D) + (1 − λ)·M̂(D) (the paper's Eq. 3).
//!
//! For every depth D of the scan (`stamp.depth_min_mm` to `stamp.depth_max_mm` by
//! `stamp.depth_step_mm`) the planner takes, among the candidate seats valid at D, the most
//! stable one (a wrench-accepted seat before a polygon-accepted one, then the larger margin),
//! and counts N_g(D) for it.
//!
//! **Normalisation** (both terms to [0, 1] over the scan): N̂_g = N_g / max N_g. The two tests'
//! margins have different units (weight units, metres), so M̂ keeps their order: a
//! wrench-accepted depth scores 0.5 + 0.5·M / max M_wrench, a polygon-accepted one
//! 0.5·M / max M_polygon; every wrench-stable depth outranks every polygon-only one on the
//! stability term. A depth where no test accepts any seat is not eligible. Ties go to the
//! shallower depth (less stamping travel, more access).
//!
//! **Drop check** (ours): the eligible depths, best first, have their seat dropped in
//! simulation ([`softjig_model::drop`]) until one lands every drop; D* is the first depth with the most
//! landings. A seat at rest is not always one a drop from the DDP reaches.

use crate::grasp::{self, GraspCandidate, Gripper, JigShape};
use crate::seat::{self, Seat, Seatable};
use crate::stability::{Contact, MARGIN_FLOOR, Method, Verdict, WrenchModel, polygon_margin};
use crate::{dropcheck, flow};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use softjig_model::drop::{DropParams, DropState, PartSurface, WhatIf, drop_part_while, perturbed};
use softjig_model::jig::{Grid, Jig, SurfaceKind};
use softjig_model::part::Part;
use softjig_shared::config::{CellConfig, PickFrom, SurfaceSampling};
use softjig_shared::plan_file::PoseMm;
use softjig_shared::progress::Progress;
use softjig_shared::rng::Rng;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Orientations whose cavity-only seat is most stable get a seat searched at every depth where
/// the part does not fit inside the cavity.
const SHALLOW_CANDIDATES: usize = 4;

/// The drop check gives a drop up once the part has slid this far sideways: it has missed
/// its seat, and the rest of its slide would only cost time.
const DROP_GIVE_UP_M: f64 = 0.02;

/// Where one plan's time went (`planner plan --profile`, `cargo xtask bench planner`): wall
/// time per stage, ms, and the drop check's work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Profile {
    /// The candidate orientations (hull faces, spins, random).
    pub orientations_ms: f64,
    /// The cavity-only ("deep") seat of every orientation, settled.
    pub deep_seats_ms: f64,
    /// The antipodal grasp candidates, part frame.
    pub grasps_ms: f64,
    /// The depth scan: the most promising orientations' seats at every shallower depth and
    /// the choice per depth, run together on both cores ([`crate::flow`]) ...
    pub scan_ms: f64,
    /// ... of which the shallow seats, summed over the threads ...
    pub shallow_seats_ms: f64,
    /// ... and the choices, summed over the threads, with the margins and tilt checks they
    /// need ...
    pub choose_ms: f64,
    /// ... of which the Ferrari-Canny margins, summed over the threads ...
    pub margins_ms: f64,
    /// ... and the tilt checks (re-settles after a tilt), summed over the threads.
    pub tilt_ms: f64,
    /// Collision-free grasps (N_g) per depth.
    pub feasible_grasps_ms: f64,
    /// The drop check.
    pub drop_check_ms: f64,
    /// Drops simulated.
    pub drops: u32,
    /// Time they simulated, s.
    pub simulated_s: f64,
    /// The whole plan.
    pub total_ms: f64,
}

impl Profile {
    /// The stages as (name, ms) rows, in order.
    pub fn rows(&self) -> [(&'static str, f64); 10] {
        [
            ("orientations", self.orientations_ms),
            ("deep seats", self.deep_seats_ms),
            ("grasp candidates", self.grasps_ms),
            ("depth scan", self.scan_ms),
            ("  shallow seats", self.shallow_seats_ms),
            ("  choice", self.choose_ms),
            ("    wrench margins", self.margins_ms),
            ("    tilt checks", self.tilt_ms),
            ("feasible grasps", self.feasible_grasps_ms),
            ("drop check", self.drop_check_ms),
        ]
    }
}

/// A stopwatch over the stages of one plan.
struct Stages(std::time::Instant);

impl Stages {
    /// ms since the last lap.
    fn lap(&mut self) -> f64 {
        let now = std::time::Instant::now();
        let ms = (now - self.0).as_secs_f64() * 1e3;
        self.0 = now;
        ms
    }
}

/// A seat the drop check drops: its depth's scan row, D (m), the ideal jammed surface, the
/// seat's SPP (jig frame) and which seat it is (0: the depth's chosen one; another seat: a hash
/// of its SPP, so that a seat's draws do not depend on which others are tried). With the row
/// and the trial, `seat` seeds the draws.
struct CheckedDepth<'a> {
    k: usize,
    d: f64,
    grid: &'a Grid,
    spp: Isometry3<f64>,
    seat: u64,
}

/// A seed for another seat than the chosen one: FNV-1a over its SPP's bits (never 0).
fn seat_key(spp: &Isometry3<f64>) -> u64 {
    let q = spp.rotation.quaternion();
    let t = spp.translation.vector;
    let bits = [q.w, q.i, q.j, q.k, t.x, t.y, t.z].map(f64::to_bits);
    let h = (bits.iter()).fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b).wrapping_mul(0x100_0000_01b3)
    });
    h.max(1)
}

/// Another seat than a depth's chosen one, for the drop check to try when no chosen seat
/// lands: the seat, its verdict, and its free grasps (as [`grasp::feasible`]).
struct Alternative<'a> {
    k: usize,
    cand: &'a Candidate,
    verdict: Verdict,
    feasible: Vec<Option<usize>>,
}

/// Time spent in one kind of work, summed over the threads doing it.
#[derive(Debug, Default)]
struct Clock(std::sync::atomic::AtomicU64);

impl Clock {
    /// `f`, timed.
    fn time<R>(&self, f: impl FnOnce() -> R) -> R {
        let t0 = std::time::Instant::now();
        let out = f();
        let ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.0.fetch_add(ns, std::sync::atomic::Ordering::Relaxed);
        out
    }

    /// The time so far, ms.
    fn ms(&self) -> f64 {
        self.0.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-6
    }
}

/// One row of the depth scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScanRow {
    /// D, mm.
    pub depth_mm: f64,
    /// The test that accepted the chosen seat at D.
    pub accepted_by: Method,
    /// Its margin (weight units for `wrench`, mm for `polygon`).
    pub margin: f64,
    /// N_g(D).
    pub n_grasps: usize,
    /// Whether the part settled into the chosen seat (false: held only by friction).
    pub settled: bool,
    /// Whether the chosen seat passed the tilt check (`planner.tilt_check_deg`).
    pub returns_after_tilt: bool,
    /// λ·N̂_g + (1 − λ)·M̂; null where no seat is stable.
    pub score: Option<f64>,
    /// How many of the drop check's drops landed; null where the check did not run.
    pub drops_landed: Option<u32>,
}

/// The drop check's verdict on the chosen depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct DropCheck {
    /// Drops simulated.
    pub trials: u32,
    /// Drops that ended within the grader's placement limits.
    pub landed: u32,
    /// Landings a feasible plan needs (`planner.drop_check_min_landed`).
    pub needed: u32,
    /// Seats the check dropped, over all depths (the chosen seats of up to
    /// `planner.drop_check_depths` depths, then any alternatives).
    pub seats_dropped: u32,
}

/// Why a plan is not expected to work on this jig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Infeasible {
    /// No seat the drop check tried lands `planner.drop_check_min_landed` of its drops.
    NoLandingSeat,
    /// The gripper cannot close on the part in its seat: no grasp is free of the jig.
    NoFreeGrasp,
}

/// An [`Infeasible`] with what a cell engineer can act on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reason {
    /// The kind.
    pub code: Infeasible,
    /// What was found, in one line (the cell's logs carry it).
    pub message: String,
    /// What could be changed.
    pub advice: String,
}

/// The reasons a plan at D = `d` (m) with `n_grasps` free grasps and `check` is infeasible;
/// empty when it is feasible.
fn infeasibility(check: Option<&DropCheck>, n_grasps: usize, d: f64) -> Vec<Reason> {
    let mut out = Vec::new();
    if let Some(c) = check
        && c.landed < c.needed
    {
        out.push(Reason {
            code: Infeasible::NoLandingSeat,
            message: format!(
                "no seat lands {} of {} drops (best {} at {:.1} mm, {} seats dropped)",
                c.needed,
                c.trials,
                c.landed,
                d * 1e3,
                c.seats_dropped
            ),
            advice: "the part leaves every cavity this stamp makes when dropped: a stamp shaped \
                     for it, or placing it instead of dropping it"
                .into(),
        });
    }
    if n_grasps == 0 {
        out.push(Reason {
            code: Infeasible::NoFreeGrasp,
            message: format!("no free grasp at {:.1} mm", d * 1e3),
            advice: "every grasp's fingers hit the jig, or the part is outside the gripper's \
                     stroke ([gripper] in the cell config)"
                .into(),
        });
    }
    out
}

/// The regrasp: the TCP pose at closing, jig frame, and the opening before closing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RegraspMm {
    /// TCP at closing (z = approach direction), jig frame.
    pub tcp: PoseMm,
    /// Opening, mm.
    pub width_mm: f64,
}

/// A contact of the chosen seat, jig frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactMm {
    /// Point, mm.
    pub point_mm: [f64; 3],
    /// Unit normal into the part.
    pub normal: [f64; 3],
    /// Cavity or membrane.
    pub surface: SurfaceKind,
}

/// The plan (its JSON is the CLI's output; the schema is in the README).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// The part's catalog id.
    pub part: String,
    /// D*, mm.
    pub d_star_mm: f64,
    /// λ.
    pub lambda: f64,
    /// Whether the plan is expected to work: its seat lands the drop check's
    /// `needed` drops and has a free regrasp. False: `reasons` says why, and the cell does not
    /// stamp for it.
    pub feasible: bool,
    /// Why the plan is infeasible; empty when feasible.
    pub reasons: Vec<Reason>,
    /// The test that accepted the SPP.
    pub accepted_by: Method,
    /// M(D*).
    pub margin: f64,
    /// Whether the part settled into the SPP (false: held only by friction).
    pub settled: bool,
    /// Whether the SPP passed the tilt check (`planner.tilt_check_deg`).
    pub returns_after_tilt: bool,
    /// The drop check at D* (`planner.drop_check_trials`); null when off.
    pub drop_check: Option<DropCheck>,
    /// N_g(D*).
    pub n_grasps: usize,
    /// Drop height (2 × D*), mm.
    pub drop_height_mm: f64,
    /// C_f in the jig frame.
    pub cavity_frame: PoseMm,
    /// The stable placement pose of the part frame, jig frame.
    pub spp: PoseMm,
    /// The deterministic dropping pose: the SPP raised by the drop height.
    pub ddp: PoseMm,
    /// The regrasp at D*, if any grasp is free.
    pub regrasp: Option<RegraspMm>,
    /// The SPP's contacts.
    pub contacts: Vec<ContactMm>,
    /// The COM at the SPP, jig frame, mm.
    pub com_mm: [f64; 3],
    /// Mass, g.
    pub mass_g: f64,
    /// The torque scale ρ used, mm.
    pub torque_scale_mm: f64,
    /// Grasp candidates sampled on the part.
    pub grasp_candidates: usize,
    /// The whole scan.
    pub scan: Vec<ScanRow>,
    /// The grasps free at D*, as their two contacts (jig frame, mm).
    pub free_grasps_mm: Vec<[[f64; 3]; 2]>,
    /// What was repaired or approximated.
    pub warnings: Vec<String>,
    /// With `supervisor.pick_from = "table"`: the part's resting poses on the pick table, the
    /// most stable first, each with its pick grasp ([`crate::pick::table_rests`]); absent
    /// otherwise.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub table_rests: Vec<crate::pick::TableRestPlan>,
}

/// Why no plan came out.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// No depth of the scan gave a stable seat.
    #[error("part {part}: no stable placement at any depth from {from_mm} to {to_mm} mm")]
    NoStablePose {
        /// The part.
        part: String,
        /// Scan start, mm.
        from_mm: f64,
        /// Scan end, mm.
        to_mm: f64,
    },
    /// The part's mesh cannot be used for collision checks.
    #[error("part {0}: its mesh cannot be turned into a collision shape")]
    BadMesh(String),
}

/// The planner with its cell.
#[derive(Debug)]
pub struct Planner {
    /// The cell.
    pub cell: CellConfig,
    /// The jig model.
    pub jig: Jig,
    /// The gripper model.
    pub gripper: Gripper,
    /// The jig's collision shape at each scanned depth, built on first use.
    shapes: std::sync::OnceLock<Vec<JigShape>>,
    /// Threads a plan may use: 1 or 2 (the cell PC's budget for planning).
    pub threads: usize,
}

/// A candidate seat: its contact model, the conic program's answer, a cheap upper bound on
/// its wrench margin and, computed only when it could win, the exact margin.
#[derive(Debug)]
struct Candidate {
    seat: Seat,
    /// The depth the seat was searched at; None for a cavity-only seat.
    depth: Option<f64>,
    /// Whether it returns after the tilt check, computed only when it could win.
    robust: std::sync::OnceLock<bool>,
    model: WrenchModel,
    inside: bool,
    bound: f64,
    exact: std::sync::OnceLock<f64>,
    polygon: f64,
    /// Whether it rests in the jig: some contact in the cavity, none beyond the ring.
    on_jig: bool,
}

/// How a seat holds the part, best first; the planner takes seats, and depths, in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum SeatTier {
    /// Settled into an energy minimum and back there after the tilt check.
    Returns,
    /// Settled into an energy minimum.
    Settled,
    /// Held only by friction.
    Friction,
}

impl Candidate {
    /// The seat's tier, running the tilt check `returns` on a settled seat the first time.
    fn tier(&self, returns: impl Fn(&Candidate) -> bool) -> SeatTier {
        if !self.seat.settled {
            SeatTier::Friction
        } else if *self.robust.get_or_init(|| returns(self)) {
            SeatTier::Returns
        } else {
            SeatTier::Settled
        }
    }

    /// The tier as far as it is known (a tilt check never run counts as failed).
    fn known_tier(&self) -> SeatTier {
        self.tier(|_| false)
    }

    fn new(seat: Seat, depth: Option<f64>, model: WrenchModel, jig: &Jig) -> Self {
        let inside = model.contains_hold();
        let bound = if inside {
            model.margin_upper_bound()
        } else {
            0.0
        };
        let polygon = polygon_margin(&model.contacts, &model.com).unwrap_or(0.0);
        let on_jig = seat.rests_in(jig);
        Self {
            seat,
            depth,
            robust: std::sync::OnceLock::new(),
            model,
            inside,
            bound,
            exact: std::sync::OnceLock::new(),
            polygon,
            on_jig,
        }
    }

    fn wrench_margin(&self) -> f64 {
        *self.exact.get_or_init(|| self.model.margin())
    }

    /// For ordering the shallow pool: wrench-capable first, then by bound or polygon margin.
    fn promise(&self) -> (u8, f64) {
        if self.inside && self.bound > MARGIN_FLOOR {
            (2, self.bound)
        } else if self.polygon > 0.0 {
            (1, self.polygon)
        } else {
            (0, 0.0)
        }
    }
}

/// The most stable of `cands` that rest in the jig (a part settled off the membrane onto the
/// ring's plane is not placed), by the paper's two-stage criterion (the largest exact wrench
/// margin, computed beforehand for every wrench-capable seat, else the largest polygon margin),
/// taken in tiers: seats the part settled into that pass the tilt check `returns` (computed
/// lazily, best first), then seats it settled into, then seats held only by friction.
fn choose<'a>(
    cands: impl Iterator<Item = &'a Candidate>,
    returns: impl Fn(&Candidate) -> bool,
    margins: &Clock,
) -> Option<(&'a Candidate, Verdict)> {
    let all: Vec<&Candidate> = cands.filter(|c| c.on_jig).collect();
    // The wrench-capable seats by their margins' upper bounds, highest first (ties: in order).
    let mut wrench: Vec<(usize, &Candidate)> = (all.iter().copied().enumerate())
        .filter(|(_, c)| c.inside && c.bound > MARGIN_FLOOR)
        .collect();
    wrench.sort_by(|a, b| b.1.bound.total_cmp(&a.1.bound));
    let mut polygon: Vec<&Candidate> = all.iter().copied().filter(|c| c.polygon > 0.0).collect();
    polygon.sort_by(|a, b| b.polygon.total_cmp(&a.polygon));
    for tier in [SeatTier::Returns, SeatTier::Settled, SeatTier::Friction] {
        let within = |c: &Candidate| c.tier(&returns) <= tier;
        // The largest exact margin within the tier (a tie to the earlier seat), by branch and
        // bound: a seat whose bound is below the best margin found cannot win, and neither its
        // margin nor its tilt check is computed; nor is the tilt check of one that would lose.
        let mut best: Option<(f64, usize, &Candidate)> = None;
        for &(i, c) in &wrench {
            if best.is_some_and(|(m, _, _)| c.bound < m) {
                break;
            }
            let m = margins.time(|| c.wrench_margin());
            let beats = best.is_none_or(|(bm, bi, _)| m > bm || (m == bm && i < bi));
            if m > MARGIN_FLOOR && beats && within(c) {
                best = Some((m, i, c));
            }
        }
        if let Some((margin, _, c)) = best {
            let verdict = Verdict {
                inside: true,
                method: Method::Wrench,
                margin,
            };
            return Some((c, verdict));
        }
        if let Some(&c) = polygon.iter().find(|c| within(c)) {
            let verdict = Verdict {
                inside: c.inside,
                method: Method::Polygon,
                margin: c.polygon,
            };
            return Some((c, verdict));
        }
    }
    all.first().map(|c| {
        let verdict = Verdict {
            inside: c.inside,
            method: Method::None,
            margin: 0.0,
        };
        (*c, verdict)
    })
}

impl Planner {
    /// The planner for `cell`.
    pub fn new(cell: &CellConfig) -> Self {
        Self {
            jig: Jig::from_config(cell, cell.planner.grid_mm * 1e-3),
            gripper: Gripper::from_config(&cell.gripper, &cell.planner),
            cell: cell.clone(),
            shapes: std::sync::OnceLock::new(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get().min(2)),
        }
    }

    /// `f` over `items` on [`threads`](Self::threads) (1 or 2), results in order. The items
    /// are handed out one at a time (their costs differ by 10× and more: a static split left a
    /// core idle).
    fn par_map<T: Sync, R: Send>(&self, items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
        if self.threads < 2 || items.len() < 2 {
            return items.iter().map(f).collect();
        }
        let next = std::sync::atomic::AtomicUsize::new(0);
        let work = || {
            let mut done = Vec::new();
            loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(item) = items.get(i) else {
                    return done;
                };
                done.push((i, f(item)));
            }
        };
        let (mut a, b) = std::thread::scope(|s| {
            let other = s.spawn(work);
            let mine = work();
            (mine, other.join().expect("planner worker panicked"))
        });
        a.extend(b);
        a.sort_unstable_by_key(|(i, _)| *i);
        a.into_iter().map(|(_, r)| r).collect()
    }

    /// What seating `part` needs, at the config's sample spacing and contact tolerance.
    pub fn seatable(&self, part: &Part) -> Seatable {
        let pc = &self.cell.planner;
        Seatable::new(
            &part.mesh,
            part.com,
            pc.surface_spacing_mm * 1e-3,
            pc.contact_tolerance_mm * 1e-3,
            pc.surface_sampling,
        )
    }

    /// `part`'s candidate orientations ([`seat::orientations`] with the config's counts).
    pub fn orientations(&self, part: &Part) -> Vec<UnitQuaternion<f64>> {
        let pc = &self.cell.planner;
        seat::orientations(
            &part.mesh,
            &self.jig,
            pc.hull_faces as usize,
            pc.spins as usize,
            pc.random_orientations as usize,
            pc.seed,
            pc.surface_sampling,
        )
    }

    /// The scanned depths, m.
    pub fn depths(&self) -> Vec<f64> {
        let s = &self.cell.stamp;
        let n = ((s.depth_max_mm - s.depth_min_mm) / s.depth_step_mm + 1e-9).floor() as usize;
        (0..=n)
            .map(|k| (s.depth_min_mm + k as f64 * s.depth_step_mm) * 1e-3)
            .collect()
    }

    /// The jig's collision shapes, one per scanned depth.
    pub fn shapes(&self) -> &[JigShape] {
        self.shapes.get_or_init(|| {
            let depths = self.depths();
            self.par_map(&depths, |&d| JigShape::new(&self.jig, d))
        })
    }

    fn rho(&self, part: &Part) -> f64 {
        match self.cell.planner.torque_scale_mm {
            r if r > 0.0 => r * 1e-3,
            _ => part.radius_about_com(),
        }
    }

    /// One drop of the check at `depth` (its scan row and `trial` seed the draws): whether it
    /// lands within the grader's placement limits of the depth's SPP. Trial 0 is exactly from
    /// the DDP; the others add the release uncertainty `planner.drop_check_sigma_mm` / `_deg`,
    /// and fall onto the surface with a fresh draw of its noise when
    /// `planner.drop_check_surface_noise_mm` is above 0.
    /// None when it was stopped because the check had its answer (`answered`).
    fn drop_lands(
        &self,
        part: &Part,
        surface: &PartSurface,
        depth: &CheckedDepth,
        trial: u32,
        work: &std::sync::Mutex<(u32, f64)>,
        answered: &std::sync::atomic::AtomicBool,
    ) -> Option<bool> {
        let CheckedDepth {
            k,
            d,
            grid,
            spp,
            seat,
        } = depth;
        let (pc, gr) = (&self.cell.planner, &self.cell.grader);
        let mut params = DropParams::from_config(&self.cell, WhatIf::None);
        params.give_up_m = DROP_GIVE_UP_M;
        params.dt = pc.drop_check_step_ms * 1e-3;
        let ddp = Translation3::new(0.0, 0.0, 2.0 * d) * spp;
        let mut rng = Rng::new(pc.seed ^ ((*k as u64) << 32) ^ seat ^ u64::from(trial));
        let noisy;
        let (release, grid) = if trial == 0 {
            (ddp, *grid)
        } else {
            let (sm, sr) = (pc.drop_check_sigma_mm, pc.drop_check_sigma_deg);
            let release = perturbed(&ddp, sm * 1e-3, sr.to_radians(), &mut rng);
            if pc.drop_check_surface_noise_mm > 0.0 {
                let (sigma, corr) = (
                    pc.drop_check_surface_noise_mm * 1e-3,
                    pc.drop_check_noise_correlation_mm * 1e-3,
                );
                noisy = grid.with_noise(sigma, corr, &mut rng);
                (release, &noisy)
            } else {
                (release, *grid)
            }
        };
        let mut rest = dropcheck::PoseRest::default();
        let go_on = |s: &DropState| !answered.load(Ordering::Relaxed) && !rest.reached(s);
        let Ok(mut out) = drop_part_while(grid, part, surface, &release, &params, &mut rng, go_on)
        else {
            return Some(false);
        };
        out.settled |= rest.at_rest;
        if answered.load(Ordering::Relaxed) {
            return None; // stopped: the check no longer needs it
        }
        if let Ok(mut w) = work.lock() {
            w.0 += 1;
            w.1 += out.time_s;
        }
        let (pe, ae) = part.pose_error(spp, &out.pose);
        Some(
            out.settled
                && pe * 1e3 <= gr.placement_position_mm
                && ae.to_degrees() <= gr.placement_angle_deg,
        )
    }

    /// The counts the sequential drop check reports for `checked` ([`dropcheck`]), its drops
    /// run on both cores, each core taking its next drop as soon as its last one ends.
    fn drop_counts(
        &self,
        part: &Part,
        surface: &PartSurface,
        checked: &[CheckedDepth],
        work: &std::sync::Mutex<(u32, f64)>,
    ) -> Vec<u32> {
        let trials = self.cell.planner.drop_check_trials as usize;
        let schedule = std::sync::Mutex::new(dropcheck::Schedule::new(checked.len(), trials));
        let ended = std::sync::Condvar::new();
        // Set once the check has its answer: the drops still running are not needed.
        let answered = std::sync::atomic::AtomicBool::new(false);
        let core = || {
            let Ok(mut s) = schedule.lock() else { return };
            loop {
                if s.reported().is_some() {
                    answered.store(true, Ordering::Relaxed);
                    ended.notify_all();
                    return;
                }
                let Some((c, t)) = s.take() else {
                    if !s.busy() {
                        return; // nothing left to run (cannot happen before an answer)
                    }
                    match ended.wait(s) {
                        Ok(g) => s = g,
                        Err(_) => return,
                    }
                    continue;
                };
                drop(s);
                let landed = self.drop_lands(part, surface, &checked[c], t as u32, work, &answered);
                let Ok(g) = schedule.lock() else { return };
                s = g;
                if let Some(landed) = landed {
                    s.record(c, t, landed);
                }
                ended.notify_all();
            }
        };
        if self.threads < 2 {
            core();
        } else {
            std::thread::scope(|scope| {
                scope.spawn(core);
                core();
            });
        }
        let s = schedule.into_inner().unwrap_or_else(|p| p.into_inner());
        s.reported().unwrap_or_default()
    }

    /// Up to `planner.drop_check_alternatives` seats besides the chosen ones, for the drop
    /// check to try when no chosen seat lands. At each eligible depth (best first, `order`):
    /// its other seats that rest in the jig and that a test may accept, settled ones first,
    /// then by the cheap bound of the wrench margin (or the polygon margin). A seat within the
    /// grader's placement limits of one already taken at its depth is that seat again and is
    /// skipped. The depths take turns, so that each gets its second seat before any gets a
    /// third, the settled seats of every depth before any held only by friction (those rarely
    /// land). A seat without a free grasp is not offered: it could not be regrasped.
    #[allow(clippy::too_many_arguments)]
    fn alternatives<'a>(
        &self,
        part: &Part,
        order: &[usize],
        depths: &[f64],
        chosen: &[Option<(&'a Candidate, Verdict)>],
        deep: &'a [Candidate],
        sweeps: &'a [Vec<OnceLock<Candidate>>],
        fresh: &'a [(usize, Candidate)],
        cf_at: &dyn Fn(f64) -> Isometry3<f64>,
        grasps: &[GraspCandidate],
        shapes: &[JigShape],
    ) -> Vec<Alternative<'a>> {
        let gr = &self.cell.grader;
        let same = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
            let (pe, ae) = part.pose_error(a, b);
            pe * 1e3 <= gr.placement_position_mm && ae.to_degrees() <= gr.placement_angle_deg
        };
        let per_depth: Vec<(usize, Vec<&'a Candidate>)> = (order.iter())
            .map(|&k| {
                let d = depths[k];
                let first = chosen[k].map(|(c, _)| c);
                let shallow = sweeps.iter().filter_map(|s| s[k].get());
                let fresh = fresh.iter().filter(|(f, _)| *f == k).map(|(_, c)| c);
                let mut cands: Vec<&Candidate> = (deep.iter())
                    .filter(|c| c.seat.valid_from_depth <= d)
                    .chain(shallow)
                    .chain(fresh)
                    .filter(|c| c.on_jig && c.promise().0 > 0)
                    .filter(|c| !first.is_some_and(|f| std::ptr::eq(f, *c)))
                    .collect();
                cands.sort_by(|a, b| {
                    let (pa, pb) = (a.promise(), b.promise());
                    (b.seat.settled.cmp(&a.seat.settled))
                        .then(pb.0.cmp(&pa.0))
                        .then(pb.1.total_cmp(&pa.1))
                });
                let cf = cf_at(d);
                let mut taken: Vec<Isometry3<f64>> = first
                    .map(|c| cf * part_to_cf(&c.seat))
                    .into_iter()
                    .collect();
                cands.retain(|c| {
                    let spp = cf * part_to_cf(&c.seat);
                    let new = !taken.iter().any(|t| same(t, &spp));
                    if new {
                        taken.push(spp);
                    }
                    new
                });
                (k, cands)
            })
            .collect();
        let cap = self.cell.planner.drop_check_alternatives as usize;
        let mut picked: Vec<(usize, &Candidate)> = Vec::new();
        for settled in [true, false] {
            for rank in 0.. {
                let round: Vec<(usize, &Candidate)> = (per_depth.iter())
                    .filter_map(|(k, c)| {
                        let mut of_kind = c.iter().filter(|c| c.seat.settled == settled);
                        of_kind.nth(rank).map(|c| (*k, *c))
                    })
                    .collect();
                if round.is_empty() || picked.len() >= cap {
                    break;
                }
                picked.extend(round);
            }
        }
        picked.truncate(cap);
        let mut alts: Vec<Alternative> = self.par_map(&picked, |&(k, c)| {
            let wrench = c.inside && c.bound > MARGIN_FLOOR && c.wrench_margin() > MARGIN_FLOOR;
            let verdict = if wrench {
                Verdict {
                    inside: true,
                    method: Method::Wrench,
                    margin: c.wrench_margin(),
                }
            } else {
                Verdict {
                    inside: c.inside,
                    method: Method::Polygon,
                    margin: c.polygon,
                }
            };
            let place = part_to_cf(&c.seat);
            let feasible = grasp::feasible(grasps, &self.gripper, &self.jig, &shapes[k], &place);
            Alternative {
                k,
                cand: c,
                verdict,
                feasible,
            }
        });
        // A seat without a free grasp cannot be regrasped: not worth a drop.
        alts.retain(|a| a.verdict.margin > 0.0 && a.feasible.iter().any(Option::is_some));
        alts
    }

    fn candidate(&self, seat: Seat, depth: Option<f64>, rho: f64) -> Candidate {
        let model = WrenchModel {
            contacts: seat
                .contacts
                .iter()
                .map(|c| Contact {
                    point: c.point,
                    normal: c.normal,
                })
                .collect(),
            com: seat.com,
            mu: self.jig.friction,
            rho,
        };
        Candidate::new(seat, depth, model, &self.jig)
    }

    /// Plans `part` with weight `lambda`.
    pub fn plan(&self, part: &Part, lambda: f64) -> Result<Plan, PlanError> {
        self.plan_profiled(part, lambda).0
    }

    /// [`plan`](Self::plan), with where its time went.
    pub fn plan_profiled(&self, part: &Part, lambda: f64) -> (Result<Plan, PlanError>, Profile) {
        self.plan_observed(part, lambda, &Progress::with_terminal("", false))
    }

    /// [`plan_profiled`](Self::plan_profiled), showing its stages on `progress` (the depths
    /// one by one where a stage goes by depth).
    pub fn plan_observed(
        &self,
        part: &Part,
        lambda: f64,
        progress: &Progress,
    ) -> (Result<Plan, PlanError>, Profile) {
        // With the shape sampling, the mass properties rounded as the samples are: the same
        // surface triangulated otherwise gets the same plan, not one a rounding apart.
        let canonical;
        let part = if self.cell.planner.surface_sampling == SurfaceSampling::Shape {
            canonical = softjig_model::sampling::canonical(part);
            &canonical
        } else {
            part
        };
        let started = std::time::Instant::now();
        let mut profile = Profile::default();
        let mut stages = Stages(started);
        let plan = self.plan_stages(part, lambda, &mut profile, &mut stages, progress);
        profile.total_ms = started.elapsed().as_secs_f64() * 1e3;
        (plan, profile)
    }

    fn plan_stages(
        &self,
        part: &Part,
        lambda: f64,
        profile: &mut Profile,
        stages: &mut Stages,
        progress: &Progress,
    ) -> Result<Plan, PlanError> {
        let pc = &self.cell.planner;
        let rho = self.rho(part);
        let seatable = self.seatable(part);
        let rotations = self.orientations(part);
        profile.orientations_ms = stages.lap();
        let deep: Vec<Candidate> = self.par_map(&rotations, |r| {
            self.candidate(seat::seat(&self.jig, None, r, &seatable, None), None, rho)
        });
        profile.deep_seats_ms = stages.lap();
        let mut order: Vec<usize> = (0..deep.len()).collect();
        order.sort_by(|&a, &b| {
            let (ra, rb) = (deep[a].promise(), deep[b].promise());
            rb.0.cmp(&ra.0).then(rb.1.total_cmp(&ra.1))
        });
        let shallow_pool: Vec<usize> = order.iter().copied().take(SHALLOW_CANDIDATES).collect();

        let shape = part
            .mesh
            .trimesh()
            .ok_or_else(|| PlanError::BadMesh(part.id.clone()))?;
        let grasps = grasp::sample(&part.mesh, &shape, &self.gripper, pc);
        profile.grasps_ms = stages.lap();

        let depths = self.depths();
        let tilt = pc.tilt_check_deg.to_radians();
        // Each shallow candidate sweeps the depths it does not seat deep at, deepest first, so
        // that each seat warm-starts from its deeper neighbour; the choice at a depth needs
        // every sweep's seats down to it. Both run on both cores as that allows ([`flow`]);
        // the seats' margins and tilt checks are computed once, by whichever depth needs them
        // first.
        let steps: Vec<Vec<usize>> = (shallow_pool.iter())
            .map(|&i| {
                let valid_from = deep[i].seat.valid_from_depth;
                (0..depths.len())
                    .rev()
                    .filter(|&k| valid_from > depths[k])
                    .collect()
            })
            .collect();
        // A sweep's steps at depth k and deeper come first.
        let needs: Vec<Vec<usize>> = (0..depths.len())
            .map(|k| {
                steps
                    .iter()
                    .map(|s| s.iter().filter(|&&j| j >= k).count())
                    .collect()
            })
            .collect();
        let sweeps: Vec<Vec<OnceLock<Candidate>>> = (shallow_pool.iter())
            .map(|_| depths.iter().map(|_| OnceLock::new()).collect())
            .collect();
        let chosen: Vec<OnceLock<Option<(&Candidate, Verdict)>>> =
            depths.iter().map(|_| OnceLock::new()).collect();
        let (tilt_clock, margin_clock) = (Clock::default(), Clock::default());
        let (seat_clock, choice_clock) = (Clock::default(), Clock::default());
        let jobs = steps.iter().map(Vec::len).sum::<usize>() + depths.len();
        let done = AtomicUsize::new(0);
        progress.update("depths: seats and margins", 0, jobs);
        let tick = || {
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress.update("depths: seats and margins", n, jobs);
        };
        let starts = (shallow_pool.iter())
            .zip(&steps)
            .map(|(&i, s)| (deep[i].seat.translation, s.len()))
            .collect();
        flow::run(
            self.threads,
            starts,
            &needs,
            |p, j, warm| {
                let (i, k) = (shallow_pool[p], steps[p][j]);
                let seat = seat_clock.time(|| {
                    seat::seat(
                        &self.jig,
                        Some(depths[k]),
                        &rotations[i],
                        &seatable,
                        Some(warm),
                    )
                });
                let warm = seat.translation;
                let _ = sweeps[p][k].set(self.candidate(seat, Some(depths[k]), rho));
                tick();
                warm
            },
            |k| {
                let d = depths[k];
                let valid = deep.iter().filter(|c| c.seat.valid_from_depth <= d);
                let shallow = sweeps.iter().filter_map(|s| s[k].get());
                let returns = |c: &Candidate| {
                    tilt_clock.time(|| {
                        tilt <= 0.0
                            || seat::returns_after_tilt(
                                &self.jig, c.depth, &seatable, &c.seat, tilt,
                            )
                    })
                };
                let choice =
                    choice_clock.time(|| choose(valid.chain(shallow), returns, &margin_clock));
                let _ = chosen[k].set(choice);
                tick();
            },
        );
        let chosen: Vec<Option<(&Candidate, Verdict)>> = chosen
            .into_iter()
            .map(|c| c.into_inner().flatten())
            .collect();
        profile.scan_ms = stages.lap();
        (profile.shallow_seats_ms, profile.choose_ms) = (seat_clock.ms(), choice_clock.ms());
        (profile.tilt_ms, profile.margins_ms) = (tilt_clock.ms(), margin_clock.ms());
        let rows: Vec<(usize, f64)> = depths.iter().copied().enumerate().collect();

        // N_g per depth for the chosen seat, on both cores.
        let shapes = self.shapes();
        let graspable_n = AtomicUsize::new(0);
        let feasible: Vec<Vec<Option<usize>>> = self.par_map(&rows, |&(k, d)| {
            let free = match &chosen[k] {
                Some((c, v)) if v.method != Method::None => {
                    let place = part_to_cf(&c.seat);
                    debug_assert_eq!(shapes[k].depth(), d);
                    grasp::feasible(&grasps, &self.gripper, &self.jig, &shapes[k], &place)
                }
                _ => vec![None; grasps.len()],
            };
            let n = graspable_n.fetch_add(1, Ordering::Relaxed) + 1;
            progress.update("depths: free grasps", n, rows.len());
            free
        });
        let n_g: Vec<usize> = feasible
            .iter()
            .map(|f| f.iter().filter(|x| x.is_some()).count())
            .collect();
        profile.feasible_grasps_ms = stages.lap();

        let max_n = n_g.iter().copied().max().unwrap_or(0) as f64;
        let max_m = |m: Method| {
            chosen
                .iter()
                .flatten()
                .filter(|(_, v)| v.method == m)
                .map(|(_, v)| v.margin)
                .fold(0.0, f64::max)
        };
        let (mw, mp) = (max_m(Method::Wrench), max_m(Method::Polygon));
        let tiers: Vec<SeatTier> = (chosen.iter())
            .map(|c| {
                c.as_ref()
                    .map_or(SeatTier::Friction, |(c, _)| c.known_tier())
            })
            .collect();
        let score_of = |v: &Verdict, n_g: usize| {
            let m_hat = match v.method {
                Method::Wrench => 0.5 + 0.5 * v.margin / mw,
                Method::Polygon => 0.5 * v.margin / mp,
                Method::None => return None,
            };
            let n_hat = if max_n > 0.0 { n_g as f64 / max_n } else { 0.0 };
            Some(lambda * n_hat + (1.0 - lambda) * m_hat)
        };
        // A scan row for depth `d`'s seat `c` (None: no seat) with its verdict and N_g.
        let row = |d: f64, c: Option<(&Candidate, &Verdict)>, n_g: usize, tier: SeatTier| {
            let none = Verdict {
                inside: false,
                method: Method::None,
                margin: 0.0,
            };
            let v = c.map_or(&none, |(_, v)| v);
            ScanRow {
                depth_mm: d * 1e3,
                accepted_by: v.method,
                margin: if v.method == Method::Polygon {
                    v.margin * 1e3
                } else {
                    v.margin
                },
                n_grasps: n_g,
                settled: tier <= SeatTier::Settled,
                returns_after_tilt: tier == SeatTier::Returns,
                score: score_of(v, n_g),
                drops_landed: None,
            }
        };
        let mut scan: Vec<ScanRow> = (depths.iter().enumerate())
            .map(|(k, &d)| {
                let c = chosen[k].as_ref().map(|(c, v)| (*c, v));
                row(d, c, n_g[k], tiers[k])
            })
            .collect();
        // The depths of the best tier present compete (see `choose`): a depth with a free
        // grasp outranks one without (the part must be regrasped); then a seat that passes the
        // tilt check outranks one that does not, which outranks one held only by friction.
        let tier = |k: usize| (scan[k].n_grasps == 0, tiers[k]);
        let mut order: Vec<usize> = (0..scan.len())
            .filter(|&k| scan[k].score.is_some())
            .collect();
        // Best first; the sort is stable, so a tie goes to the shallower depth.
        let score = |k: usize| scan[k].score.unwrap_or(f64::NEG_INFINITY);
        order.sort_by(|&a, &b| tier(a).cmp(&tier(b)).then(score(b).total_cmp(&score(a))));
        let cf_at = |d: f64| {
            Isometry3::from_parts(
                Translation3::from(self.jig.apex(d)),
                UnitQuaternion::identity(),
            )
        };
        let spp_at = |k: usize| {
            let (c, _) = chosen[k].as_ref().expect("an eligible depth has a seat");
            cf_at(depths[k]) * part_to_cf(&c.seat)
        };
        let mut drop_check = None;
        let fresh: Vec<(usize, Candidate)>;
        let mut alternative: Option<Alternative> = None;
        let best = if pc.drop_check_trials == 0 {
            order.first().copied()
        } else {
            let surface = PartSurface::sampled(part, pc.surface_sampling)
                .map_err(|_| PlanError::BadMesh(part.id.clone()))?;
            let trials = pc.drop_check_trials;
            let needed = pc.drop_check_min_landed.min(trials);
            let grids: Vec<std::sync::OnceLock<Grid>> =
                depths.iter().map(|_| std::sync::OnceLock::new()).collect();
            let grid = |k: usize| grids[k].get_or_init(|| self.jig.jammed(depths[k]));
            let checked: Vec<CheckedDepth> = (order.iter().take(pc.drop_check_depths as usize))
                .map(|&k| CheckedDepth {
                    k,
                    d: depths[k],
                    grid: grid(k),
                    spp: spp_at(k),
                    seat: 0,
                })
                .collect();
            progress.update("drop check", 0, 1);
            let work = std::sync::Mutex::new((0, 0.0));
            let counts = self.drop_counts(part, &surface, &checked, &work);
            let mut best: Option<(usize, u32)> = None;
            for (&CheckedDepth { k, .. }, &n) in checked.iter().zip(&counts) {
                scan[k].drops_landed = Some(n);
                if best.is_none_or(|(_, b)| n > b) {
                    best = Some((k, n));
                }
            }
            let mut dropped = counts.len() as u32;
            // No chosen seat lands: the other seats, the next most stable at each depth in turn.
            if best.is_none_or(|(_, n)| n < needed) && pc.drop_check_alternatives > 0 {
                // Every orientation seated afresh at the depths the check looked at (the
                // scan seats only the most promising ones at depths the part does not fit in).
                let jobs: Vec<(usize, usize)> = (order.iter().take(pc.drop_check_depths as usize))
                    .flat_map(|&k| {
                        let pool = &shallow_pool;
                        (0..rotations.len())
                            .filter(move |i| !pool.contains(i))
                            .map(move |i| (k, i))
                    })
                    .collect();
                fresh = self.par_map(&jobs, |&(k, i)| {
                    let d = depths[k];
                    let s = seat::seat(&self.jig, Some(d), &rotations[i], &seatable, None);
                    (k, self.candidate(s, Some(d), rho))
                });
                let alts = self.alternatives(
                    part, &order, &depths, &chosen, &deep, &sweeps, &fresh, &cf_at, &grasps, shapes,
                );
                let checked: Vec<CheckedDepth> = (alts.iter())
                    .map(|a| {
                        let spp = cf_at(depths[a.k]) * part_to_cf(&a.cand.seat);
                        CheckedDepth {
                            k: a.k,
                            d: depths[a.k],
                            grid: grid(a.k),
                            spp,
                            seat: seat_key(&spp),
                        }
                    })
                    .collect();
                let counts = self.drop_counts(part, &surface, &checked, &work);
                for (a, n) in alts.iter().zip(&counts) {
                    tracing::debug!(
                        part = %part.id,
                        depth_mm = depths[a.k] * 1e3,
                        settled = a.cand.seat.settled,
                        margin = a.verdict.margin,
                        landed = n,
                        "drop check: an alternative seat"
                    );
                }
                dropped += counts.len() as u32;
                let top =
                    (counts.iter().enumerate()).fold(None, |b: Option<(usize, u32)>, (i, &n)| {
                        if b.is_none_or(|(_, bn)| n > bn) {
                            Some((i, n))
                        } else {
                            b
                        }
                    });
                if let Some((i, n)) = top
                    && best.is_none_or(|(_, b)| n > b)
                {
                    let a = alts.into_iter().nth(i).expect("a counted alternative");
                    let n_g = a.feasible.iter().filter(|f| f.is_some()).count();
                    let returns = a.cand.seat.settled
                        && (tilt <= 0.0
                            || seat::returns_after_tilt(
                                &self.jig,
                                a.cand.depth,
                                &seatable,
                                &a.cand.seat,
                                tilt,
                            ));
                    let tier = match (a.cand.seat.settled, returns) {
                        (false, _) => SeatTier::Friction,
                        (true, false) => SeatTier::Settled,
                        (true, true) => SeatTier::Returns,
                    };
                    scan[a.k] = ScanRow {
                        drops_landed: Some(n),
                        ..row(depths[a.k], Some((a.cand, &a.verdict)), n_g, tier)
                    };
                    best = Some((a.k, n));
                    alternative = Some(a);
                }
            }
            drop_check = best.map(|(_, landed)| DropCheck {
                trials,
                landed,
                needed,
                seats_dropped: dropped,
            });
            (profile.drops, profile.simulated_s) = work.into_inner().unwrap_or_default();
            best.map(|(k, _)| k)
        };
        profile.drop_check_ms = stages.lap();
        let Some(k) = best else {
            return Err(PlanError::NoStablePose {
                part: part.id.clone(),
                from_mm: self.cell.stamp.depth_min_mm,
                to_mm: self.cell.stamp.depth_max_mm,
            });
        };
        let d = depths[k];
        let (c, free) = match &alternative {
            Some(a) => (a.cand, &a.feasible),
            None => (
                chosen[k].expect("an eligible depth has a seat").0,
                &feasible[k],
            ),
        };
        let cf = cf_at(d);
        let spp = cf * part_to_cf(&c.seat);
        let drop = 2.0 * d;
        let ddp = Translation3::new(0.0, 0.0, drop) * spp;
        let regrasp = pick_regrasp(&grasps, free, &spp);
        let reasons = infeasibility(drop_check.as_ref(), scan[k].n_grasps, d);
        let table_rests = if self.cell.supervisor.pick_from == PickFrom::Table {
            crate::pick::table_rests(
                (part, &shape),
                &grasps,
                &self.gripper,
                &self.jig,
                &JigShape::new(&self.jig, d),
                &cf,
                &(cf.inverse() * ddp),
            )
        } else {
            Vec::new()
        };
        Ok(Plan {
            part: part.id.clone(),
            d_star_mm: d * 1e3,
            lambda,
            feasible: reasons.is_empty(),
            reasons,
            accepted_by: scan[k].accepted_by,
            margin: scan[k].margin,
            settled: scan[k].settled,
            returns_after_tilt: scan[k].returns_after_tilt,
            drop_check,
            n_grasps: scan[k].n_grasps,
            drop_height_mm: drop * 1e3,
            cavity_frame: PoseMm::from_iso(&cf),
            spp: PoseMm::from_iso(&spp),
            ddp: PoseMm::from_iso(&ddp),
            regrasp,
            contacts: c
                .seat
                .contacts
                .iter()
                .map(|s| {
                    let p = cf * s.point;
                    ContactMm {
                        point_mm: [p.x * 1e3, p.y * 1e3, p.z * 1e3],
                        normal: [s.normal.x, s.normal.y, s.normal.z],
                        surface: s.kind,
                    }
                })
                .collect(),
            com_mm: {
                let p = cf * c.seat.com;
                [p.x * 1e3, p.y * 1e3, p.z * 1e3]
            },
            mass_g: part.mass_kg * 1e3,
            torque_scale_mm: rho * 1e3,
            grasp_candidates: grasps.len(),
            scan,
            free_grasps_mm: grasps
                .iter()
                .zip(free)
                .filter(|(_, f)| f.is_some())
                .map(|(g, _)| {
                    let (a, b) = (spp * g.a, spp * g.b);
                    [
                        [a.x * 1e3, a.y * 1e3, a.z * 1e3],
                        [b.x * 1e3, b.y * 1e3, b.z * 1e3],
                    ]
                })
                .collect(),
            warnings: part.warnings.clone(),
            table_rests,
        })
    }
}

/// The seat as a part-frame → C_f isometry.
pub fn part_to_cf(seat: &Seat) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(seat.translation), seat.rotation)
}

/// Among the free grasps, the one whose approach is most nearly straight down.
fn pick_regrasp(
    grasps: &[GraspCandidate],
    free: &[Option<usize>],
    spp: &Isometry3<f64>,
) -> Option<RegraspMm> {
    grasps
        .iter()
        .zip(free)
        .filter_map(|(g, f)| f.map(|k| (g, k)))
        .map(|(g, k)| {
            let tcp = spp * g.frame(k);
            let down = -(tcp.rotation * Vector3::z()).z;
            (down, tcp, g.width())
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, tcp, w)| RegraspMm {
            tcp: PoseMm::from_iso(&tcp),
            width_mm: w * 1e3,
        })
}

/// The contact points' support polygon and the COM for display, jig frame (m).
pub fn support_polygon(plan: &Plan) -> (Vec<[f64; 2]>, Point3<f64>) {
    let pts = plan
        .contacts
        .iter()
        .map(|c| [c.point_mm[0] * 1e-3, c.point_mm[1] * 1e-3])
        .collect();
    let com = Point3::from(plan.com_mm) * 1e-3;
    (crate::stability::convex_hull_2d(pts), com)
}
