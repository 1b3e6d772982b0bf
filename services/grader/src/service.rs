//! The grader process. A grade request names the plan to compare with; the next camera cloud
//! that arrives after it is graded: moved from the camera frame (header pose) into the jig
//! frame, cropped to the planned cavity ([`crop_to_cavity`]),
//! downsampled, cleaned of statistical outliers, and registered to the planned surface. An empty
//! or degenerate crop, or a missing plan, is an `Invalid` grade with its reason, never a number.
//!
//! Placement grading registers the part's visible model (built from the catalog like the
//! planner builds it, and kept) to the scene around the plan's SPP.

use crate::SERVICE;
use crate::cavity::{CavityModel, crop_to_cavity, grade_cavity};
use crate::cloud::Cloud;
use iceoryx2::prelude::*;
use nalgebra::Point3;
use nalgebra::{Isometry3, Translation3};
use softjig_shared::config::{CellConfig, PartCatalog};
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::telemetry::{self, paths};
use softjig_shared::topics::{
    CavityGrades, Clouds, GradeRequests, PlacementGrades, Plans, Sightings,
};
use softjig_shared::*;

/// Grades one observed cloud (jig frame) against a plan; pure, for the service and the tests.
/// `jig` (the planner's model of the jig) says where the undisturbed membrane is.
pub fn cavity_grade(
    cell: &CellConfig,
    jig: &softjig_model::jig::Jig,
    plan: &CavityPlan,
    observed_jig: &Cloud,
    request_id: u64,
) -> CavityGrade {
    let g = &cell.grader;
    let limit_m = g.cavity_rmse_limit_mm * 1e-3;
    let invalid = |reason: String| CavityGrade {
        request_id,
        cloud_seq: 0,
        outcome: GradeOutcome::Invalid,
        transformation: Pose::identity(FrameId::Jig),
        fitness: 0.0,
        inlier_rmse_m: 0.0,
        correspondences: 0,
        limit_m,
        reason: Text::new(&reason),
    };
    if !plan.ok {
        return invalid(format!("plan {} failed: {}", plan.request_id, plan.reason));
    }
    let model = CavityModel {
        corner_angle: cell.stamp.corner_angle_deg.to_radians(),
        depth: plan.d_star_m,
    };
    let cf = pose_to_isometry(&plan.cavity_frame);
    // The undisturbed dome (jig frame): what lies on it is membrane, not cavity.
    let dome = |x: f64, y: f64| jig.dome(x, y);
    let crop = crop_to_cavity(observed_jig, &model, &cf, Some(&dome));
    let voxel = g.voxel_mm * 1e-3;
    let crop = crop
        .voxel_down_sample(voxel)
        .remove_statistical_outlier(16, 2.0);
    if crop.len() < 30 {
        return invalid(format!(
            "empty or degenerate crop: {} points around C_f",
            crop.len()
        ));
    }
    // The planned surface is sampled finely (0.5 mm), so the point-to-point residual measures
    // the shape, not the sampling.
    let Some(r) = grade_cavity(&crop, &model, &cf, 0.0005, g.max_distance_mm * 1e-3) else {
        return invalid("registration failed (degenerate crop)".into());
    };
    // How far the observed cavity had to be moved onto the plan: a shape that fits but sits
    // elsewhere (a stalled press leaves a shallower, i.e. higher, pyramid) is not the planned
    // cavity.
    let apex = Point3::from(cf.translation.vector);
    let offset = (r.transformation.inverse() * apex - apex).norm();
    let offset_ok = offset <= g.cavity_offset_limit_mm * 1e-3;
    let pass = r.inlier_rmse <= limit_m && r.fitness >= g.cavity_min_fitness && offset_ok;
    CavityGrade {
        request_id,
        cloud_seq: 0,
        outcome: if pass {
            GradeOutcome::Pass
        } else {
            GradeOutcome::Fail
        },
        transformation: isometry_to_pose(&r.transformation, FrameId::Jig),
        fitness: r.fitness,
        inlier_rmse_m: r.inlier_rmse,
        correspondences: r.correspondences as u32,
        limit_m,
        reason: Text::new(&if pass {
            String::new()
        } else {
            format!(
                "inlier_rmse {:.2} mm (limit {:.2} mm), fitness {:.2} (min {:.2}), offset {:.1} mm (limit {:.1} mm)",
                r.inlier_rmse * 1e3,
                g.cavity_rmse_limit_mm,
                r.fitness,
                g.cavity_min_fitness,
                offset * 1e3,
                g.cavity_offset_limit_mm
            )
        }),
    }
}

