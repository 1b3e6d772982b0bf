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

    let register = |src: &std::path::Path, tgt: &std::path::Path| {
        Command::new(bin_dir().join("grader"))
            .args(["register", "--json", "--source"])
            .arg(src)
            .arg("--target")
            .arg(tgt)
            .output()
            .expect("run grader register")
    };
    // A source in millimetres against a target in metres: nothing corresponds, and that is a
    // failure with its reason, not an RMSE of 0 and a transform kilometres away.
    let target_m = dir.path().join("target-m.ply");
    ply::write(&target_m, &target).expect("write");
    let out = register(&src, &target_m);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["converged"], false, "{v}");
    assert!(
        v["inlier_rmse_mm"].is_null() && v["transform"].is_null(),
        "{v}"
    );
    assert!(
        v["reason"].as_str().unwrap_or("").contains("--unit mm"),
        "{v}"
    );
    // A collinear source fixes no rotation about its line: refused as input.
    let line: Vec<Point3<f64>> = (0..200)
        .map(|i| Point3::new(i as f64 * 1e-3, 0.0, 0.0))
        .collect();
    let line_ply = dir.path().join("line.ply");
    ply::write(&line_ply, &line).expect("write");
    let out = register(&line_ply, &target_m);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is a line"), "{err}");
    // A row of four values under a header of three is named by its line, not misread.
    let four = dir.write(
        "four.ply",
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0 1\n1 1 1 1\n",
    );
    let out = register(&four, &target_m);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 8") && err.contains("more values"),
        "{err}"
    );
}

use softjig_tests::cell;

/// A plan for part `a` stamped to `depth` at the jig's centre, as the planner places C_f.
fn twin_plan(request_id: u64, cell: &softjig_shared::config::CellConfig, depth: f64) -> CavityPlan {
    let jig = softjig_model::jig::Jig::from_config(cell, cell.planner.grid_mm * 1e-3);
    let apex = jig.apex(depth);
    softjig_grader::service::cavity_plan(
        request_id,
        depth,
        &Isometry3::translation(apex.x, apex.y, apex.z),
    )
}

/// One frame of the twin's camera (its header and its points, camera frame) over the twin's jig
/// stamped and jammed with the apex at `apex` (jig frame), with `part` (mesh, jig-frame pose) on
/// it.
fn twin_frame(
    cell: &softjig_shared::config::CellConfig,
    apex: [f64; 3],
    part: Option<(&softjig_model::part::Part, &Isometry3<f64>)>,
) -> (CloudHeader, Vec<CloudPoint>) {
    let mut jig = softjig_simcell::jig::JigModel::new(cell);
    jig.press_and_jam(apex);
    let cam = softjig_simcell::camera::Camera::new(cell);
    let mesh = part.map(|(p, _)| p.mesh.trimesh().expect("collision mesh"));
    let mut points = Vec::new();
    cam.render(
        &jig,
        mesh.as_ref().zip(part.map(|(_, pose)| pose)),
        &mut softjig_shared::rng::Rng::new(3),
        &mut points,
    );
    // The header says where the cell believes the camera is (the twin may know better).
    let header = CloudHeader {
        camera_pose: softjig_shared::convert::isometry_to_pose(&cam.believed, FrameId::World),
        frame: FrameId::Camera,
        ..CloudHeader::default()
    };
    (header, points)
}

