//! The grader process. A grade request names the plan to compare with; the next camera cloud
//! that arrives after it is graded: moved from the camera frame (header pose) into the jig
//! frame, cropped to the planned cavity ([`crop_to_cavity`]),
//! downsampled, cleaned of statistical outliers, and registered to the planned surface. An empty
//! or degenerate crop, or a missing plan, is an `Invalid` grade with its reason, never a number.
//!
//! Placement grading registers the part's model to the scene; the part models come with the
//! planner, and until then a placement request is answered `Invalid` with that reason.

use crate::SERVICE;
use crate::cavity::{CavityModel, crop_to_cavity, grade_cavity};
use crate::cloud::Cloud;
use iceoryx2::prelude::*;
use nalgebra::{Isometry3, Translation3};
use softjig_shared::config::CellConfig;
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::topics::{CavityGrades, Clouds, GradeRequests, PlacementGrades, Plans};
use softjig_shared::*;

/// Grades one observed cloud (jig frame) against a plan; pure, for the service and the tests.
pub fn cavity_grade(
    cell: &CellConfig,
    plan: &CavityPlan,
    observed_jig: &Cloud,
    request_id: u64,
) -> CavityGrade {
    let g = &cell.grader;
    let limit_m = g.cavity_rmse_limit_mm * 1e-3;
    let invalid = |reason: String| CavityGrade {
        request_id,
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
    let crop = crop_to_cavity(observed_jig, &model, &cf);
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
    let pass = r.inlier_rmse <= limit_m && r.fitness >= g.cavity_min_fitness;
    CavityGrade {
        request_id,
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
                "inlier_rmse {:.2} mm (limit {:.2} mm), fitness {:.2} (min {:.2})",
                r.inlier_rmse * 1e3,
                g.cavity_rmse_limit_mm,
                r.fitness,
                g.cavity_min_fitness
            )
        }),
    }
}

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let plans = Sub::<Plans>::open(&rt.node)?;
    let requests = Sub::<GradeRequests>::open(&rt.node)?;
    let clouds = Sub::<Clouds>::open(&rt.node)?;
    let cavity_out = Pub::<CavityGrades>::open(&rt.node)?;
    let placement_out = Pub::<PlacementGrades>::open(&rt.node)?;
    let jig_in_world = Translation3::from(convert::vec3(convert::mm_to_m(rt.cell.jig.position_mm)));
    rt.set_detail("cavity grading ready; placement grading waits for the planner's part models");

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
        return Ok(how);
    }
    let mut latest_plans: Vec<CavityPlan> = Vec::new();
    let mut pending: Vec<GradeRequest> = Vec::new();
    let mut failure: Option<RuntimeError> = None;
    let mut handle = |id: WaitSetAttachmentId<Ipc>| -> Result<(), RuntimeError> {
        live.handle(&id)?;
        while let Some(p) = plans.take()? {
            latest_plans.retain(|q| q.request_id != p.request_id);
            latest_plans.push(p);
            if latest_plans.len() > 16 {
                latest_plans.remove(0);
            }
        }
        if id.has_event_from(&req_guard) {
            requests.clear_events();
            while let Some(r) = requests.take()? {
                pending.push(r);
            }
        }
        if id.has_event_from(&cloud_guard) {
            clouds.clear_events();
            while let Some(sample) = clouds.take_cloud()? {
                if pending.is_empty() {
                    continue;
                }
                let header = *sample.user_header();
                let camera_in_world = convert::pose_to_isometry(&header.camera_pose);
                let to_jig: Isometry3<f64> =
                    Isometry3::from(jig_in_world).inverse() * camera_in_world;
                let observed = Cloud::from_wire(sample.payload()).transformed(&to_jig);
                drop(sample);
                for r in pending.drain(..) {
                    let plan = latest_plans
                        .iter()
                        .find(|p| p.request_id == r.plan_request_id);
                    match r.kind {
                        GradeKind::Cavity => {
                            let grade = match plan {
                                Some(plan) => cavity_grade(&rt.cell, plan, &observed, r.request_id),
                                None => CavityGrade {
                                    request_id: r.request_id,
                                    outcome: GradeOutcome::Invalid,
                                    transformation: Pose::identity(FrameId::Jig),
                                    fitness: 0.0,
                                    inlier_rmse_m: 0.0,
                                    correspondences: 0,
                                    limit_m: rt.cell.grader.cavity_rmse_limit_mm * 1e-3,
                                    reason: Text::new(&format!(
                                        "no plan {} received",
                                        r.plan_request_id
                                    )),
                                },
                            };
                            cavity_out.send(grade)?;
                        }
                        GradeKind::Placement => {
                            placement_out.send(PlacementGrade {
                                request_id: r.request_id,
                                outcome: GradeOutcome::Invalid,
                                estimated: Pose::identity(FrameId::Jig),
                                planned: plan.map(|p| p.spp).unwrap_or(Pose::identity(FrameId::Jig)),
                                position_error_m: 0.0,
                                angle_error_rad: 0.0,
                                fitness: 0.0,
                                inlier_rmse_m: 0.0,
                                reason: Text::new("placement grading needs the part model, which the planner does not build yet"),
                            })?;
                        }
                    }
                }
            }
        }
        Ok(())
    };
    let result = waitset
        .wait_and_process(|id| match handle(id) {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        })
        .map_err(ipc::waitset_error)?;
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(result.into())
}
