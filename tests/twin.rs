//! The twin as a process: `simcell` renders the jig with its depth camera and publishes the
//! cloud zero-copy on `softjig/camera/cloud`; the undisturbed dome is where the camera says;
//! with `--rerun` the cloud and the ground truth are recorded.

use iceoryx2::prelude::*;
use nalgebra::Point3;
use softjig_shared::ipc::{self, Ipc, Sub};
use softjig_shared::topics::Clouds;
use softjig_shared::{FrameId, ServiceId};
use softjig_tests::{
    InstanceGuard, TempDir, cell_config_with_port, free_port, sim_topology_file, spawn_service,
    unique_instance,
};
use std::time::{Duration, Instant};

#[test]
fn simcell_publishes_camera_clouds_of_the_dome() {
    let instance = unique_instance("twin");
    let _cleanup = InstanceGuard(instance.clone());
    let dir = TempDir::new("twin");
    let config = cell_config_with_port(&dir, free_port());
    let node = ipc::node(&instance, ServiceId::Grader, false).expect("node");
    let clouds = Sub::<Clouds>::open(&node).expect("clouds");
    let rrd = dir.path().join("simcell.rrd");
    let sink = format!("save:{}", rrd.display());
    let mut sim = spawn_service(
        "simcell",
        &sim_topology_file(),
        &instance,
        &[
            "--config".as_ref(),
            config.as_os_str(),
            "--rerun".as_ref(),
            sink.as_ref(),
        ],
    );
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("ws");
    let _g = waitset
        .attach_notification(clouds.listener())
        .expect("attach");
    let start = Instant::now();
    let (header, points) = loop {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no cloud from simcell"
        );
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(200),
            )
            .expect("wait");
        clouds.clear_events();
        if let Some(s) = clouds.take_cloud().expect("take") {
            let pts: Vec<[f32; 3]> = s.payload().iter().map(|p| p.xyz_m).collect();
            break (*s.user_header(), pts);
        }
    };
    assert_eq!(header.frame, FrameId::Camera);
    assert_eq!(
        (header.intrinsics.width, header.intrinsics.height),
        (848, 480)
    );
    assert_eq!(header.num_points as usize, points.len());
    assert!(points.len() > 100_000, "{} points", points.len());
    // Into the jig frame (jig at (0.45, 0, 0) in the world): near the centre, the dome's top
    // (36 mm above the ring plane) within the camera's noise (~0.6 mm at 0.5 m).
    let cam = softjig_shared::convert::pose_to_isometry(&header.camera_pose);
    let near: Vec<f64> = points
        .iter()
        .map(|p| cam * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .filter(|w| (w.x - 0.45).hypot(w.y) < 0.004)
        .map(|w| w.z)
        .collect();
    assert!(near.len() > 20, "{} points near the centre", near.len());
    let mean = near.iter().sum::<f64>() / near.len() as f64;
    assert!((mean - 0.036).abs() < 0.5e-3, "dome top at {mean} m");
    // SAFETY: signalling our own child.
    unsafe { libc::kill(sim.0.id() as i32, libc::SIGINT) };
    assert!(sim.0.wait().expect("exit").success());
    // The first frame's cloud (decimated to every n-th point, n = points / 50 000: 50 to 100
    // thousand) and the true surface went to rerun (read back with rerun's own reader).
    let rrd = softjig_tests::rrd_contents(&rrd);
    let cloud = softjig_tests::rrd_column(&rrd, "/camera/cloud", "Points3D:positions");
    let n = cloud.first().map_or(0, |v| v["len"].as_u64().unwrap_or(0));
    assert!(
        (50_000..=100_000).contains(&n),
        "the logged cloud has {n} points"
    );
    let surface =
        softjig_tests::rrd_column(&rrd, "/world/jig/truth/surface", "Mesh3D:vertex_positions");
    assert!(
        surface
            .first()
            .map_or(0, |v| v["len"].as_u64().unwrap_or(0))
            > 1000,
        "no true surface mesh: {:?}",
        rrd["entities"]
            .as_object()
            .map(|e| e.keys().collect::<Vec<_>>())
    );
    drop(_g);
    drop(waitset);
    drop((clouds, node));
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

/// The twin's stamped and jammed cavity, seen by the twin's camera, passes the grader's cavity
/// grade against the plan that stamped it (the twin and the grader agree on the geometry).
#[test]
fn the_twins_stamped_cavity_passes_the_grader() {
    use softjig_model::part::Part;
    use softjig_planner::plan::Planner;
    let cell = softjig_shared::config::CellConfig::load(
        &softjig_tests::workspace_root().join("config/cell.toml"),
    )
    .expect("cell.toml");
    let catalog = softjig_shared::config::PartCatalog::load_dir(
        &softjig_tests::workspace_root().join("config/parts"),
    )
    .expect("parts");
    let planner = Planner::new(&cell);
    // A deep cavity (f, D* 23 mm) and a shallow one (g, D* 8 mm).
    for id in ["f", "g"] {
        let part = Part::build(
            catalog.get(id).expect("part"),
            2.0 * planner.jig.ring_radius,
        )
        .unwrap();
        let plan = planner.plan(&part, 0.5).expect("plan");
        let wire = softjig_planner::service::to_wire(
            &softjig_shared::PlanRequest {
                request_id: 1,
                part: softjig_shared::Text::new(id),
                lambda: 0.5,
                ahead: false,
            },
            &Ok(plan.clone()),
        );
        let mut jig = softjig_simcell::jig::JigModel::new(&cell);
        let cf = softjig_shared::convert::pose_to_isometry(&wire.cavity_frame);
        let apex = cf.translation.vector;
        jig.press_and_jam([apex.x, apex.y, apex.z]);
        let cam = softjig_simcell::camera::Camera::new(&cell);
        let mut frame = Vec::new();
        cam.render(
            &jig,
            None,
            &mut softjig_shared::rng::Rng::new(3),
            &mut frame,
        );
        let to_jig = nalgebra::Isometry3::translation(-0.45, 0.0, 0.0) * cam.pose;
        let observed = softjig_grader::cloud::Cloud::from_wire(&frame).transformed(&to_jig);
        let g = softjig_grader::service::cavity_grade(&cell, &planner.jig, &wire, &observed, 1);
        assert_eq!(g.outcome, softjig_shared::GradeOutcome::Pass, "{id}: {g:?}");
        // A press that stalled 10 mm short (the twin's bad-cavity fault): a shallower pyramid
        // that fits the planned shape but not its place — not the planned cavity.
        let mut jig = softjig_simcell::jig::JigModel::new(&cell);
        jig.press_and_jam([apex.x, apex.y, apex.z + 0.010]);
        cam.render(
            &jig,
            None,
            &mut softjig_shared::rng::Rng::new(3),
            &mut frame,
        );
        let observed = softjig_grader::cloud::Cloud::from_wire(&frame).transformed(&to_jig);
        let g = softjig_grader::service::cavity_grade(&cell, &planner.jig, &wire, &observed, 2);
        assert_ne!(g.outcome, softjig_shared::GradeOutcome::Pass, "{id}: {g:?}");
    }
}
