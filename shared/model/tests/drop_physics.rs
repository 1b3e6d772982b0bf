//! The drop model against closed-form mechanics, independent of the planner: a block on an
//! incline slides iff tan θ > μ (and then at g(sin θ − μ cos θ)), a cylinder rolls down an
//! incline at (2/3)·g·sin θ, a sphere dropped on a flat rebounds to e²·h, and a part's energy
//! never grows without input; a block held by friction is shaken loose by the recovery's
//! vibration once its friction margin is below the shake. Each case is a plane tabulated as the jig's height field, so the
//! answer is known; docs/twin.md (the drop model, checked) gives the figures and what they say about the model.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use softjig_model::drop::{
    DropParams, DropState, PartSurface, WhatIf, drop_part, drop_part_observed, shake_from_rest,
};
use softjig_model::jig::{Grid, Jig};
use softjig_model::mesh::Mesh;
use softjig_model::part::Part;
use softjig_shared::config::CellConfig;
use softjig_shared::rng::Rng;
use std::f64::consts::{PI, TAU};

const G: f64 = 9.81;

/// A solid part of `mesh` at `density_kg_m3`, its frame at the COM.
fn solid(id: &str, mesh: Mesh, density_kg_m3: f64) -> Part {
    Part::solid(id, mesh, density_kg_m3).expect("a closed test mesh")
}

/// A closed cylinder of radius `r` and length `len` along y, `segments` around.
fn cylinder(r: f64, len: f64, segments: usize) -> Mesh {
    let mut mesh = Mesh::default();
    for side in [-0.5, 0.5] {
        mesh.vertices.push(Point3::new(0.0, side * len, 0.0));
        for k in 0..segments {
            let a = TAU * k as f64 / segments as f64;
            mesh.vertices
                .push(Point3::new(r * a.cos(), side * len, r * a.sin()));
        }
    }
    let (c0, c1) = (0u32, segments as u32 + 1);
    for k in 0..segments as u32 {
        let (a, b) = (k, (k + 1) % segments as u32);
        let (a0, b0, a1, b1) = (c0 + 1 + a, c0 + 1 + b, c1 + 1 + a, c1 + 1 + b);
        mesh.triangles
            .extend([[c0, b0, a0], [c1, a1, b1], [a0, b0, b1], [a0, b1, a1]]);
    }
    mesh
}

/// A UV sphere of radius `r`.
fn sphere(r: f64, rings: usize, segments: usize) -> Mesh {
    let mut mesh = Mesh::default();
    mesh.vertices.push(Point3::new(0.0, 0.0, -r));
    for i in 1..rings {
        let polar = PI * i as f64 / rings as f64;
        for k in 0..segments {
            let a = TAU * k as f64 / segments as f64;
            mesh.vertices.push(Point3::new(
                r * polar.sin() * a.cos(),
                r * polar.sin() * a.sin(),
                -r * polar.cos(),
            ));
        }
    }
    mesh.vertices.push(Point3::new(0.0, 0.0, r));
    let ring = |i: usize, k: usize| (1 + (i - 1) * segments + k % segments) as u32;
    let top = mesh.vertices.len() as u32 - 1;
    for k in 0..segments {
        mesh.triangles.push([0, ring(1, k + 1), ring(1, k)]);
        mesh.triangles
            .push([top, ring(rings - 1, k), ring(rings - 1, k + 1)]);
        for i in 1..rings - 1 {
            let (a, b, c, d) = (
                ring(i, k),
                ring(i, k + 1),
                ring(i + 1, k),
                ring(i + 1, k + 1),
            );
            mesh.triangles.extend([[a, b, d], [a, d, c]]);
        }
    }
    mesh
}

/// The membrane as the cell has it (`[jig]`, `[twin]` defaults), with friction `mu` and
/// restitution `e`.
fn params(mu: f64, e: f64) -> DropParams {
    let cell = CellConfig::default();
    DropParams {
        friction: mu,
        restitution: e,
        what_if: WhatIf::None,
        give_up_m: f64::INFINITY,
        ..DropParams::from_config(&cell, WhatIf::None)
    }
}

/// A plane through the origin rising at `theta` along +x, as a height field.
fn incline(theta: f64) -> Grid {
    Grid::tabulate(0.12, 0.002, |x, _| x * theta.tan())
}

/// Every step of dropping `part` from `release` onto `grid`.
fn run(
    grid: &Grid,
    part: &Part,
    release: Isometry3<f64>,
    p: &DropParams,
) -> (Vec<DropState>, bool) {
    let surface = PartSurface::new(part).unwrap();
    let mut steps = Vec::new();
    let out = drop_part_observed(grid, part, &surface, &release, p, &mut Rng::new(1), |s| {
        steps.push(*s)
    })
    .unwrap();
    (steps, out.settled)
}

