//! `cargo xtask bench grader`: the cavity grade (three-plane RANSAC + point-to-plane ICP) on a
//! 50k-point cavity crop and on a full 848x480 frame (the frame is cropped, downsampled and
//! cleaned first, as the service does). Then the service's path on a real frame (the twin's
//! camera over its jig stamped 20 mm deep), before and after reading the sample in place:
//! widening the whole frame to f64 and moving it to the jig frame, against widening only the
//! points over the jig. Writes `target/bench/grader.json`: `{"crop_ms", "frame_ms",
//! "in_place": {...}}`.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use softjig_grader::cavity::{CavityModel, Rng, crop_to_cavity, grade_cavity};
use softjig_grader::cloud::Cloud;
use softjig_shared::config::CellConfig;
use softjig_shared::*;
use std::time::Instant;

fn main() {
    let json = softjig_shared::bench::json_path();
    let model = CavityModel {
        corner_angle: 90f64.to_radians(),
        depth: 0.02,
    };
    let planned = Isometry3::identity();
    let actual = Isometry3::from_parts(
        Vector3::new(0.002, -0.001, 0.0).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1),
    );
    let mut rng = Rng::new(5);
    let mut noise = || (rng.below(2001) as f64 - 1000.0) * 5e-7;
    // 50k points on the cavity (0.27 mm grid), with ±0.5 mm noise.
    let crop = Cloud::new(
        model
            .sample(0.00027)
            .transformed(&actual)
            .points
            .iter()
            .map(|p| p + Vector3::new(noise(), noise(), noise()))
            .collect(),
    );
    let crop = Cloud::new(crop.points.into_iter().take(50_000).collect());
    let t0 = Instant::now();
    let downsampled = crop.voxel_down_sample(0.002);
    let r = grade_cavity(&downsampled, &model, &planned, 0.0005, 0.005).expect("graded");
    let crop_ms = t0.elapsed().as_secs_f64() * 1e3;

    // A full frame: the cavity plus the surrounding jig surface and table, 848x480 points.
    let mut frame = Vec::with_capacity(MAX_CLOUD_POINTS);
    for v in 0..DEPTH_HEIGHT {
        for u in 0..DEPTH_WIDTH {
            let (x, y) = ((u as f64 - 424.0) * 0.0005, (v as f64 - 240.0) * 0.0005);
            frame.push(Point3::new(x, y, model.depth + noise()));
        }
    }
    let cavity_points = model.sample(0.0005).transformed(&actual).points;
    for (i, p) in cavity_points.iter().enumerate() {
        frame[i * 7 % MAX_CLOUD_POINTS] = *p;
    }
    let frame = Cloud::new(frame);
    let cell = CellConfig::default();
    let t0 = Instant::now();
    let cropped = crop_to_cavity(&frame, &model, &planned, None);
    let cleaned = cropped
        .voxel_down_sample(cell.grader.voxel_mm * 1e-3)
        .remove_statistical_outlier(16, 2.0);
    let rf = grade_cavity(&cleaned, &model, &planned, 0.0005, 0.005).expect("graded");
    let frame_ms = t0.elapsed().as_secs_f64() * 1e3;

    println!("cavity grade (three-plane RANSAC + point-to-plane ICP)");
    println!(
        "{:<34} {:>10} {:>10} {:>12}",
        "input", "ms", "fitness", "rmse_mm"
    );
    println!(
        "{:<34} {:>10.1} {:>10.3} {:>12.3}",
        "50k-point crop",
        crop_ms,
        r.fitness,
        r.inlier_rmse * 1e3
    );
    println!(
        "{:<34} {:>10.1} {:>10.3} {:>12.3}",
        "full 848x480 frame (crop included)",
        frame_ms,
        rf.fitness,
        rf.inlier_rmse * 1e3
    );
    let in_place = in_place();
    if let Some(path) = json {
        std::fs::write(
            &path,
            format!(
                "{{\"crop_ms\": {crop_ms:.3}, \"frame_ms\": {frame_ms:.3}, \"in_place\": {in_place}}}\n"
            ),
        )
        .expect("write");
        println!("wrote {path}");
    }
}

/// The cavity grade of a twin frame as the service runs it, the frame read whole (before) and
/// in place over the jig (after), alternately, 15 times each: p50 ms of the read and of the
/// whole grade, the points kept, and whether both grades agree. Prints its table; returns JSON.
fn in_place() -> String {
    use softjig_grader::service::{OverJig, cavity_grade};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cell = CellConfig::load(&root.join("config/cell.toml")).expect("cell.toml");
    let jig = softjig_model::jig::Jig::from_config(&cell, cell.planner.grid_mm * 1e-3);
    let depth = 0.02;
    let apex = jig.apex(depth);
    let mut twin = softjig_simcell::jig::JigModel::new(&cell);
    twin.press_and_jam([apex.x, apex.y, apex.z]);
    let cam = softjig_simcell::camera::Camera::new(&cell);
    let mut wire = Vec::new();
    cam.render(
        &twin,
        None,
        &mut softjig_shared::rng::Rng::new(3),
        &mut wire,
    );
    let j = cell.jig.position_mm;
    let to_jig = Isometry3::translation(-j[0] * 1e-3, -j[1] * 1e-3, -j[2] * 1e-3) * cam.pose;
    let plan = softjig_grader::service::cavity_plan(
        1,
        depth,
        &Isometry3::translation(apex.x, apex.y, apex.z),
    );
    let over = OverJig::new(&jig);
    let (mut read, mut total) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
    let mut kept = [0usize; 2];
    let mut grades = [None, None];
    for _ in 0..15 {
        for (i, whole) in [true, false].into_iter().enumerate() {
            let t = Instant::now();
            let observed = if whole {
                Cloud::from_wire(&wire).transformed(&to_jig)
            } else {
                Cloud::from_wire_within(&wire, &to_jig, |p| over.contains(p))
            };
            read[i].push(t.elapsed().as_secs_f64() * 1e3);
            let g = cavity_grade(&cell, &jig, &plan, &observed, 1);
            total[i].push(t.elapsed().as_secs_f64() * 1e3);
            kept[i] = observed.len();
            grades[i] = Some(g);
        }
    }
    let p50 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (read_before, read_after) = (p50(&mut read[0]), p50(&mut read[1]));
    let (grade_before, grade_after) = (p50(&mut total[0]), p50(&mut total[1]));
    let same = grades[0] == grades[1];
    println!();
    println!(
        "the service's cavity grade of a twin frame ({} pixels), p50 of 15",
        wire.len()
    );
    println!(
        "{:<44} {:>10} {:>12} {:>12}",
        "the sample read", "read ms", "grade ms", "points kept"
    );
    println!(
        "{:<44} {:>10.1} {:>12.1} {:>12}",
        "whole: f64 copy, then moved to the jig frame", read_before, grade_before, kept[0]
    );
    println!(
        "{:<44} {:>10.1} {:>12.1} {:>12}",
        "in place: only the points over the jig", read_after, grade_after, kept[1]
    );
    println!("the two grades are identical: {same}");
    format!(
        "{{\"read_before_ms\": {read_before:.3}, \"read_after_ms\": {read_after:.3}, \"grade_before_ms\": {grade_before:.3}, \"grade_after_ms\": {grade_after:.3}, \"kept_before\": {}, \"kept_after\": {}, \"pixels\": {}, \"same_grade\": {same}}}",
        kept[0],
        kept[1],
        wire.len()
    )
}