/// The twin's calibration errors: its camera truly sits 5 mm, or turned 1°, from where
/// `[camera]` puts it, or its jig 3 mm from `jig.position_mm`. The grader can only use the believed pose, so it sees the part millimetres from where
/// it truly lies — the bias a calibration has to remove (issue 29); without the error its
/// estimate is within a millimetre.
#[test]
fn a_camera_off_its_configured_pose_biases_the_placement_estimate() {
    let mut cell = cell();
    let softjig_tests::PlannedPart {
        planner,
        part,
        plan,
        settled: truth,
    } = softjig_tests::planned_part(&cell, "f", 12);
    let apex = softjig_shared::convert::pose_to_isometry(&plan.cavity_frame)
        .translation
        .vector;
    let estimate = |cell: &softjig_shared::config::CellConfig| -> f64 {
        let (header, points) = twin_frame(cell, [apex.x, apex.y, apex.z], Some((&part, &truth)));
        let j = cell.jig.position_mm;
        let to_jig = Isometry3::translation(-j[0] * 1e-3, -j[1] * 1e-3, -j[2] * 1e-3)
            * softjig_shared::convert::pose_to_isometry(&header.camera_pose);
        let observed = softjig_grader::cloud::Cloud::from_wire(&points).transformed(&to_jig);
        let (_, placement) = softjig_grader::service::placement_grade(
            cell,
            &plan,
            &part,
            &observed,
            &planner.jig,
            1,
        );
        let p = placement.expect("the part is found");
        (p.registration.transformation.translation.vector - truth.translation.vector).norm()
    };
    let exact = estimate(&cell);
    assert!(
        exact < 1e-3,
        "calibrated: {:.2} mm off the truth",
        exact * 1e3
    );
    // Moved 5 mm: everything it sees moves 5 mm.
    cell.twin.camera_position_error_mm = [5.0, 0.0, 0.0];
    let moved = estimate(&cell);
    assert!(
        (moved - 5e-3).abs() < 1e-3,
        "a camera 5 mm off: the estimate {:.2} mm off the truth",
        moved * 1e3
    );
    // Turned 1° about its optical centre: the part, 0.5 m away, moves about 9 mm.
    cell.twin.camera_position_error_mm = [0.0; 3];
    cell.twin.camera_rotation_error_deg = [1.0, 0.0, 0.0];
    let turned = estimate(&cell);
    assert!(
        turned > 5e-3,
        "a camera turned 1°: the estimate only {:.2} mm off the truth",
        turned * 1e3
    );
    // The jig 3 mm from `jig.position_mm`: the part, placed in the true jig, is seen 3 mm off.
    cell.twin.camera_rotation_error_deg = [0.0; 3];
    cell.twin.jig_position_error_mm = [0.0, 3.0, 0.0];
    let shifted = estimate(&cell);
    assert!(
        (shifted - 3e-3).abs() < 1e-3,
        "a jig 3 mm off: the estimate {:.2} mm off the truth",
        shifted * 1e3
    );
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
    // The observed cloud comes from an independent source: the twin's jig stamped and jammed
    // 1 mm off the planned C_f, seen by the twin's ray-cast camera (noise, dropouts, springback),
    // not from the grader's own cavity model.
    let cell = cell();
    let depth = 0.02;
    let plan = twin_plan(7, &cell, depth);
    let apex = softjig_shared::convert::pose_to_isometry(&plan.cavity_frame)
        .translation
        .vector;
    let (header, points) = twin_frame(&cell, [apex.x + 0.001, apex.y, apex.z], None);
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
            plans.send(plan).expect("plan");
            requests
                .send(GradeRequest {
                    // Any frame: the test's clouds carry the twin's stamps.
                    stamp_ns: 0,
                    request_id,
                    plan_request_id: plan_id,
                    kind: GradeKind::Cavity,
                    expected: Pose::identity(FrameId::World),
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
    assert!(g.inlier_rmse_m < 0.0015 && g.fitness > 0.9, "{g:?}");
    assert!((g.limit_m - 0.0044).abs() < 1e-12);
    // The registration moved the observed cavity back by the 1 mm it was stamped off.
    let t = softjig_shared::convert::pose_to_isometry(&g.transformation);
    let seen_apex = t.inverse() * nalgebra::Point3::from(apex);
    assert!(
        (seen_apex.x - apex.x - 0.001).abs() < 0.5e-3 && (seen_apex.y - apex.y).abs() < 0.5e-3,
        "the observed apex at {seen_apex:?}, stamped at {apex:?} + 1 mm in x"
    );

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
    // The idler pulley (f) as the planner seats it, settled 2 mm and 2° off its SPP in the
    // twin's jig stamped at its D*; the scene is the twin's ray-cast camera frame of the jig and
    // the part (an independent source: not the grader's visible-surface model).
    let cell = cell();
    let softjig_tests::PlannedPart {
        part,
        plan: p,
        settled: truth,
        ..
    } = softjig_tests::planned_part(&cell, "f", 11);
    let spp = softjig_shared::convert::pose_to_isometry(&p.spp);
    let apex = softjig_shared::convert::pose_to_isometry(&p.cavity_frame)
        .translation
        .vector;
    let (header, points) = twin_frame(&cell, [apex.x, apex.y, apex.z], Some((&part, &truth)));
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("ws");
    let _g = waitset
        .attach_notification(grades.listener())
        .expect("attach");
    let ask = |request_id: u64, points: &[CloudPoint]| -> PlacementGrade {
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no placement grade for request {request_id}"
            );
            plans.send(p).expect("plan");
            requests
                .send(GradeRequest {
                    // Any frame: the test's clouds carry the twin's stamps.
                    stamp_ns: 0,
                    request_id,
                    plan_request_id: 11,
                    kind: GradeKind::Placement,
                    expected: Pose::identity(FrameId::World),
                })
                .expect("request");
            clouds.publish(header, points).expect("cloud");
            waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(300),
                )
                .expect("wait");
            grades.clear_events();
            if let Some(g) = std::iter::from_fn(|| grades.take().expect("take"))
                .find(|g| g.request_id == request_id)
            {
                return g;
            }
        }
    };
    let grade = ask(21, &points);
    // Against a scene the grader did not make (the twin's ray cast: occlusion by the jig and by
    // the part itself, the camera's noise) it measures the placement to within a small part of
    // the 5 mm / 5° limits: 0.6 mm and 1.2° (its visible-face model ignores self-occlusion).
    assert_eq!(grade.outcome, GradeOutcome::Pass, "{}", grade.reason);
    let true_offset = (truth.translation.vector - spp.translation.vector).norm();
    assert!(
        (grade.position_error_m - true_offset).abs() < 0.6e-3,
        "{} vs {true_offset}",
        grade.position_error_m
    );
    // The pulley is axisymmetric: the angle error is that of its axis, which the 2° turn about
    // the vertical tilts by as much as the axis leans.
    let axis = part.symmetry_axis().expect("axisymmetric");
    let true_angle = (spp.rotation * axis).angle(&(truth.rotation * axis));
    assert!(
        (grade.angle_error_rad - true_angle).abs() < 1.2f64.to_radians(),
        "{} vs {}",
        grade.angle_error_rad.to_degrees(),
        true_angle.to_degrees()
    );
    // The same part 7 mm off its seat: measured, and failed.
    let off = Isometry3::from_parts(
        (spp.translation.vector + Vector3::new(0.007, 0.0, 0.0)).into(),
        spp.rotation,
    );
    let (_, points) = twin_frame(&cell, [apex.x, apex.y, apex.z], Some((&part, &off)));
    let far = ask(22, &points);
    assert_eq!(far.outcome, GradeOutcome::Fail, "{}", far.reason);
    assert!(
        (far.position_error_m - 0.007).abs() < 0.6e-3,
        "measured {} m off for 7 mm",
        far.position_error_m
    );
    // SAFETY: signalling the child we started.
    unsafe { libc::kill(grader.0.id() as i32, libc::SIGINT) };
    assert!(grader.0.wait().expect("exit").success());
    // The observed cloud, the estimate's mesh and the grade went to rerun (read back with
    // rerun's own reader).
    let rrd = softjig_tests::rrd_contents(&rrd);
    let observed =
        softjig_tests::rrd_column(&rrd, "/world/jig/grader/observed", "Points3D:positions");
    let n = observed
        .last()
        .map_or(0, |v| v["len"].as_u64().unwrap_or(0));
    assert!(n > 500, "the observed cloud has {n} points");
    let mesh = softjig_tests::rrd_column(
        &rrd,
        "/world/jig/grader/estimate",
        "Mesh3D:vertex_positions",
    );
    assert_eq!(
        mesh.last().map_or(0, |v| v["len"].as_u64().unwrap_or(0)) as usize,
        part.mesh.vertices.len(),
        "the estimate is the part's mesh"
    );
    let logged = softjig_tests::rrd_column(&rrd, "/grader/grades", "TextLog:text");
    assert!(
        logged.iter().any(|g| g.to_string().contains("Pass")),
        "no passing grade logged: {logged:?}"
    );
    drop(_g);
    drop(waitset);
    drop((plans, requests, clouds, grades, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

/// A size derived from input is bounded before it is allocated: a micrometre spacing (1.8e9
/// points) is an error naming the flag and the limit, and writes nothing.
#[test]
fn sample_cavity_refuses_a_spacing_that_would_take_gigabytes() {
    let dir = softjig_tests::TempDir::new("sample-cavity");
    let out_file = dir.path().join("cavity.ply");
    let out = Command::new(bin_dir().join("grader"))
        .args([
            "sample-cavity",
            "--depth-mm",
            "20",
            "--spacing-mm",
            "0.001",
            "--out",
        ])
        .arg(&out_file)
        .output()
        .expect("run grader sample-cavity");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--spacing-mm 0.001") && err.contains("5000000"),
        "{err}"
    );
    assert!(!out_file.exists());
}

/// The cell picking from the table, without IPC: the twin's feeder, its camera and the grader.
struct Table {
    cell: softjig_shared::config::CellConfig,
    catalog: softjig_shared::config::PartCatalog,
    cam: softjig_simcell::camera::Camera,
    jig: softjig_simcell::jig::JigModel,
    jig_in_world: Isometry3<f64>,
}

impl Table {
    fn new() -> Self {
        let mut cell = softjig_tests::cell();
        cell.supervisor.pick_from = softjig_shared::config::PickFrom::Table;
        let catalog = softjig_shared::config::PartCatalog::load_dir(
            &softjig_tests::workspace_root().join("config/parts"),
        )
        .expect("parts");
        let j = cell.jig.position_mm;
        Self {
            cam: softjig_simcell::camera::Camera::new(&cell),
            jig: softjig_simcell::jig::JigModel::new(&cell),
            jig_in_world: Isometry3::translation(j[0] * 1e-3, j[1] * 1e-3, j[2] * 1e-3),
            cell,
            catalog,
        }
    }

    /// The twin's world for `planned`, its feeder ready.
    fn scene(&self, planned: &softjig_tests::PlannedPart) -> softjig_simcell::scene::Scene {
        let mut scene = softjig_simcell::scene::Scene::new(&self.cell, self.catalog.clone());
        scene.on_plan(&planned.plan);
        scene
    }

    /// The feeder drops the part from a random orientation onto the table, the camera sees it
    /// (noise seeded by `trial`), and the grader answers the supervisor's request: the part's
    /// true pose (jig frame) and the sighting.
    fn present_and_locate(
        &self,
        scene: &mut softjig_simcell::scene::Scene,
        planned: &softjig_tests::PlannedPart,
        trial: u64,
    ) -> (Isometry3<f64>, Sighting) {
        scene.part = None;
        let truth = match scene.present(&planned.part.id).expect("presented") {
            softjig_simcell::scene::Happening::Presented(_, pose) => pose,
            other => panic!("{other:?}"),
        };
        let mesh = planned.part.mesh.trimesh().expect("mesh");
        let mut points = Vec::new();
        self.cam.render(
            &self.jig,
            Some((&mesh, &truth)),
            &mut softjig_shared::rng::Rng::new(trial),
            &mut points,
        );
        let to_jig = self.jig_in_world.inverse() * self.cam.believed;
        let scene_jig = softjig_grader::cloud::Cloud::from_wire(&points).transformed(&to_jig);
        let s = self.cell.supervisor.pick_station_mm;
        let station = softjig_shared::convert::isometry_to_pose(
            &Isometry3::translation(
                s[0] * 1e-3,
                s[1] * 1e-3,
                self.cell.jig.position_mm[2] * 1e-3,
            ),
            FrameId::World,
        );
        let r = GradeRequest {
            stamp_ns: 0,
            request_id: 9,
            plan_request_id: planned.plan.request_id,
            kind: GradeKind::Part,
            expected: station,
        };
        let camera = Point3::from(to_jig.translation.vector);
        let sighting = softjig_grader::pick::part_sighting(
            &self.cell,
            &planned.plan,
            &planned.part,
            &r,
            &scene_jig,
            &camera,
        );
        (truth, sighting)
    }
}

/// The grader finds a part the feeder dropped on the table (`GradeKind::Part`) in the plan's
/// rest it truly lies in, where it lies: within 2 mm (its COM) and 3° (about its axis for a body
/// of revolution), or says why not.
#[test]
fn a_part_the_feeder_drops_on_the_table_is_located_in_its_rest() {
    let table = Table::new();
    let mut report = Vec::new();
    let mut found = 0;
    let mut tries = 0;
    for (k, id) in ["a", "d", "e", "f"].iter().enumerate() {
        let planned = softjig_tests::planned_part(&table.cell, id, k as u64 + 1);
        let rotations = softjig_shared::convert::table_rotations(&planned.plan.table);
        assert!(
            !rotations.is_empty(),
            "{id}: the plan has no rests on the table"
        );
        let mut scene = table.scene(&planned);
        for trial in 0..3 {
            tries += 1;
            let (truth, s) = table.present_and_locate(&mut scene, &planned, trial);
            let truth_world = table.jig_in_world * truth;
            // Which plan rest the part truly lies in.
            let true_rest =
                softjig_model::resting::nearest_rest(&planned.part, &rotations, &truth.rotation)
                    .expect("a rest");
            let down = truth.rotation.inverse() * -Vector3::z();
            if s.outcome != GradeOutcome::Pass {
                let q = rotations[true_rest];
                report.push(format!(
                    "{id} trial {trial}: not found: {} (its down {:.0}° from its nearest rest's, {true_rest}; at {:?})",
                    s.reason,
                    (q.inverse() * -Vector3::z()).angle(&down).to_degrees(),
                    truth.translation.vector
                ));
                continue;
            }
            let at = softjig_shared::convert::pose_to_isometry(&s.estimated);
            let (moved, turned) = planned.part.pose_error(&truth_world, &at);
            // Where the part's surface is: a pose the part's own symmetry makes identical
            // (a block turned end for end, a pulley face down or up) is the same to the
            // camera and to the fingers.
            let apart = mean_vertex_distance(&planned.part.mesh, &truth_world, &at);
            let ok = moved < 2e-3 && apart < 1.5e-3;
            found += usize::from(ok);
            report.push(format!(
                "{id} trial {trial}: rest {} (truly {true_rest}), COM {:.2} mm, {:.2}°, surface {:.2} mm apart, fitness {:.2}{}",
                s.rest,
                moved * 1e3,
                turned.to_degrees(),
                apart * 1e3,
                s.fitness,
                if ok { "" } else { "  <- wrong" }
            ));
        }
    }
    assert_eq!(found, tries, "{}", report.join("\n"));
}

/// A part located on the table is closed on by the pick of the rest the grader found it in,
/// at the plan's width: the fingers meet it where the located pose says, although the
/// location is a millimetre or two off and a block turned end for end looks the same to the
/// camera (the planner's picks tolerate that, `planner::pick::tolerant`). Before they did, a
/// terminal block's pick closed at 0.2 mm, or on nothing, where the camera had it turned.
#[test]
fn a_part_located_on_the_table_is_closed_on_by_its_rests_pick_at_the_planned_width() {
    let table = Table::new();
    let mut report = Vec::new();
    let (mut picked, mut missed) = (0, 0);
    for (k, id) in ["d", "e", "j"].iter().enumerate() {
        let planned = softjig_tests::planned_part(&table.cell, id, k as u64 + 1);
        let rests = planned.plan.table.filled().to_vec();
        let mut scene = table.scene(&planned);
        for trial in 0..8 {
            let (_, s) = table.present_and_locate(&mut scene, &planned, trial);
            let Some(row) = (s.outcome == GradeOutcome::Pass)
                .then(|| &rests[s.rest as usize])
                .filter(|r| r.pickable)
            else {
                continue;
            };
            // The supervisor's pick: the TCP at `located · G`, the fingers closing there.
            let at = softjig_shared::convert::pose_to_isometry(&s.estimated);
            let tcp = at * softjig_shared::convert::pose_to_isometry(&row.pick.tcp);
            scene
                .on_robot(&RobotState {
                    stamp_ns: 0,
                    tcp: softjig_shared::convert::isometry_to_pose(&tcp, FrameId::World),
                    gripper_width_m: row.pick.width_m + 0.02,
                    holding: Holding::Nothing,
                })
                .expect("moved");
            let g = scene.graspable();
            let ok = g.is_some_and(|g| {
                (tcp.translation.vector - g.com).norm() <= g.radius
                    && (g.width - row.pick.width_m).abs() <= 1e-3
            });
            picked += 1;
            missed += usize::from(!ok);
            report.push(format!(
                "{id} trial {trial}: rest {}, planned {:.1} mm, closed at {:?} mm{}",
                s.rest,
                row.pick.width_m * 1e3,
                g.map(|g| (g.width * 1e4).round() / 10.0),
                if ok { "" } else { "  <- missed" }
            ));
        }
    }
    assert!(
        picked >= 12,
        "too few picks to judge:\n{}",
        report.join("\n")
    );
    assert_eq!(missed, 0, "{}", report.join("\n"));
}

/// The mean distance from each vertex of `mesh` at `a` to the nearest vertex of it at `b`, m.
fn mean_vertex_distance(
    mesh: &softjig_model::mesh::Mesh,
    a: &Isometry3<f64>,
    b: &Isometry3<f64>,
) -> f64 {
    let at_b: Vec<Point3<f64>> = mesh.vertices.iter().map(|v| b * v).collect();
    let sum: f64 = mesh
        .vertices
        .iter()
        .map(|v| {
            let p = a * v;
            at_b.iter()
                .map(|q| (q - p).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    sum / mesh.vertices.len().max(1) as f64
}
