//! Registration and cavity grading on synthetic clouds with known transforms and noise.

use crate::cavity::{CavityModel, Rng, grade_cavity};
use crate::cloud::Cloud;
use crate::registration::{RegisterParams, evaluate, register};
use crate::{cloud::Tree, ply};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

/// Gaussian noise (Box–Muller) from the deterministic generator.
fn gauss(rng: &mut Rng, sigma: f64) -> f64 {
    let u1 = (rng.below(1 << 30) as f64 + 1.0) / (1u64 << 30) as f64;
    let u2 = rng.below(1 << 30) as f64 / (1u64 << 30) as f64;
    sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn noisy(c: &Cloud, sigma: f64, seed: u64) -> Cloud {
    let mut rng = Rng::new(seed);
    Cloud::new(
        c.points
            .iter()
            .map(|p| {
                p + Vector3::new(
                    gauss(&mut rng, sigma),
                    gauss(&mut rng, sigma),
                    gauss(&mut rng, sigma),
                )
            })
            .collect(),
    )
}

/// An asymmetric test object: a box with a step and a slanted roof, 80 × 50 × 30 mm.
fn object(spacing: f64) -> Cloud {
    let mut pts = Vec::new();
    let n = |len: f64| (len / spacing).round() as usize;
    let (w, l, h) = (0.08, 0.05, 0.03);
    for i in 0..=n(w) {
        for j in 0..=n(l) {
            let (x, y) = (i as f64 * spacing, j as f64 * spacing);
            pts.push(Point3::new(x, y, 0.0));
            let roof = if x < 0.03 {
                h
            } else {
                h * 0.5 + 0.2 * (x - 0.03) * (y / l)
            };
            pts.push(Point3::new(x, y, roof));
        }
        for k in 0..=n(h) {
            let z = k as f64 * spacing;
            pts.push(Point3::new(i as f64 * spacing, 0.0, z.min(h)));
            pts.push(Point3::new(i as f64 * spacing, l, z * 0.6));
        }
    }
    for j in 0..=n(l) {
        for k in 0..=n(h) {
            pts.push(Point3::new(0.0, j as f64 * spacing, k as f64 * spacing));
        }
    }
    Cloud::new(pts)
}

fn offset(mm: f64, deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Vector3::new(mm, -mm * 0.5, mm * 0.3)
            .normalize()
            .scale(mm * 1e-3)
            .into(),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(0.3, -0.5, 0.8).normalize() * deg.to_radians(),
        ),
    )
}

/// [`errors`] up to the cavity's own threefold symmetry about C_f's axis (a 120° turn maps the
/// cavity onto itself): the least of the three.
fn cavity_errors(
    found: &Isometry3<f64>,
    planned: &Isometry3<f64>,
    truth: &Isometry3<f64>,
) -> (f64, f64) {
    (0..3)
        .map(|k| {
            let turn = planned
                * UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    k as f64 * 120f64.to_radians(),
                )
                * planned.inverse();
            errors(found, &(turn * truth))
        })
        .min_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)))
        .unwrap_or((f64::INFINITY, f64::INFINITY))
}

fn errors(found: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = found * truth.inverse();
    (
        d.translation.vector.norm() * 1e3,
        d.rotation.angle().to_degrees(),
    )
}

#[test]
fn the_transform_is_recovered_from_20_mm_and_20_degrees_at_half_a_millimetre_noise() {
    let target = object(0.0015);
    let truth = offset(20.0, 20.0);
    // The source is the target seen through the inverse of the truth, with noise.
    let source = noisy(&target.transformed(&truth.inverse()), 0.0005, 3);
    let params = RegisterParams {
        voxel: 0.002,
        max_distance: 0.004,
        global: true,
    };
    let r = register(&source, &target, &Isometry3::identity(), &params).expect("registered");
    let (t_mm, r_deg) = errors(&r.transformation, &truth);
    assert!(
        t_mm < 0.5 && r_deg < 0.5,
        "error {t_mm:.3} mm, {r_deg:.3} deg"
    );
    assert!(r.fitness > 0.95, "fitness {}", r.fitness);
    // Noise of σ per axis between independent noisy points and a clean surface: RMSE ≈ σ·√3 bound.
    assert!(
        r.inlier_rmse < 0.0005 * 3f64.sqrt() * 1.2,
        "rmse {}",
        r.inlier_rmse
    );
}