/// A placement grade that is not a number: `Invalid` with its reason.
fn invalid_placement(request_id: u64, planned: Pose, reason: &str) -> PlacementGrade {
    PlacementGrade {
        request_id,
        cloud_seq: 0,
        outcome: GradeOutcome::Invalid,
        estimated: Pose::identity(FrameId::Jig),
        planned,
        position_error_m: 0.0,
        angle_error_rad: 0.0,
        fitness: 0.0,
        inlier_rmse_m: 0.0,
        reason: Text::new(reason),
    }
}

/// How far above the planned jammed surface a point must lie to be taken for the part, m
/// (springback, surface noise and the camera's noise stay below it).
pub const ABOVE_SURFACE_M: f64 = 0.002;

/// Grades a placement: the part's visible model registered to the scene (jig frame) near the
/// plan's SPP; pure, for the service and the tests. The scene's points on the planned jammed
/// surface (`jig`, the planner's model of the jig) are background and left out first, so
/// only the part is registered and a part that is not there is `Invalid`, not a fit to the
/// membrane.
pub fn placement_grade(
    cell: &CellConfig,
    plan: &CavityPlan,
    part: &softjig_model::part::Part,
    observed_jig: &Cloud,
    jig: &softjig_model::jig::Jig,
    request_id: u64,
) -> (PlacementGrade, Option<crate::placement::Placement>) {
    let g = &cell.grader;
    let planned = pose_to_isometry(&plan.spp);
    let invalid = |reason: String| invalid_placement(request_id, plan.spp, &reason);
    if !plan.ok {
        return (
            invalid(format!("plan {} failed: {}", plan.request_id, plan.reason)),
            None,
        );
    }
    let camera = Point3::from(
        cell.camera_frame().translation.vector
            - convert::vec3(convert::mm_to_m(cell.jig_position_mm())),
    );
    let model = crate::placement::visible_model(&part.mesh, &planned, &camera, 1e-3);
    let (d, cf) = (plan.d_star_m, pose_to_isometry(&plan.cavity_frame));
    let foreground = observed_jig.filtered(|p| {
        let q = cf.inverse() * p;
        q.z > jig.surface_cf(d, q.x, q.y).0 + ABOVE_SURFACE_M
    });
    let observed_jig = &foreground;
    let voxel = (g.voxel_mm * 1e-3).max(1e-3);
    let Some(p) = crate::placement::grade_placement(
        &model,
        observed_jig,
        &planned,
        voxel,
        g.max_distance_mm * 1e-3,
        part.symmetry_axis(),
    ) else {
        return (
            invalid("empty or degenerate crop around the SPP".into()),
            None,
        );
    };
    if p.registration.fitness < g.placement_min_fitness {
        return (
            invalid(format!(
                "no part near the SPP: registration fitness {:.2} (min {:.2})",
                p.registration.fitness, g.placement_min_fitness
            )),
            None,
        );
    }
    let pass = p.position_error <= g.placement_position_mm * 1e-3
        && p.angle_error <= g.placement_angle_deg.to_radians();
    let grade = PlacementGrade {
        request_id,
        cloud_seq: 0,
        outcome: if pass {
            GradeOutcome::Pass
        } else {
            GradeOutcome::Fail
        },
        estimated: isometry_to_pose(&p.registration.transformation, FrameId::Jig),
        planned: plan.spp,
        position_error_m: p.position_error,
        angle_error_rad: p.angle_error,
        fitness: p.registration.fitness,
        inlier_rmse_m: p.registration.inlier_rmse,
        reason: Text::new(&format!(
            "{:.2} mm, {:.2} deg from the SPP (limits {} mm, {} deg)",
            p.position_error * 1e3,
            p.angle_error.to_degrees(),
            g.placement_position_mm,
            g.placement_angle_deg
        )),
    };
    (grade, Some(p))
}

/// The observed cloud (jig frame), every 4th point of a full frame at most.
fn log_observed(rec: &telemetry::RecordingStream, observed: &Cloud) {
    let step = (observed.points.len() / 100_000).max(1);
    let pts: Vec<[f32; 3]> = observed
        .points
        .iter()
        .step_by(step)
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let _ = rec.log(
        format!("{}/observed", paths::GRADER),
        &rerun::Points3D::new(pts).with_radii([0.0004]),
    );
}