/// The acceleration of `s(t)` by a least-squares parabola, m/s².
fn acceleration(samples: &[(f64, f64)]) -> f64 {
    // Normal equations of s = c0 + c1·t + c2·t² (t centred for conditioning).
    let mean = samples.iter().map(|s| s.0).sum::<f64>() / samples.len() as f64;
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for &(t, s) in samples {
        let row = Vector3::new(1.0, t - mean, (t - mean).powi(2));
        a += row * row.transpose();
        b += row * s;
    }
    2.0 * a.lu().solve(&b).expect("enough samples")[2]
}

/// The part released 0.2 mm above the incline, resting on its face `half_height` below the
/// COM, and its path along the fall line after it has landed: (t, s) with s downhill, m.
fn on_incline(
    part: &Part,
    theta: f64,
    half_height: f64,
    p: &DropParams,
) -> (Vec<(f64, f64)>, bool) {
    let normal = Vector3::new(-theta.sin(), 0.0, theta.cos());
    let downhill = Vector3::new(-theta.cos(), 0.0, -theta.sin());
    let release = Isometry3::from_parts(
        Translation3::from(normal * (half_height + 2e-4)),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -theta),
    );
    let (steps, settled) = run(&incline(theta), part, release, p);
    let landed = steps
        .iter()
        .find(|s| s.touching)
        .map(|s| s.t)
        .expect("it lands");
    let path = steps
        .iter()
        .filter(|s| s.t > landed + 0.05)
        .map(|s| (s.t, s.com.dot(&downhill)))
        .collect();
    (path, settled)
}

#[test]
fn a_block_on_an_incline_slides_iff_tan_theta_exceeds_mu() {
    // 20 x 20 x 10 mm of aluminium on its large face, μ = 0.5: tan θ = μ at 26.6°.
    let block = solid("block", Mesh::cuboid([0.02, 0.02, 0.01]), 2700.0);
    let mu = 0.5;
    for deg in [15.0, 24.0, 29.0, 35.0] {
        let theta = f64::to_radians(deg);
        let mut p = params(mu, 0.1);
        p.give_up_m = 0.03;
        let (path, settled) = on_incline(&block, theta, 0.005, &p);
        let moved = path.last().unwrap().1 - path[0].1;
        if theta.tan() < mu {
            assert!(settled, "{deg}°: held by friction, it comes to rest");
            assert!(moved.abs() < 1e-4, "{deg}°: crept {:.3} mm", moved * 1e3);
        } else {
            let want = G * (theta.sin() - mu * theta.cos());
            let got = acceleration(&path);
            assert!(!settled && moved > 0.02, "{deg}°: slides ({moved} m)");
            assert!(
                (got - want).abs() < 0.03 * want,
                "{deg}°: slides at {got:.3} m/s², Coulomb says {want:.3}"
            );
        }
    }
}

/// The paper's recovery: a block at rest on an incline with a friction margin
/// g·(μ cos θ − sin θ) below the shake's 3 m/s² is shaken loose and slides down, then rests
/// again; left alone it stays; with a margin above the shake it stays, shaken or not.
#[test]
fn the_recovery_vibration_shakes_loose_a_block_held_by_less_friction_than_the_shake() {
    let block = solid("block", Mesh::cuboid([0.02, 0.02, 0.01]), 2700.0);
    let surface = PartSurface::new(&block).unwrap();
    // μ = 0.5: at 24° the margin is 0.49 m/s², at 5° it is 4.03 m/s² (the shake also lifts
    // the block by up to 1.5 m/s² of its weight: a margin just above 3 would not hold).
    for (deg, loosened) in [(24.0, true), (5.0, false)] {
        let theta = f64::to_radians(deg);
        let margin = G * (0.5 * theta.cos() - theta.sin());
        assert_eq!(margin < 3.0, loosened, "{deg}°: margin {margin:.2} m/s²");
        let p = params(0.5, 0.1);
        let grid = incline(theta);
        let downhill = Vector3::new(-theta.cos(), 0.0, -theta.sin());
        let normal = Vector3::new(-theta.sin(), 0.0, theta.cos());
        let release = Isometry3::from_parts(
            Translation3::from(normal * (0.005 + 2e-4)),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -theta),
        );
        let rest = drop_part(&grid, &block, &surface, &release, &p, &mut Rng::new(1)).unwrap();
        assert!(rest.settled, "{deg}°: it comes to rest on the incline");
        let along = |pose: &Isometry3<f64>| {
            (pose.translation.vector - rest.pose.translation.vector).dot(&downhill)
        };
        let left = drop_part(&grid, &block, &surface, &rest.pose, &p, &mut Rng::new(1)).unwrap();
        assert!(
            left.settled && along(&left.pose).abs() < 1e-4,
            "{deg}°: left alone, it stays"
        );
        for seed in 1..=3 {
            let shaken =
                shake_from_rest(&grid, &block, &surface, &rest.pose, &p, &mut Rng::new(seed))
                    .unwrap();
            let moved = along(&shaken.pose);
            assert!(
                shaken.settled,
                "{deg}° seed {seed}: it rests again after the shake"
            );
            if loosened {
                assert!(
                    moved > 2e-3,
                    "{deg}° seed {seed}: slid {:.2} mm downhill",
                    moved * 1e3
                );
            } else {
                assert!(
                    moved.abs() < 5e-4,
                    "{deg}° seed {seed}: moved {:.2} mm",
                    moved * 1e3
                );
            }
        }
    }
}

