//! The offline commands: `planner plan`, `planner pick` and `planner stability`.

use crate::plan::{Plan, Planner};
use crate::stability::{Contact, WrenchModel};
use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use softjig_model::part::Part;
use softjig_shared::config::{PartCatalog, PartConfig, PartModel, PartSpec};
use softjig_shared::plan_file::PoseMm;
use softjig_shared::progress::Progress;
use softjig_shared::service::CommonArgs;
use std::path::Path;

/// Resolves `what` to a validated part entry, a catalog id against the topology's catalog.
pub fn part_config(args: &CommonArgs, what: &PartSpec) -> Result<PartConfig, String> {
    match what {
        PartSpec::Toml(p) => PartConfig::load(p).map_err(|e| e.to_string()),
        PartSpec::Catalog(id) => {
            let (topology, _) = args.load_configs().map_err(|e| e.to_string())?;
            let dir = topology.parts_dir_path();
            let cat = PartCatalog::load_dir(&dir).map_err(|e| e.to_string())?;
            cat.get(id).cloned().ok_or_else(|| {
                let ids: Vec<&str> = cat.parts.iter().map(|p| p.id.as_str()).collect();
                format!(
                    "no part {id:?} in {} (have: {})",
                    dir.display(),
                    ids.join(", ")
                )
            })
        }
        PartSpec::Mesh { file, mass_g, unit } => {
            PartConfig::from_mesh(file, *mass_g, *unit, Path::new("--mass-g"))
                .map_err(|e| e.to_string())
        }
    }
}

/// Builds and plans one part.
pub fn plan_part(planner: &Planner, cfg: &PartConfig, lambda: f64) -> Result<Plan, String> {
    plan_part_profiled(planner, cfg, lambda).0
}

/// [`plan_part`], with where the plan's time went.
pub fn plan_part_profiled(
    planner: &Planner,
    cfg: &PartConfig,
    lambda: f64,
) -> (Result<Plan, String>, crate::plan::Profile) {
    plan_part_observed(planner, cfg, lambda, &Progress::with_terminal("", false))
}

/// [`plan_part_profiled`], showing the mesh import and the plan's stages on `progress`.
pub fn plan_part_observed(
    planner: &Planner,
    cfg: &PartConfig,
    lambda: f64,
    progress: &Progress,
) -> (Result<Plan, String>, crate::plan::Profile) {
    match build_part(planner, cfg, progress) {
        Ok(part) => {
            let (plan, profile) = planner.plan_observed(&part, lambda, progress);
            (plan.map_err(|e| e.to_string()), profile)
        }
        Err(e) => (Err(e), Default::default()),
    }
}

/// Builds the part of `cfg` for `planner`'s jig, showing a mesh import on `progress`.
pub fn build_part(
    planner: &Planner,
    cfg: &PartConfig,
    progress: &Progress,
) -> Result<Part, String> {
    if let PartModel::Mesh { file, .. } = &cfg.model {
        let mb = std::fs::metadata(file).map_or(0.0, |m| m.len() as f64 / 1e6);
        progress.update(&format!("importing {} ({mb:.1} MB)", file.display()), 0, 1);
    }
    Part::build(cfg, 2.0 * planner.jig.ring_radius).map_err(|e| e.to_string())
}

/// The profile as a table, for the terminal.
pub fn profile_table(p: &crate::plan::Profile) -> String {
    let mut out = format!("{:<20} {:>10}\n", "stage", "ms");
    for (name, ms) in p.rows() {
        out.push_str(&format!("{name:<20} {ms:>10.1}\n"));
    }
    out.push_str(&format!(
        "{:<20} {:>10.1}\n({} drops simulated, {:.1} s of simulated time)\n",
        "total", p.total_ms, p.drops, p.simulated_s
    ));
    out
}

