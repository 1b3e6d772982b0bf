//! The grader through its CLI and as a process: `grader register` recovers a known transform
//! from PLY files (and names what is wrong in a malformed one); the `grader` process grades a
//! cavity cloud sent zero-copy on the camera topic against a plan, and answers a bad crop with
//! an `Invalid` grade and its reason.

use iceoryx2::prelude::*;
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use softjig_grader::cavity::CavityModel;
use softjig_grader::ply;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::topics::{CavityGrades, GradeRequests, Plans};
use softjig_shared::*;
use softjig_tests::{
    InstanceGuard, TempDir, bin_dir, sim_topology_file, spawn_service, unique_instance,
};
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn grader_register_recovers_a_known_transform_from_ply_files() {
    let dir = TempDir::new("reg");
    // A cavity (three planes) plus a rim plane: enough structure to fix all six DoF up to the
    // cavity's symmetry, which the rim breaks.
    let model = CavityModel {
        corner_angle: 90f64.to_radians(),
        depth: 0.02,
    };
    let mut target = model.sample(0.001).points;
    for i in 0..40 {
        for j in 0..10 {
            target.push(Point3::new(0.03 + i as f64 * 0.001, j as f64 * 0.001, 0.02));
        }
    }
    let truth = Isometry3::from_parts(
        Vector3::new(0.004, -0.003, 0.002).into(),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.05, -0.04, 0.1)),
    );
    let source: Vec<Point3<f64>> = target
        .iter()
        .map(|p| truth.inverse() * p * 1000.0)
        .collect();
    let target_mm: Vec<Point3<f64>> = target.iter().map(|p| p * 1000.0).collect();
    let (src, tgt) = (dir.path().join("source.ply"), dir.path().join("target.ply"));
    ply::write(&src, &source).expect("write");
    ply::write(&tgt, &target_mm).expect("write");
    let out = Command::new(bin_dir().join("grader"))
        .args([
            "register",
            "--unit",
            "mm",
            "--voxel-mm",
            "1",
            "--max-distance-mm",
            "3",
            "--json",
            "--source",
        ])
        .arg(&src)
        .arg("--target")
        .arg(&tgt)
        .output()
        .expect("run grader register");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let m = &v["transform"];
    let t = Vector3::new(
        m[0][3].as_f64().expect("t"),
        m[1][3].as_f64().expect("t"),
        m[2][3].as_f64().expect("t"),
    );
    assert!(
        (t - truth.translation.vector).norm() < 5e-4,
        "translation {t:?} vs {:?}",
        truth.translation.vector
    );
    assert!(v["fitness"].as_f64().expect("fitness") > 0.95, "{v}");
    assert!(v["inlier_rmse_mm"].as_f64().expect("rmse") < 0.3, "{v}");

    let bad = dir.write(
        "bad.ply",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
    );
    let out = Command::new(bin_dir().join("grader"))
        .args(["register", "--source"])
        .arg(&bad)
        .arg("--target")
        .arg(&tgt)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.ply") && err.contains("no `y`"), "{err}");
}

fn plan(request_id: u64, depth: f64) -> CavityPlan {
    CavityPlan {
        request_id,
        part: Text::new("a"),
        ok: true,
        reason: Text::empty(),
        d_star_m: depth,
        lambda: 0.5,
        accepted_by: StabilityTest::Wrench,
        margin: 0.1,
        n_grasps: 10,
        drop_height_m: 2.0 * depth,
        cavity_frame: Pose {
            frame: FrameId::Jig,
            position_m: [0.0, 0.0, -depth],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        },
        spp: Pose::identity(FrameId::Jig),
        ddp: Pose::identity(FrameId::Jig),
        regrasp: Grasp {
            tcp: Pose::identity(FrameId::Jig),
            width_m: 0.05,
        },
    }
}

