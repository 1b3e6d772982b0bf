//! The twin's robot: it tracks the setpoint stream with a first-order lag and reports its
//! measured TCP and gripper.
//!
//! Position and orientation follow the latest setpoint as `x ← x + (x_sp − x)·(1 − e^(−dt/τ))`
//! (slerp for the orientation), τ = `robot.tracking_lag_ms`; the fingers move at
//! `robot.gripper_speed_mm_s` towards the commanded opening (0 when closing). Limits: no joint
//! space, no dynamics beyond the lag, no collisions; what it holds is not modelled yet (the jig,
//! stamp and part models come with the rest of the twin), so it always reports `Nothing`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::RobotConfig;
use softjig_shared::convert::{isometry_to_pose, pose_to_isometry};
use softjig_shared::{FrameId, GripperAction, Holding, RobotSetpoint, RobotState};

/// The robot model.
#[derive(Debug, Clone)]
pub struct Robot {
    tcp: Isometry3<f64>,
    target: Isometry3<f64>,
    width_m: f64,
    target_width_m: f64,
    tau_s: f64,
    finger_speed_m_s: f64,
}

impl Robot {
    /// At its home pose, gripper open.
    pub fn new(cfg: &RobotConfig) -> Self {
        let [r, p, y] = cfg.home_rpy_deg.map(f64::to_radians);
        let home = Isometry3::from_parts(
            Translation3::from(Vector3::from(cfg.home_position_mm.map(|v| v * 1e-3))),
            UnitQuaternion::from_euler_angles(r, p, y),
        );
        Self {
            tcp: home,
            target: home,
            width_m: 0.08,
            target_width_m: 0.08,
            tau_s: cfg.tracking_lag_ms * 1e-3,
            finger_speed_m_s: cfg.gripper_speed_mm_s * 1e-3,
        }
    }

    /// Takes a setpoint (the latest one wins).
    pub fn command(&mut self, sp: &RobotSetpoint) {
        if sp.tcp.is_valid() {
            self.target = pose_to_isometry(&sp.tcp);
        }
        match sp.gripper.action {
            GripperAction::Open => self.target_width_m = sp.gripper.width_m.max(0.0),
            GripperAction::Close => self.target_width_m = 0.0,
            GripperAction::Keep => {}
        }
    }

    /// Advances the model by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let a = 1.0 - (-dt_s / self.tau_s).exp();
        let t = self.tcp.translation.vector
            + (self.target.translation.vector - self.tcp.translation.vector) * a;
        let r = self.tcp.rotation.slerp(&self.target.rotation, a);
        self.tcp = Isometry3::from_parts(Translation3::from(t), r);
        let dw = self.target_width_m - self.width_m;
        let max = self.finger_speed_m_s * dt_s;
        self.width_m += dw.clamp(-max, max);
    }

    /// The measured state.
    pub fn state(&self, stamp_ns: u64) -> RobotState {
        RobotState {
            stamp_ns,
            tcp: isometry_to_pose(&self.tcp, FrameId::World),
            gripper_width_m: self.width_m,
            holding: Holding::Nothing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::{GripperCommand, Pose};

    #[test]
    fn a_step_in_the_setpoint_is_followed_with_the_configured_lag() {
        let cfg = RobotConfig::default();
        let mut robot = Robot::new(&cfg);
        let start = robot.state(0).tcp;
        let mut sp = RobotSetpoint {
            seq: 1,
            stamp_ns: 0,
            tcp: Pose {
                position_m: [
                    start.position_m[0] + 0.01,
                    start.position_m[1],
                    start.position_m[2],
                ],
                ..start
            },
            velocity: [0.0; 6],
            acceleration: [0.0; 6],
            gripper: GripperCommand {
                action: GripperAction::Close,
                width_m: 0.0,
            },
        };
        robot.command(&sp);
        // After one time constant (5 ms, stepped at 1 ms): 1 − 1/e of the step.
        for _ in 0..5 {
            robot.step(0.001);
        }
        let moved = robot.state(0).tcp.position_m[0] - start.position_m[0];
        assert!(
            (moved - 0.01 * (1.0 - (-1.0f64).exp())).abs() < 1e-9,
            "{moved}"
        );
        // The fingers close at their speed: 0.1 m/s × 5 ms = 0.5 mm.
        assert!((robot.state(0).gripper_width_m - 0.0795).abs() < 1e-12);
        // An invalid setpoint is ignored.
        sp.tcp.orientation_wxyz = [0.0; 4];
        robot.command(&sp);
        for _ in 0..200 {
            robot.step(0.001);
        }
        assert!((robot.state(0).tcp.position_m[0] - start.position_m[0] - 0.01).abs() < 1e-9);
    }
}