/// `planner plan`: Ok(whether the plan is feasible).
pub fn plan(
    args: &CommonArgs,
    what: PartSpec,
    lambda: Option<f64>,
    json: bool,
    profile: bool,
    export: Option<&Path>,
) -> Result<bool, String> {
    let (_, cell) = args.load_configs().map_err(|e| e.to_string())?;
    let lambda = lambda.unwrap_or(cell.planner.lambda);
    if !(0.0..=1.0).contains(&lambda) {
        return Err(format!("--lambda {lambda}: must be in [0, 1]"));
    }
    let cfg = part_config(args, &what)?;
    let planner = Planner::new(&cell);
    let progress = Progress::new(format!("part {}", cfg.id));
    let part = build_part(&planner, &cfg, &progress)?;
    let (plan, stages) = planner.plan_observed(&part, lambda, &progress);
    progress.finish();
    if profile {
        eprint!("{}", profile_table(&stages));
    }
    let plan = plan.map_err(|e| e.to_string())?;
    if let Some(dir) = export {
        for f in crate::export::export(dir, &planner, &part, &plan)? {
            eprintln!("wrote {}", f.display());
        }
    }
    // An infeasible plan is said on stderr in either output mode (the plan is still printed:
    // it is the best the planner found, and its scan shows why).
    for r in &plan.reasons {
        eprintln!(
            "warning: part {} is infeasible on this jig: {}; {}",
            plan.part, r.message, r.advice
        );
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&plan).map_err(|e| e.to_string())?
        );
        return Ok(plan.feasible);
    }
    for w in &plan.warnings {
        println!("warning: {w}");
    }
    println!(
        "part {}: D* = {:.1} mm (λ = {}), accepted by {:?}, margin {:.4}, N_g = {} of {}, drop {:.1} mm",
        plan.part,
        plan.d_star_mm,
        plan.lambda,
        plan.accepted_by,
        plan.margin,
        plan.n_grasps,
        plan.grasp_candidates,
        plan.drop_height_mm
    );
    if let Some(c) = plan.drop_check {
        println!(
            "  drop check: {} of {} simulated drops landed ({} needed; {} seats dropped)",
            c.landed, c.trials, c.needed, c.seats_dropped
        );
    }
    if !plan.feasible {
        println!("  INFEASIBLE on this jig (reasons on stderr)");
    }
    let pose = |p: &PoseMm| {
        let [x, y, z] = p.position_mm;
        let [qw, qx, qy, qz] = p.quat_wxyz;
        format!("({x:.2}, {y:.2}, {z:.2}) mm, quaternion wxyz ({qw:.4}, {qx:.4}, {qy:.4}, {qz:.4})")
    };
    println!("  SPP {} (jig frame)", pose(&plan.spp));
    println!("  DDP {} (jig frame)", pose(&plan.ddp));
    println!("  depth_mm  accepted_by  margin     n_grasps  score  drops_landed");
    for r in &plan.scan {
        println!(
            "  {:8.1}  {:11}  {:9.4}  {:8}  {:5}  {}",
            r.depth_mm,
            format!("{:?}", r.accepted_by).to_lowercase(),
            r.margin,
            r.n_grasps,
            r.score.map_or("-".into(), |s| format!("{s:.3}")),
            r.drops_landed.map_or("-".into(), |n| n.to_string())
        );
    }
    if !plan.table_rests.is_empty() {
        println!("  on the pick table (supervisor.pick_from = \"table\"), the most stable first:");
        println!("  rest  down (part frame)          tipping_deg  pick");
        for (k, r) in plan.table_rests.iter().enumerate() {
            let [x, y, z] = r.down;
            let pick = match (&r.pick, &r.reason) {
                (Some(p), _) => format!(
                    "width {:.1} mm, {:.0}° from straight down",
                    p.width_mm, p.tilt_deg
                ),
                (None, Some(why)) => format!("none: {why}"),
                (None, None) => "none".into(),
            };
            println!(
                "  {k:4}  ({x:6.3}, {y:6.3}, {z:6.3})   {:11.1}  {pick}",
                r.tipping_deg
            );
        }
    }
    Ok(plan.feasible)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactIn {
    point: [f64; 3],
    normal: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactSetIn {
    contacts: Vec<ContactIn>,
    com: [f64; 3],
    mass_kg: f64,
    mu: f64,
    torque_scale_m: f64,
}

/// How far a contact may be from the COM, m.
const MAX_CONTACT_REACH_M: f64 = 1.0;

/// Parses and checks a contact-set file.
pub fn load_contact_set(path: &Path) -> Result<WrenchModel, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    let set: ContactSetIn = serde_path_to_error::deserialize(de)
        .map_err(|e| format!("{}: field {}: {}", path.display(), e.path(), e.inner()))?;
    let bad = |field: String, value: String, why: &str| {
        Err(format!(
            "{}: field {field} = {value}: {why}",
            path.display()
        ))
    };
    if !(set.mass_kg.is_finite() && set.mass_kg > 0.0) {
        return bad("mass_kg".into(), set.mass_kg.to_string(), "must be above 0");
    }
    if !(set.mu.is_finite() && set.mu >= 0.0) {
        return bad("mu".into(), set.mu.to_string(), "must be ≥ 0");
    }
    if !(set.torque_scale_m.is_finite() && set.torque_scale_m > 0.0) {
        return bad(
            "torque_scale_m".into(),
            set.torque_scale_m.to_string(),
            "must be above 0",
        );
    }
    if !set.com.iter().all(|v| v.is_finite()) {
        return bad("com".into(), format!("{:?}", set.com), "must be finite");
    }
    let mut contacts = Vec::with_capacity(set.contacts.len());
    let com = Point3::from(set.com);
    for (i, c) in set.contacts.iter().enumerate() {
        if !c.point.iter().all(|v| v.is_finite()) {
            return bad(
                format!("contacts[{i}].point"),
                format!("{:?}", c.point),
                "must be finite",
            );
        }
        // No part on the jig is a metre across: such a point is a typo or millimetres.
        if (Point3::from(c.point) - com).norm() > MAX_CONTACT_REACH_M {
            return bad(
                format!("contacts[{i}].point"),
                format!("{:?}", c.point),
                "is more than 1 m from the COM (the file is in metres)",
            );
        }
        let n = Vector3::from(c.normal);
        if !(n.iter().all(|v| v.is_finite()) && n.norm() > 1e-9) {
            return bad(
                format!("contacts[{i}].normal"),
                format!("{:?}", c.normal),
                "must be a finite, non-zero vector",
            );
        }
        contacts.push(Contact {
            point: Point3::from(c.point),
            normal: n.normalize(),
        });
    }
    Ok(WrenchModel {
        contacts,
        com: Point3::from(set.com),
        mu: set.mu,
        rho: set.torque_scale_m,
    })
}

