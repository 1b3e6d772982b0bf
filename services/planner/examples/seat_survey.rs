//! Every settled seat of one part at one depth, each dropped exactly from its DDP onto the
//! ideal jammed surface (what the planner's drop check does for its chosen seat only): which
//! seats a drop reaches. For finding out why a part's plan does not land.
//!
//! `cargo run --release -p softjig-planner --example seat_survey -- PART|MESH@GRAMS DEPTH_MM`

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use softjig_model::drop::{DropParams, PartSurface, WhatIf, drop_part};
use softjig_model::part::Part;
use softjig_planner::cli::part_config;
use softjig_planner::plan::{Planner, part_to_cf};
use softjig_planner::seat;
use softjig_shared::config::{CellConfig, LengthUnit, PartCatalog, PartSpec};
use softjig_shared::rng::Rng;
use softjig_shared::service::CommonArgs;

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (what, depth_mm) = (&args[1], args[2].parse::<f64>().expect("DEPTH_MM"));
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cell = CellConfig::load(&root.join("config/cell.toml")).unwrap();
    let what = match what.rsplit_once('@') {
        Some((file, g)) => PartSpec::Mesh {
            file: file.into(),
            mass_g: g.parse().unwrap(),
            unit: LengthUnit::Millimetre,
        },
        None => PartSpec::Catalog(what.clone()),
    };
    let cfg = match &what {
        PartSpec::Catalog(id) => PartCatalog::load_dir(&root.join("config/parts"))
            .unwrap()
            .get(id)
            .unwrap()
            .clone(),
        mesh => {
            let a: Args = clap::Parser::parse_from(["seat_survey"]);
            part_config(&a.common, mesh).unwrap()
        }
    };
    let planner = Planner::new(&cell);
    let part = Part::build(&cfg, 2.0 * planner.jig.ring_radius).unwrap();
    let (lo, hi) = part.mesh.bounds();
    println!(
        "{}: {:.1} x {:.1} x {:.1} mm, {:.2} cm³, {:.0} kg/m³, COM {:.1?} mm, {} triangles; {}",
        part.id,
        (hi.x - lo.x) * 1e3,
        (hi.y - lo.y) * 1e3,
        (hi.z - lo.z) * 1e3,
        part.volume_m3 * 1e6,
        part.density(),
        (part.com.coords * 1e3).as_slice(),
        part.mesh.triangles.len(),
        part.warnings.join("; ")
    );
    let pc = &cell.planner;
    let seatable = planner.seatable(&part);
    let rotations = planner.orientations(&part);
    let d = depth_mm * 1e-3;
    let grid = planner.jig.jammed(d);
    let surface = PartSurface::new(&part).unwrap();
    let mut params = DropParams::from_config(&cell, WhatIf::None);
    params.dt = pc.drop_check_step_ms * 1e-3;
    let cf = Isometry3::from_parts(
        Translation3::from(planner.jig.apex(d)),
        UnitQuaternion::identity(),
    );
    let tilt = pc.tilt_check_deg.to_radians();
    let (mut n, mut landed) = (0, 0);
    for (i, r) in rotations.iter().enumerate() {
        let s = seat::seat(&planner.jig, Some(d), r, &seatable, None);
        if !s.settled || !s.rests_in(&planner.jig) {
            continue;
        }
        let returns = seat::returns_after_tilt(&planner.jig, Some(d), &seatable, &s, tilt);
        let spp = cf * part_to_cf(&s);
        let ddp = Translation3::new(0.0, 0.0, 2.0 * d) * spp;
        let out = drop_part(&grid, &part, &surface, &ddp, &params, &mut Rng::new(1)).unwrap();
        let (pe, ae) = part.pose_error(&spp, &out.pose);
        let ok = out.settled && pe * 1e3 <= 5.0 && ae.to_degrees() <= 5.0;
        n += 1;
        landed += usize::from(ok);
        let up = s.rotation.inverse() * nalgebra::Vector3::z();
        println!(
            "seat {i:3}: com z {:5.1} mm, {} contacts, returns {returns:5}, up (part) [{:5.2} {:5.2} {:5.2}] -> {:6.2} mm {:6.2} deg settled {} {}",
            s.com.z * 1e3,
            s.contacts.len(),
            up.x,
            up.y,
            up.z,
            pe * 1e3,
            ae.to_degrees(),
            out.settled,
            if ok { "LANDS" } else { "" }
        );
    }
    println!("{landed} of {n} settled seats land at D = {depth_mm} mm");
}