#[test]
fn the_grader_process_grades_a_cavity_cloud_from_the_camera_topic() {
    let instance = unique_instance("gr");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let plans = Pub::<Plans>::open(&node).expect("plans");
    let requests = Pub::<GradeRequests>::open(&node).expect("requests");
    let clouds = Pub::open_clouds(&node).expect("clouds");
    let grades = Sub::<CavityGrades>::open(&node).expect("grades");
    let mut grader = spawn_service("grader", &sim_topology_file(), &instance, &[]);
    let depth = 0.02;
    // The imprint as the camera sees it: the jig frame is at (0.45, 0, 0) in the world; the
    // camera pose in the header is the identity, so points are world coordinates. 1 mm off.
    let model = CavityModel {
        corner_angle: 90f64.to_radians(),
        depth,
    };
    let jig = Vector3::new(0.45, 0.0, 0.0);
    let actual = Isometry3::translation(0.001, 0.0, -depth);
    let points: Vec<CloudPoint> = model
        .sample(0.0008)
        .transformed(&actual)
        .points
        .iter()
        .map(|p| CloudPoint {
            xyz_m: [
                (p.x + jig.x) as f32,
                (p.y + jig.y) as f32,
                (p.z + jig.z) as f32,
            ],
        })
        .collect();
    let header = CloudHeader {
        camera_pose: Pose::identity(FrameId::World),
        frame: FrameId::World,
        ..CloudHeader::default()
    };

    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("ws");
    let _g = waitset
        .attach_notification(grades.listener())
        .expect("attach");
    let ask = |request_id: u64, plan_id: u64, points: &[CloudPoint]| -> CavityGrade {
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            // The planner publishes its plan before the grade is asked for; resent here because
            // a subscriber that joins later gets iceoryx2's history only at the next send.
            plans.send(plan(7, depth)).expect("plan");
            requests
                .send(GradeRequest {
                    request_id,
                    plan_request_id: plan_id,
                    kind: GradeKind::Cavity,
                })
                .expect("request");
            clouds.publish(header, points).expect("cloud");
            waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(200),
                )
                .expect("wait");
            grades.clear_events();
            while let Some(g) = grades.take().expect("receive") {
                if g.request_id == request_id {
                    return g;
                }
            }
        }
        panic!("no grade for request {request_id}");
    };
    let g = ask(1, 7, &points);
    assert_eq!(g.outcome, GradeOutcome::Pass, "{g:?}");
    assert!(g.inlier_rmse_m < 0.001 && g.fitness > 0.9, "{g:?}");
    assert!((g.limit_m - 0.0044).abs() < 1e-12);

    // A cloud with nothing around C_f: invalid, with the reason, never a number.
    let far: Vec<CloudPoint> = (0..500)
        .map(|i| CloudPoint {
            xyz_m: [1.0 + i as f32 * 1e-3, 1.0, 0.3],
        })
        .collect();
    let g = ask(2, 7, &far);
    assert_eq!(g.outcome, GradeOutcome::Invalid);
    assert!(
        g.reason.as_str().contains("empty or degenerate crop"),
        "{}",
        g.reason
    );
    // An unknown plan.
    let g = ask(3, 99, &points);
    assert_eq!(g.outcome, GradeOutcome::Invalid);
    assert!(g.reason.as_str().contains("no plan 99"), "{}", g.reason);

    // SAFETY: signalling the child we started.
    unsafe { libc::kill(grader.0.id() as i32, libc::SIGINT) };
    assert!(grader.0.wait().expect("exit").success());
    drop(_g);
    drop(waitset);
    drop((plans, requests, clouds, grades, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

#[test]
fn the_grader_process_grades_a_placement_by_registering_the_part_model() {
    use softjig_shared::topics::PlacementGrades;
    let instance = unique_instance("grp");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let plans = Pub::<Plans>::open(&node).expect("plans");
    let requests = Pub::<GradeRequests>::open(&node).expect("requests");
    let clouds = Pub::open_clouds(&node).expect("clouds");
    let grades = Sub::<PlacementGrades>::open(&node).expect("grades");
    let dir = TempDir::new("grader-rrd");
    let rrd = dir.path().join("grader.rrd");
    let sink = format!("save:{}", rrd.display());
    let mut grader = spawn_service(
        "grader",
        &sim_topology_file(),
        &instance,
        &["--rerun".as_ref(), sink.as_ref()],
    );
    // The idler pulley (f) planned flat 30 mm above the jig's origin; it settled 2 mm and 2°
    // off. The camera sees its visible surface and the jig's flat top around it.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let catalog =
        softjig_shared::config::PartCatalog::load_dir(&root.join("config/parts")).expect("parts");
    let part = softjig_model::part::Part::build(catalog.get("f").unwrap(), 0.11).expect("part");
    let spp = Isometry3::from_parts(
        Vector3::new(0.0, 0.0, 0.03).into(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4),
    );
    let truth = Isometry3::from_parts(
        Vector3::new(0.0015, -0.0013, 0.0).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2f64.to_radians()),
    ) * spp;
    let cell = softjig_shared::config::CellConfig::load(&root.join("config/cell.toml")).unwrap();
    let camera_jig = Point3::new(0.0, -0.2, 0.5);
    let seen = softjig_grader::placement::visible_model(&part.mesh, &truth, &camera_jig, 0.7e-3);
    let jig = Vector3::new(0.45, 0.0, 0.0);
    let mut points: Vec<CloudPoint> = seen
        .points
        .iter()
        .map(|p| {
            let q = truth * p + jig;
            CloudPoint {
                xyz_m: [q.x as f32, q.y as f32, q.z as f32],
            }
        })
        .collect();
    for i in 0..80 {
        for j in 0..80 {
            let (x, y) = (-0.04 + i as f64 * 0.001, -0.04 + j as f64 * 0.001);
            points.push(CloudPoint {
                xyz_m: [(x + jig.x) as f32, y as f32, 0.0],
            });
        }
    }
    assert!(cell.camera.position_mm[1] < 0.0);
    let mut p = plan(11, 0.02);
    p.part = Text::new("f");
    p.spp = softjig_shared::convert::isometry_to_pose(&spp, FrameId::Jig);
    let header = CloudHeader {
        camera_pose: Pose::identity(FrameId::World),
        frame: FrameId::World,
        ..CloudHeader::default()
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("ws");
    let _g = waitset
        .attach_notification(grades.listener())
        .expect("attach");
    let start = Instant::now();
    let grade = loop {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no placement grade"
        );
        plans.send(p).expect("plan");
        requests
            .send(GradeRequest {
                request_id: 21,
                plan_request_id: 11,
                kind: GradeKind::Placement,
            })
            .expect("request");
        clouds.publish(header, &points).expect("cloud");
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(300),
            )
            .expect("wait");
        grades.clear_events();
        if let Some(g) =
            std::iter::from_fn(|| grades.take().expect("take")).find(|g| g.request_id == 21)
        {
            break g;
        }
    };
    assert_eq!(grade.outcome, GradeOutcome::Pass, "{}", grade.reason);
    let true_offset = (truth.translation.vector - spp.translation.vector).norm();
    assert!(
        (grade.position_error_m - true_offset).abs() < 0.5e-3,
        "{} vs {true_offset}",
        grade.position_error_m
    );
    // The pulley is axisymmetric: the angle error is that of its axis, which the 2° turn about
    // the vertical tilts by 2°·sin(0.4 rad).
    let axis = part.symmetry_axis().expect("axisymmetric");
    let true_angle = (spp.rotation * axis).angle(&(truth.rotation * axis));
    assert!(
        (grade.angle_error_rad - true_angle).abs() < 0.3f64.to_radians(),
        "{} vs {}",
        grade.angle_error_rad.to_degrees(),
        true_angle.to_degrees()
    );
    // SAFETY: signalling the child we started.
    unsafe { libc::kill(grader.0.id() as i32, libc::SIGINT) };
    assert!(grader.0.wait().expect("exit").success());
    // The observed cloud, the estimate's mesh and the grade went to rerun.
    let size = std::fs::metadata(&rrd).expect("grader.rrd").len();
    assert!(size > 20_000, "grader.rrd: {size} bytes");
    drop(_g);
    drop(waitset);
    drop((plans, requests, clouds, grades, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}