#[test]
fn a_cylinder_rolls_down_an_incline_at_two_thirds_g_sin_theta() {
    // A steel rod, 20 mm across and 40 mm long, axis across the fall line, on the membrane's
    // friction (μ = 1.97 holds it from slipping: rolling needs μ ≥ tan θ / 3).
    let (r, deg) = (0.01, 8.0);
    let rod = solid("rod", cylinder(r, 0.04, 256), 7850.0);
    let theta = f64::to_radians(deg);
    let want = 2.0 / 3.0 * G * theta.sin();
    // With little damping it rolls as a rigid cylinder on a rigid plane. The cell's membrane
    // (e = 0.1) damps the indentation running ahead of the contact more than the one it leaves
    // behind: rolling resistance, which slows it by a few per cent (never speeds it).
    for e in [0.1, 0.5, 0.8, 0.95] {
        let mut p = params(1.97, e);
        p.give_up_m = 0.04;
        let (path, settled) = on_incline(&rod, theta, r, &p);
        assert!(!settled, "e {e}: it rolls away");
        // Its first 10 mm, before it is fast enough for the damping to brake it much.
        let early: Vec<(f64, f64)> = path
            .iter()
            .copied()
            .take_while(|&(_, s)| s - path[0].1 < 0.01)
            .collect();
        let got = acceleration(&early);
        let (low, high) = if e < 0.5 { (0.85, 1.0) } else { (0.97, 1.03) };
        assert!(
            got > low * want && got < high * want,
            "e {e}: rolls at {got:.3} m/s², a rolling cylinder at {want:.3}"
        );
    }
}

/// The restitution of the model's contact law at impact speed `v` (m/s) for its damping `c`
/// (s/m). Each patch pushes with k·a·δ·(1 + c·δ̇), so the whole contact's force is K(δ)·(1 + c·δ̇)
/// whatever its shape, and m·v·dv = −K(δ)(1 + c·v)·dδ separates: the compression and the
/// restitution meet at the same ∫K dδ, which gives α − ln(1 + α) = −α·e − ln(1 − α·e) with
/// α = c·v (gravity during the contact aside). Solved for e by bisection.
fn hunt_crossley_restitution(c: f64, v: f64) -> f64 {
    let a = c * v;
    let target = a - a.ln_1p();
    let (mut lo, mut hi) = (0.0, (1.0 / a).min(1.0));
    for _ in 0..200 {
        let e = 0.5 * (lo + hi);
        if -a * e - (-a * e).ln_1p() > target {
            hi = e;
        } else {
            lo = e;
        }
    }
    lo
}

/// A ball of `density` dropped onto a flat so that it lands at `v` (m/s): how high it comes
/// back up (0 when it never leaves the membrane) and how long it was in contact, m and s.
fn rebound(density: f64, v: f64, p: &DropParams) -> (f64, f64) {
    let r = 0.01;
    let ball = solid("ball", sphere(r, 48, 96), density);
    let flat = Grid::tabulate(0.05, 0.002, |_, _| 0.0);
    let release = Isometry3::translation(0.0, 0.0, r + v * v / (2.0 * G));
    let (steps, _) = run(&flat, &ball, release, p);
    let first = steps.iter().position(|s| s.touching).expect("it lands");
    let Some(off) = steps[first..].iter().position(|s| !s.touching) else {
        return (0.0, steps.last().unwrap().t - steps[first].t);
    };
    let apex = steps[first + off..]
        .iter()
        .take_while(|s| !s.touching)
        .map(|s| s.com.z - r)
        .fold(0.0, f64::max);
    (apex, steps[first + off].t - steps[first].t)
}