/// `planner stability`.
pub fn stability(path: &Path, json: bool) -> Result<(), String> {
    let model = load_contact_set(path)?;
    let v = model.evaluate();
    let method = format!("{:?}", v.method).to_lowercase();
    // The plan's convention: a polygon margin in mm, a wrench margin in units of the weight.
    let (margin, unit) = match v.method {
        crate::stability::Method::Polygon => (v.margin * 1e3, "mm"),
        _ => (v.margin, "weight"),
    };
    if json {
        println!(
            "{}",
            serde_json::json!({"accepted_by": method, "margin": margin, "margin_unit": unit,
                "wrench_holds": v.inside})
        );
    } else {
        let wrench = if v.inside {
            "the contacts can hold the weight"
        } else {
            "the contacts cannot hold the weight"
        };
        match v.method {
            crate::stability::Method::None => println!("not stable ({wrench})"),
            _ => println!(
                "accepted by the {method} test ({wrench}); margin {margin:.6} {}",
                if unit == "mm" { "mm" } else { "× the weight" }
            ),
        }
    }
    Ok(())
}

/// `planner pick`: for each resting pose of the part on the pick table, the best pick and the
/// TCP at the plan's DDP for it ([`crate::pick`]), as a table or JSON.
pub fn pick(
    args: &CommonArgs,
    what: PartSpec,
    drops: usize,
    seed: u64,
    json: bool,
) -> Result<(), String> {
    use crate::grasp::JigShape;
    use softjig_model::drop::{DropParams, WhatIf};
    if !(1..=10_000).contains(&drops) {
        return Err(format!("--drops {drops}: must be 1 to 10000"));
    }
    let (_, cell) = args.load_configs().map_err(|e| e.to_string())?;
    let cfg = part_config(args, &what)?;
    let planner = Planner::new(&cell);
    let progress = Progress::new(format!("part {}", cfg.id));
    let part = build_part(&planner, &cfg, &progress)?;
    let plan = planner
        .plan_observed(&part, cell.planner.lambda, &progress)
        .0
        .map_err(|e| e.to_string())?;
    progress.finish();
    for r in &plan.reasons {
        eprintln!(
            "warning: part {} is infeasible on this jig: {}",
            plan.part, r.message
        );
    }
    let params = DropParams::from_config(&cell, WhatIf::None);
    let mut rng = softjig_shared::rng::Rng::new(seed);
    let rests = softjig_model::resting::resting_poses(&part, &params, drops, &mut rng)?;
    let gripper = &planner.gripper;
    let grasps = crate::pick::candidates(&part, gripper, &cell.planner)?;
    let shape = JigShape::new(&planner.jig, plan.d_star_mm * 1e-3);
    let cavity = plan.cavity_frame.to_iso();
    let ddp = cavity.inverse() * plan.ddp.to_iso();
    let part_shape = part
        .mesh
        .trimesh()
        .ok_or_else(|| format!("part {}: its mesh is not a collision shape", part.id))?;
    let mut rows = Vec::new();
    for rest in &rests.poses {
        let (found, free) = crate::pick::best(
            &grasps,
            gripper,
            &part_shape,
            &rest.example,
            &part.com,
            |g, k| crate::pick::transfer(g, k, gripper, &planner.jig, &shape, &ddp),
        );
        let mut row = serde_json::json!({
            "down_part": [rest.down.x, rest.down.y, rest.down.z],
            "fraction": rest.fraction,
            "com_height_mm": rest.com_height_m * 1e3,
            "free_on_table": free,
        });
        match found {
            Ok((p, at_ddp)) => {
                let at_ddp = cavity * at_ddp;
                row["pick"] = serde_json::json!({
                    "tcp_table": PoseMm::from_iso(&p.tcp),
                    "tilt_deg": p.tilt_deg,
                    "width_mm": grasps[p.grasp].width() * 1e3,
                    "com_offset_mm": p.com_offset * 1e3,
                });
                row["at_ddp"] = serde_json::json!({
                    "tcp_jig": PoseMm::from_iso(&at_ddp),
                    "tilt_deg": crate::pick::tilt_deg(&at_ddp),
                });
            }
            Err(why) => row["reason"] = why.into(),
        }
        rows.push(row);
    }
    if json {
        let out = serde_json::json!({
            "part": plan.part,
            "d_star_mm": plan.d_star_mm,
            "candidates": grasps.len(),
            "rests": rows,
            "unsettled": rests.unsettled,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "part {}: D* {:.0} mm, {} grasp candidates; per resting pose on the table (down, part frame):",
        plan.part,
        plan.d_star_mm,
        grasps.len()
    );
    println!(
        "{:<22} {:>6} {:>6}  best pick (tilt, width, off the COM) → at the DDP",
        "down", "share", "free"
    );
    for r in &rows {
        let d = &r["down_part"];
        let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        let what = match r.get("pick") {
            Some(p) => format!(
                "{:.0}°, {:.1} mm, {:.1} mm → {:.0}° from down",
                f(&p["tilt_deg"]),
                f(&p["width_mm"]),
                f(&p["com_offset_mm"]),
                f(&r["at_ddp"]["tilt_deg"])
            ),
            None => r["reason"].as_str().unwrap_or("").to_string(),
        };
        println!(
            "[{:>5.2} {:>5.2} {:>5.2}]  {:>5.0}% {:>6}  {what}",
            f(&d[0]),
            f(&d[1]),
            f(&d[2]),
            100.0 * f(&r["fraction"]),
            r["free_on_table"]
        );
    }
    Ok(())
}