#[test]
fn the_rmse_equals_the_analytic_value_for_a_known_offset() {
    // A dense plane and a copy 2 mm above it: every correspondence is 2 mm away.
    let mut target = Vec::new();
    for i in 0..200 {
        for j in 0..200 {
            target.push(Point3::new(i as f64 * 0.0005, j as f64 * 0.0005, 0.0));
        }
    }
    let target = Cloud::new(target);
    let source = Cloud::new(
        (0..50)
            .flat_map(|i| {
                (0..50).map(move |j| {
                    Point3::new(0.02 + i as f64 * 0.001, 0.02 + j as f64 * 0.001, 0.002)
                })
            })
            .collect(),
    );
    let tree = Tree::new(&target.points).expect("tree");
    let r = evaluate(&source, &tree, 0.005, &Isometry3::identity());
    assert_eq!(r.correspondences, 2500);
    assert!((r.fitness - 1.0).abs() < 1e-12);
    assert!((r.inlier_rmse - 0.002).abs() < 1e-9, "{}", r.inlier_rmse);
    // Beyond the max distance nothing corresponds: fitness 0, RMSE 0 (Open3D's convention).
    let far = evaluate(&source, &tree, 0.001, &Isometry3::identity());
    assert_eq!(
        (far.correspondences, far.fitness, far.inlier_rmse),
        (0, 0.0, 0.0)
    );
}

#[test]
fn partial_overlap_and_outliers_do_not_break_it() {
    let target = object(0.0015);
    let truth = offset(10.0, 10.0);
    let full = noisy(&target.transformed(&truth.inverse()), 0.0005, 5);
    // Keep 60 % of the source and add 10 % far outliers.
    let mut rng = Rng::new(9);
    let mut pts: Vec<Point3<f64>> = full.points.iter().filter(|p| p.x < 0.05).copied().collect();
    let n = pts.len() / 10;
    for _ in 0..n {
        pts.push(Point3::new(
            rng.below(1000) as f64 * 2e-4 - 0.1,
            rng.below(1000) as f64 * 2e-4,
            0.1 + rng.below(100) as f64 * 1e-3,
        ));
    }
    let source = Cloud::new(pts);
    let params = RegisterParams {
        voxel: 0.002,
        max_distance: 0.004,
        global: false,
    };
    let r = register(&source, &target, &Isometry3::identity(), &params).expect("registered");
    let (t_mm, r_deg) = errors(&r.transformation, &truth);
    assert!(
        t_mm < 1.0 && r_deg < 1.0,
        "error {t_mm:.3} mm, {r_deg:.3} deg"
    );
    assert!(
        r.fitness > 0.8 && r.fitness < 0.95,
        "outliers have no correspondence: {}",
        r.fitness
    );
}

#[test]
fn an_imprinted_cavity_is_graded_against_its_plan() {
    let model = CavityModel {
        corner_angle: 90f64.to_radians(),
        depth: 0.02,
    };
    let planned = Isometry3::translation(0.002, -0.001, -0.01);
    // The observed cavity: 2 mm off and 8° turned about the axis, with 0.5 mm noise.
    let actual = planned
        * Isometry3::from_parts(
            Vector3::new(0.002, 0.0, 0.0).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 8f64.to_radians()),
        );
    let observed = noisy(&model.sample(0.001).transformed(&actual), 0.0005, 11);
    let r = grade_cavity(&observed, &model, &planned, 0.001, 0.004).expect("graded");
    assert!(r.fitness > 0.9, "fitness {}", r.fitness);
    assert!(r.inlier_rmse < 0.0009, "rmse {}", r.inlier_rmse);
    // The registration undoes the offset: observed → planned, up to the cavity's own threefold
    // symmetry about C_f's axis (a 120° turn maps the cavity onto itself).
    let truth = planned * actual.inverse();
    let (t_mm, r_deg) = cavity_errors(&r.transformation, &planned, &truth);
    assert!(
        t_mm < 0.5 && r_deg < 0.5,
        "error {t_mm:.3} mm, {r_deg:.3} deg"
    );
}

