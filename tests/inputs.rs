//! Every parser of an input the cell takes from a file or a user, fed random mutations of real
//! files (bytes replaced, inserted, the file cut short): each answers or errs, never panics.
//! And the corpus of malformed files found on the way (`tests/data/malformed/`), each with the
//! error it must give (`tests/data/malformed/README.md`).
//!
//! Memory stays bounded by construction, not by this test: every size read from an input (an
//! STL's triangle count, a PLY's vertex count) is checked against the bytes there are before
//! anything is allocated for it.

use proptest::prelude::*;
use proptest::sample::Index;
use softjig_shared::config::{CellConfig, PartConfig, Topology, parse_toml};
use softjig_tests::{TempDir, workspace_root};
use std::path::{Path, PathBuf};

/// `base` with `edits` (byte replaced at an index), `insert` spliced in at `at`, then cut to
/// `keep` of its length (in 1/256ths; 256 = all).
fn mutate(base: &[u8], edits: &[(Index, u8)], at: Index, insert: &[u8], keep: u16) -> Vec<u8> {
    let mut v = base.to_vec();
    if !v.is_empty() {
        for (i, b) in edits {
            let k = i.index(v.len());
            v[k] = *b;
        }
    }
    let at = at.index(v.len() + 1);
    v.splice(at..at, insert.iter().copied());
    let keep = (v.len() * usize::from(keep.min(256))) / 256;
    v.truncate(keep);
    v
}

/// A byte: any, or (as often) printable text, a digit or a line break, so that text formats
/// are mutated past their UTF-8 check.
fn byte() -> impl Strategy<Value = u8> {
    prop_oneof![any::<u8>(), 0x20u8..0x7f, b'0'..=b'9', Just(b'\n')]
}

/// Mutations: up to 12 byte replacements, up to 12 bytes inserted, and most often the whole
/// file (a cut in a quarter of the cases).
fn mutations() -> impl Strategy<Value = (Vec<(Index, u8)>, Index, Vec<u8>, u16)> {
    (
        prop::collection::vec((any::<Index>(), byte()), 0..12),
        any::<Index>(),
        prop::collection::vec(byte(), 0..12),
        prop_oneof![3 => Just(256u16), 1 => 0u16..256],
    )
}

fn repo(path: &str) -> PathBuf {
    workspace_root().join(path)
}