/// The part's mesh at the estimated pose, with the fit's numbers.
fn log_placement(
    rec: &telemetry::RecordingStream,
    part: &softjig_model::part::Part,
    p: &crate::placement::Placement,
) {
    let _ = rec.log(
        format!("{}/estimate", paths::GRADER),
        &telemetry::posed_mesh(
            &part.mesh.vertices,
            &part.mesh.triangles,
            &p.registration.transformation,
        ),
    );
}

/// A plan that says only where a cavity is and how deep (part `a`, no seat or grasp): all a
/// cavity grade reads of a plan. For grading offline: the tests and the benchmark.
pub fn cavity_plan(request_id: u64, depth_m: f64, cavity_frame: &Isometry3<f64>) -> CavityPlan {
    use softjig_shared::{Grasp, StabilityTest};
    CavityPlan {
        request_id,
        part: Text::new("a"),
        ok: true,
        reason: Text::empty(),
        d_star_m: depth_m,
        lambda: 0.5,
        accepted_by: StabilityTest::Wrench,
        margin: 0.1,
        n_grasps: 1,
        drop_height_m: 2.0 * depth_m,
        cavity_frame: isometry_to_pose(cavity_frame, FrameId::Jig),
        spp: Pose::identity(FrameId::Jig),
        ddp: Pose::identity(FrameId::Jig),
        regrasp: Grasp {
            tcp: Pose::identity(FrameId::Jig),
            width_m: 0.05,
        },
        table: softjig_shared::TableRests::NONE,
    }
}

/// A part is looked for on the pick table within this of its station (x, y), m: the crop
/// the worker's search ([`crate::pick::part_sighting`]) narrows to the part's size.
pub const PICK_CROP_M: f64 = 0.2;

/// The region of the jig frame every grade's crop lies in: a cylinder of twice the ring's
/// radius about the jig's axis, from 50 mm below the ring plane to 200 mm above the dome's top
/// (the cavity is stamped inside the ring; a part in it reaches no further). A frame's points
/// outside it (the table, the cell) are never widened nor stored.
#[derive(Debug, Clone, Copy)]
pub struct OverJig {
    radius2: f64,
    z: (f64, f64),
}

impl OverJig {
    /// Of this jig.
    pub fn new(jig: &softjig_model::jig::Jig) -> Self {
        let r = 2.0 * jig.ring_radius;
        Self {
            radius2: r * r,
            z: (-0.05, jig.dome_top + 0.2),
        }
    }

    /// True for a point (jig frame) in the region.
    #[inline]
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        p.x * p.x + p.y * p.y <= self.radius2 && (self.z.0..=self.z.1).contains(&p.z)
    }
}

/// A finished grade, for the main thread to publish.
#[derive(Debug, Clone, Copy)]
pub enum Graded {
    /// A cavity grade.
    Cavity(CavityGrade),
    /// A placement grade.
    Placement(PlacementGrade),
    /// A calibration sighting.
    Sighting(Sighting),
}

impl Graded {
    /// Names the cloud it was measured on.
    pub fn set_cloud_seq(&mut self, seq: u64) {
        match self {
            Graded::Cavity(g) => g.cloud_seq = seq,
            Graded::Placement(g) => g.cloud_seq = seq,
            Graded::Sighting(g) => g.cloud_seq = seq,
        }
    }
}

/// A calibration sighting of `r` (its `expected` already in the camera frame) in `observed`
/// (camera frame, cropped around it); pure, for the service and the tests.
pub fn sighting(
    cell: &CellConfig,
    jig: &softjig_model::jig::Jig,
    r: &GradeRequest,
    observed: &Cloud,
) -> Sighting {
    let expected = pose_to_isometry(&r.expected);
    let voxel = (cell.grader.voxel_mm * 1e-3).clamp(1e-3, 2e-3);
    let found = match r.kind {
        GradeKind::Stamp => crate::locate::locate_stamp(jig, observed, &expected, voxel),
        _ => crate::locate::locate_jig(jig, observed, &expected, voxel),
    };
    match found {
        Ok(l) => {
            let t = l.registration.transformation;
            Sighting {
                request_id: r.request_id,
                cloud_seq: 0,
                kind: r.kind,
                outcome: GradeOutcome::Pass,
                estimated: isometry_to_pose(&t, FrameId::Camera),
                rest: 0,
                fitness: l.registration.fitness,
                inlier_rmse_m: l.registration.inlier_rmse,
                points: l.points as u32,
                reason: Text::new(&format!(
                    "fitness {:.2}, inlier_rmse {:.2} mm over {} points; {:.1} mm from the expected pose",
                    l.registration.fitness,
                    l.registration.inlier_rmse * 1e3,
                    l.points,
                    (t.translation.vector - expected.translation.vector).norm() * 1e3
                )),
            }
        }
        Err(why) => Sighting::invalid(r, &why),
    }
}