#[test]
fn a_sphere_dropped_on_a_flat_rebounds_to_e_squared_h() {
    // A foam ball (200 kg/m³) at 2 m/s: a 2 ms contact, in which gravity takes 1 % of the
    // speed: it comes back up to e²·h for the restitution of the model's law at that speed.
    let v = 2.0;
    let h = v * v / (2.0 * G);
    for e in [0.5, 0.8, 0.95] {
        let p = params(1.97, e);
        let want = hunt_crossley_restitution(p.damping(), v);
        let (apex, _) = rebound(200.0, v, &p);
        let got = (apex / h).sqrt();
        assert!(
            (got - want).abs() < 0.04 * want,
            "restitution {e}: rebounds to {:.2} of {:.1} mm (e = {got:.3}); the law says {want:.3}",
            apex * 1e3,
            h * 1e3
        );
    }
    // A steel ball at 1 m/s (a catalog part's drop from 2·D): a contact of about 10 ms, in
    // which gravity takes up to g·t of the rebound's speed and never gives.
    for e in [0.1, 0.5, 0.8] {
        let p = params(1.97, e);
        let want = hunt_crossley_restitution(p.damping(), 1.0);
        let (apex, contact_s) = rebound(7850.0, 1.0, &p);
        let got = (apex * 2.0 * G).sqrt();
        assert!(
            got <= want + 1e-3 && got >= want - G * contact_s,
            "restitution {e}: rebounds at {got:.3} m/s after {:.1} ms; the law says {want:.3}",
            contact_s * 1e3
        );
    }
}

#[test]
fn energy_never_grows_without_input() {
    // Tumbling drops of a box and a rod into the stamped cavity at 20 mm: the mechanical energy
    // (kinetic, rotational and gravity) at every step off the membrane, and at the end, is at
    // most the release's.
    let mut cell = CellConfig::default();
    cell.twin.surface_noise_mm = 0.0;
    let jig = Jig::from_config(&cell, 1e-3);
    let depth = 0.02;
    let grid = jig.jammed(depth);
    let apex = jig.apex(depth);
    let parts = [
        solid("box", Mesh::cuboid([0.03, 0.02, 0.012]), 2700.0),
        solid("rod", cylinder(0.006, 0.05, 64), 7850.0),
    ];
    let mut rng = Rng::new(7);
    for part in &parts {
        for trial in 0..3 {
            let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
            let release = Isometry3::from_parts(
                Translation3::new(
                    0.004 * rng.normal(),
                    0.004 * rng.normal(),
                    apex.z + part.radius_about_com() + 2.0 * depth,
                ),
                UnitQuaternion::from_scaled_axis(axis.normalize() * PI * rng.uniform()),
            );
            let (steps, _) = run(&grid, part, release, &params(1.97, 0.1));
            let energy = |s: &DropState| {
                let r = s.rotation.to_rotation_matrix();
                let inertia = r.matrix() * part.inertia * r.matrix().transpose();
                let w = s.angular_velocity;
                0.5 * part.mass_kg * s.velocity.norm_squared()
                    + 0.5 * w.dot(&(inertia * w))
                    + part.mass_kg * G * s.com.z
            };
            let start = part.mass_kg * G * release.translation.vector.z;
            // Semi-implicit Euler under gravity alone drifts by about m·g·v·dt per step.
            let slack = part.mass_kg * G * 1e-5;
            let worst = steps
                .iter()
                .filter(|s| !s.touching)
                .map(|s| energy(s) - start)
                .fold(f64::MIN, f64::max);
            assert!(
                worst <= slack,
                "{} trial {trial}: {:.3e} J more than released",
                part.id,
                worst
            );
            let end = energy(steps.last().unwrap());
            assert!(
                end < start,
                "{} trial {trial}: ends above the release",
                part.id
            );
        }
    }
    // A 0.8 g foam ball hitting at 3 m/s is too stiff a contact for the 0.2 ms step: the
    // explicit step would throw it back up faster than it came; the drop says so instead.
    let ball = solid("foam", sphere(0.01, 48, 96), 200.0);
    let flat = Grid::tabulate(0.05, 0.002, |_, _| 0.0);
    let release = Isometry3::translation(0.0, 0.0, 0.01 + 9.0 / (2.0 * G));
    let surface = PartSurface::new(&ball).unwrap();
    let p = params(1.97, 0.1);
    let err = drop_part_observed(
        &flat,
        &ball,
        &surface,
        &release,
        &p,
        &mut Rng::new(1),
        |_| {},
    )
    .unwrap_err();
    assert!(
        err.contains("gained") && err.contains("physics_step_ms"),
        "{err}"
    );
}