fn read(path: &str) -> Vec<u8> {
    std::fs::read(repo(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A mesh parsed and repaired as the planner does, whatever the bytes.
fn mesh_from(bytes: &[u8], stl: bool) {
    let name = Path::new(if stl { "mutated.stl" } else { "mutated.obj" });
    let parsed = if stl {
        softjig_model::mesh::parse_stl(name, bytes)
    } else {
        softjig_model::mesh::parse_obj(name, bytes)
    };
    if let Ok(mut mesh) = parsed
        && let Ok((_, bodies)) = softjig_model::mesh::repair(&mut mesh, 1e-6, name)
    {
        // The mass properties as a part's: closed bodies by their surface, open ones by their
        // hull (degenerate, flat or collinear after a mutation).
        for (tris, _) in &bodies {
            let _ = softjig_model::mesh::VolumeMoments::of_triangles(&mesh, tris.iter().copied());
            let pts: Vec<_> = tris.iter().flat_map(|&t| mesh.corners(t)).collect();
            let _ = softjig_model::mesh::convex_hull(&pts);
        }
    }
}

/// A config text parsed and checked as its loader does (the same functions, from text).
fn config_from(bytes: &[u8], kind: &str) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    let file = Path::new("mutated.toml");
    match kind {
        "cell" => {
            if let Ok(c) = parse_toml::<CellConfig>(file, text) {
                let _ = c.validate(file);
            }
        }
        "part" => {
            if let Ok(p) = parse_toml::<PartConfig>(file, text) {
                let _ = p.validate(file);
            }
        }
        _ => {
            if let Ok(t) = parse_toml::<Topology>(file, text) {
                let _ = t.validate();
            }
        }
    }
}

/// A 20 mm cube (12 triangles), coordinates in mm.
fn cube_mm() -> softjig_model::mesh::Mesh {
    let mut m = softjig_model::mesh::Mesh::cube(20.0);
    m.vertices
        .iter_mut()
        .for_each(|v| *v = v.map(|c| c.round()));
    m
}

/// The cube as an ASCII STL.
fn ascii_cube() -> Vec<u8> {
    let m = cube_mm();
    let mut s = String::from("solid cube\n");
    for t in &m.triangles {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for &i in t {
            let v = m.vertices[i as usize];
            s += &format!("      vertex {} {} {}\n", v.x, v.y, v.z);
        }
        s += "    endloop\n  endfacet\n";
    }
    s += "endsolid cube\n";
    s.into_bytes()
}

/// The cube as an OBJ, with a comment, a normal and faces as v//vn.
fn obj_cube() -> Vec<u8> {
    let m = cube_mm();
    let mut s = String::from("# cube\no cube\nvn 0 0 1\n");
    for v in &m.vertices {
        s += &format!("v {} {} {}\n", v.x, v.y, v.z);
    }
    for t in &m.triangles {
        let f: Vec<String> = t.iter().map(|i| format!("{}//1", i + 1)).collect();
        s += &format!("f {}\n", f.join(" "));
    }
    s.into_bytes()
}

/// A binary and an ASCII PLY of a small cloud, as the grader reads them.
fn plys(dir: &TempDir) -> [Vec<u8>; 2] {
    let pts: Vec<nalgebra::Point3<f64>> = (0..50)
        .map(|i| nalgebra::Point3::new(i as f64 * 0.01, (i % 7) as f64 * 0.02, 0.3))
        .collect();
    let path = dir.path().join("cloud.ply");
    softjig_grader::ply::write(&path, &pts).unwrap();
    let mut ascii = String::from(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
         property float z\nproperty uchar red\nend_header\n",
    );
    ascii += "0 0 0.3 255\n0.01 0 0.3 0\n0 0.01 0.31 7\n";
    [std::fs::read(&path).unwrap(), ascii.into_bytes()]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn meshes_never_panic(m in mutations()) {
        for (base, stl) in [
            (read("tests/data/o2ac-meshes/08_KZAF1075NA4WA55GA20AA0.stl"), true),
            (ascii_cube(), true),
            (obj_cube(), false),
        ] {
            mesh_from(&mutate(&base, &m.0, m.1, &m.2, m.3), stl);
        }
    }

    #[test]
    fn clouds_never_panic(m in mutations()) {
        let dir = TempDir::new("inputs-ply");
        for base in plys(&dir) {
            for scale in [1.0, 1e-3] {
                let _ = softjig_grader::ply::parse(&mutate(&base, &m.0, m.1, &m.2, m.3), scale);
            }
        }
    }

    #[test]
    fn configs_never_panic(m in mutations()) {
        for (path, kind) in [
            ("config/cell.toml", "cell"),
            ("config/parts/b-bearing-holder.toml", "part"),
            ("tests/data/o2ac-meshes/parts/o2ac-07.toml", "part"),
            ("config/topologies/sim.toml", "topology"),
        ] {
            config_from(&mutate(&read(path), &m.0, m.1, &m.2, m.3), kind);
        }
    }

    #[test]
    fn json_inputs_and_the_run_log_never_panic(m in mutations()) {
        let dir = TempDir::new("inputs-json");
        // `trajgen plan --from/--to`: a state.
        let state = br#"{"position": [0.1, 0.0, 0.3, 0.0, 3.14, 0.0], "velocity": [0, 0, 0, 0, 0, 0]}"#;
        let text = mutate(state, &m.0, m.1, &m.2, m.3);
        if let Ok(s) = serde_json::from_slice::<softjig_trajgen::offline::State>(&text) {
            let _ = s.validate("--from");
        }
        // `planner stability --contacts`: a contact set, evaluated when it loads.
        let set = br#"{"contacts": [{"point": [0.01, 0, 0], "normal": [0, 0, 1]},
            {"point": [-0.01, 0.01, 0], "normal": [0, 0, 1]}, {"point": [-0.01, -0.01, 0],
            "normal": [0, 0, 1]}], "com": [0, 0, 0.01], "mass_kg": 0.1, "mu": 0.5,
            "torque_scale_m": 0.02}"#;
        let path = dir.path().join("contacts.json");
        std::fs::write(&path, mutate(set, &m.0, m.1, &m.2, m.3)).unwrap();
        if let Ok(model) = softjig_planner::cli::load_contact_set(&path) {
            let _ = model.evaluate();
        }
        // The run log, and its report.
        let log = dir.path().join("run.jsonl");
        std::fs::write(&log, mutate(&read("tests/data/run-sample.jsonl"), &m.0, m.1, &m.2, m.3))
            .unwrap();
        if let Ok((records, cut)) = softjig_shared::runlog::read(&log) {
            let r = softjig_shared::runlog::report(&records, cut);
            let _ = softjig_shared::runlog::table(&r);
        }
    }
}

/// The malformed files found (by these tests and by hand), each with the error it gives.
#[test]
fn the_malformed_corpus_gives_its_errors() {
    let dir = repo("tests/data/malformed");
    let index = std::fs::read_to_string(dir.join("README.md")).unwrap();
    let (mut n, mut wrong) = (0, Vec::new());
    // Rows of the README's table: | file | error contains |
    for line in index.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let (file, wanted) = (cells[1].trim_matches('`'), cells[2].trim_matches('`'));
        let path = dir.join(file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        let err = match file.rsplit_once('.').map(|(_, e)| e) {
            Some("stl") => softjig_model::mesh::parse_stl(&path, &bytes)
                .and_then(|mut m| softjig_model::mesh::repair(&mut m, 1e-6, &path).map(|_| ()))
                .err()
                .map(|e| e.to_string()),
            Some("obj") => softjig_model::mesh::parse_obj(&path, &bytes)
                .and_then(|mut m| softjig_model::mesh::repair(&mut m, 1e-6, &path).map(|_| ()))
                .err()
                .map(|e| e.to_string()),
            Some("ply") => softjig_grader::ply::parse(&bytes, 1.0).err(),
            Some("toml") => {
                let text = String::from_utf8_lossy(&bytes);
                parse_toml::<CellConfig>(&path, &text)
                    .and_then(|c| c.validate(&path))
                    .err()
                    .map(|e| e.to_string())
            }
            Some("json") => softjig_planner::cli::load_contact_set(&path).err(),
            Some("jsonl") => softjig_shared::runlog::read(&path).err(),
            other => panic!("{file}: no parser for {other:?}"),
        };
        match err {
            Some(e) if e.contains(wanted) => {}
            Some(e) => wrong.push(format!("{file}: {e:?} lacks {wanted:?}")),
            None => wrong.push(format!("{file}: accepted, wanted an error with {wanted:?}")),
        }
        n += 1;
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    assert!(n >= 8, "the corpus has {n} files");
}
