//! `cargo xtask bench grader`: the cavity grade (three-plane RANSAC + point-to-plane ICP) on a
//! 50k-point cavity crop and on a full 848x480 frame (the frame is cropped, downsampled and
//! cleaned first, as the service does). Writes `target/bench/grader.json`: `{"crop_ms", "frame_ms"}`.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use softjig_grader::cavity::{CavityModel, Rng, crop_to_cavity, grade_cavity};
use softjig_grader::cloud::Cloud;
use softjig_shared::config::CellConfig;
use softjig_shared::*;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1).cloned());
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
    if let Some(path) = json {
        std::fs::write(
            &path,
            format!("{{\"crop_ms\": {crop_ms:.3}, \"frame_ms\": {frame_ms:.3}}}\n"),
        )
        .expect("write");
        println!("wrote {path}");
    }
}
