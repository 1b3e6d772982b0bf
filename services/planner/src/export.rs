//! `planner plan --export DIR`: the scene a plan is about, in files another tool loads as they
//! are (trimesh, Open3D, MuJoCo, Blender), so that a plan can be checked outside softjig.
//!
//! Everything is in metres; poses are the part frame's in the jig frame J (the centre of the
//! ring's top plane, z up), quaternions (w, x, y, z):
//!
//! * `part.stl`: the part as the planner built it (after repair), binary STL, part frame.
//! * `surface.stl`: the jammed surface at D*, the height field the seat and the drop check use,
//!   two triangles per cell, jig frame.
//! * `surface.json`: the same height field as a grid: `half_m`, `step_m`, `n`, and `z_m`, `n`
//!   rows of `n` heights (row i at y = −half + i·step, column j at x = −half + j·step), bilinear
//!   between nodes.
//! * `scene.json`: the plan's poses and contacts ([`Scene`]).

use crate::plan::{Plan, Planner};
use serde::Serialize;
use softjig_model::part::Part;
use softjig_shared::plan_file::PoseMm;
use std::path::{Path, PathBuf};

/// A pose in metres: position and orientation (w, x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseM {
    /// Position, m.
    pub position_m: [f64; 3],
    /// Orientation quaternion (w, x, y, z).
    pub quat_wxyz: [f64; 4],
}

impl From<&PoseMm> for PoseM {
    fn from(p: &PoseMm) -> Self {
        Self {
            position_m: p.position_mm.map(|v| v * 1e-3),
            quat_wxyz: p.quat_wxyz,
        }
    }
}

/// A contact of the seat, jig frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactM {
    /// Point, m.
    pub point_m: [f64; 3],
    /// Unit normal into the part.
    pub normal: [f64; 3],
}

/// `scene.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scene {
    /// What this file is.
    pub format: &'static str,
    /// The part's catalog id.
    pub part: String,
    /// D*, m.
    pub d_star_m: f64,
    /// The drop height (2·D*), m.
    pub drop_height_m: f64,
    /// The files beside this one.
    pub part_mesh: &'static str,
    /// The jammed surface as a mesh.
    pub surface_mesh: &'static str,
    /// The jammed surface as a grid.
    pub surface_grid: &'static str,
    /// C_f, jig frame.
    pub cavity_frame: PoseM,
    /// The stable placement pose of the part frame, jig frame.
    pub spp: PoseM,
    /// The deterministic dropping pose, jig frame.
    pub ddp: PoseM,
    /// The SPP's contacts: points on the jammed surface (the seat's exact surface, which the
    /// grid's bilinear cells follow to about 0.2 mm at the cavity's rounded edges) where the
    /// part is within `contact_band_m` along the normal.
    pub contacts: Vec<ContactM>,
    /// `planner.contact_tolerance_mm`, m.
    pub contact_band_m: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Volume of the closed mesh, m³.
    pub volume_m3: f64,
    /// The COM, part frame, m.
    pub com_part_m: [f64; 3],
    /// The inertia about the COM, part frame axes, kg·m², row-major.
    pub inertia_kg_m2: [[f64; 3]; 3],
    /// The membrane's friction coefficient μ.
    pub friction: f64,
    /// Whether the plan is expected to work.
    pub feasible: bool,
}

/// `surface.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
struct SurfaceGrid<'a> {
    format: &'static str,
    frame: &'static str,
    half_m: f64,
    step_m: f64,
    n: usize,
    z_m: Vec<&'a [f64]>,
}

/// Writes the scene of `plan` (of `part`, by `planner`) into `dir`, creating it; the files
/// written.
pub fn export(
    dir: &Path,
    planner: &Planner,
    part: &Part,
    plan: &Plan,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("--export {}: {e}", dir.display()))?;
    let grid = planner.jig.jammed(plan.d_star_mm * 1e-3);
    let m = part.inertia;
    let scene = Scene {
        format: "softjig.scene.v1",
        part: plan.part.clone(),
        d_star_m: plan.d_star_mm * 1e-3,
        drop_height_m: plan.drop_height_mm * 1e-3,
        part_mesh: "part.stl",
        surface_mesh: "surface.stl",
        surface_grid: "surface.json",
        cavity_frame: (&plan.cavity_frame).into(),
        spp: (&plan.spp).into(),
        ddp: (&plan.ddp).into(),
        contacts: plan
            .contacts
            .iter()
            .map(|c| ContactM {
                point_m: c.point_mm.map(|v| v * 1e-3),
                normal: c.normal,
            })
            .collect(),
        contact_band_m: planner.cell.planner.contact_tolerance_mm * 1e-3,
        mass_kg: part.mass_kg,
        volume_m3: part.volume_m3,
        com_part_m: part.com.coords.into(),
        inertia_kg_m2: [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]),
        friction: planner.jig.friction,
        feasible: plan.feasible,
    };
    let surface = SurfaceGrid {
        format: "softjig.height-field.v1",
        frame: "jig",
        half_m: grid.half,
        step_m: grid.step,
        n: grid.n,
        z_m: grid.z.chunks(grid.n).collect(),
    };
    let files: [(&str, Vec<u8>); 4] = [
        (
            "part.stl",
            part.mesh
                .to_binary_stl(&format!("softjig part {} (m, part frame)", plan.part)),
        ),
        (
            "surface.stl",
            grid.to_mesh().to_binary_stl(&format!(
                "softjig jammed surface at D* = {} mm (m, jig frame)",
                plan.d_star_mm
            )),
        ),
        ("surface.json", pretty(&surface)?),
        ("scene.json", pretty(&scene)?),
    ];
    let mut written = Vec::new();
    for (name, bytes) in files {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

fn pretty<T: Serialize>(v: &T) -> Result<Vec<u8>, String> {
    serde_json::to_vec_pretty(v).map_err(|e| e.to_string())
}
