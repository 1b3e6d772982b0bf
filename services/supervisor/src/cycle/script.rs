//! Each state's script: the steps (motions, grips, vacuum actions, grades, dwells) that
//! [`Cycle::script`] builds from the plan and the cell's stations. The paper's regrasp, move by
//! move; the waypoint geometry is [`crate::moves`].

use super::{Cycle, Step};
use crate::moves::{self, MoveSpeeds, Waypoint};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use softjig_shared::config::RegraspAt;
use softjig_shared::convert::{isometry_to_pose, mm_to_m, pose_to_isometry, vec3};
use softjig_shared::{
    CellState, FrameId, GradeKind, GripperAction, GripperCommand, Holding, Pose, Segment,
    VacuumAction,
};

impl Cycle {
    /// The world pose of a jig-frame pose.
    fn world(&self, jig: &Isometry3<f64>) -> Isometry3<f64> {
        Translation3::from(vec3(mm_to_m(self.cell.jig_position_mm()))) * jig
    }

    /// A state's steps.
    pub fn script(&self, state: CellState) -> Result<Vec<Step>, String> {
        use CellState::*;
        let sv = &self.cell.supervisor;
        let speeds = MoveSpeeds {
            free: sv.free_speed,
            contact: sv.contact_speed,
        };
        let up = |tcp: &Isometry3<f64>| Translation3::new(0.0, 0.0, sv.clearance_mm * 1e-3) * tcp;
        let mv = |segment, tcp, action, width_m, velocity_scale| {
            Step::Move(Waypoint {
                segment,
                tcp,
                gripper: GripperCommand {
                    action,
                    width_m,
                    grasp: Holding::Nothing,
                },
                velocity_scale,
            })
        };
        let keep = GripperAction::Keep;
        let stroke = self.cell.gripper.stroke_mm * 1e-3;
        // Open 10 mm wider than the stamp's handle to take it or let it go.
        let stamp_open = ((self.cell.stamp.handle_width_mm + 10.0) * 1e-3).min(stroke);
        let [r, p, y] = self.cell.robot.home_rpy_deg.map(f64::to_radians);
        let down = UnitQuaternion::from_euler_angles(r, p, y);
        let holder = Isometry3::from_parts(
            Translation3::from(vec3(mm_to_m(self.cell.stamp.holder_position_mm))),
            down,
        );
        // Descend open, close, wait for the grip, leave.
        let grasp = |at: Isometry3<f64>, width: f64, what: Holding| {
            vec![
                mv(
                    Segment::Approach,
                    up(&at),
                    GripperAction::Open,
                    width,
                    speeds.free,
                ),
                mv(Segment::Approach, at, keep, 0.0, speeds.contact),
                Step::Move(Waypoint {
                    segment: Segment::Approach,
                    tcp: at,
                    gripper: GripperCommand::close(what),
                    velocity_scale: speeds.contact,
                }),
                Step::Hold(what),
                mv(Segment::Retract, up(&at), keep, 0.0, speeds.contact),
            ]
        };
        // Back to the holder, let go, leave.
        let return_stamp = vec![
            mv(Segment::Transfer, up(&holder), keep, 0.0, speeds.free),
            mv(Segment::Approach, holder, keep, 0.0, speeds.contact),
            mv(
                Segment::Approach,
                holder,
                GripperAction::Open,
                stroke,
                speeds.contact,
            ),
            Step::Hold(Holding::Nothing),
            mv(Segment::Retract, up(&holder), keep, 0.0, speeds.free),
        ];
        match state {
            ResetMembrane => return Ok(vec![Step::Vacuum(VacuumAction::Reset)]),
            PickStamp => return Ok(grasp(holder, stamp_open, Holding::Stamp)),
            ReturnStamp => return Ok(return_stamp),
            ShowStamp => {
                let cal = self.calibration.as_ref().ok_or("not calibrating")?;
                let settle = self.cell.calibration.view_settle_ms;
                return Ok(cal
                    .views
                    .iter()
                    .flat_map(|v| {
                        [
                            mv(Segment::Transfer, v.tcp, keep, 0.0, speeds.free),
                            Step::Dwell(settle),
                            Step::Grade(
                                GradeKind::Stamp,
                                isometry_to_pose(&v.apex, FrameId::World),
                            ),
                        ]
                    })
                    .collect());
            }
            LocateJig => {
                // Where the jig is believed to be, level, seen by the fitted camera.
                let fit = self
                    .calibration
                    .as_ref()
                    .and_then(|c| c.fit.as_ref())
                    .ok_or("no camera fit")?;
                let jig = fit.frame.inverse() * self.world(&Isometry3::identity());
                return Ok(vec![Step::Grade(
                    GradeKind::Jig,
                    isometry_to_pose(&jig, FrameId::Camera),
                )]);
            }
            _ => {}
        }
        if matches!(
            state,
            Idle | Done | Safe | Startup | StatusRoundTrip | RequestPlan
        ) {
            return Ok(if state == RequestPlan {
                vec![Step::Plan]
            } else {
                vec![]
            });
        }
        let plan = self.plan.as_ref().ok_or("no plan")?;
        let regrasp = pose_to_isometry(&plan.regrasp.tcp);
        let spp = pose_to_isometry(&plan.spp);
        // The part in the TCP frame: as the planned regrasp holds it, or, picked from the
        // table (and not picked again from the jig since), as the rest's pick holds it.
        let table_pick = match (self.on_table, self.seen) {
            (Some((at, rest)), None) => {
                let row = plan.table.filled().get(rest).ok_or("no such rest")?;
                Some((at, pose_to_isometry(&row.pick.tcp), row.pick.width_m))
            }
            _ => None,
        };
        let (tcp_to_part, width) = match table_pick {
            Some((_, pick, width)) => (pick.inverse(), width),
            None => (regrasp.inverse() * spp, plan.regrasp.width_m),
        };
        let open = (width + 0.02).min(stroke);
        let cf = self.world(&pose_to_isometry(&plan.cavity_frame));
        // The stamp's apex `height` along the TCP's z, its axis out of the cavity (TCP z down).
        let tcp_to_apex = self.cell.stamp.tcp_to_apex();
        let stamp = moves::stamp_sequence(
            &cf,
            &tcp_to_apex,
            plan.d_star_m,
            sv.clearance_mm * 1e-3,
            speeds,
        );
        let ddp = self.world(&pose_to_isometry(&plan.ddp));
        let drop = moves::drop_sequence(&ddp, &tcp_to_part, sv.clearance_mm * 1e-3, open, speeds);
        Ok(match state {
            Press => vec![Step::Move(stamp[0]), Step::Move(stamp[1])],
            Jam => vec![Step::Vacuum(VacuumAction::Jam)],
            RetractStamp => std::iter::once(Step::Move(stamp[3]))
                .chain(return_stamp)
                .collect(),
            GradeCavity => vec![Step::Grade(
                GradeKind::Cavity,
                Pose::identity(FrameId::World),
            )],
            // The fed part is given the dropped part's time to come to rest, then looked for.
            LocatePart => vec![
                Step::Dwell(sv.settle_ms),
                Step::Grade(
                    GradeKind::Part,
                    isometry_to_pose(
                        &Isometry3::translation(
                            sv.pick_station_mm[0] * 1e-3,
                            sv.pick_station_mm[1] * 1e-3,
                            self.cell.jig_position_mm()[2] * 1e-3,
                        ),
                        FrameId::World,
                    ),
                ),
            ],
            // On the cell the feeder (or an operator) presents the part again; the state is
            // the request. The twin's feeder drops it anew from a random orientation.
            Refeed => vec![Step::Dwell(sv.refeed_ms)],
            PickPart => {
                // Fresh: the fixture holds the part's frame at the pick station, SPP-oriented,
                // or the camera found it on the table; a re-pick: where the grader saw it.
                let part = match (self.seen, table_pick) {
                    (Some(seen), _) => self.world(&seen),
                    (None, Some((at, _, _))) => at,
                    (None, None) => Isometry3::from_parts(
                        Translation3::from(vec3(mm_to_m(sv.pick_station_mm))),
                        spp.rotation,
                    ),
                };
                grasp(part * tcp_to_part.inverse(), open, Holding::Part)
            }
            MoveToDdp => vec![Step::Move(drop[0]), Step::Move(drop[1])],
            Release => vec![
                Step::Move(drop[2]),
                Step::Hold(Holding::Nothing),
                mv(Segment::Retract, drop[0].tcp, keep, 0.0, speeds.free),
                Step::Dwell(sv.settle_ms),
            ],
            GradePlacement => vec![Step::Grade(
                GradeKind::Placement,
                Pose::identity(FrameId::World),
            )],
            Regrasp => {
                // The planned grasp in the part's frame, moved with the part where it was seen.
                let at = match (sv.regrasp_at, self.seen) {
                    (RegraspAt::Seen, Some(seen)) => seen * spp.inverse() * regrasp,
                    _ => regrasp,
                };
                grasp(self.world(&at), open, Holding::Part)
            }
            HandOff => {
                let at = Isometry3::from_parts(
                    Translation3::from(vec3(mm_to_m(sv.handoff_position_mm))),
                    self.world(&regrasp).rotation,
                );
                vec![
                    mv(Segment::Transfer, at, keep, 0.0, speeds.free),
                    mv(
                        Segment::Transfer,
                        at,
                        GripperAction::Open,
                        open,
                        speeds.free,
                    ),
                    Step::Hold(Holding::Nothing),
                ]
            }
            _ => vec![],
        })
    }
}
