//! The twin's robot: it tracks the target its controller gives it (`ur_controller`: the control
//! program's servo target, or its stop) with a first-order lag and reports its measured TCP
//! and gripper.
//!
//! Position and orientation follow the target as `x ← x + (x_sp − x)·(1 − e^(−dt/τ))`
//! (slerp for the orientation), τ = `robot.tracking_lag_ms`; the fingers move at
//! `robot.gripper_speed_mm_s` towards the requested opening (0 when closing).
//!
//! **The stamp.** It waits at `stamp.holder_position_mm`. Closing the gripper with the TCP
//! within [`GRAB_RADIUS`] of it picks it up (the fingers stop on its handle,
//! `stamp.handle_width_mm` wide); opening releases it where it is (back in the holder when within the
//! radius). Held, its apex lies `stamp.height_mm` along the TCP's z axis.
//!
//! **The part.** The world thread says where a graspable part is ([`Graspable`]: its COM, its
//! radius about the COM and its width between the fingers, through a [`PartSlot`]). Closing with
//! the TCP inside that radius grasps it: the fingers stop at its width and the state says
//! `Holding::Part`; opening wider releases it (the world thread then drops it). Limits: no
//! joint space, no dynamics beyond the lag, no collisions, no finger contact mechanics (a grasp
//! is a rigid attachment where the fingers closed).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::{RobotConfig, StampConfig};
use softjig_shared::convert::isometry_to_pose;
use softjig_shared::{FrameId, Holding, RobotState};
use std::sync::atomic::{AtomicU64, Ordering};

/// How close the TCP must be to the stamp to pick it up, m.
pub const GRAB_RADIUS: f64 = 0.005;

/// Where a held stamp's apex is for a TCP pose: `length` along the TCP's z axis.
pub fn stamp_apex(tcp: &Isometry3<f64>, length: f64) -> Vector3<f64> {
    tcp.translation.vector + tcp.rotation * Vector3::z() * length
}

/// A part the fingers can close on, world frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Graspable {
    /// Its COM.
    pub com: Vector3<f64>,
    /// The TCP must be this close to the COM (the part's radius about it).
    pub radius: f64,
    /// The fingers stop at this opening.
    pub width: f64,
}

/// The world thread's [`Graspable`] for the robot thread, without a lock: a seqlock of five
/// words (the robot's 500 Hz loop never waits on the world thread).
#[derive(Debug, Default)]
pub struct PartSlot {
    seq: AtomicU64,
    words: [AtomicU64; 5],
}

impl PartSlot {
    /// Publishes `g` (`None`: nothing to grasp). One writer only.
    pub fn set(&self, g: Option<Graspable>) {
        let w = g.map_or([f64::NAN; 5], |g| {
            [g.com.x, g.com.y, g.com.z, g.radius, g.width]
        });
        self.seq.fetch_add(1, Ordering::AcqRel); // odd: writing
        for (slot, v) in self.words.iter().zip(w) {
            slot.store(v.to_bits(), Ordering::Release);
        }
        self.seq.fetch_add(1, Ordering::AcqRel); // even: done
    }

    /// The latest value; retries while a write is in progress.
    pub fn get(&self) -> Option<Graspable> {
        loop {
            let before = self.seq.load(Ordering::Acquire);
            let w: [f64; 5] =
                std::array::from_fn(|i| f64::from_bits(self.words[i].load(Ordering::Acquire)));
            if before.is_multiple_of(2) && self.seq.load(Ordering::Acquire) == before {
                return (!w[3].is_nan()).then(|| Graspable {
                    com: Vector3::new(w[0], w[1], w[2]),
                    radius: w[3],
                    width: w[4],
                });
            }
            std::hint::spin_loop();
        }
    }
}

