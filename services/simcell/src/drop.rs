//! The drop: the part falls from its release pose onto the jammed surface under rigid-body
//! physics (rapier3d), and settles.
//!
//! **Model.** The jig is a static triangle mesh of the jammed height field; the part is a
//! dynamic body with the convex decomposition of its mesh as collider ([`part_shape`]) and its
//! own mass, COM and inertia
//! (from the planner's part). Friction μ = `jig.membrane_friction` on both sides (1.97) and
//! restitution `twin.restitution` (the membrane's elasticity) on both sides, averaged; gravity
//! −z; time step `twin.physics_step_ms`; contact stiffness [`CONTACT_HZ`]; a table at the
//! ring plane around the jig. The part has settled when its speed stays below
//! 2 mm/s and 0.02 rad/s for 0.2 s (or after 4 s). **What-if remedies** (the paper's
//! Discussion): `lubricated` lowers μ to 0.4; `vibration` shakes the jig (a pseudo-force of
//! ±3 m/s² at 40 Hz in a random direction) for the first 1.5 s after impact.
//!
//! **Limits.** No rolling resistance (rapier has none; a soft membrane has some), so a disc that
//! lands on its rim can roll away. The decomposition approximates a concave part by convex
//! pieces (V-HACD at resolution 64: features under ~1/64 of its size are filled); the membrane
//! is rigid once jammed (its elasticity is only the restitution, no local compliance or
//! damping absorbs an impact); f32 physics (rapier's default), so positions are good to ~1 µm.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use softjig_planner::part::Part;
use softjig_shared::rng::Rng;

/// The paper's remedies, as what-if options of the twin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WhatIf {
    /// As built.
    #[default]
    None,
    /// A lubricated membrane: μ = 0.4.
    Lubricated,
    /// The jig vibrated after impact.
    Vibration,
}

/// Drop parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropParams {
    /// Friction coefficient.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// Time step, s.
    pub dt: f64,
    /// The remedy tried.
    pub what_if: WhatIf,
}

/// Where and how the part came to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropResult {
    /// The part frame's final pose in the jig frame.
    pub pose: Isometry3<f64>,
    /// Simulated time until rest, s.
    pub time_s: f64,
    /// False when it still moved after the time limit.
    pub settled: bool,
}

/// Natural frequency of the contact constraints, Hz.
pub const CONTACT_HZ: f32 = 300.0;

fn v(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as f32, y as f32, z as f32)
}

/// The part's collider: the convex decomposition (V-HACD, parry's defaults) of its mesh, so a
/// concave part (an L-bracket, a grooved pulley, a toothed sprocket) touches the jig where its
/// real surface does, as the planner seated it. Its convex hull would bridge the grooves and
/// rest elsewhere. Costs ~0.05–0.4 s per part: build it once per part.
pub fn part_shape(part: &Part) -> Result<SharedShape, String> {
    let points: Vec<Vector> = part
        .mesh
        .vertices
        .iter()
        .map(|p| v(p.x, p.y, p.z))
        .collect();
    if part.mesh.triangles.is_empty() {
        return Err(format!("part {}: no triangles", part.id));
    }
    Ok(SharedShape::convex_decomposition(
        &points,
        &part.mesh.triangles,
    ))
}

