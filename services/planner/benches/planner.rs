//! `cargo xtask bench planner`: the whole plan (seats, stability, grasps, depth scan) for each
//! of the ten catalog parts, built from config/parts/ with the default cell. Prints a table and
//! writes `target/bench/planner.json`: `{"parts": [{"part", "total_ms", "per_depth_ms",
//! "stages"}], "total_ms"}`, `stages` the plan's [`Profile`](softjig_planner::plan::Profile)
//! (ms per stage, the drops simulated), printed as a table per stage and part. Part building (mesh, mass properties) is timed apart from planning.

use softjig_model::part::Part;
use softjig_planner::plan::Planner;
use softjig_shared::config::{CellConfig, PartCatalog};
use std::path::Path;
use std::time::Instant;

fn main() {
    let json = softjig_shared::bench::json_path();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cell = CellConfig::load(&root.join("config/cell.toml")).expect("config/cell.toml");
    let catalog = PartCatalog::load_dir(&root.join("config/parts")).expect("config/parts");
    let t_setup = Instant::now();
    let planner = Planner::new(&cell);
    planner.shapes();
    let setup_ms = t_setup.elapsed().as_secs_f64() * 1e3;
    let depths = planner.depths().len();
    println!(
        "planner benchmark: {} parts, {depths} depths each, jig model and collision shapes {setup_ms:.1} ms",
        catalog.parts.len()
    );
    println!(
        "{:<6} {:>9} {:>10} {:>13} {:>8} {:>9}",
        "part", "build_ms", "total_ms", "per_depth_ms", "D*_mm", "accepted"
    );
    let mut rows = Vec::new();
    let mut profiles = Vec::new();
    let mut total = 0.0;
    for cfg in &catalog.parts {
        let t0 = Instant::now();
        let part = Part::build(cfg, 2.0 * planner.jig.ring_radius).expect("part");
        let build_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let (plan, profile) = planner.plan_profiled(&part, cell.planner.lambda);
        let plan = plan.expect("plan");
        let ms = t1.elapsed().as_secs_f64() * 1e3 + build_ms;
        total += ms;
        println!(
            "{:<6} {:>9.1} {:>10.1} {:>13.2} {:>8.1} {:>9}",
            cfg.id,
            build_ms,
            ms,
            ms / depths as f64,
            plan.d_star_mm,
            format!("{:?}", plan.accepted_by).to_lowercase()
        );
        rows.push(
            serde_json::json!({"part": cfg.id, "total_ms": ms, "per_depth_ms": ms / depths as f64,
            "build_ms": build_ms, "d_star_mm": plan.d_star_mm, "stages": profile}),
        );
        profiles.push((cfg.id.clone(), profile));
    }
    println!("all ten: {total:.1} ms (target: under 2000 ms in release on the 2-core VM)");
    // Where the time went: ms per stage and part, the sum over the parts last.
    let names: Vec<&str> = softjig_planner::plan::Profile::default()
        .rows()
        .iter()
        .map(|r| r.0)
        .collect();
    print!("{:<20}", "stage, ms");
    for (id, _) in &profiles {
        print!(" {id:>7}");
    }
    println!(" {:>8}", "sum");
    for (i, name) in names.iter().enumerate() {
        print!("{name:<20}");
        let mut sum = 0.0;
        for (_, p) in &profiles {
            let ms = p.rows()[i].1;
            sum += ms;
            print!(" {ms:>7.0}");
        }
        println!(" {sum:>8.0}");
    }
    print!("{:<20}", "drops simulated");
    for (_, p) in &profiles {
        print!(" {:>7}", p.drops);
    }
    println!(" {:>8}", profiles.iter().map(|p| p.1.drops).sum::<u32>());
    if let Some(path) = json {
        let doc = serde_json::json!({"parts": rows, "total_ms": total, "jig_model_ms": setup_ms,
            "depths": depths, "threads": std::thread::available_parallelism().map_or(1, |n| n.get().min(2))});
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).expect("write json");
        println!("wrote {path}");
    }
}
