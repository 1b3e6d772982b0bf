//! The camera bridge through librealsense's C API without a camera: the twin's depth frames of
//! a stamped, jammed jig (and of the part dropped into it) recorded through librealsense's
//! software device, played back by the `camera` process, and graded from the clouds it
//! publishes as the twin's own clouds of the same scene are; and every bad input (library,
//! version, recording) named, exit status 2, no panic.

use iceoryx2::prelude::*;
use nalgebra::Isometry3;
use softjig_grader::cloud::Cloud;
use softjig_shared::ipc::{self, Ipc, Sub};
use softjig_shared::topics::Clouds;
use softjig_shared::*;
use softjig_simcell::camera::{Camera, DepthImage};
use softjig_tests::camera::{self as rs, Intrinsics, Stream};
use softjig_tests::{
    InstanceGuard, TempDir, bin_dir, sim_topology_file, spawn_service, unique_instance,
};
use std::process::Command;
use std::time::{Duration, Instant};

/// The recordings' depth units: 0.1 mm, so quantisation (±0.05 mm) stays below the noise.
const UNITS_M: f64 = 1e-4;

use softjig_tests::cell;

/// One scene as the twin's camera sees it: its Z16 depth image and its own organized cloud,
/// from the same draws of noise and dropouts.
fn twin_views(
    cam: &Camera,
    jig: &softjig_simcell::jig::JigModel,
    part: Option<(&parry3d::shape::TriMesh, &Isometry3<f64>)>,
    seed: u64,
) -> (Vec<u16>, Vec<CloudPoint>) {
    let mut image = DepthImage::default();
    cam.update(&mut image, jig, part);
    let n = cam.width * cam.height;
    let mut rng = rng::Rng::new(seed);
    let mut e = cam.exposure(&mut rng);
    let depth: Vec<u16> = (0..n).map(|k| e.z16(&image, k, UNITS_M)).collect();
    let mut rng = rng::Rng::new(seed);
    let mut e = cam.exposure(&mut rng);
    let cloud: Vec<CloudPoint> = (0..n).map(|k| e.point(&image, k)).collect();
    (depth, cloud)
}

fn cloud_bits(points: &[CloudPoint]) -> u64 {
    softjig_tests::fnv1a(
        points
            .iter()
            .flat_map(|p| p.xyz_m)
            .flat_map(f32::to_le_bytes),
    )
}