/// Grades off the main thread (a full frame takes longer than a heartbeat period), keeping the
/// parts it has built.
struct GradeWorker {
    cell: CellConfig,
    catalog: PartCatalog,
    parts: std::collections::HashMap<String, Result<softjig_model::part::Part, String>>,
    jig: softjig_model::jig::Jig,
    rec: Option<telemetry::RecordingStream>,
}

/// The plan's part, built once into `parts`.
fn built<'a>(
    parts: &'a mut std::collections::HashMap<String, Result<softjig_model::part::Part, String>>,
    catalog: &PartCatalog,
    cell: &CellConfig,
    plan: &CavityPlan,
) -> &'a Result<softjig_model::part::Part, String> {
    let id = plan.part.as_str().to_string();
    parts.entry(id.clone()).or_insert_with(|| {
        let cfg = catalog
            .get(&id)
            .ok_or_else(|| format!("no part {id:?} in the catalog"))?;
        softjig_model::part::Part::build(cfg, 2.0 * cell.jig.ring_radius_mm * 1e-3)
            .map_err(|e| e.to_string())
    })
}

impl GradeWorker {
    /// `observed` is in the jig frame, cropped for its request; `camera` the camera's position
    /// there.
    fn grade(
        &mut self,
        r: &GradeRequest,
        plan: Option<&CavityPlan>,
        observed: &Cloud,
        camera: &Point3<f64>,
    ) -> Graded {
        if let Some(rec) = &self.rec {
            telemetry::set_time(rec, softjig_shared::time::monotonic_ns());
            log_observed(rec, observed);
        }
        let no_plan = format!("no plan {} received", r.plan_request_id);
        let graded = match r.kind {
            GradeKind::Stamp | GradeKind::Jig => {
                Graded::Sighting(sighting(&self.cell, &self.jig, r, observed))
            }
            GradeKind::Part => {
                let invalid = |why: &str| Sighting::invalid(r, why);
                Graded::Sighting(match plan {
                    Some(plan) => match built(&mut self.parts, &self.catalog, &self.cell, plan) {
                        Ok(part) => {
                            crate::pick::part_sighting(&self.cell, plan, part, r, observed, camera)
                        }
                        Err(e) => invalid(e),
                    },
                    None => invalid(&no_plan),
                })
            }
            GradeKind::Cavity => Graded::Cavity(match plan {
                Some(plan) => cavity_grade(&self.cell, &self.jig, plan, observed, r.request_id),
                None => CavityGrade {
                    request_id: r.request_id,
                    cloud_seq: 0,
                    outcome: GradeOutcome::Invalid,
                    transformation: Pose::identity(FrameId::Jig),
                    fitness: 0.0,
                    inlier_rmse_m: 0.0,
                    correspondences: 0,
                    limit_m: self.cell.grader.cavity_rmse_limit_mm * 1e-3,
                    reason: Text::new(&no_plan),
                },
            }),
            GradeKind::Placement => Graded::Placement(match plan {
                Some(plan) => match built(&mut self.parts, &self.catalog, &self.cell, plan) {
                    Ok(part) => {
                        let (grade, placement) = placement_grade(
                            &self.cell,
                            plan,
                            part,
                            observed,
                            &self.jig,
                            r.request_id,
                        );
                        if let (Some(rec), Some(p)) = (&self.rec, placement) {
                            log_placement(rec, part, &p);
                        }
                        grade
                    }
                    Err(e) => invalid_placement(r.request_id, plan.spp, e),
                },
                None => invalid_placement(r.request_id, Pose::identity(FrameId::Jig), &no_plan),
            }),
        };
        if let Some(rec) = &self.rec {
            let (what, id, outcome, reason) = match &graded {
                Graded::Cavity(g) => ("cavity", g.request_id, g.outcome, g.reason),
                Graded::Placement(g) => ("placement", g.request_id, g.outcome, g.reason),
                Graded::Sighting(g) => ("sighting", g.request_id, g.outcome, g.reason),
            };
            let _ = rec.log(
                paths::GRADER_LOG,
                &rerun::TextLog::new(format!("{what} {id}: {outcome:?}, {reason}")),
            );
        }
        graded
    }
}

