//! `[planner]`: the placement planner's search (weights, sampling, tolerances, checks).

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The placement planner's search: weights, sampling and tolerances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The weight λ ∈ [0, 1] of the grasp count against the stability margin (paper: 0.5).
    pub lambda: f64,
    /// The torque scale ρ of the wrench space, mm; 0 = the part's largest distance from its COM.
    pub torque_scale_mm: f64,
    /// A surface point closer than this to the jig counts as a contact, mm.
    pub contact_tolerance_mm: f64,
    /// Spacing of the points sampled on the part's surface for seating, mm.
    pub surface_spacing_mm: f64,
    /// Where the surface points come from: `mesh` (the triangles' corners and a grid in each:
    /// the same part meshed otherwise plans otherwise) or `shape` (corners, creases and faces
    /// of the surface, whatever its triangulation; the seats, the grasps and the drop check's
    /// patches alike). `mesh` is the default the campaign's figures are for.
    pub surface_sampling: SurfaceSampling,
    /// Grid spacing of the jig's surface model, mm.
    pub grid_mm: f64,
    /// Orientation candidates: the largest convex-hull faces used ...
    pub hull_faces: u32,
    /// ... each turned about its normal in this many steps ...
    pub spins: u32,
    /// ... plus this many seeded random orientations.
    pub random_orientations: u32,
    /// Antipodal grasp candidates sampled on the part.
    pub grasp_candidates: u32,
    /// Approach directions tried per grasp, evenly about the grasp axis.
    pub approach_directions: u32,
    /// The two contact normals may deviate from antiparallel by at most this, deg.
    pub antipodal_tolerance_deg: f64,
    /// Fingers stand off the part by this before closing, mm.
    pub finger_clearance_mm: f64,
    /// The tilt check: a seat is preferred when, tilted this much about any horizontal axis
    /// and let go, it settles back (the drop's pose uncertainty); 0 = off, deg.
    pub tilt_check_deg: f64,
    /// The drop check: the seat chosen at a depth is dropped this often in simulation (the
    /// twin's membrane model; the first drop exactly from the DDP, the others with the release
    /// uncertainty below) and the depth counts as landing when every drop ends within the
    /// grader's placement limits; 0 = off.
    pub drop_check_trials: u32,
    /// ... for at most this many depths, best first, until one lands.
    pub drop_check_depths: u32,
    /// A plan is feasible only when its seat lands at least this many of the check's drops
    /// (at most `drop_check_trials`; not used with the check off); fewer, and the plan says
    /// `feasible: false`.
    pub drop_check_min_landed: u32,
    /// When no depth's chosen seat lands `drop_check_min_landed`, the check drops up to this
    /// many other seats (the next most stable at each eligible depth, in turn) before it calls
    /// the part infeasible; 0 = never.
    pub drop_check_alternatives: u32,
    /// The release uncertainty the check draws: position sigma, mm ...
    pub drop_check_sigma_mm: f64,
    /// ... and orientation sigma, deg.
    pub drop_check_sigma_deg: f64,
    /// The jammed surface's noise the check drops its perturbed drops onto (a fresh draw per
    /// drop; the exact first drop keeps the ideal surface): sigma, mm (0 = none) ...
    pub drop_check_surface_noise_mm: f64,
    /// ... correlated over this length, mm (the membrane bridges the beads).
    pub drop_check_noise_correlation_mm: f64,
    /// The time step of the check's drops, ms (the twin's is `twin.physics_step_ms`). The
    /// check's cost is about inversely proportional to it, but a single drop's outcome is
    /// chaotic in it (0.4 ms: 20 % faster, and D* of part d moves to a depth where one of three
    /// drops lands; 0.3 ms moves the o2ac terminal block's, which then lands fewer).
    pub drop_check_step_ms: f64,
    /// Seed of every random choice, so a plan is repeatable.
    pub seed: u64,
}

/// Where the planner's surface points come from (`planner.surface_sampling`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SurfaceSampling {
    /// From the triangles: every vertex, a grid in each large triangle, one per cell.
    #[default]
    Mesh,
    /// From the shape: the same points for any triangulation of the same surface.
    Shape,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            lambda: 0.5,
            torque_scale_mm: 0.0,
            contact_tolerance_mm: 0.5,
            surface_spacing_mm: 2.0,
            surface_sampling: SurfaceSampling::Mesh,
            grid_mm: 1.0,
            hull_faces: 6,
            spins: 4,
            random_orientations: 12,
            grasp_candidates: 48,
            approach_directions: 8,
            antipodal_tolerance_deg: 10.0,
            finger_clearance_mm: 1.0,
            tilt_check_deg: 15.0,
            drop_check_trials: 3,
            drop_check_depths: 6,
            drop_check_min_landed: 2,
            drop_check_alternatives: 24,
            drop_check_sigma_mm: 1.0,
            drop_check_sigma_deg: 2.0,
            drop_check_surface_noise_mm: 0.0,
            drop_check_noise_correlation_mm: 3.0,
            drop_check_step_ms: 0.2,
            seed: 1,
        }
    }
}