/// The global step: a cavity observed 30 mm and 60° about its axis (tilted 20°) away from the
/// plan is out of ICP's reach from the plan alone, and the three-plane RANSAC hypotheses bring
/// it back — both asserted, so a grade that loses its RANSAC step fails here.
#[test]
fn a_cavity_far_from_its_plan_is_found_by_ransac_where_icp_from_the_plan_fails() {
    use crate::registration::best_refined;
    let model = CavityModel {
        corner_angle: 90f64.to_radians(),
        depth: 0.02,
    };
    let planned = Isometry3::translation(0.0, 0.0, -0.01);
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians());
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 60f64.to_radians());
    let actual =
        planned * Isometry3::from_parts(Vector3::new(0.024, -0.018, 0.0).into(), tilt * turn);
    assert!((actual.translation.vector - planned.translation.vector).norm() >= 0.030);
    let observed = noisy(&model.sample(0.001).transformed(&actual), 0.0005, 13);
    let (spacing, d) = (0.001, 0.004);
    let target = model.sample(spacing).transformed(&planned);
    let tree = Tree::new(&target.points).expect("tree");
    let icp_only = best_refined(
        &observed,
        &target,
        &tree,
        &[Isometry3::identity()],
        &[d * 4.0, d],
    )
    .expect("icp");
    assert!(
        icp_only.fitness < 0.5,
        "ICP from the plan alone should not reach it: fitness {}",
        icp_only.fitness
    );
    let r = grade_cavity(&observed, &model, &planned, spacing, d).expect("graded");
    assert!(
        r.fitness > 0.9 && r.inlier_rmse < 0.0009,
        "fitness {}, rmse {}",
        r.fitness,
        r.inlier_rmse
    );
    let truth = planned * actual.inverse();
    let (t_mm, r_deg) = cavity_errors(&r.transformation, &planned, &truth);
    assert!(
        t_mm < 0.5 && r_deg < 0.5,
        "error {t_mm:.3} mm, {r_deg:.3} deg"
    );
}

/// A press that stalled short leaves a shallower pyramid of the same shape, higher up: it fits
/// the planned faces, so the residual alone cannot tell; the offset the registration needed to
/// move it onto the plan does, and the grade fails on it.
#[test]
fn a_shallower_imprint_than_planned_fails_its_grade_on_the_offset() {
    use softjig_shared::GradeOutcome;
    let cell = softjig_shared::config::CellConfig::default();
    let jig = softjig_model::jig::Jig::from_config(&cell, cell.planner.grid_mm * 1e-3);
    let depth = 0.02;
    let cf = Isometry3::translation(0.0, 0.0, jig.apex(depth).z);
    let plan = crate::service::cavity_plan(1, depth, &cf);
    let imprint = |d: f64| {
        let model = CavityModel {
            depth: d,
            corner_angle: cell.stamp.corner_angle_deg.to_radians(),
        };
        // The stalled press's apex is (depth − d) higher than planned.
        let at = cf * Isometry3::translation(0.0, 0.0, depth - d);
        noisy(&model.sample(0.001).transformed(&at), 0.0005, 12)
    };
    let moved = |g: &softjig_shared::CavityGrade| {
        let t = softjig_shared::convert::pose_to_isometry(&g.transformation);
        let apex = Point3::from(cf.translation.vector);
        (t.inverse() * apex - apex).norm()
    };
    let exact = crate::service::cavity_grade(&cell, &jig, &plan, &imprint(depth), 1);
    assert_eq!(exact.outcome, GradeOutcome::Pass, "{exact:?}");
    assert!(moved(&exact) < 0.5e-3, "offset {} m", moved(&exact));
    // 8 mm short: the same faces, 8 mm higher.
    let shallow = crate::service::cavity_grade(&cell, &jig, &plan, &imprint(0.012), 2);
    assert_eq!(shallow.outcome, GradeOutcome::Fail, "{shallow:?}");
    let off = moved(&shallow);
    assert!(
        (0.006..0.010).contains(&off),
        "measured offset {off} m for an 8 mm stall"
    );
    assert!(
        shallow.reason.as_str().contains("offset"),
        "{}",
        shallow.reason
    );
    // The residual is no larger than the exact imprint's by more than the noise: the offset is
    // what fails it, and what the check is for.
    assert!(
        shallow.inlier_rmse_m < exact.inlier_rmse_m + 0.5e-3,
        "{shallow:?}"
    );
}