/// The pending requests a cloud stamped `stamp_ns` answers: those asked at or before it. The
/// others stay pending for a later frame.
fn answered_by(pending: &mut Vec<GradeRequest>, stamp_ns: u64) -> Vec<GradeRequest> {
    let (now, later) = pending.drain(..).partition(|r| r.stamp_ns <= stamp_ns);
    *pending = later;
    now
}

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let plans = Sub::<Plans>::open(&rt.node)?;
    let requests = Sub::<GradeRequests>::open(&rt.node)?;
    let clouds = Sub::<Clouds>::open(&rt.node)?;
    let cavity_out = Pub::<CavityGrades>::open(&rt.node)?;
    let placement_out = Pub::<PlacementGrades>::open(&rt.node)?;
    let sightings_out = Pub::<Sightings>::open(&rt.node)?;
    let jig_in_world =
        Translation3::from(convert::vec3(convert::mm_to_m(rt.cell.jig_position_mm())));
    let mut worker = GradeWorker {
        cell: rt.cell.clone(),
        catalog: rt.parts()?,
        parts: std::collections::HashMap::new(),
        jig: softjig_model::jig::Jig::from_config(&rt.cell, rt.cell.planner.grid_mm * 1e-3),
        rec: telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?,
    };
    let over_jig = OverJig::new(&worker.jig);
    /// A request, its plan, the cloud, that cloud's `seq` (echoed in the grade) and the
    /// camera's position in the jig frame.
    type Job = (
        GradeRequest,
        Option<CavityPlan>,
        std::sync::Arc<Cloud>,
        u64,
        Point3<f64>,
    );
    let (to_worker, jobs) = std::sync::mpsc::channel::<Job>();
    let (done, results) = std::sync::mpsc::channel::<Graded>();
    let thread = std::thread::Builder::new()
        .name("grader-worker".into())
        .spawn(move || {
            for (r, plan, observed, seq, camera) in jobs {
                let mut graded = worker.grade(&r, plan.as_ref(), &observed, &camera);
                graded.set_cloud_seq(seq);
                if done.send(graded).is_err() {
                    break;
                }
            }
        })
        .map_err(|e| RuntimeError::Service(format!("worker thread: {e}")))?;
    rt.set_detail("ready: cavity and placement grading, calibration sightings");

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let req_guard = waitset
        .attach_notification(requests.listener())
        .map_err(ipc::waitset_error)?;
    let cloud_guard = waitset
        .attach_notification(clouds.listener())
        .map_err(ipc::waitset_error)?;
    if let Some(how) = live.start()? {
        drop(to_worker);
        let _ = thread.join();
        return Ok(how);
    }
    let mut latest_plans: Vec<CavityPlan> = Vec::new();
    let mut pending: Vec<GradeRequest> = Vec::new();
    let mut handle = |id: WaitSetAttachmentId<Ipc>| -> Result<(), RuntimeError> {
        live.handle(&id)?;
        while let Some(p) = plans.take()? {
            latest_plans.retain(|q| q.request_id != p.request_id);
            latest_plans.push(p);
            if latest_plans.len() > 16 {
                latest_plans.remove(0);
            }
        }
        // Requests first, whichever event woke us: a request sent before a cloud is pending
        // when that cloud is taken, and a cloud stamped before the request is not graded for
        // it, so the frame graded is the first one stamped after the request (what a replay of
        // a bag relies on to feed the same frame, and what the recorder keeps).
        if id.has_event_from(&req_guard) || id.has_event_from(&cloud_guard) {
            requests.clear_events();
            while let Some(r) = requests.take()? {
                pending.push(r);
            }
        }
        if id.has_event_from(&cloud_guard) {
            clouds.clear_events();
            while let Some(sample) = clouds.take_cloud()? {
                let header = *sample.user_header();
                // Only the requests asked before this frame: a frame that waited in the buffer
                // while the grader was slow to wake is older than a request it took with it.
                let mut now = answered_by(&mut pending, header.stamp_ns);
                if now.is_empty() {
                    continue;
                }
                let camera_in_world = convert::pose_to_isometry(&header.camera_pose);
                let to_jig: Isometry3<f64> =
                    Isometry3::from(jig_in_world).inverse() * camera_in_world;
                // Read in place, and only what lies over the jig is widened and kept.
                let observed =
                    std::sync::Arc::new(Cloud::from_wire_within(sample.payload(), &to_jig, |p| {
                        over_jig.contains(p)
                    }));
                // A sighting looks near its expected pose, in the camera frame.
                let to_camera = camera_in_world.inverse();
                let sightings: Vec<_> = now
                    .iter()
                    .filter(|r| matches!(r.kind, GradeKind::Stamp | GradeKind::Jig))
                    .map(|r| {
                        let mut r = *r;
                        // In the world (then the header's camera pose maps it), or already
                        // in the camera frame (the calibration's fit's own).
                        let given = convert::pose_to_isometry(&r.expected);
                        let expected = if r.expected.frame == FrameId::Camera {
                            given
                        } else {
                            to_camera * given
                        };
                        r.expected = isometry_to_pose(&expected, FrameId::Camera);
                        let (c, r2) = (Point3::from(expected.translation.vector), 0.15f64.powi(2));
                        let crop = Cloud::from_wire_within(
                            sample.payload(),
                            &Isometry3::identity(),
                            |p| (p - c).norm_squared() <= r2,
                        );
                        (r, std::sync::Arc::new(crop))
                    })
                    .collect();
                now.retain(|r| !matches!(r.kind, GradeKind::Stamp | GradeKind::Jig));
                // A part on the pick table: the table around its station, jig frame.
                let on_table: Vec<_> = now
                    .iter()
                    .filter(|r| r.kind == GradeKind::Part)
                    .map(|r| {
                        let station = Isometry3::from(jig_in_world).inverse()
                            * convert::pose_to_isometry(&r.expected);
                        let c = station.translation.vector.xy();
                        let crop = Cloud::from_wire_within(sample.payload(), &to_jig, |p| {
                            (p.coords.xy() - c).norm() <= PICK_CROP_M && p.z.abs() < PICK_CROP_M
                        });
                        (*r, std::sync::Arc::new(crop))
                    })
                    .collect();
                now.retain(|r| r.kind != GradeKind::Part);
                drop(sample);
                let camera = Point3::from(to_jig.translation.vector);
                let plan_of = |r: &GradeRequest| {
                    latest_plans
                        .iter()
                        .find(|p| p.request_id == r.plan_request_id)
                        .copied()
                };
                let jobs = sightings
                    .into_iter()
                    .map(|(r, crop)| (r, None, crop))
                    .chain(on_table.into_iter().map(|(r, crop)| (r, plan_of(&r), crop)))
                    .chain(now.into_iter().map(|r| (r, plan_of(&r), observed.clone())));
                for (r, plan, cloud) in jobs {
                    to_worker
                        .send((r, plan, cloud, header.seq, camera))
                        .map_err(|_| RuntimeError::Service("the grading thread stopped".into()))?;
                }
            }
        }
        while let Ok(g) = results.try_recv() {
            match g {
                Graded::Cavity(g) => cavity_out.send(g)?,
                Graded::Placement(g) => placement_out.send(g)?,
                Graded::Sighting(g) => sightings_out.send(g)?,
            };
        }
        Ok(())
    };
    let result = ipc::process(&waitset, |id| handle(id).map(|()| true));
    drop(to_worker);
    let _ = thread.join();
    Ok(result?.into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::{FrameId, Pose};

    #[test]
    fn a_frame_from_before_the_ask_does_not_answer_it() {
        let ask = |request_id, stamp_ns| GradeRequest {
            stamp_ns,
            request_id,
            plan_request_id: 1,
            kind: GradeKind::Placement,
            expected: Pose::identity(FrameId::World),
        };
        let mut pending = vec![ask(1, 100), ask(2, 0), ask(3, 300)];
        let ids = |v: &[GradeRequest]| v.iter().map(|r| r.request_id).collect::<Vec<_>>();
        // A frame stamped at 90 waited in the buffer: only the request for any frame takes it.
        assert_eq!(ids(&answered_by(&mut pending, 90)), [2]);
        assert_eq!(
            ids(&answered_by(&mut pending, 100)),
            [1],
            "at the ask itself"
        );
        assert_eq!(ids(&pending), [3]);
        assert!(answered_by(&mut pending, 299).is_empty());
        assert_eq!(ids(&answered_by(&mut pending, 301)), [3]);
        assert!(pending.is_empty());
    }
}