/// The robot model.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Where the stamp is when not held (its grasp point, world frame, m).
    pub stamp_rest: Vector3<f64>,
    /// The stamp's apex along the TCP's z axis when held, m.
    pub stamp_length: f64,
    /// The stamp's handle width between the fingers, m.
    pub stamp_handle: f64,
    /// What the fingers hold.
    pub holding: Holding,
    /// The part the fingers could close on, if any (set by the world before each step).
    pub part: Option<Graspable>,
    /// The part's width while held, m.
    held_width: f64,
    tcp: Isometry3<f64>,
    target: Isometry3<f64>,
    width_m: f64,
    target_width_m: f64,
    tau_s: f64,
    finger_speed_m_s: f64,
}

impl Robot {
    /// At its home pose, gripper open, the stamp in its holder.
    pub fn with_stamp(cfg: &RobotConfig, stamp: &StampConfig) -> Self {
        let mut r = Self::new(cfg);
        r.stamp_rest = Vector3::from(stamp.holder_position_mm.map(|v| v * 1e-3));
        r.stamp_length = stamp.height_mm * 1e-3;
        r.stamp_handle = stamp.handle_width_mm * 1e-3;
        r
    }

    /// The stamp's apex (world frame, m) while it is held.
    pub fn stamp_apex(&self) -> Option<Vector3<f64>> {
        (self.holding == Holding::Stamp).then(|| stamp_apex(&self.tcp, self.stamp_length))
    }

    /// At its home pose, gripper open.
    pub fn new(cfg: &RobotConfig) -> Self {
        let [r, p, y] = cfg.home_rpy_deg.map(f64::to_radians);
        let home = Isometry3::from_parts(
            Translation3::from(Vector3::from(cfg.home_position_mm.map(|v| v * 1e-3))),
            UnitQuaternion::from_euler_angles(r, p, y),
        );
        Self {
            stamp_rest: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
            stamp_length: 0.0,
            stamp_handle: 0.02,
            holding: Holding::Nothing,
            part: None,
            held_width: 0.0,
            tcp: home,
            target: home,
            width_m: 0.08,
            target_width_m: 0.08,
            tau_s: cfg.tracking_lag_ms * 1e-3,
            finger_speed_m_s: cfg.gripper_speed_mm_s * 1e-3,
        }
    }

    /// Tracks `target` (world frame) from now on: the controller's servo target.
    pub fn set_target(&mut self, target: Isometry3<f64>) {
        self.target = target;
    }

    /// Moves the fingers towards `width_m` (0: close on whatever is between them).
    pub fn set_finger_target(&mut self, width_m: f64) {
        self.target_width_m = width_m.max(0.0);
    }

    /// The measured TCP, world frame.
    pub fn tcp(&self) -> Isometry3<f64> {
        self.tcp
    }

    /// The fingers: the measured opening and the opening they move to, m.
    pub fn fingers(&self) -> (f64, f64) {
        (self.width_m, self.target_width_m)
    }

    /// The fingers rest on what they hold (their opening is its width).
    pub fn fingers_blocked(&self) -> bool {
        let floor = match self.holding {
            Holding::Stamp => self.stamp_handle,
            Holding::Part => self.held_width,
            Holding::Nothing => return false,
        };
        self.target_width_m < floor && (self.width_m - floor).abs() < 1e-9
    }

