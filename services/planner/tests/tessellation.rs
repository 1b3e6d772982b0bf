//! A plan depends on the part's shape, not on how its surface is cut into triangles: one
//! 20 mm cube as 12 triangles, as finer regular subdivisions and as a fan of slivers, and a
//! catalog part with its triangles split in four, plan the same (the same depth, seat, grasps
//! and drop check; margins within 1e-6 relative).

use nalgebra::{Matrix3, Point3};
use softjig_model::mesh::Mesh;
use softjig_model::part::Part;
use softjig_planner::plan::{Plan, Planner};
use softjig_shared::config::{CellConfig, PartCatalog};
use std::path::{Path, PathBuf};

const SIDE_M: f64 = 0.02;
const MASS_KG: f64 = 0.0216; // aluminium

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn planner() -> Planner {
    Planner::new(&CellConfig::load(&root().join("config/cell.toml")).unwrap())
}

fn cube(mesh: Mesh) -> Part {
    let c = SIDE_M / 2.0;
    Part {
        id: format!("cube-{}", mesh.triangles.len()),
        name: "20 mm cube".into(),
        mesh,
        mass_kg: MASS_KG,
        volume_m3: SIDE_M.powi(3),
        com: Point3::new(c, c, c),
        inertia: Matrix3::identity() * MASS_KG * SIDE_M * SIDE_M / 6.0,
        warnings: Vec::new(),
    }
}

/// Panics with the first difference between two plans beyond the tolerance.
fn assert_same(what: &str, a: &Plan, b: &Plan) {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(y.abs()).max(1e-9);
    assert_eq!(a.d_star_mm, b.d_star_mm, "{what}: D*");
    assert_eq!(a.n_grasps, b.n_grasps, "{what}: N_g(D*)");
    assert_eq!(a.drop_check, b.drop_check, "{what}: the drop check");
    assert_eq!(a.feasible, b.feasible, "{what}: feasible");
    assert!(
        close(a.margin, b.margin),
        "{what}: M(D*) {} and {}",
        a.margin,
        b.margin
    );
    for (x, y) in a.spp.position_mm.iter().zip(&b.spp.position_mm) {
        assert!(
            (x - y).abs() < 1e-6,
            "{what}: SPP {:?} and {:?}",
            a.spp,
            b.spp
        );
    }
    for (r, s) in a.scan.iter().zip(&b.scan) {
        let d = r.depth_mm;
        assert_eq!(r.accepted_by, s.accepted_by, "{what}: accepted at {d} mm");
        assert_eq!(r.n_grasps, s.n_grasps, "{what}: N_g at {d} mm");
        assert_eq!(r.drops_landed, s.drops_landed, "{what}: drops at {d} mm");
        assert!(close(r.margin, s.margin), "{what}: margin at {d} mm");
    }
}

#[test]
fn a_cube_plans_the_same_however_it_is_triangulated() {
    let planner = planner();
    let coarse = Mesh::cube(SIDE_M);
    let want = planner.plan(&cube(coarse.clone()), 0.5).unwrap();
    for mesh in [
        coarse.subdivided().subdivided(),
        coarse.subdivided().subdivided().subdivided().subdivided(),
        coarse.fanned().fanned(),
    ] {
        let n = mesh.triangles.len();
        let got = planner.plan(&cube(mesh), 0.5).unwrap();
        assert_same(&format!("the cube as {n} triangles"), &want, &got);
    }
}

#[test]
fn a_catalog_part_plans_the_same_with_its_triangles_split() {
    let planner = planner();
    let catalog = PartCatalog::load_dir(&root().join("config/parts")).unwrap();
    // An extrusion (flat faces, sharp edges) and a solid of revolution (a faceted curve).
    for id in ["e", "c"] {
        let part = Part::build(catalog.get(id).unwrap(), 2.0 * planner.jig.ring_radius).unwrap();
        let mut split = part.clone();
        split.mesh = part.mesh.subdivided();
        let (a, b) = (
            planner.plan(&part, 0.5).unwrap(),
            planner.plan(&split, 0.5).unwrap(),
        );
        assert_same(&format!("part {id} split in four"), &a, &b);
    }
}