fn wait_exit(
    child: &mut std::process::Child,
    within: Duration,
) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return Some(s);
        }
        if start.elapsed() > within {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_recording_of_the_twin_played_through_the_bridge_grades_as_the_twins_own_clouds() {
    let dir = TempDir::new("cam");
    let cell = cell();
    let cfg = rs::cell_config_with_wheel(&dir);
    // Part f as the planner seats it, settled 1.5 mm and 2° off its SPP in the twin's jig
    // stamped at its D*.
    let softjig_tests::PlannedPart {
        planner,
        part,
        plan,
        settled: truth,
    } = softjig_tests::planned_part(&cell, "f", 7);
    let apex = convert::pose_to_isometry(&plan.cavity_frame)
        .translation
        .vector;
    let mut jig = softjig_simcell::jig::JigModel::new(&cell);
    jig.press_and_jam([apex.x, apex.y, apex.z]);
    let cam = Camera::new(&cell);
    let mesh = part.mesh.trimesh().expect("collision mesh");
    let (depth0, own0) = twin_views(&cam, &jig, None, 3);
    let (depth1, own1) = twin_views(&cam, &jig, Some((&mesh, &truth)), 4);
    let recording = rs::record(
        &dir,
        "twin.db3",
        Intrinsics::from(cell.camera.intrinsics()),
        UNITS_M,
        Stream::Depth,
        &[depth0, depth1],
    );

    let instance = unique_instance("cam");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Grader, false).expect("node");
    let clouds = Sub::<Clouds>::open(&node).expect("clouds");
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("waitset");
    let _g = waitset
        .attach_notification(clouds.listener())
        .expect("attach");
    // At the recorded pace, then as fast as the bridge takes the frames.
    let play = |pace: &[&str], all: bool| -> Vec<(CloudHeader, Vec<CloudPoint>)> {
        let mut args = vec![
            "--config".as_ref(),
            cfg.as_os_str(),
            "--from".as_ref(),
            recording.as_os_str(),
        ];
        args.extend(pace.iter().map(|a| std::ffi::OsStr::new(*a)));
        let mut bridge = spawn_service("camera", &sim_topology_file(), &instance, &args);
        let mut got: Vec<(CloudHeader, Vec<CloudPoint>)> = Vec::new();
        let start = Instant::now();
        // At the recorded pace a slow reader loses frames, as with a camera: then the bridge's
        // exit ends the wait.
        while got.len() < 2 && (all || bridge.0.try_wait().expect("wait").is_none()) {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "{} of 2 clouds from the bridge",
                got.len()
            );
            waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(200),
                )
                .expect("wait");
            clouds.clear_events();
            while let Some(s) = clouds.take_cloud().expect("take") {
                got.push((*s.user_header(), s.payload().to_vec()));
            }
        }
        let status = wait_exit(&mut bridge.0, Duration::from_secs(10))
            .expect("the bridge ends with its recording");
        assert!(
            status.success(),
            "the bridge exits 0 at the end of a recording: {status:?}"
        );
        got
    };
    let real_time = play(&[], false);
    let got = play(&["--fast"], true);
    let fast: Vec<u64> = got.iter().map(|(_, p)| cloud_bits(p)).collect();
    assert!(!real_time.is_empty());
    for (_, p) in &real_time {
        assert!(
            fast.contains(&cloud_bits(p)),
            "the same points at either pace"
        );
    }

    let (h, _) = &got[0];
    assert_eq!((h.intrinsics.width, h.intrinsics.height), (848, 480));
    assert!(
        (h.intrinsics.fx - cam.fx).abs() < 1e-3 && (h.intrinsics.cx - cam.cx).abs() < 1e-3,
        "{h:?}"
    );
    assert_eq!(
        h.num_points as usize,
        cam.width * cam.height,
        "an organized cloud"
    );
    // Every pixel where the twin has a point, the bridge has the same point, within the depth
    // units' rounding along the pixel's ray (0.05 mm × |ray|) and f32's.
    let mut both = 0usize;
    for (a, b) in own0.iter().zip(&got[0].1) {
        assert_eq!(a.xyz_m[2].is_finite(), b.xyz_m[2].is_finite());
        if a.xyz_m[2].is_finite() {
            both += 1;
            let norm = |p: &[f32; 3]| p.iter().map(|c| c * c).sum::<f32>().sqrt();
            let d: [f32; 3] = std::array::from_fn(|i| a.xyz_m[i] - b.xyz_m[i]);
            let allowed = (0.5 * UNITS_M) as f32 * norm(&a.xyz_m) / a.xyz_m[2] + 2e-6;
            assert!(norm(&d) <= allowed, "the twin's {a:?}, the bridge's {b:?}");
        }
    }
    assert!(both > cam.width * cam.height / 2, "{both} points");

    let to_jig = |h: &CloudHeader| {
        Isometry3::translation(
            -cell.jig.position_mm[0] * 1e-3,
            -cell.jig.position_mm[1] * 1e-3,
            -cell.jig.position_mm[2] * 1e-3,
        ) * convert::pose_to_isometry(&h.camera_pose)
    };
    let observed =
        |h: &CloudHeader, pts: &[CloudPoint]| Cloud::from_wire(pts).transformed(&to_jig(h));
    let own_header = CloudHeader {
        camera_pose: convert::isometry_to_pose(&cam.pose, FrameId::World),
        ..CloudHeader::default()
    };
    let via_bridge = softjig_grader::service::cavity_grade(
        &cell,
        &planner.jig,
        &plan,
        &observed(&got[0].0, &got[0].1),
        1,
    );
    let own = softjig_grader::service::cavity_grade(
        &cell,
        &planner.jig,
        &plan,
        &observed(&own_header, &own0),
        1,
    );
    assert_eq!(via_bridge.outcome, GradeOutcome::Pass, "{via_bridge:?}");
    assert_eq!(own.outcome, GradeOutcome::Pass, "{own:?}");
    assert!(
        (via_bridge.inlier_rmse_m - own.inlier_rmse_m).abs() <= 1e-4,
        "cavity RMSE through the bridge {:.4} mm, the twin's own {:.4} mm",
        via_bridge.inlier_rmse_m * 1e3,
        own.inlier_rmse_m * 1e3
    );
    let (via_bridge, _) = softjig_grader::service::placement_grade(
        &cell,
        &plan,
        &part,
        &observed(&got[1].0, &got[1].1),
        &planner.jig,
        2,
    );
    let (own, _) = softjig_grader::service::placement_grade(
        &cell,
        &plan,
        &part,
        &observed(&own_header, &own1),
        &planner.jig,
        2,
    );
    assert_eq!(via_bridge.outcome, GradeOutcome::Pass, "{via_bridge:?}");
    assert_eq!(own.outcome, GradeOutcome::Pass, "{own:?}");
    assert!(
        (via_bridge.inlier_rmse_m - own.inlier_rmse_m).abs() <= 1e-4,
        "placement RMSE through the bridge {:.4} mm, the twin's own {:.4} mm",
        via_bridge.inlier_rmse_m * 1e3,
        own.inlier_rmse_m * 1e3
    );
}

