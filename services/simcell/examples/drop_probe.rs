//! Deterministic drops, one per catalog part: each part released exactly at its DDP (no grasp
//! uncertainty) into its cavity stamped at D*, with its position and angle error at rest, the
//! planner's margin and the wall time. Separates what the impact does from what the grasp
//! uncertainty does (`cargo xtask campaign` has both).
//!
//! `cargo run --release -p softjig-simcell --example drop_probe`; environment: `ONLY=abc` (parts),
//! `HFAC=0.005` (release at that fraction of the drop height: ~set down), `CLEAN=1` (no surface
//! noise or springback), `DT`, `K`, `REST`, `CORR`, `MU` (override `twin.physics_step_ms`,
//! `membrane_stiffness_kpa_per_mm`, `restitution`, `surface_noise_correlation_mm`,
//! `jig.membrane_friction`), `SPACING` (`planner.surface_spacing_mm`), `TILT` (`planner.tilt_check_deg`), `PEN=1` (instead of dropping, how deep the SPP's mesh cuts into the
//! jammed surface), `TRIALS=n` (after the exact release, n − 1 more with the grasp uncertainty), `SLIP`
//! (mm along +x, as the twin's failed-drop fault), `MESH=FILE@GRAMS` (a mesh in mm instead of
//! the catalog parts).

use nalgebra::{Isometry3, Translation3, Vector3};
use softjig_model::drop::{DropParams, PartSurface, WhatIf, drop_part, perturbed};
use softjig_model::part::Part;
use softjig_planner::plan::Planner;
use softjig_shared::config::{CellConfig, LengthUnit, PartCatalog, PartConfig, PartModel};
use softjig_shared::rng::Rng;
use softjig_simcell::jig::JigModel;

fn env(k: &str) -> Option<f64> {
    let v = std::env::var(k).ok()?;
    Some(
        v.parse()
            .unwrap_or_else(|_| panic!("{k}={v}: not a number")),
    )
}

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cell = CellConfig::load(&root.join("config/cell.toml")).unwrap();
    if std::env::var("CLEAN").is_ok() {
        cell.twin.surface_noise_mm = 0.0;
        cell.twin.springback_fraction = 0.0;
    }
    if let Some(v) = env("CORR") {
        cell.twin.surface_noise_correlation_mm = v;
    }
    if let Some(v) = env("DT") {
        cell.twin.physics_step_ms = v;
    }
    if let Some(v) = env("K") {
        cell.twin.membrane_stiffness_kpa_per_mm = v;
    }
    if let Some(v) = env("REST") {
        cell.twin.restitution = v;
    }
    if let Some(v) = env("SPACING") {
        cell.planner.surface_spacing_mm = v;
    }
    if let Some(v) = env("TILT") {
        cell.planner.tilt_check_deg = v;
    }
    if let Some(v) = env("MU") {
        cell.jig.membrane_friction = v;
    }
    let catalog = PartCatalog::load_dir(&root.join("config/parts")).unwrap();
    let planner = Planner::new(&cell);
    let hfac = env("HFAC").unwrap_or(1.0);
    let trials = env("TRIALS").unwrap_or(1.0) as usize;
    let only = std::env::var("ONLY").unwrap_or("abcdefghij".into());
    let mut parts: Vec<PartConfig> = only
        .chars()
        .map(|c| catalog.get(&c.to_string()).unwrap().clone())
        .collect();
    if let Ok(m) = std::env::var("MESH") {
        let (file, grams) = m.rsplit_once('@').expect("MESH=FILE@GRAMS");
        let file = std::path::PathBuf::from(file);
        parts = vec![PartConfig {
            id: file.file_stem().unwrap().to_string_lossy()[..2].to_string(),
            name: m.clone(),
            mass_g: grams.parse().expect("MESH=FILE@GRAMS"),
            size_mm: None,
            com_override_mm: None,
            model: PartModel::Mesh {
                file: file.clone(),
                unit: LengthUnit::Millimetre,
            },
            source: file,
        }];
    }
    for cfg in &parts {
        let id = &cfg.id;
        let part = Part::build(cfg, 2.0 * planner.jig.ring_radius).unwrap();
        println!(
            "{id}: symmetry axis {:?}",
            part.symmetry_axis().map(|a| [a.x, a.y, a.z])
        );
        let plan = planner.plan(&part, cell.planner.lambda).unwrap();
        let mut jig = JigModel::new(&cell);
        let apex = jig.jig.apex(plan.d_star_mm * 1e-3);
        jig.press_and_jam([apex.x, apex.y, apex.z]);
        let spp = plan.spp.to_iso();
        let ddp = plan.ddp.to_iso();
        let dz = ddp.translation.vector - spp.translation.vector;
        let slip = Vector3::x() * (env("SLIP").unwrap_or(0.0) * 1e-3);
        let release = Isometry3::from_parts(
            Translation3::from(spp.translation.vector + dz * hfac + slip),
            ddp.rotation,
        );
        if std::env::var("PEN").is_ok() {
            let (mut worst, mut below) = (f64::MIN, 0usize);
            for t in &part.mesh.triangles {
                let [a, b, c] = t.map(|i| spp * part.mesh.vertices[i as usize]);
                for i in 0..=10 {
                    for j in 0..=(10 - i) {
                        let (u, v) = (i as f64 / 10.0, j as f64 / 10.0);
                        let p = a + (b - a) * u + (c - a) * v;
                        let d = jig.height(p.x, p.y) - p.z;
                        worst = worst.max(d);
                        if d > 0.0 {
                            below += 1;
                        }
                    }
                }
            }
            println!(
                "{id}: deepest point of the mesh below the surface at the SPP {:.2} mm ({below} samples below)",
                worst * 1e3
            );
            continue;
        }
        let params = DropParams::from_config(&cell, WhatIf::None);
        let sp = PartSurface::new(&part).unwrap();
        let mut rng = Rng::new(1);
        for trial in 0..trials {
            // Trial 0 is the exact release; the others add the grasp uncertainty.
            let release = if trial == 0 {
                release
            } else {
                let t = &cell.twin;
                let (sm, sr) = (t.release_sigma_mm * 1e-3, t.release_sigma_deg.to_radians());
                perturbed(&release, sm, sr, &mut rng)
            };
            let t0 = std::time::Instant::now();
            let out = drop_part(&jig.surface, &part, &sp, &release, &params, &mut rng).unwrap();
            let (pe, ae) = part.pose_error(&spp, &out.pose);
            let (c0, c1) = (spp * part.com, out.pose * part.com);
            let full = (spp.rotation.inverse() * out.pose.rotation)
                .angle()
                .to_degrees();
            println!(
                "{id}#{trial}: {:.2} mm {:.2} deg (full turn {full:.1} deg, COM moved {:.1?} mm) settled {} t {:.2} wall {:.2}s margin {:.2} patches {}",
                pe * 1e3,
                ae.to_degrees(),
                ((c1 - c0) * 1e3).as_slice(),
                out.settled,
                out.time_s,
                t0.elapsed().as_secs_f64(),
                plan.margin,
                sp.len()
            );
        }
    }
}
