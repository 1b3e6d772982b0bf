//! The planner through its CLI and as a process: every catalog part and every real CAD mesh
//! plans without failure (the paper: "applied without failure to all ten objects"), a
//! degenerate mesh and a malformed contact file are rejected with the file named, and the
//! `planner` process answers a plan request over iceoryx2.

use iceoryx2::prelude::*;
use serde_json::Value;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::msg::{PlanRequest, StabilityTest, Text};
use softjig_shared::topics::{PlanRequests, Plans};
use softjig_tests::{
    InstanceGuard, TempDir, bin_dir, sim_topology_file, spawn_service, unique_instance,
};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn planner(args: &[&str]) -> Output {
    Command::new(bin_dir().join("planner"))
        .current_dir(repo())
        .args(args)
        .output()
        .expect("run planner")
}

fn plan_json(args: &[&str]) -> Value {
    let out = planner(args);
    assert!(
        out.status.success(),
        "planner {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("plan JSON")
}

/// The plan's documented keys, and values that make sense.
fn check_plan(p: &Value, stroke_mm: f64) {
    for key in [
        "part",
        "d_star_mm",
        "lambda",
        "accepted_by",
        "margin",
        "n_grasps",
        "settled",
        "returns_after_tilt",
        "drop_check",
        "feasible",
        "reasons",
        "drop_height_mm",
        "spp",
        "ddp",
        "scan",
    ] {
        assert!(p.get(key).is_some(), "plan lacks {key}: {p}");
    }
    let d = p["d_star_mm"].as_f64().unwrap();
    assert!((8.0..=30.0).contains(&d), "D* {d} outside the scan");
    assert!((p["drop_height_mm"].as_f64().unwrap() - 2.0 * d).abs() < 1e-9);
    let accepted = p["accepted_by"].as_str().unwrap();
    assert!(accepted == "wrench" || accepted == "polygon", "{accepted}");
    assert!(p["margin"].as_f64().unwrap() > 0.0);
    let (spp, ddp) = (&p["spp"]["position_mm"], &p["ddp"]["position_mm"]);
    assert!((ddp[2].as_f64().unwrap() - spp[2].as_f64().unwrap() - 2.0 * d).abs() < 1e-6);
    let q: Vec<f64> = p["spp"]["quat_wxyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-9);
    let scan = p["scan"].as_array().unwrap();
    assert_eq!(scan.len(), 23, "8..=30 mm by 1 mm");
    for row in scan {
        for key in [
            "depth_mm",
            "accepted_by",
            "margin",
            "n_grasps",
            "settled",
            "returns_after_tilt",
            "score",
            "drops_landed",
        ] {
            assert!(row.get(key).is_some(), "scan row lacks {key}");
        }
    }
    // The depths are taken best first: a free grasp, then a seat that settled and passed
    // the tilt check, then one that settled; then the score. The drop check runs down that
    // order (at most 6 depths) and stops at the first depth where all 3 drops land; D* is
    // the first depth with the most landings.
    let tier = |r: &Value| {
        let settled = r["settled"].as_bool().unwrap();
        let returns = r["returns_after_tilt"].as_bool().unwrap();
        (r["n_grasps"].as_u64() == Some(0), !settled, !returns)
    };
    let mut order: Vec<&Value> = scan.iter().filter(|r| r["score"].is_f64()).collect();
    order.sort_by(|a, b| {
        let (sa, sb) = (a["score"].as_f64().unwrap(), b["score"].as_f64().unwrap());
        tier(a).cmp(&tier(b)).then(sb.total_cmp(&sa))
    });
    let checked: Vec<u64> = order
        .iter()
        .map_while(|r| r["drops_landed"].as_u64())
        .collect();
    let n_checked = scan.iter().filter(|r| r["drops_landed"].is_u64()).count();
    let check = &p["drop_check"];
    assert_eq!(check["trials"].as_u64(), Some(3));
    assert_eq!(check["needed"].as_u64(), Some(2));
    let landed = check["landed"].as_u64().unwrap();
    let seats = check["seats_dropped"].as_u64().unwrap() as usize;
    let at_d = scan
        .iter()
        .find(|r| r["depth_mm"].as_f64() == Some(d))
        .unwrap();
    assert_eq!(at_d["drops_landed"].as_u64(), Some(landed));
    if seats == n_checked {
        // Only the chosen seats were dropped.
        assert!(
            (1..=6).contains(&checked.len()) && checked.len() == n_checked,
            "the drop check ran on a prefix of the order: {checked:?} of {n_checked}"
        );
        let most = *checked.iter().max().unwrap();
        assert!(
            checked[..checked.len() - 1].iter().all(|&n| n < 3),
            "{checked:?}"
        );
        let at = checked.iter().position(|&n| n == most).unwrap();
        assert_eq!(order[at]["depth_mm"].as_f64(), Some(d), "{checked:?}");
        assert_eq!(landed, most);
    } else {
        // No chosen seat landed 2 of 3, so other seats were dropped: D*'s row is the one that
        // landed most, and every other dropped row fell short.
        assert!(seats > n_checked && n_checked <= 6 + 1, "{check}");
        for r in scan.iter().filter(|r| r["drops_landed"].is_u64()) {
            if r["depth_mm"].as_f64() != Some(d) {
                assert!(r["drops_landed"].as_u64().unwrap() < 2, "{r}");
            }
        }
    }
    assert_eq!(p["feasible"].as_bool(), Some(landed >= 2), "{p}");
    if let Some(g) = p["regrasp"].as_object() {
        assert!(g["width_mm"].as_f64().unwrap() <= stroke_mm);
    }
    assert!(p["n_grasps"].as_u64().unwrap() > 0, "a regrasp exists: {p}");
    // The part rests in the jig: on the cavity, nothing beyond the ring (55 mm).
    let contacts = p["contacts"].as_array().unwrap();
    assert!(contacts.iter().any(|c| c["surface"] == "cavity"), "{p}");
    for c in contacts {
        let x = c["point_mm"][0].as_f64().unwrap();
        let y = c["point_mm"][1].as_f64().unwrap();
        assert!(x.hypot(y) < 55.0, "a contact off the membrane: {c}");
    }
}

#[test]
fn every_catalog_part_plans_without_failure() {
    for id in ["a", "b", "c", "d", "e", "f", "g", "h", "i", "j"] {
        let p = plan_json(&["plan", "--part", id, "--json"]);
        assert_eq!(p["part"], id);
        check_plan(&p, 85.0);
        assert!(p["warnings"].as_array().unwrap().is_empty());
        // The drop check found a depth where all three simulated drops land (the exact one and
        // both perturbed ones) for every part but the terminal block d, whose best depth lands
        // the exact drop and one of the two perturbed ones.
        let landed = p["drop_check"]["landed"].as_u64().unwrap();
        let wanted = if id == "d" { 2 } else { 3 };
        assert!(
            landed >= wanted,
            "{id}: {landed} of 3 simulated drops landed"
        );
    }
}

/// `planner plan --export DIR` writes a scene that trimesh (PyPI, no softjig code) loads as it
/// is: the part mesh is closed with the plan's volume and COM, the surface mesh is its grid,
/// and the part placed at its SPP rests on that surface at the plan's contacts.
#[test]
fn an_exported_scene_loads_in_trimesh_and_agrees_with_its_plan() {
    let dir = TempDir::new("planner-export");
    let out = dir.path().join("scene");
    let p = plan_json(&[
        "plan",
        "--part",
        "g",
        "--json",
        "--export",
        out.to_str().unwrap(),
    ]);
    let got = softjig_tests::venv_json("scene_check.py", &[out.as_os_str()]);
    let scene: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    assert_eq!(scene["part"], "g");
    assert!((f(&scene, "d_star_m") * 1e3 - f(&p, "d_star_mm")).abs() < 1e-9);
    assert_eq!(got["part_watertight"], true, "{got}");
    let volume = f(&scene, "volume_m3");
    assert!(
        (f(&got, "part_volume_m3") - volume).abs() < 1e-4 * volume,
        "trimesh's volume {got} vs the plan's {volume}"
    );
    for k in 0..3 {
        let (a, b) = (
            got["part_com_m"][k].as_f64().unwrap(),
            scene["com_part_m"][k].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-5, "COM[{k}]: trimesh {a}, plan {b}");
    }
    let n = scene_grid_n(&out);
    assert_eq!(
        got["surface_triangles"].as_u64().unwrap(),
        (2 * (n - 1) * (n - 1)) as u64
    );
    assert!(f(&got, "surface_z_error_m") < 1e-6, "{got}");
    // The part at its SPP: on the surface, not in it (the grid's cells follow the seat's
    // exact surface to a fraction of a mm), touching it where the plan says.
    assert!(got["contacts"].as_u64().unwrap() >= 3, "{got}");
    assert!(f(&got, "min_clearance_m") > -0.3e-3, "{got}");
    assert!(f(&got, "contact_to_surface_m") < 0.5e-3, "{got}");
    // A contact is a surface point the part is within the band of along the normal; the
    // cavity's faces are at 54.7°, so up to twice the band straight down.
    assert!(
        f(&got, "contact_to_part_m") < 2.0 * f(&scene, "contact_band_m"),
        "{got}"
    );
    assert!((f(&got, "ddp_above_spp_m") - f(&scene, "drop_height_m")).abs() < 1e-9);
}

/// A cell config with `planner.surface_sampling = "shape"`, in `dir`.
fn shape_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("config/cell.toml")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("surface_sampling"))
        .expect("config/cell.toml sets planner.surface_sampling");
    let path = dir.join("shape.toml");
    let shaped = text.replace(line, r#"surface_sampling = "shape""#);
    std::fs::write(&path, shaped).unwrap();
    path
}

/// What a plan decides, for comparing two: D*, feasibility, the drop check, the free grasps,
/// the margin, the SPP.
fn decided(p: &Value) -> (f64, bool, Value, u64, f64, Vec<f64>) {
    let spp = p["spp"]["position_mm"]
        .as_array()
        .unwrap()
        .iter()
        .chain(p["spp"]["quat_wxyz"].as_array().unwrap())
        .map(|v| v.as_f64().unwrap())
        .collect();
    (
        p["d_star_mm"].as_f64().unwrap(),
        p["feasible"].as_bool().unwrap(),
        p["drop_check"].clone(),
        p["n_grasps"].as_u64().unwrap(),
        p["margin"].as_f64().unwrap(),
        spp,
    )
}

fn same_plan(what: &str, a: &Value, b: &Value) {
    let (a, b) = (decided(a), decided(b));
    assert!(
        (a.0 - b.0).abs() < 1e-9,
        "{what}: D* {} against {} mm",
        a.0,
        b.0
    );
    assert_eq!(
        (a.1, &a.2, a.3),
        (b.1, &b.2, b.3),
        "{what}: feasible, drop check, free grasps"
    );
    // The stated tolerance (docs/planner.md): the margin to 1 % of its value, the SPP to
    // 0.05 mm and 0.1° (both plans here agree to the JSON's last digits; the margin's search
    // and the settle are iterative, so rounding may still move them a little).
    assert!(
        (a.4 - b.4).abs() <= 1e-2 * a.4.abs().max(1e-9),
        "{what}: margin {} against {}",
        a.4,
        b.4
    );
    let moved = (0..3)
        .map(|k| (a.5[k] - b.5[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let dot: f64 = (3..7).map(|k| a.5[k] * b.5[k]).sum();
    let turned = 2.0 * dot.abs().min(1.0).acos().to_degrees();
    assert!(
        moved < 0.05 && turned < 0.1,
        "{what}: the SPP {moved:.4} mm and {turned:.4}° apart"
    );
}

#[test]
fn with_the_shape_sampling_a_mesh_split_finer_plans_the_same() {
    let dir = TempDir::new("planner-tessellation");
    let config = shape_config(dir.path());
    let config = config.to_str().unwrap();
    let write = |name: &str, mesh: &softjig_model::mesh::Mesh| {
        let path = dir.path().join(name);
        std::fs::write(&path, mesh.to_binary_stl(name)).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let plan = |mesh: &str, mass_g: &str| {
        plan_json(&[
            "plan", "--config", config, "--mesh", mesh, "--unit", "m", "--mass-g", mass_g, "--json",
        ])
    };
    // The issue's cube: 12 triangles, and each split into 64 (the mesh sampling planned D*
    // 16 and 13 mm, 2 and 13 free grasps).
    let cube = softjig_model::mesh::Mesh::cube(0.02);
    let split = softjig_model::sampling::subdivide(&softjig_model::sampling::subdivide(
        &softjig_model::sampling::subdivide(&cube),
    ));
    same_plan(
        "a 20 mm cube as 12 and as 768 triangles",
        &plan(&write("cube.stl", &cube), "21.6"),
        &plan(&write("cube-split.stl", &split), "21.6"),
    );
    // A catalog part as the planner builds it, and that mesh with every triangle split in
    // four, as OBJ at full precision.
    let catalog =
        softjig_shared::config::PartCatalog::load_dir(&repo().join("config/parts")).unwrap();
    let d = softjig_model::part::Part::build(catalog.get("d").unwrap(), 0.2).unwrap();
    let obj = |name: &str, mesh: &softjig_model::mesh::Mesh| {
        let mut text = String::new();
        for v in &mesh.vertices {
            text += &format!("v {:e} {:e} {:e}\n", v.x, v.y, v.z);
        }
        for t in &mesh.triangles {
            text += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let (pa, pb) = (
        plan(&obj("d.obj", &d.mesh), "12"),
        plan(
            &obj("d-split.obj", &softjig_model::sampling::subdivide(&d.mesh)),
            "12",
        ),
    );
    same_plan("part d as built and split in four", &pa, &pb);
}

fn scene_grid_n(dir: &Path) -> usize {
    let grid: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("surface.json")).unwrap()).unwrap();
    let n = grid["n"].as_u64().unwrap() as usize;
    assert_eq!(grid["z_m"].as_array().unwrap().len(), n);
    n
}

#[test]
fn every_real_cad_mesh_plans_a_seat_that_lands_with_its_repairs_named() {
    // tests/data/o2ac-meshes/parts: the six meshes as exported, each with the mass of its
    // counterpart in the paper's table. Each plan's seat lands at least 2 of its 3 simulated
    // drops (feasible); the multi-body ones (07, 11, 13) and the shaft land only with seats
    // other than the most stable one at their depths, which the drop check tries when no
    // chosen seat lands.
    let dir = repo().join("tests/data/o2ac-meshes/parts");
    let cases = [
        ("o2ac-04", Some("reversed the winding"), false),
        ("o2ac-05", None, false),
        ("o2ac-07", Some("5 bodies"), true),
        ("o2ac-08", None, true),
        ("o2ac-11", Some("not watertight"), true),
        ("o2ac-13", Some("3 bodies"), true),
    ];
    for (id, warning, other_seat) in cases {
        let path = dir.join(format!("{id}.toml"));
        let p = plan_json(&["plan", "--part", path.to_str().unwrap(), "--json"]);
        assert_eq!(p["part"], id);
        check_plan(&p, 85.0);
        assert_eq!(p["feasible"], true, "{id}: {}", p["reasons"]);
        assert!(p["reasons"].as_array().unwrap().is_empty());
        let landed = p["drop_check"]["landed"].as_u64().unwrap();
        assert!(landed >= 2, "{id}: {landed} of 3 simulated drops landed");
        let seats = p["drop_check"]["seats_dropped"].as_u64().unwrap();
        let rows = p["scan"].as_array().unwrap();
        let chosen = rows.iter().filter(|r| r["drops_landed"].is_u64()).count() as u64;
        assert_eq!(
            seats > chosen,
            other_seat,
            "{id}: {seats} seats dropped, {chosen} chosen"
        );
        let warnings: Vec<&str> = p["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap())
            .collect();
        if let Some(w) = warning {
            assert!(
                warnings.iter().any(|x| x.contains(w)),
                "{id}: expected a warning with {w:?}, got {warnings:?}"
            );
        }
    }
}

#[test]
fn an_infeasible_plan_says_why_on_stderr_and_exits_3() {
    let dir = TempDir::new("planner-infeasible");
    let run = |extra: &str, part: &str| {
        let cfg = dir.path().join("cell.toml");
        let base = std::fs::read_to_string(repo().join("config/cell.toml")).unwrap();
        let mut doc: toml::Table = base.parse().unwrap();
        for (section, key, value) in toml::from_str::<toml::Table>(extra)
            .unwrap()
            .into_iter()
            .flat_map(|(s, t)| {
                let t = t.as_table().unwrap().clone();
                t.into_iter().map(move |(k, v)| (s.clone(), k, v))
            })
        {
            doc[&section].as_table_mut().unwrap().insert(key, value);
        }
        std::fs::write(&cfg, toml::to_string(&doc).unwrap()).unwrap();
        planner(&[
            "--config",
            cfg.to_str().unwrap(),
            "plan",
            "--part",
            part,
            "--json",
        ])
    };
    // Part d's best seat lands 2 of 3: asked for 3, with no other seat to try, it is infeasible.
    let out = run(
        "[planner]\ndrop_check_min_landed = 3\ndrop_check_alternatives = 0\n",
        "d",
    );
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p: Value = serde_json::from_slice(&out.stdout).expect("the plan is still printed");
    assert_eq!(p["feasible"], false);
    assert_eq!(p["reasons"][0]["code"], "no_landing_seat");
    let msg = p["reasons"][0]["message"].as_str().unwrap();
    assert!(
        msg.contains("no seat lands 3 of 3 drops (best 2 at"),
        "{msg}"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("part d is infeasible on this jig: no seat lands 3 of 3"),
        "{err}"
    );
    // A gripper that opens 2 mm (and a stamp handle it can still hold): no grasp of the 10 mm
    // shaft is free at any depth.
    let out = run(
        "[gripper]\nstroke_mm = 2.0\n[stamp]\nhandle_width_mm = 1.5\n",
        "g",
    );
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(p["n_grasps"], 0);
    let codes: Vec<&str> = (p["reasons"].as_array().unwrap().iter())
        .map(|r| r["code"].as_str().unwrap())
        .collect();
    assert!(codes.contains(&"no_free_grasp"), "{codes:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("no free grasp at"));
}

#[test]
fn degenerate_and_oversized_meshes_are_rejected_with_the_file_named() {
    let dir = TempDir::new("planner-bad");
    // A flat square: two triangles, zero volume.
    let flat = dir.path().join("flat.stl");
    std::fs::write(
        &flat,
        "solid f\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 10 0 0\nvertex 10 10 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 10 10 0\nvertex 0 10 0\nendloop\nendfacet\nendsolid f\n",
    )
    .unwrap();
    let out = planner(&[
        "plan",
        "--mesh",
        flat.to_str().unwrap(),
        "--mass-g",
        "10",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("flat.stl") && err.contains("volume"), "{err}");
    // A NaN vertex.
    let nan = dir.path().join("nan.obj");
    std::fs::write(
        &nan,
        "v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    let out = planner(&["plan", "--mesh", nan.to_str().unwrap(), "--mass-g", "10"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("non-finite"));
    // The shaft in metres read as millimetres is 75 m long: larger than the jig. And the other
    // way round, a 75 mm shaft read as metres.
    let shaft = repo().join("tests/data/o2ac-meshes/08_KZAF1075NA4WA55GA20AA0.stl");
    let out = planner(&[
        "plan",
        "--mesh",
        shaft.to_str().unwrap(),
        "--mass-g",
        "45",
        "--unit",
        "m",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("larger than the jig"));
    // A bad mass.
    let out = planner(&["plan", "--mesh", shaft.to_str().unwrap(), "--mass-g", "-3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mass_g"));
    // Masses no solid of the shaft's volume has: 1000 kg, 1 µg. The density is named.
    for mass in ["1e6", "1e-6"] {
        let out = planner(&["plan", "--mesh", shaft.to_str().unwrap(), "--mass-g", mass]);
        assert_eq!(out.status.code(), Some(2), "--mass-g {mass}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("kg/m³") && err.contains("08_KZAF"), "{err}");
    }
    // --mass-g does nothing for a catalog part: refused, not ignored.
    let out = planner(&["plan", "--part", "a", "--mass-g", "5"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--mass-g applies to --mesh only"));
}

#[test]
fn stability_cli_evaluates_a_contact_set_and_names_bad_fields() {
    let dir = TempDir::new("planner-stab");
    // A 20 mm cube in a cube corner (its diagonal vertical), friction 1.97: the four corners of
    // each lower face, normals along the cube's axes, rotated so that (1,1,1) is up.
    let s = 0.02;
    let r = nalgebra::Rotation3::rotation_between(
        &nalgebra::Vector3::new(1.0, 1.0, 1.0),
        &nalgebra::Vector3::z(),
    )
    .unwrap();
    let mut contacts = Vec::new();
    for axis in 0..3 {
        for (a, b) in [(0.0, 0.0), (s, 0.0), (0.0, s), (s, s)] {
            let mut p = nalgebra::Vector3::zeros();
            p[(axis + 1) % 3] = a;
            p[(axis + 2) % 3] = b;
            let (p, n) = (r * p, r * nalgebra::Vector3::ith(axis, 1.0));
            contacts.push(serde_json::json!({"point": [p.x, p.y, p.z], "normal": [n.x, n.y, n.z]}));
        }
    }
    let com = r * nalgebra::Vector3::new(s, s, s) / 2.0;
    let file = dir.path().join("cube.json");
    let set = serde_json::json!({"contacts": contacts, "com": [com.x, com.y, com.z],
        "mass_kg": 0.06, "mu": 1.97, "torque_scale_m": s});
    std::fs::write(&file, set.to_string()).unwrap();
    let out = planner(&["stability", "--contacts", file.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["wrench_holds"], true);
    assert_eq!(v["accepted_by"], "wrench");
    assert_eq!(v["margin_unit"], "weight");
    assert!(v["margin"].as_f64().unwrap() > 0.0);
    // A tall part on a tiny tripod, COM off its support: not stable by either test.
    let tip = serde_json::json!({"contacts": [
            {"point": [0.001, 0.0, 0.0], "normal": [0, 0, 1]},
            {"point": [-0.0005, 0.00087, 0.0], "normal": [0, 0, 1]},
            {"point": [-0.0005, -0.00087, 0.0], "normal": [0, 0, 1]}],
        "com": [0.003, 0.0, 0.05], "mass_kg": 0.05, "mu": 1.97, "torque_scale_m": 0.05});
    // The verdict on a contact set, as JSON.
    let verdict = |set: &Value| -> Value {
        std::fs::write(&file, set.to_string()).unwrap();
        let out = planner(&["stability", "--contacts", file.to_str().unwrap(), "--json"]);
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let v = verdict(&tip);
    assert_eq!(v["wrench_holds"], false);
    assert_eq!(v["accepted_by"], "none");
    // Without friction the tripod cannot hold the weight; the COM over its support polygon
    // passes the fallback, its margin in mm as in a plan.
    let flat = serde_json::json!({"contacts": [
            {"point": [0.01, 0.0, 0.0], "normal": [0, 0, 1]},
            {"point": [-0.005, 0.0087, 0.0], "normal": [0, 0, 1]},
            {"point": [-0.005, -0.0087, 0.0], "normal": [0, 0, 1]}],
        "com": [0.0, 0.0, 0.01], "mass_kg": 0.05, "mu": 0.0, "torque_scale_m": 0.02});
    let v = verdict(&flat);
    assert_eq!(
        (v["accepted_by"].as_str(), v["margin_unit"].as_str()),
        (Some("polygon"), Some("mm")),
        "{v}"
    );
    assert!(
        (v["margin"].as_f64().unwrap() - 5.0).abs() < 0.01,
        "the inradius, 5 mm: {v}"
    );
    // A contact a metre off (a typo, or millimetres) is an error naming it.
    let mut far = flat.clone();
    far["contacts"][0]["point"] = serde_json::json!([1e308, 0.0, 0.0]);
    std::fs::write(&file, far.to_string()).unwrap();
    let out = planner(&["stability", "--contacts", file.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("contacts[0].point") && err.contains("1 m from the COM"),
        "{err}"
    );
    // Malformed: a missing field, a zero normal.
    std::fs::write(
        &file,
        r#"{"contacts": [], "com": [0,0,0], "mass_kg": 1, "mu": 1}"#,
    )
    .unwrap();
    let out = planner(&["stability", "--contacts", file.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cube.json") && err.contains("torque_scale_m"),
        "{err}"
    );
    std::fs::write(
        &file,
        r#"{"contacts": [{"point": [0,0,0], "normal": [0,0,0]}], "com": [0,0,0], "mass_kg": 1, "mu": 1, "torque_scale_m": 0.1}"#,
    )
    .unwrap();
    let out = planner(&["stability", "--contacts", file.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("contacts[0].normal"));
}

#[test]
fn planner_process_answers_a_plan_request_over_iceoryx2() {
    let instance = unique_instance("plan");
    let _guard = InstanceGuard(instance.clone());
    let topology = sim_topology_file();
    let dir = TempDir::new("planner-rrd");
    let rrd = dir.path().join("planner.rrd");
    let sink = format!("save:{}", rrd.display());
    let mut child = spawn_service(
        "planner",
        &topology,
        &instance,
        &["--rerun".as_ref(), sink.as_ref()],
    );
    let node = ipc::node(&instance, softjig_shared::ServiceId::Supervisor, false).expect("node");
    let requests = Pub::<PlanRequests>::open(&node).expect("pub");
    let plans = Sub::<Plans>::open(&node).expect("sub");
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("ws");
    let _g = waitset
        .attach_notification(plans.listener())
        .expect("attach");
    let deadline = Instant::now() + Duration::from_secs(180);
    let mut got: Vec<softjig_shared::msg::CavityPlan> = Vec::new();
    while got.len() < 3 && Instant::now() < deadline {
        // Re-sent until answered: a request sent before the planner subscribed is not seen;
        // the planner answers each request id once. Request 3 is asked ahead (one thread).
        for (id, part, ahead) in [(1u64, "g", false), (2, "nope", false), (3, "g", true)] {
            if !got.iter().any(|p| p.request_id == id) {
                requests
                    .send(PlanRequest {
                        request_id: id,
                        part: Text::new(part),
                        lambda: f64::NAN,
                        ahead,
                    })
                    .expect("send");
            }
        }
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(200),
            )
            .expect("wait");
        plans.clear_events();
        while let Some(p) = plans.take().expect("take") {
            if !got.iter().any(|q| q.request_id == p.request_id) {
                got.push(p);
            }
        }
    }
    // The plans the cell waits for run at normal priority, those asked ahead behind it.
    let nice_of = |thread: &str| -> Option<i64> {
        let tasks = std::fs::read_dir(format!("/proc/{}/task", child.0.id())).ok()?;
        tasks.flatten().find_map(|t| {
            let comm = std::fs::read_to_string(t.path().join("comm")).ok()?;
            if comm.trim() != thread {
                return None;
            }
            // Field 19 of stat is the nice value; the command name (field 2) is in parentheses.
            let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
            let rest = stat.rsplit_once(')')?.1;
            rest.split_whitespace().nth(16)?.parse().ok()
        })
    };
    assert_eq!(
        nice_of("planner-now"),
        Some(0),
        "the urgent worker's niceness"
    );
    assert_eq!(
        nice_of("planner-ahead"),
        Some(10),
        "the ahead worker's niceness"
    );
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGINT) };
    assert!(
        child.0.wait().expect("exit").success(),
        "planner exits 0 on SIGINT"
    );
    let ok = got
        .iter()
        .find(|p| p.request_id == 1)
        .expect("plan for part g");
    assert!(ok.ok, "{}", ok.reason.as_str());
    assert!((0.008..=0.030).contains(&ok.d_star_m));
    assert_ne!(ok.accepted_by, StabilityTest::None);
    assert!((ok.drop_height_m - 2.0 * ok.d_star_m).abs() < 1e-9);
    // Planned on one thread, the same plan.
    let mut ahead = *got
        .iter()
        .find(|p| p.request_id == 3)
        .expect("plan asked ahead");
    ahead.request_id = 1;
    assert!(ahead == *ok, "one thread: {ahead:?}\ntwo: {ok:?}");
    let bad = got
        .iter()
        .find(|p| p.request_id == 2)
        .expect("answer for the unknown part");
    assert!(
        !bad.ok && bad.reason.as_str().contains("no part"),
        "{}",
        bad.reason.as_str()
    );
}

/// `bin args…` run from the repository root.
fn offline(bin: &str, args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join(bin))
        .current_dir(repo())
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {bin}: {e}"))
}

/// The one JSON object `bin args…` prints, having succeeded.
fn json_of(bin: &str, args: &[&str]) -> Value {
    let out = offline(bin, args);
    assert!(
        out.status.success(),
        "{bin} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// `simcell resting-poses --json`: one object per part, its poses' shares summing to one, each
/// down direction a unit vector; a bad count is bad input.
#[test]
fn resting_poses_cli_prints_each_part_s_poses_as_json() {
    let doc = json_of(
        "simcell",
        &["resting-poses", "--parts", "d", "--drops", "6", "--json"],
    );
    assert_eq!(doc["part"], "d");
    assert_eq!(doc["drops"], 6);
    let poses = doc["poses"].as_array().unwrap();
    let counted: u64 = poses.iter().map(|p| p["drops"].as_u64().unwrap()).sum();
    assert_eq!(counted + doc["unsettled"].as_u64().unwrap(), 6, "{doc}");
    let share: f64 = poses.iter().map(|p| p["fraction"].as_f64().unwrap()).sum();
    assert!(poses.is_empty() || (share - 1.0).abs() < 1e-9, "{doc}");
    for p in poses {
        let d: Vec<f64> = p["down_part"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(
            (d.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9,
            "{p}"
        );
        assert!(p["com_height_mm"].as_f64().unwrap() > 0.0, "{p}");
    }
    let bad = offline("simcell", &["resting-poses", "--drops", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--drops 0: must be 1 to 10000"));
}

/// `planner pick --json`: per resting pose of part d, the best pick from above (every box over
/// the table) with its TCP at the DDP within the arm's tilt, or why there is none; a bad count
/// is bad input.
#[test]
fn pick_cli_gives_each_resting_pose_a_pick_and_its_transfer_or_the_reason() {
    let doc = json_of(
        "planner",
        &["pick", "--part", "d", "--drops", "12", "--json"],
    );
    assert_eq!(doc["part"], "d");
    let rests = doc["rests"].as_array().unwrap();
    assert!(rests.len() >= 2, "{doc}");
    let mut transferred = 0;
    for r in rests {
        match (r.get("pick"), r.get("reason")) {
            (Some(p), None) => {
                transferred += 1;
                let max = softjig_planner::pick::MAX_TILT_DEG;
                assert!(p["tilt_deg"].as_f64().unwrap() <= max, "{r}");
                assert!(r["at_ddp"]["tilt_deg"].as_f64().unwrap() <= max, "{r}");
                // The TCP above the table: the fingertips reach 3 mm past the contacts.
                assert!(
                    p["tcp_table"]["position_mm"][2].as_f64().unwrap() > 0.0,
                    "{r}"
                );
                assert!(p["width_mm"].as_f64().unwrap() > 0.0, "{r}");
            }
            (None, Some(why)) => assert!(why.as_str().is_some_and(|w| !w.is_empty()), "{r}"),
            _ => panic!("a pick or a reason: {r}"),
        }
    }
    // Part d lies on its base or its top as often as not: one of them goes to the DDP as held.
    assert!(transferred >= 1, "{doc}");
    let bad = offline("planner", &["pick", "--part", "d", "--drops", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--drops 0: must be 1 to 10000"));
}

#[test]
fn campaign_cli_writes_its_json_table_and_plot() {
    let dir = TempDir::new("campaign");
    let out = Command::new(bin_dir().join("simcell"))
        .current_dir(repo())
        .args([
            "campaign",
            "--trials",
            "2",
            "--parts",
            "g,mesh:tests/data/o2ac-meshes/05_MBRFA30-2-P6.stl@19g",
            "--seed",
            "5",
            "--run-dir",
        ])
        .arg(dir.path())
        .output()
        .expect("run simcell campaign");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("campaign.json")).unwrap()).unwrap();
    let p = &doc["parts"][0];
    assert_eq!(p["part"], "g");
    assert_eq!(p["trials"], 2);
    let (s, rate) = (
        p["successes"].as_u64().unwrap(),
        p["rate"].as_f64().unwrap(),
    );
    assert!((rate - s as f64 / 2.0).abs() < 1e-12);
    // A bare mesh, planned by its file and mass, named by its file's stem.
    assert_eq!(doc["parts"][1]["part"], "05_MBRFA30-2-P6");
    assert_eq!(doc["parts"][1]["trials"], 2);
    assert!(doc["parts"][1]["infeasible"].is_null());
    let plan: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("plans/05_MBRFA30-2-P6.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(plan["mass_g"], 19.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("successes") && stdout.contains("05_MBRFA30-2-P6"));
    // Not a terminal: no progress bar in the captured stderr.
    assert!(!String::from_utf8_lossy(&out.stderr).contains("/4 drops"));
    let svg = std::fs::read_to_string(dir.path().join("campaign.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("(g)") && svg.contains("(05)"));
    // A bad part id is refused before any drop.
    let out = Command::new(bin_dir().join("simcell"))
        .current_dir(repo())
        .args(["campaign", "--parts", "zz", "--run-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("zz"));
}

/// `simcell campaign --lambda` plans and drops at each λ into its own folder, the planner
/// reading the changed config; `--sweep-plan` changes what the planner believes and not the
/// twin; a field that does not exist or a value it refuses is named before anything runs.
#[test]
fn a_campaign_sweep_runs_a_campaign_per_value_and_compares_them() {
    let dir = TempDir::new("sweep");
    let campaign = |args: &[&str]| {
        Command::new(bin_dir().join("simcell"))
            .current_dir(repo())
            .args(["campaign", "--trials", "2", "--parts", "g", "--run-dir"])
            .arg(dir.path())
            .args(args)
            .output()
            .expect("run simcell campaign")
    };
    let out = campaign(&["--lambda", "0.2,0.9"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("sweep.json")).unwrap()).unwrap();
    assert_eq!(doc["field"], "planner.lambda");
    assert_eq!(doc["applies_to"], "planner");
    assert_eq!(doc["values"], serde_json::json!(["0.2", "0.9"]));
    for (k, lambda) in [0.2, 0.9].into_iter().enumerate() {
        let sub = dir.path().join(format!("planner.lambda={lambda}"));
        let plan: Value =
            serde_json::from_slice(&std::fs::read(sub.join("plans/g.json")).unwrap()).unwrap();
        assert_eq!(
            plan["lambda"], lambda,
            "the planner planned with the swept λ"
        );
        assert!(sub.join("campaign.json").is_file());
        let c = &doc["campaigns"][k]["parts"][0];
        assert_eq!(
            (c["part"].as_str(), c["trials"].as_u64()),
            (Some("g"), Some(2))
        );
        assert_eq!(c["d_star_mm"], plan["d_star_mm"]);
    }
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("planner.lambda") && table.contains("0.9") && table.contains("all"));
    let svg = std::fs::read_to_string(dir.path().join("sweep.svg")).unwrap();
    assert_eq!(svg.matches("<polyline").count(), 2, "g and all: {svg}");
    // What the drop check believes, not what the twin is: the planner's config file has the
    // value, and the sweep says it applied to the planner only.
    let out = campaign(&["--sweep-plan", "twin.membrane_stiffness_kpa_per_mm=42"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg = std::fs::read_to_string(
        dir.path()
            .join("twin.membrane_stiffness_kpa_per_mm=42/planner-cell.toml"),
    )
    .unwrap();
    assert!(cfg.contains("membrane_stiffness_kpa_per_mm = 42"), "{cfg}");
    // The pick's uncertainty reaches the twin alone: the plans are reused (here the λ 0.2
    // ones), the levels are paired, and the in-hand error after the pick follows them (at 0 / 0
    // only the fingers' 0.2 mm slip is left).
    let plans = dir.path().join("planner.lambda=0.2/plans");
    let pick = TempDir::new("pick-sigma");
    let out = Command::new(bin_dir().join("simcell"))
        .current_dir(repo())
        .args(["campaign", "--trials", "2", "--parts", "g", "--plans"])
        .arg(&plans)
        .args([
            "--pick-sigma-mm",
            "0,4",
            "--pick-sigma-deg",
            "0,8",
            "--run-dir",
        ])
        .arg(pick.path())
        .output()
        .expect("run simcell campaign");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        !err.contains("planning part"),
        "the plans were reused: {err}"
    );
    let doc: Value =
        serde_json::from_slice(&std::fs::read(pick.path().join("sweep.json")).unwrap()).unwrap();
    assert_eq!(doc["applies_to"], "twin");
    assert_eq!(doc["field"], "twin.release_sigma_mm+twin.release_sigma_deg");
    assert_eq!(doc["values"], serde_json::json!(["0/0", "4/8"]));
    assert_eq!(doc["levels"], serde_json::json!([["0", "0"], ["4", "8"]]));
    let pick_mm = |k: usize| doc["campaigns"][k]["parts"][0]["pick_position_error_mm"].as_f64();
    assert!(
        pick_mm(0).is_some_and(|e| e > 0.0 && e < 1.0),
        "{:?}",
        pick_mm(0)
    );
    assert!(pick_mm(1).is_some_and(|e| e > 2.0), "{:?}", pick_mm(1));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("after the pick -> after the regrasp"),
        "{table}"
    );
    assert!(pick.path().join("sweep-regrasp.svg").is_file());
    for (args, says) in [
        (["--pick-sigma-mm=1,2", "--pick-sigma-deg=2"], "paired"),
        (
            ["--pick-sigma-mm=1", "--pick-sigma-deg=-2"],
            "twin.release_sigma_deg",
        ),
    ] {
        let out = campaign(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let out = campaign(&["--pick-sigma-mm", "1"]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "--pick-sigma-mm needs --pick-sigma-deg"
    );
    for (args, says) in [
        (["--sweep", "planner.nope=1"], "planner.nope"),
        (["--sweep", "planner.lambda=0.5,7"], "planner.lambda"),
        (["--sweep", "planner.lambda"], "FIELD=V1,V2"),
    ] {
        let out = campaign(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            !err.contains("planning part"),
            "{args:?}: refused before planning: {err}"
        );
    }
}

#[test]
fn a_stop_during_a_plan_does_not_wait_for_it() {
    let instance = unique_instance("planstop");
    let _guard = InstanceGuard(instance.clone());
    let topology = sim_topology_file();
    let stop_timeout = softjig_shared::config::Topology::load(&topology)
        .expect("sim topology")
        .stop_timeout_ms;
    let mut child = Command::new(bin_dir().join("planner"))
        .arg("--topology")
        .arg(&topology)
        .args(["--instance", &instance])
        .env("SOFTJIG_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start planner");
    let (lines, log) = std::sync::mpsc::channel::<String>();
    let stderr = child.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = lines.send(line);
        }
    });
    let node = ipc::node(&instance, softjig_shared::ServiceId::Supervisor, false).expect("node");
    let requests = Pub::<PlanRequests>::open(&node).expect("pub");
    // h, on one thread (asked ahead), plans for seconds; re-sent until the planner has it.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut seen = Vec::new();
    while !seen.iter().any(|l: &String| l.contains("planning part h")) {
        assert!(
            Instant::now() < deadline,
            "the planner never started: {seen:?}"
        );
        requests
            .send(PlanRequest {
                request_id: 1,
                part: Text::new("h"),
                lambda: f64::NAN,
                ahead: true,
            })
            .expect("send");
        if let Ok(l) = log.recv_timeout(Duration::from_millis(200)) {
            seen.push(l);
        }
    }
    let stopped = Instant::now();
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().expect("exit");
    let took = stopped.elapsed();
    reader.join().expect("reader");
    seen.extend(log.try_iter());
    assert!(status.success(), "exit 0 on SIGTERM: {status:?}\n{seen:#?}");
    assert!(
        seen.iter().any(|l| l.contains("stopped during a plan")),
        "stopped mid-plan: {seen:#?}"
    );
    assert!(
        took < Duration::from_millis(stop_timeout),
        "a stop took {took:?}, past the launcher's {stop_timeout} ms"
    );
}