/// Drops `part` (collider `shape`, from [`part_shape`]) from `release` (part frame → jig
/// frame) onto the surface mesh (jig frame, m).
pub fn drop_part(
    surface: (&[[f64; 3]], &[[u32; 3]]),
    part: &Part,
    shape: &SharedShape,
    release: &Isometry3<f64>,
    params: &DropParams,
    rng: &mut Rng,
) -> Result<DropResult, String> {
    let friction = match params.what_if {
        WhatIf::Lubricated => 0.4,
        _ => params.friction,
    };
    let mut world = PhysicsWorld::new();
    world.gravity = v(0.0, 0.0, -9.81);
    world.integration_parameters.dt = params.dt as f32;
    // Stiffer contacts than rapier's 30 Hz default: at that softness a 1 m/s impact of a
    // 20-200 g part sinks millimetres into the surface and wedges there.
    world
        .integration_parameters
        .contact_softness
        .natural_frequency = CONTACT_HZ;
    world
        .integration_parameters
        .static_contact_softness
        .natural_frequency = CONTACT_HZ;
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    let verts: Vec<Vector> = surface.0.iter().map(|p| v(p[0], p[1], p[2])).collect();
    let jig = ColliderBuilder::trimesh_with_flags(
        verts,
        surface.1.to_vec(),
        TriMeshFlags::FIX_INTERNAL_EDGES | TriMeshFlags::ORIENTED,
    )
    .map_err(|e| format!("jig mesh: {e:?}"))?
    .friction(friction as f32)
    .restitution(params.restitution as f32);
    world.insert_collider(jig, Some(ground));
    // The table around the jig, its top at the ring plane.
    world.insert_collider(
        ColliderBuilder::cuboid(1.0, 1.0, 0.01)
            .translation(v(0.0, 0.0, -0.0101))
            .friction(0.5),
        Some(ground),
    );

    let hull = ColliderBuilder::new(shape.clone())
        .density(0.0)
        .friction(friction as f32)
        .restitution(params.restitution as f32);
    let i = part.inertia;
    let inertia = parry3d::math::Matrix::from_cols_array(&[
        i[(0, 0)] as f32,
        i[(1, 0)] as f32,
        i[(2, 0)] as f32,
        i[(0, 1)] as f32,
        i[(1, 1)] as f32,
        i[(2, 1)] as f32,
        i[(0, 2)] as f32,
        i[(1, 2)] as f32,
        i[(2, 2)] as f32,
    ]);
    let mass = MassProperties::with_inertia_matrix(
        v(part.com.x, part.com.y, part.com.z),
        part.mass_kg as f32,
        inertia,
    );
    let q = release.rotation.quaternion();
    let t = release.translation.vector;
    let body = RigidBodyBuilder::dynamic()
        .pose(Pose::from_parts(
            v(t.x, t.y, t.z),
            Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
        ))
        .additional_mass_properties(mass)
        .ccd_enabled(true)
        .can_sleep(false);
    let handle = world.insert_body(body);
    world.insert_collider(hull, Some(handle));

    let shake_dir = Vector3::new(rng.normal(), rng.normal(), 0.5 * rng.normal()).normalize();
    let phase = rng.uniform() * std::f64::consts::TAU;
    let (mut time, mut calm, mut impact) = (0.0, 0.0, None::<f64>);
    let max_time = 4.0;
    let mut settled = false;
    while time < max_time {
        if let (WhatIf::Vibration, Some(t0)) = (params.what_if, impact)
            && time - t0 < 1.5
        {
            let a = 3.0 * (std::f64::consts::TAU * 40.0 * (time - t0) + phase).sin();
            let f = shake_dir * (-a * part.mass_kg);
            let b = &mut world.bodies[handle];
            b.reset_forces(true);
            b.add_force(v(f.x, f.y, f.z), true);
        } else {
            world.bodies[handle].reset_forces(false);
        }
        world.step();
        time += params.dt;
        if impact.is_none()
            && world
                .narrow_phase
                .contact_pairs()
                .any(|p| p.has_any_active_contact())
        {
            impact = Some(time);
        }
        let b = &world.bodies[handle];
        let (lin, ang) = (b.linvel().length() as f64, b.angvel().length() as f64);
        let shaking =
            params.what_if == WhatIf::Vibration && impact.is_none_or(|t0| time - t0 < 1.5);
        if impact.is_some() && !shaking && lin < 2e-3 && ang < 0.02 {
            calm += params.dt;
            if calm >= 0.2 {
                settled = true;
                break;
            }
        } else {
            calm = 0.0;
        }
        if b.translation().z < -0.5 {
            break; // fell off the table: reported as not settled
        }
    }
    let p = world.bodies[handle].position();
    let pose = Isometry3::from_parts(
        Translation3::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ),
        UnitQuaternion::from_quaternion(Quaternion::new(
            p.rotation.w as f64,
            p.rotation.x as f64,
            p.rotation.y as f64,
            p.rotation.z as f64,
        )),
    );
    Ok(DropResult {
        pose,
        time_s: time,
        settled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jig::JigModel;
    use nalgebra::{Matrix3, Point3};
    use softjig_planner::mesh::Mesh;
    use softjig_shared::config::CellConfig;

    fn box_part(sx: f64, sy: f64, sz: f64, mass: f64) -> Part {
        let inertia = Matrix3::from_diagonal(&Vector3::new(
            mass * (sy * sy + sz * sz) / 12.0,
            mass * (sx * sx + sz * sz) / 12.0,
            mass * (sx * sx + sy * sy) / 12.0,
        ));
        Part {
            id: "box".into(),
            name: "box".into(),
            mesh: Mesh::cuboid([sx, sy, sz]),
            mass_kg: mass,
            volume_m3: sx * sy * sz,
            com: Point3::origin(),
            inertia,
            warnings: vec![],
        }
    }

    fn params() -> DropParams {
        DropParams {
            friction: 1.97,
            restitution: 0.3,
            dt: 0.0005,
            what_if: WhatIf::None,
        }
    }

    #[test]
    fn flat_plate_dropped_on_a_flat_surface_rests_flat() {
        let n = 21;
        let v: Vec<[f64; 3]> = (0..n * n)
            .map(|k| {
                [
                    ((k % n) as f64 - 10.0) * 0.01,
                    ((k / n) as f64 - 10.0) * 0.01,
                    0.0,
                ]
            })
            .collect();
        let mut t = Vec::new();
        for i in 0..n - 1 {
            for j in 0..n - 1 {
                let (a, b, c, e) = (
                    i * n + j,
                    i * n + j + 1,
                    (i + 1) * n + j + 1,
                    (i + 1) * n + j,
                );
                t.push([a as u32, b as u32, c as u32]);
                t.push([a as u32, c as u32, e as u32]);
            }
        }
        let plate = box_part(0.04, 0.04, 0.004, 0.05);
        // Released 30 mm up, tilted 3°.
        let release = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.032),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians()),
        );
        let shape = part_shape(&plate).unwrap();
        let r = drop_part(
            (&v, &t),
            &plate,
            &shape,
            &release,
            &params(),
            &mut Rng::new(1),
        )
        .unwrap();
        assert!(r.settled, "{r:?}");
        let up = r.pose.rotation * Vector3::z();
        assert!(
            up.z.acos().to_degrees() < 0.5,
            "tilt {}",
            up.z.acos().to_degrees()
        );
        assert!(
            (r.pose.translation.vector.z - 0.002).abs() < 0.3e-3,
            "{r:?}"
        );
    }

    #[test]
    fn cube_dropped_into_a_cube_corner_cavity_seats_in_the_corner() {
        let mut cell = CellConfig::default();
        cell.twin.surface_noise_mm = 0.0;
        cell.twin.springback_fraction = 0.0;
        cell.stamp.fillet_radius_mm = 1.0;
        let mut jig = JigModel::new(&cell);
        let d = 0.025;
        let apex = jig.jig.apex(d);
        jig.step(0.01, 0.0, Some([apex.x, apex.y, apex.z]));
        jig.step(0.01, -95.0, None);
        let (v, t) = jig.mesh(1);
        let s = 0.02;
        let cube = box_part(s, s, s, 0.06);
        let shape = part_shape(&cube).unwrap();
        // The cube's axes onto the stamp's face normals (its diagonal vertical), released 2·D
        // above its seat.
        let n = jig.jig.stamp.normals;
        let mut m = Matrix3::from_columns(&[n[0], n[1], n[2]]);
        if m.determinant() < 0.0 {
            m = Matrix3::from_columns(&[n[0], n[2], n[1]]);
        }
        let r = UnitQuaternion::from_matrix(&m);
        let seat_z = apex.z + s * 3f64.sqrt() / 2.0;
        // (a) With the membrane's friction, set down 3 mm above its seat and 0.5 mm off the
        // axis: it seats. (b) From the DDP height 2·D, 2 mm off, with a friction low enough to
        // slide on the 54.7° faces (tan 54.7° = 1.41): it slides into the corner; the impact
        // leaves it within a looser bound (it tumbles a little on the 1 m/s impact).
        for (offset, lift, mu, tol_m, tol_deg) in [
            ((0.0005, 0.0), 0.003, 1.97, 1.5e-3, 6.0),
            ((0.002, -0.001), 2.0 * d, 0.5, 2.5e-3, 10.0),
        ] {
            let release =
                Isometry3::from_parts(Translation3::new(offset.0, offset.1, seat_z + lift), r);
            let mut p = params();
            p.friction = mu;
            let out = drop_part((&v, &t), &cube, &shape, &release, &p, &mut Rng::new(2)).unwrap();
            assert!(out.settled, "{out:?}");
            let c = out.pose.translation.vector;
            assert!(c.x.hypot(c.y) < tol_m, "mu {mu}: off the axis: {c:?}");
            // Its corner in the (rounded) apex: the COM half a diagonal up.
            assert!(
                (c.z - seat_z).abs() < tol_m,
                "mu {mu}: {} vs {}",
                c.z,
                seat_z
            );
            let turn = (r.inverse() * out.pose.rotation).angle().to_degrees();
            assert!(turn < tol_deg, "mu {mu}: turned {turn}°");
        }
    }
}