/// Runs `camera` with `args`, expecting exit status 2 and `wanted` in what it printed.
fn refused(args: &[std::ffi::OsString], wanted: &[&str]) {
    let out = Command::new(bin_dir().join("camera"))
        .args(args)
        .env("SOFTJIG_LOG", "warn")
        .output()
        .expect("run camera");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(2), "{args:?}: {text}");
    assert!(!text.contains("panicked"), "{text}");
    for w in wanted {
        assert!(text.contains(w), "{args:?}: no {w:?} in: {text}");
    }
}

#[test]
fn a_missing_library_a_wrong_version_and_bad_recordings_are_named_and_exit_2() {
    let dir = TempDir::new("camerr");
    let k = Intrinsics::from(cell().camera.intrinsics());
    let frame = vec![5000u16; k.width * k.height];
    let good = rs::record(
        &dir,
        "good.db3",
        k,
        UNITS_M,
        Stream::Depth,
        std::slice::from_ref(&frame),
    );
    let infrared = rs::record(&dir, "ir.db3", k, UNITS_M, Stream::Infrared, &[frame]);
    let corrupt = dir.path().join("corrupt.db3");
    let bytes = std::fs::read(&good).expect("read");
    std::fs::write(&corrupt, &bytes[..bytes.len() / 3]).expect("write");
    let wheel = rs::cell_config_with_wheel(&dir);
    let topo = sim_topology_file();
    let run = |cfg: &std::path::Path, from: &std::path::Path| -> Vec<std::ffi::OsString> {
        [
            "--topology".into(),
            topo.clone().into_os_string(),
            "--instance".into(),
            unique_instance("ce").into(),
            "--config".into(),
            cfg.as_os_str().to_owned(),
            "--from".into(),
            from.as_os_str().to_owned(),
        ]
        .into_iter()
        .collect()
    };

    let sub = TempDir::new("camerr-missing");
    let missing = softjig_tests::cell_config_with_lines(
        &sub,
        &[(
            "library = ",
            "library = \"/nonexistent/librealsense2.so.2\"".into(),
        )],
    );
    let v = run(&missing, &good);
    refused(
        &v,
        &["/nonexistent/librealsense2.so.2", "install librealsense"],
    );

    let sub = TempDir::new("camerr-version");
    let fake = rs::fake_librealsense(&sub, 11203);
    let old = softjig_tests::cell_config_with_lines(
        &sub,
        &[("library = ", format!("library = {}", rs::toml_path(&fake)))],
    );
    let v = run(&old, &good);
    refused(&v, &["librealsense 1.12.3", "written for 2.59.1"]);

    let v = run(&wheel, &infrared);
    refused(&v, &["ir.db3", "no depth stream"]);
    let v = run(&wheel, &corrupt);
    refused(&v, &["corrupt.db3", "cannot read it"]);
    let v = run(&wheel, &dir.path().join("absent.db3"));
    refused(&v, &["absent.db3", "No such file"]);
    let not_a_recording = dir.write("frame.ply", "ply\n");
    let v = run(&wheel, &not_a_recording);
    refused(&v, &["frame.ply", ".db3"]);
}