    /// Advances the model by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let a = 1.0 - (-dt_s / self.tau_s).exp();
        let t = self.tcp.translation.vector
            + (self.target.translation.vector - self.tcp.translation.vector) * a;
        let r = self.tcp.rotation.slerp(&self.target.rotation, a);
        self.tcp = Isometry3::from_parts(Translation3::from(t), r);
        let closing = self.target_width_m < self.width_m;
        let near_stamp = (self.tcp.translation.vector - self.stamp_rest).norm() <= GRAB_RADIUS;
        match self.holding {
            Holding::Nothing
                if closing
                    && near_stamp
                    && self.width_m > self.stamp_handle
                    && self.width_m - self.finger_speed_m_s * dt_s <= self.stamp_handle =>
            {
                self.holding = Holding::Stamp;
            }
            Holding::Nothing
                if closing
                    && let Some(p) = self.part
                    && (self.tcp.translation.vector - p.com).norm() <= p.radius
                    && self.width_m > p.width
                    && self.width_m - self.finger_speed_m_s * dt_s <= p.width =>
            {
                self.holding = Holding::Part;
                self.held_width = p.width;
            }
            Holding::Stamp if self.target_width_m > self.stamp_handle => {
                self.holding = Holding::Nothing;
                self.stamp_rest = self.tcp.translation.vector;
            }
            Holding::Part if self.target_width_m > self.held_width => {
                self.holding = Holding::Nothing;
            }
            _ => {}
        }
        let floor = match self.holding {
            Holding::Stamp => self.stamp_handle,
            Holding::Part => self.held_width,
            Holding::Nothing => 0.0,
        };
        let dw = self.target_width_m.max(floor) - self.width_m;
        let max = self.finger_speed_m_s * dt_s;
        self.width_m += dw.clamp(-max, max);
    }

    /// The measured state.
    pub fn state(&self, stamp_ns: u64) -> RobotState {
        RobotState {
            stamp_ns,
            tcp: isometry_to_pose(&self.tcp, FrameId::World),
            gripper_width_m: self.width_m,
            holding: self.holding,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::convert::pose_to_isometry;
    use softjig_shared::{GripperAction, Pose};

    #[test]
    fn a_step_in_the_target_is_followed_with_the_configured_lag() {
        let cfg = RobotConfig::default();
        let mut robot = Robot::new(&cfg);
        let start = robot.state(0).tcp;
        let target = Pose {
            position_m: [
                start.position_m[0] + 0.01,
                start.position_m[1],
                start.position_m[2],
            ],
            ..start
        };
        robot.set_target(pose_to_isometry(&target));
        robot.set_finger_target(0.0);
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
        for _ in 0..200 {
            robot.step(0.001);
        }
        assert!((robot.state(0).tcp.position_m[0] - start.position_m[0] - 0.01).abs() < 1e-9);
    }

    #[test]
    fn closing_on_the_stamp_picks_it_up_and_opening_puts_it_down() {
        let cfg = RobotConfig::default();
        let stamp = StampConfig::default();
        let mut robot = Robot::with_stamp(&cfg, &stamp);
        let home = robot.state(0).tcp;
        let go = |robot: &mut Robot, pos: [f64; 3], action: GripperAction, width: f64| {
            robot.set_target(pose_to_isometry(&Pose {
                position_m: pos,
                ..home
            }));
            match action {
                GripperAction::Open => robot.set_finger_target(width),
                GripperAction::Close => robot.set_finger_target(0.0),
                GripperAction::Keep => {}
            }
            for _ in 0..1000 {
                robot.step(0.001);
            }
        };
        // Closing away from the stamp grasps nothing.
        go(&mut robot, [0.4, 0.0, 0.2], GripperAction::Close, 0.0);
        assert_eq!(robot.holding, Holding::Nothing);
        go(&mut robot, [0.4, 0.0, 0.2], GripperAction::Open, 0.08);
        // At the holder: picked up, the fingers stop on the handle.
        go(&mut robot, [0.3, -0.2, 0.06], GripperAction::Close, 0.0);
        assert_eq!(robot.state(0).holding, Holding::Stamp);
        assert!((robot.state(0).gripper_width_m - robot.stamp_handle).abs() < 1e-9);
        // Carried: its apex 45 mm along the TCP's z (pointing down at home: 180° roll).
        go(&mut robot, [0.45, 0.0, 0.1], GripperAction::Keep, 0.0);
        let apex = robot.stamp_apex().unwrap();
        assert!(
            (apex - Vector3::new(0.45, 0.0, 0.055)).norm() < 1e-6,
            "{apex:?}"
        );
        // Opened above the jig: put down there.
        go(&mut robot, [0.45, 0.0, 0.1], GripperAction::Open, 0.08);
        assert_eq!(robot.holding, Holding::Nothing);
        assert!(robot.stamp_apex().is_none());
        assert!((robot.stamp_rest - Vector3::new(0.45, 0.0, 0.1)).norm() < 1e-6);
    }
}
