//! The online Cartesian generator: one Ruckig instance over the TCP's six DoF.
//!
//! **Orientation.** The orientation is parameterised as a rotation vector `r` relative to a
//! reference orientation `R_ref` that is re-anchored at every new command:
//! `R(t) = R_ref · Exp(r(t))`, with `r = 0` at the command. The target is
//! `r* = Log(R_ref⁻¹ · R_target)`, whose angle is at most π, so the rotation always takes the
//! short way, and a rotation vector never meets a singularity within |r| < π. Ruckig runs with
//! phase synchronisation: from rest (and whenever the current state allows) all six DoF move
//! along one straight line in DoF space, so the TCP moves on a straight line and rotates about
//! one fixed axis (a geodesic) — the press along C_f stays on its axis. When phase
//! synchronisation is impossible (re-targeting at speed), Ruckig falls back to time
//! synchronisation and the path curves smoothly.
//!
//! The body angular velocity is `ω = J_r(r) ṙ` (the right Jacobian of SO(3)); at re-anchoring
//! `r = 0`, so `ṙ = ω` exactly, and `r̈ = J_r(r) r̈_old` (exact when `ṙ ∥ r`, as on phase-synchronised
//! paths): position, velocity and acceleration stay continuous through a re-target.
//!
//! Angular limits apply per rotation-vector component (a box, as Ruckig's per-DoF limits are):
//! the angular speed about a diagonal axis can reach √3 × the configured limit.

use crate::limits::{DOF, Limits, Vec6, Workspace};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rsruckig::prelude::*;
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::{
    FrameId, GripperCommand, LoopCount, MotionCommand, MotionKind, MotionState, MotionStatus,
    Reason, RobotSetpoint, Text,
};

/// Why a command was refused (nothing moved because of it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// A NaN or infinity in the target pose.
    #[error("target pose has a non-finite value")]
    NonFinite,
    /// The quaternion is not of unit norm.
    #[error("target orientation is not a unit quaternion (norm {0:.6})")]
    NotUnitQuaternion(f64),
    /// The target is outside the workspace box.
    #[error("target {axis} = {value:.4} m is outside the workspace [{min:.4}, {max:.4}] m")]
    OutsideWorkspace {
        /// x, y or z.
        axis: &'static str,
        /// The offending coordinate, m.
        value: f64,
        /// The box's lower bound, m.
        min: f64,
        /// The box's upper bound, m.
        max: f64,
    },
    /// The velocity scale is not in (0, 1].
    #[error("velocity_scale = {0}: must be in (0, 1]")]
    BadScale(f64),
    /// The target is not in the world frame.
    #[error("target pose must be in the world frame, not {0:?}")]
    WrongFrame(FrameId),
    /// Ruckig refused the problem.
    #[error("no trajectory: {0}")]
    Ruckig(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// At rest; no trajectory is evaluated.
    Hold,
    /// Following a position trajectory to the target.
    Position,
    /// Braking to rest (velocity interface, target velocity 0).
    Stopping,
}

/// The generator: feed it commands, call [`step`](Self::step) once per control cycle. A clone
/// goes on exactly as the original would (the re-simulation tries a command at several cycles).
#[derive(Debug, Clone)]
pub struct Generator {
    otg: Ruckig<DOF, ThrowErrorHandler>,
    input: InputParameter<DOF>,
    output: OutputParameter<DOF>,
    limits: Limits,
    workspace: Workspace,
    reference: UnitQuaternion<f64>,
    mode: Mode,
    state: MotionState,
    command_id: u64,
    pending_gripper: GripperCommand,
    gripper: GripperCommand,
    reason: Reason,
    seq: u64,
}

const KEEP: GripperCommand = GripperCommand::KEEP;

fn right_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let theta = r.norm();
    let k = r.cross_matrix();
    if theta < 1e-6 {
        Matrix3::identity() - 0.5 * k + k * k / 6.0
    } else {
        let t2 = theta * theta;
        Matrix3::identity() - (1.0 - theta.cos()) / t2 * k
            + (theta - theta.sin()) / (t2 * theta) * (k * k)
    }
}

fn v3(a: &DataArrayOrVec<f64, DOF>, from: usize) -> Vector3<f64> {
    Vector3::new(a[from], a[from + 1], a[from + 2])
}

