//! What the planner shows in rerun (the paper's Fig. 3): the jammed surface at D*, the part at
//! its SPP, the contacts with their normals, the COM, the support polygon and the free grasps,
//! all under the jig's frame.

use crate::plan::Plan;
use softjig_model::jig::Jig;
use softjig_model::part::Part;
use softjig_shared::config::CellConfig;
use softjig_shared::telemetry::{RecordingStream, paths, posed_mesh};

fn p32(p: [f64; 3]) -> [f32; 3] {
    p.map(|v| (v * 1e-3) as f32)
}

/// Logs one plan; errors are returned for the caller to report once.
pub fn log_plan(
    rec: &RecordingStream,
    cell: &CellConfig,
    jig: &Jig,
    part: &Part,
    plan: &Plan,
) -> Result<(), rerun::RecordingStreamError> {
    let j = cell.jig_position_mm();
    rec.log_static(paths::JIG, &rerun::Transform3D::from_translation(p32(j)))?;
    // The jammed surface at D*, on a 2 mm grid over the ring.
    let d = plan.d_star_mm * 1e-3;
    let apex = jig.apex(d);
    let n = 57usize;
    let half = jig.ring_radius;
    let step = 2.0 * half / (n - 1) as f64;
    let mut vertices = Vec::with_capacity(n * n);
    for i in 0..n {
        for k in 0..n {
            let (x, y) = (-half + k as f64 * step, -half + i as f64 * step);
            let z = jig.surface_cf(d, x, y).0 + apex.z;
            vertices.push([x as f32, y as f32, z as f32]);
        }
    }
    let triangles = softjig_model::jig::grid_triangles(n);
    rec.log(
        paths::JIG_SURFACE,
        &rerun::Mesh3D::new(vertices)
            .with_triangle_indices(triangles)
            .with_albedo_factor(rerun::Rgba32::from_rgb(120, 160, 200)),
    )?;
    // The part at its SPP.
    let spp = plan.spp.to_iso();
    rec.log(
        format!("{}/part", paths::PLAN),
        &posed_mesh(&part.mesh.vertices, &part.mesh.triangles, &spp)
            .with_albedo_factor(rerun::Rgba32::from_rgb(200, 170, 90)),
    )?;
    let contacts: Vec<[f32; 3]> = plan.contacts.iter().map(|c| p32(c.point_mm)).collect();
    rec.log(
        format!("{}/contacts", paths::PLAN),
        &rerun::Points3D::new(contacts.clone()).with_radii([0.0008]),
    )?;
    rec.log(
        format!("{}/contacts/normals", paths::PLAN),
        &rerun::Arrows3D::from_vectors(
            plan.contacts
                .iter()
                .map(|c| c.normal.map(|v| (v * 0.01) as f32)),
        )
        .with_origins(contacts),
    )?;
    rec.log(
        format!("{}/com", paths::PLAN),
        &rerun::Points3D::new([p32(plan.com_mm)])
            .with_radii([0.0015])
            .with_colors([rerun::Color::from_rgb(220, 40, 40)]),
    )?;
    let (polygon, com) = crate::plan::support_polygon(plan);
    let z = plan
        .contacts
        .iter()
        .map(|c| c.point_mm[2] * 1e-3)
        .fold(f64::INFINITY, f64::min);
    if polygon.len() >= 2 && z.is_finite() {
        let mut strip: Vec<[f32; 3]> = polygon
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, z as f32])
            .collect();
        strip.push(strip[0]);
        rec.log(
            format!("{}/support_polygon", paths::PLAN),
            &rerun::LineStrips3D::new([strip]),
        )?;
        rec.log(
            format!("{}/com_projection", paths::PLAN),
            &rerun::Points3D::new([[com.x as f32, com.y as f32, z as f32]]).with_radii([0.001]),
        )?;
    }
    rec.log(
        format!("{}/grasps", paths::PLAN),
        &rerun::LineStrips3D::new(
            plan.free_grasps_mm
                .iter()
                .map(|[a, b]| vec![p32(*a), p32(*b)]),
        ),
    )?;
    rec.log(
        format!("{}/summary", paths::PLAN),
        &rerun::TextLog::new(format!(
            "part {}: D* {:.1} mm, {:?}, margin {:.4}, N_g {}",
            plan.part, plan.d_star_mm, plan.accepted_by, plan.margin, plan.n_grasps
        )),
    )?;
    Ok(())
}
