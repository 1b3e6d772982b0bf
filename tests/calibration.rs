//! The cell's calibration end to end in the twin: a true cell that differs from `cell.toml`
//! (the camera 5 mm and 1° off, the jig 3 mm), `supervisor --mode calibrate` through the real
//! processes (the arm shows the stamp over RTDE, the twin's camera renders it, the grader
//! locates it), the file it writes against the twin's truth; then `calibrate-check` with the
//! cell unchanged, and after the camera moved.

use nalgebra::Vector3;
use softjig_shared::config::{Calibration, CellConfig};
use softjig_tests::{
    MISTYPED_CELL, TempDir, cell_config_with_port, free_port, launch_report, run_calibration,
    unique_instance, with_keys,
};

fn log(dir: &TempDir, name: &str) -> String {
    std::fs::read_to_string(dir.path().join(format!("{name}.log"))).unwrap_or_default()
}

#[test]
fn calibration_recovers_the_twins_true_cell_and_its_check_sees_a_moved_camera() {
    let dir = TempDir::new("calib");
    let instance = unique_instance("calib");
    let cell_path = cell_config_with_port(&dir, free_port());
    let text = std::fs::read_to_string(&cell_path).expect("cell");
    std::fs::write(&cell_path, with_keys(&text, &MISTYPED_CELL)).expect("write");
    let nominal = CellConfig::load(&cell_path).expect("cell");
    assert!(nominal.calibrated.is_none());

    let outcome = run_calibration(&dir, &cell_path, &instance, "calibrate");
    assert!(outcome.success(), "{}", launch_report(&dir, &outcome));
    let file = dir.path().join("calibration.toml");
    let cal = Calibration::load(&file).expect("the calibration file");
    let truth = nominal.twin.true_camera_frame(&nominal.camera);
    let jig_truth = Vector3::from(nominal.twin.true_jig_position_m(&nominal.jig)) * 1e3;
    let camera = cal.camera_frame();
    let camera_mm = (camera.translation.vector - truth.translation.vector).norm() * 1e3;
    let camera_deg = camera.rotation.angle_to(&truth.rotation).to_degrees();
    let jig_mm = (Vector3::from(cal.jig_position_mm) - jig_truth).norm();
    println!(
        "recovered: camera {camera_mm:.3} mm and {camera_deg:.4} deg from the truth, jig {jig_mm:.3} mm; \
         camera RMS residual {:.3} mm over {} of {} views, jig inlier RMSE {:.3} mm",
        cal.camera_rmse_mm, cal.views_used, cal.views_made, cal.jig_rmse_mm
    );
    assert!(camera_mm < 1.0, "camera {camera_mm} mm off the truth");
    assert!(camera_deg < 0.2, "camera {camera_deg} deg off the truth");
    assert!(jig_mm < 1.0, "jig {jig_mm} mm off the truth");
    assert_eq!(cal.views.len() as u32, cal.views_made);
    // The typed cell was 5 mm / 1° / 3 mm off: the calibration moved it that far.
    let typed = nominal.camera.optical_frame();
    assert!((camera.translation.vector - typed.translation.vector).norm() > 4e-3);

    // The config now loads it: every service reads the calibrated poses.
    let loaded = CellConfig::load(&cell_path).expect("cell");
    assert_eq!(loaded.camera_frame(), camera);
    assert_eq!(loaded.jig_position_mm(), cal.jig_position_mm);

    // Nothing changed: the check passes and writes nothing.
    let outcome = run_calibration(&dir, &cell_path, &instance, "calibrate-check");
    let sv = log(&dir, "supervisor");
    assert!(outcome.success(), "{}", launch_report(&dir, &outcome));
    assert!(sv.contains("calibration check: within"), "{sv}");
    assert_eq!(
        Calibration::load(&file).expect("kept"),
        cal,
        "a check writes nothing"
    );

    // The camera is knocked 3 mm along x: the check reports the drift (exit 1).
    let text = std::fs::read_to_string(&cell_path).expect("cell");
    let moved = with_keys(&text, &[("camera_position_error_mm", "[6.0, -4.0, 0.0]")]);
    std::fs::write(&cell_path, &moved).expect("write");
    let outcome = run_calibration(&dir, &cell_path, &instance, "calibrate-check");
    let sv = log(&dir, "supervisor");
    assert!(
        !outcome.success(),
        "a drifted camera must fail the check:\n{sv}"
    );
    assert!(
        sv.contains("drifted beyond"),
        "{}",
        launch_report(&dir, &outcome)
    );
    // The drift it reports is the 3 mm the camera moved (within the fit's noise).
    let moved_mm: f64 = sv
        .rsplit("camera moved ")
        .next()
        .and_then(|t| t.split(" mm").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no drift reported:\n{sv}"));
    assert!(
        (moved_mm - 3.0).abs() < 0.3,
        "reported {moved_mm} mm:\n{sv}"
    );

    // Views spread beyond the image: each is skipped with its reason, and too few good views
    // fail the calibration, which writes nothing.
    let wide = with_keys(&moved, &[("view_spread_mm", "[200.0, 250.0]")]);
    std::fs::write(&cell_path, wide).expect("write");
    let outcome = run_calibration(&dir, &cell_path, &instance, "calibrate");
    let sv = log(&dir, "supervisor");
    assert!(!outcome.success(), "too few views must fail:\n{sv}");
    assert!(
        sv.contains("too few good views"),
        "{}",
        launch_report(&dir, &outcome)
    );
    assert!(sv.contains("skipped: view 1: no stamp found"), "{sv}");
    assert_eq!(
        Calibration::load(&file).expect("kept"),
        cal,
        "a failed calibration writes nothing"
    );
}

/// A run (`--mode cycle`) refuses a calibration too old or too poor, and none where one is
/// required, before it starts anything; a bad calibration file is an error naming its field.
#[test]
fn a_run_refuses_a_stale_or_missing_calibration_and_a_bad_file_names_its_field() {
    use softjig_tests::{bin_dir, sim_topology_file};
    let dir = TempDir::new("calib_refuse");
    let cell_path = cell_config_with_port(&dir, free_port());
    let supervisor = |extra: &[&str]| {
        let out = std::process::Command::new(bin_dir().join("supervisor"))
            .args(["--mode", "cycle", "--parts", "a", "--topology"])
            .arg(sim_topology_file())
            .arg("--config")
            .arg(&cell_path)
            .args(extra)
            .env("SOFTJIG_INSTANCE", unique_instance("calib_refuse"))
            .output()
            .expect("supervisor");
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    // A calibration of 1 Jan 2026 (cell.toml keeps 30 days).
    let old = Calibration {
        unix_s: 1_767_225_600,
        date: "2026-01-01 00:00:00 UTC".into(),
        camera_position_mm: [450.0, -200.0, 500.0],
        camera_wxyz: [0.0, 1.0, 0.0, 0.0],
        camera_rmse_mm: 0.05,
        views_used: 12,
        views_made: 12,
        jig_position_mm: [450.0, 0.0, 0.0],
        jig_rmse_mm: 0.8,
        views: Vec::new(),
    };
    let file = dir.path().join("calibration.toml");
    old.save(&file).expect("save");
    let (code, err) = supervisor(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("days old (calibration.max_age_days 30)"),
        "{err}"
    );
    assert!(err.contains("--accept-calibration"), "{err}");

    // Fresh but with a camera residual above its threshold.
    let poor = Calibration {
        unix_s: softjig_shared::time::unix_secs(),
        camera_rmse_mm: 2.5,
        ..old.clone()
    };
    poor.save(&file).expect("save");
    let (code, err) = supervisor(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("camera residual 2.50 mm is above calibration.max_camera_rmse_mm 1.5"),
        "{err}"
    );

    // None, where one is required.
    std::fs::remove_file(&file).expect("rm");
    let text = std::fs::read_to_string(&cell_path).expect("cell");
    std::fs::write(&cell_path, with_keys(&text, &[("required", "true")])).expect("write");
    let (code, err) = supervisor(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("no calibration, and calibration.required is set"),
        "{err}"
    );

    // A hand-edited file: the error names the file and the field.
    let text = toml::to_string(&old).expect("toml").replace(
        "camera_wxyz = [0.0, 1.0, 0.0, 0.0]",
        "camera_wxyz = [0.5, 1.0, 0.0, 0.0]",
    );
    std::fs::write(&file, text).expect("write");
    let e = CellConfig::load(&cell_path).unwrap_err().to_string();
    assert!(
        e.contains("calibration.toml") && e.contains("camera_wxyz"),
        "{e}"
    );
    assert!(e.contains("unit quaternion"), "{e}");
}