impl Generator {
    /// A generator at rest at `start` (world frame), stepping every `dt` s.
    pub fn new(
        start: Isometry3<f64>,
        limits: Limits,
        workspace: Workspace,
        dt: f64,
    ) -> Result<Self, String> {
        limits.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!("cycle time {dt} s must be above 0"));
        }
        let mut input = InputParameter::new(None);
        input.synchronization = Synchronization::Phase;
        let t = start.translation.vector;
        for i in 0..3 {
            input.current_position[i] = t[i];
            input.target_position[i] = t[i];
        }
        let mut g = Self {
            otg: Ruckig::new(None, dt),
            input,
            output: OutputParameter::new(None),
            limits,
            workspace,
            reference: start.rotation,
            mode: Mode::Hold,
            state: MotionState::Idle,
            command_id: 0,
            pending_gripper: KEEP,
            gripper: KEEP,
            reason: Text::empty(),
            seq: 0,
        };
        g.apply_limits(&limits);
        Ok(g)
    }

    fn apply_limits(&mut self, l: &Limits) {
        for i in 0..DOF {
            self.input.max_velocity[i] = l.max_velocity[i];
            self.input.max_acceleration[i] = l.max_acceleration[i];
            self.input.max_jerk[i] = l.max_jerk[i];
        }
    }

    /// The commanded TCP pose now (world frame).
    pub fn pose(&self) -> Isometry3<f64> {
        let p = &self.input.current_position;
        let r = v3(p, 3);
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            self.reference * UnitQuaternion::from_scaled_axis(r),
        )
    }

    /// The commanded TCP twist and acceleration, world frame (linear, then angular).
    pub fn twist_and_acceleration(&self) -> (Vec6, Vec6) {
        let i = &self.input;
        let r = v3(&i.current_position, 3);
        let jr = right_jacobian(&r);
        let rot = self.reference * UnitQuaternion::from_scaled_axis(r);
        let w = rot * (jr * v3(&i.current_velocity, 3));
        let alpha = rot * (jr * v3(&i.current_acceleration, 3));
        (
            [
                i.current_velocity[0],
                i.current_velocity[1],
                i.current_velocity[2],
                w.x,
                w.y,
                w.z,
            ],
            [
                i.current_acceleration[0],
                i.current_acceleration[1],
                i.current_acceleration[2],
                alpha.x,
                alpha.y,
                alpha.z,
            ],
        )
    }

    /// Re-anchors the orientation parameterisation at the current orientation (r = 0),
    /// keeping position, velocity and acceleration continuous.
    fn reanchor(&mut self) {
        let i = &mut self.input;
        let r = v3(&i.current_position, 3);
        let jr = right_jacobian(&r);
        let w = jr * v3(&i.current_velocity, 3);
        let alpha = jr * v3(&i.current_acceleration, 3);
        self.reference *= UnitQuaternion::from_scaled_axis(r);
        for k in 0..3 {
            i.current_position[3 + k] = 0.0;
            i.current_velocity[3 + k] = w[k];
            i.current_acceleration[3 + k] = alpha[k];
        }
    }

    fn check(&self, cmd: &MotionCommand) -> Result<(), Rejection> {
        let t = &cmd.target;
        if t.frame != FrameId::World {
            return Err(Rejection::WrongFrame(t.frame));
        }
        if !t
            .position_m
            .iter()
            .chain(&t.orientation_wxyz)
            .all(|v| v.is_finite())
        {
            return Err(Rejection::NonFinite);
        }
        let norm = t.orientation_wxyz.iter().map(|q| q * q).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(Rejection::NotUnitQuaternion(norm));
        }
        if !(cmd.velocity_scale > 0.0 && cmd.velocity_scale <= 1.0) {
            return Err(Rejection::BadScale(cmd.velocity_scale));
        }
        if let Some((axis, value, min, max)) = self.workspace.violation(&t.position_m) {
            return Err(Rejection::OutsideWorkspace {
                axis: ["x", "y", "z"][axis],
                value,
                min,
                max,
            });
        }
        Ok(())
    }

    /// Takes a command. A `MoveTo` re-targets from the current state without a jump; a `Stop`
    /// brakes. An invalid command is refused: at rest nothing moves, in motion the generator
    /// brakes; either way the status turns `Failed` with the reason.
    pub fn command(&mut self, cmd: &MotionCommand) -> Result<(), Rejection> {
        self.command_id = cmd.command_id;
        if cmd.kind == MotionKind::Stop {
            self.stop("stop command");
            return Ok(());
        }
        if let Err(e) = self.check(cmd) {
            self.fail(&e.to_string());
            return Err(e);
        }
        self.reanchor();
        let target = pose_to_isometry(&cmd.target);
        let r = (self.reference.inverse() * target.rotation).scaled_axis();
        let i = &mut self.input;
        i.control_interface = ControlInterface::Position;
        for k in 0..3 {
            i.target_position[k] = cmd.target.position_m[k];
            i.target_position[3 + k] = r[k];
        }
        for k in 0..DOF {
            i.target_velocity[k] = 0.0;
            i.target_acceleration[k] = 0.0;
        }
        let w = &self.workspace;
        i.min_position = Some(DataArrayOrVec::Stack([
            w.min_m[0],
            w.min_m[1],
            w.min_m[2],
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ]));
        i.max_position = Some(DataArrayOrVec::Stack([
            w.max_m[0],
            w.max_m[1],
            w.max_m[2],
            f64::INFINITY,
            f64::INFINITY,
            f64::INFINITY,
        ]));
        let scaled = self.limits.with_velocity_scale(cmd.velocity_scale);
        self.apply_limits(&scaled);
        self.pending_gripper = cmd.gripper;
        self.gripper = KEEP;
        self.mode = Mode::Position;
        self.state = MotionState::Moving;
        self.reason = Text::empty();
        Ok(())
    }

    fn fail(&mut self, reason: &str) {
        self.reason = Text::new(reason);
        if self.mode == Mode::Hold {
            self.state = MotionState::Failed;
        } else {
            self.brake();
        }
    }

    /// Jerk-limited stop from the current state; the status turns `Failed` with `reason`.
    pub fn stop(&mut self, reason: &str) {
        self.reason = Text::new(reason);
        if self.mode == Mode::Hold {
            self.state = MotionState::Failed;
            return;
        }
        self.brake();
    }

    fn brake(&mut self) {
        self.reanchor();
        let limits = self.limits;
        self.apply_limits(&limits);
        let i = &mut self.input;
        i.control_interface = ControlInterface::Velocity;
        i.min_position = None;
        i.max_position = None;
        for k in 0..DOF {
            i.target_velocity[k] = 0.0;
            i.target_acceleration[k] = 0.0;
        }
        self.mode = Mode::Stopping;
        self.state = MotionState::Moving;
    }

    /// True while the TCP moves (a trajectory or a stop is running).
    pub fn is_moving(&self) -> bool {
        self.mode != Mode::Hold
    }

    /// One control cycle: advances the trajectory by `dt` and returns the new setpoint.
    /// Allocation-free once the generator exists.
    pub fn step(&mut self, stamp_ns: u64) -> RobotSetpoint {
        if self.mode != Mode::Hold {
            match self.otg.update(&self.input, &mut self.output) {
                Ok(result) => {
                    self.output.pass_to_input(&mut self.input);
                    if result == RuckigResult::Finished {
                        self.finish();
                    } else if result != RuckigResult::Working {
                        self.reason = Text::new("trajectory calculation failed");
                        self.brake_or_hold();
                    }
                }
                Err(_) => {
                    self.reason = Text::new("trajectory calculation failed");
                    self.brake_or_hold();
                }
            }
        }
        self.seq += 1;
        let (velocity, acceleration) = self.twist_and_acceleration();
        RobotSetpoint {
            seq: self.seq,
            stamp_ns,
            tcp: isometry_to_pose(&self.pose(), FrameId::World),
            velocity,
            acceleration,
            gripper: self.gripper,
        }
    }

    fn brake_or_hold(&mut self) {
        if self.mode == Mode::Stopping {
            // Braking itself failed (should not happen: no position limits while braking).
            self.hold_here();
            self.state = MotionState::Failed;
        } else {
            self.brake();
        }
    }

    fn hold_here(&mut self) {
        for k in 0..DOF {
            self.input.current_velocity[k] = 0.0;
            self.input.current_acceleration[k] = 0.0;
        }
        self.mode = Mode::Hold;
    }

    fn finish(&mut self) {
        match self.mode {
            Mode::Position => {
                self.gripper = self.pending_gripper;
                self.state = MotionState::Done;
            }
            Mode::Stopping => self.state = MotionState::Failed,
            Mode::Hold => {}
        }
        self.hold_here();
    }

    /// The motion status now, with the loop's timing so far.
    pub fn status(&self, timing: &LoopCount, stamp_ns: u64) -> MotionStatus {
        let (progress, time_left_s) = match self.mode {
            Mode::Hold => (
                if self.state == MotionState::Done {
                    1.0
                } else {
                    0.0
                },
                0.0,
            ),
            _ => {
                let d = self.output.trajectory.get_duration();
                let t = self.output.time;
                if d > 0.0 {
                    ((t / d).clamp(0.0, 1.0), (d - t).max(0.0))
                } else {
                    (0.0, 0.0)
                }
            }
        };
        MotionStatus {
            command_id: self.command_id,
            state: self.state,
            progress,
            time_left_s,
            control: *timing,
            reason: self.reason,
            stamp_ns,
        }
    }

    /// The generator's six-DoF state (position with the rotation vector relative to the
    /// current reference, velocity, acceleration), for tests and diagnostics.
    pub fn dof_state(&self) -> (Vec6, Vec6, Vec6) {
        let i = &self.input;
        let get = |a: &DataArrayOrVec<f64, DOF>| core::array::from_fn(|k| a[k]);
        (
            get(&i.current_position),
            get(&i.current_velocity),
            get(&i.current_acceleration),
        )
    }
}