#[test]
fn malformed_ply_is_rejected_with_a_reason() {
    for (bytes, expect) in [
        (&b"hello"[..], "end_header"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nend_header\n1 2\n3 4\n", "no `z`"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n", "line 9 (vertex 1): fewer values"),
        (b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n", "not supported"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 3\n", "not finite"),
    ] {
        let err = ply::parse(bytes, 1.0).expect_err(expect);
        assert!(err.contains(expect), "{err}");
    }
}

#[test]
fn ply_round_trips_binary_and_reads_ascii_with_extra_properties() {
    let dir = std::env::temp_dir().join(format!("grader-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let pts = vec![Point3::new(0.1, -0.2, 0.3), Point3::new(1.5, 2.5, -3.5)];
    let path = dir.join("a.ply");
    ply::write(&path, &pts).expect("write");
    let back = ply::read(&path, 1.0).expect("read");
    assert_eq!(back.len(), 2);
    assert!((back[1] - pts[1]).norm() < 1e-6);
    let ascii = b"ply\nformat ascii 1.0\ncomment mm\nelement vertex 2\nproperty uchar red\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n255 10 20 30\n0 -1 -2 -3\n3 0 1 0\n";
    let mm = ply::parse(ascii, 1e-3).expect("ascii");
    assert!((mm[0] - Point3::new(0.01, 0.02, 0.03)).norm() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_placement_is_graded_by_registering_the_part_model_near_the_spp() {
    use crate::placement::grade_placement;
    // The part model (part frame, centred) and a scene: the part lying on a plane.
    let part = object(0.0015);
    let centred = part.transformed(&Isometry3::translation(-0.04, -0.025, -0.015));
    let planned = Isometry3::translation(0.0, 0.0, 0.02);
    let floor: Vec<Point3<f64>> = (0..120)
        .flat_map(|i| {
            (0..120).map(move |j| {
                Point3::new(-0.09 + i as f64 * 0.0015, -0.09 + j as f64 * 0.0015, 0.0)
            })
        })
        .collect();
    let scene_with = |actual: &Isometry3<f64>| {
        let mut pts = noisy(&centred.transformed(actual), 0.0003, 21).points;
        pts.extend(floor.iter().copied());
        Cloud::new(pts)
    };
    // Settled 3 mm and 3° off the plan: a success, with both errors reported.
    let actual = planned
        * Isometry3::from_parts(
            Vector3::new(0.003, 0.0, 0.0).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians()),
        );
    let p = grade_placement(&centred, &scene_with(&actual), &planned, 0.002, 0.004, None)
        .expect("graded");
    assert!((p.position_error - 0.003).abs() < 0.0005, "{p:?}");
    assert!((p.angle_error.to_degrees() - 3.0).abs() < 0.5, "{p:?}");
    // Settled 8 mm off: measured as such (a failure against the 5 mm criterion).
    let actual = planned * Isometry3::translation(0.0, 0.008, 0.0);
    let p = grade_placement(&centred, &scene_with(&actual), &planned, 0.002, 0.004, None)
        .expect("graded");
    assert!((p.position_error - 0.008).abs() < 0.001, "{p:?}");
    // Nothing near the SPP: no grade.
    assert!(
        grade_placement(
            &centred,
            &Cloud::new(
                floor
                    .iter()
                    .map(|p| p + Vector3::new(1.0, 0.0, 0.0))
                    .collect()
            ),
            &planned,
            0.002,
            0.004,
            None
        )
        .is_none()
    );
}