/// A 1280x720 recording is more than one cloud: the bridge says to decimate, and with
/// `decimation = 2` librealsense's own decimation filter (through the bridge's FFI) halves it.
#[test]
fn a_stream_larger_than_a_cloud_is_refused_until_librealsense_decimates_it() {
    let dir = TempDir::new("camhd");
    let k = Intrinsics {
        width: 1280,
        height: 720,
        fx: 640.0,
        fy: 640.0,
        ppx: 640.0,
        ppy: 360.0,
    };
    let rec = rs::record(
        &dir,
        "hd.db3",
        k,
        UNITS_M,
        Stream::Depth,
        &[vec![6000u16; 1280 * 720]],
    );
    let plain = rs::cell_config_with_wheel(&dir);
    let instance = unique_instance("camhd");
    let _cleanup = InstanceGuard(instance.clone());
    let out = Command::new(bin_dir().join("camera"))
        .arg("--topology")
        .arg(sim_topology_file())
        .args(["--instance", &instance, "--config"])
        .arg(&plain)
        .arg("--from")
        .arg(&rec)
        .arg("--fast")
        .env("SOFTJIG_LOG", "warn")
        .output()
        .expect("run camera");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("1280x720") && err.contains("camera.realsense.decimation"),
        "{err}"
    );

    let sub = TempDir::new("camhd-dec");
    let text = std::fs::read_to_string(&plain).expect("config");
    let decimated = sub.write(
        "cell.toml",
        &text.replacen("decimation = 1", "decimation = 2", 1),
    );
    let node = ipc::node(&instance, ServiceId::Grader, false).expect("node");
    let clouds = Sub::<Clouds>::open(&node).expect("clouds");
    let mut bridge = spawn_service(
        "camera",
        &sim_topology_file(),
        &instance,
        &[
            "--config".as_ref(),
            decimated.as_os_str(),
            "--from".as_ref(),
            rec.as_os_str(),
            "--fast".as_ref(),
        ],
    );
    let start = Instant::now();
    let (header, points) = loop {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no cloud from the bridge"
        );
        if let Some(s) = clouds.take_cloud().expect("take") {
            break (*s.user_header(), s.payload().to_vec());
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let status = wait_exit(&mut bridge.0, Duration::from_secs(10)).expect("the bridge ends");
    assert!(status.success(), "{status:?}");
    assert_eq!(
        (header.intrinsics.width, header.intrinsics.height),
        (640, 360)
    );
    assert_eq!(points.len(), 640 * 360);
    let centre = points[180 * 640 + 320].xyz_m;
    assert!(
        (centre[2] - 0.6).abs() < 1e-3 && centre[0].abs() < 2e-3,
        "{centre:?}"
    );
}

#[test]
fn camera_list_and_snapshot_go_through_librealsense() {
    let dir = TempDir::new("camcli");
    let cfg = rs::cell_config_with_wheel(&dir);
    let out = Command::new(bin_dir().join("camera"))
        .args(["list", "--json", "--topology"])
        .arg(sim_topology_file())
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("camera list");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["librealsense"], "2.59.1", "{v}");
    assert_eq!(
        v["devices"].as_array().map(Vec::len),
        Some(0),
        "no camera here: {v}"
    );

    // A frame of three depths: one inside the range, one nearer than min_depth (400 mm), none.
    let k = Intrinsics::from(cell().camera.intrinsics());
    let n = k.width * k.height;
    let frame: Vec<u16> = (0..n).map(|i| [6000, 1000, 0][i % 3]).collect();
    let rec = rs::record(&dir, "three.db3", k, UNITS_M, Stream::Depth, &[frame]);
    let ply = dir.path().join("snap.ply");
    let out = Command::new(bin_dir().join("camera"))
        .args(["snapshot", "--topology"])
        .arg(sim_topology_file())
        .arg("--config")
        .arg(&cfg)
        .arg("--from")
        .arg(&rec)
        .arg("--out")
        .arg(&ply)
        .output()
        .expect("camera snapshot");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let points = softjig_grader::ply::read(&ply, 1.0).expect("the snapshot reads back");
    assert_eq!(points.len(), n.div_ceil(3), "only the in-range third");
    let p = points
        .iter()
        .find(|p| p.x.abs() < 2e-3 && p.y.abs() < 2e-3)
        .expect("a point near the axis");
    assert!((p.z - 0.6).abs() < 1e-6, "{p:?}");
}