impl PlannerConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let p = self;
        c.that(
            (0.0..=1.0).contains(&p.lambda),
            "planner.lambda",
            p.lambda,
            "must be in [0, 1]",
        )?;
        c.that(
            p.torque_scale_mm.is_finite() && p.torque_scale_mm >= 0.0,
            "planner.torque_scale_mm",
            p.torque_scale_mm,
            "must be a finite number ≥ 0 (0: the part's radius about its COM)",
        )?;
        c.positive("planner.contact_tolerance_mm", p.contact_tolerance_mm)?;
        c.positive("planner.surface_spacing_mm", p.surface_spacing_mm)?;
        c.that(
            p.tilt_check_deg.is_finite() && (0.0..=45.0).contains(&p.tilt_check_deg),
            "planner.tilt_check_deg",
            p.tilt_check_deg,
            "must be in [0, 45] deg (0: off)",
        )?;
        c.that(
            p.drop_check_trials <= 20,
            "planner.drop_check_trials",
            p.drop_check_trials,
            "must be at most 20 (0: off)",
        )?;
        c.that(
            (1..=64).contains(&p.drop_check_depths),
            "planner.drop_check_depths",
            p.drop_check_depths,
            "must be in [1, 64]",
        )?;
        // With the check off (0 trials) nothing is dropped and the count is not used.
        c.that(
            p.drop_check_trials == 0
                || (1..=p.drop_check_trials).contains(&p.drop_check_min_landed),
            "planner.drop_check_min_landed",
            p.drop_check_min_landed,
            "must be in [1, planner.drop_check_trials]",
        )?;
        c.that(
            p.drop_check_alternatives <= 200,
            "planner.drop_check_alternatives",
            p.drop_check_alternatives,
            "must be at most 200 (0: never)",
        )?;
        c.that(
            p.drop_check_sigma_mm.is_finite() && (0.0..=10.0).contains(&p.drop_check_sigma_mm),
            "planner.drop_check_sigma_mm",
            p.drop_check_sigma_mm,
            "must be in [0, 10] mm",
        )?;
        c.that(
            p.drop_check_sigma_deg.is_finite() && (0.0..=10.0).contains(&p.drop_check_sigma_deg),
            "planner.drop_check_sigma_deg",
            p.drop_check_sigma_deg,
            "must be in [0, 10] deg",
        )?;
        c.that(
            p.drop_check_surface_noise_mm.is_finite()
                && (0.0..=2.0).contains(&p.drop_check_surface_noise_mm),
            "planner.drop_check_surface_noise_mm",
            p.drop_check_surface_noise_mm,
            "must be in [0, 2] mm",
        )?;
        c.that(
            p.drop_check_noise_correlation_mm.is_finite()
                && (0.0..=20.0).contains(&p.drop_check_noise_correlation_mm),
            "planner.drop_check_noise_correlation_mm",
            p.drop_check_noise_correlation_mm,
            "must be in [0, 20] mm",
        )?;
        c.that(
            p.drop_check_step_ms.is_finite() && (0.01..=0.5).contains(&p.drop_check_step_ms),
            "planner.drop_check_step_ms",
            p.drop_check_step_ms,
            "must be in [0.01, 0.5] ms (beyond 0.5 ms the membrane's contact is not resolved)",
        )?;
        c.that(
            p.grid_mm.is_finite() && (0.1..=5.0).contains(&p.grid_mm),
            "planner.grid_mm",
            p.grid_mm,
            "must be in [0.1, 5] mm",
        )?;
        c.that(
            p.hull_faces + p.random_orientations > 0,
            "planner.hull_faces",
            p.hull_faces,
            "hull_faces and random_orientations must not both be 0",
        )?;
        c.that(p.spins > 0, "planner.spins", p.spins, "must be above 0")?;
        c.that(
            p.approach_directions > 0,
            "planner.approach_directions",
            p.approach_directions,
            "must be above 0",
        )?;
        c.that(
            p.antipodal_tolerance_deg.is_finite()
                && (0.0..90.0).contains(&p.antipodal_tolerance_deg),
            "planner.antipodal_tolerance_deg",
            p.antipodal_tolerance_deg,
            "must be in [0, 90) deg",
        )?;
        c.that(
            p.finger_clearance_mm.is_finite() && p.finger_clearance_mm >= 0.0,
            "planner.finger_clearance_mm",
            p.finger_clearance_mm,
            "must be a finite number ≥ 0",
        )?;
        Ok(())
    }
}
