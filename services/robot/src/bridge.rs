//! One controller cycle of the bridge, without IPC: the newest setpoint becomes the base-frame
//! target, the sample becomes the cell's [`RobotState`], a stop cause becomes an E-stop once.
//! The process ([`crate`]'s `main`) feeds it from iceoryx2 and the driver.

use crate::driver::ArmSample;
use crate::frames::BaseFrame;
use crate::safety::StopCause;
use softjig_shared::{GripperAction, GripperCommand, Holding, RobotSetpoint, RobotState};
use std::sync::atomic::{AtomicU64, Ordering};

/// What the bridge does this cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The cell's robot state from this sample.
    pub state: RobotState,
    /// The target to send (`None` once stopped: the program is told to stop instead).
    pub target: Option<[f64; 6]>,
    /// A stop that happened this cycle (reported once).
    pub stopped: Option<StopCause>,
}

/// The bridge's cycle state.
#[derive(Debug, Clone)]
pub struct Bridge {
    frame: BaseFrame,
    target: Option<[f64; 6]>,
    stopped: Option<StopCause>,
}

impl Bridge {
    /// A bridge for a base at `frame`.
    pub fn new(frame: BaseFrame) -> Self {
        Self {
            frame,
            target: None,
            stopped: None,
        }
    }

    /// trajgen's newest setpoint: the next cycle's target.
    pub fn on_setpoint(&mut self, sp: &RobotSetpoint) {
        if sp.tcp.is_valid() {
            self.target = Some(self.frame.to_base(&sp.tcp));
        }
    }

    /// Why the bridge stopped, once it has.
    pub fn stopped(&self) -> Option<&StopCause> {
        self.stopped.as_ref()
    }

    /// One cycle: `sample` measured at `now_ns`, `cause` the driver's verdict on it, `fingers`
    /// the gripper's last state. Until a setpoint arrives the target is the measured pose
    /// (the arm holds still and the program's watchdog sees the bridge alive).
    pub fn step(
        &mut self,
        sample: &ArmSample,
        cause: Option<StopCause>,
        fingers: FingerState,
        now_ns: u64,
    ) -> Step {
        let state = RobotState {
            stamp_ns: now_ns,
            tcp: self.frame.to_world(&sample.tcp_pose),
            gripper_width_m: fingers.width_m,
            holding: fingers.holding,
        };
        let mut stopped = None;
        if self.stopped.is_none()
            && let Some(c) = cause
        {
            self.stopped = Some(c.clone());
            stopped = Some(c);
        }
        let target = if self.stopped.is_some() {
            None
        } else {
            Some(*self.target.get_or_insert(sample.tcp_pose))
        };
        Step {
            state,
            target,
            stopped,
        }
    }

    /// The bridge lost its controller: a stop, once.
    pub fn lost(&mut self, why: &str) -> Option<StopCause> {
        if self.stopped.is_some() {
            return None;
        }
        let c = StopCause::ConnectionLost(why.to_string());
        self.stopped = Some(c.clone());
        Some(c)
    }
}

/// The gripper as the RTDE loop sees it: the opening and what the fingers hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerState {
    /// Measured opening, m.
    pub width_m: f64,
    /// What the fingers hold.
    pub holding: Holding,
}

/// One word shared between the RTDE loop and the gripper thread, without a lock: the newest
/// gripper command one way, the newest finger state the other (an f32 and a small code in one
/// `AtomicU64`, so a reader never sees half of an update).
#[derive(Debug, Default)]
pub struct Mailbox(AtomicU64);

impl Mailbox {
    fn put(&self, code: u32, value: f64) {
        let word = (u64::from(code) << 32) | u64::from((value as f32).to_bits());
        self.0.store(word | (1 << 63), Ordering::Release);
    }

    fn get(&self) -> Option<(u32, f64)> {
        let w = self.0.load(Ordering::Acquire);
        (w >> 63 == 1).then(|| {
            (
                ((w >> 32) as u32) & 0x7fff_ffff,
                f64::from(f32::from_bits(w as u32)),
            )
        })
    }

    /// Posts a gripper command.
    pub fn put_command(&self, cmd: &GripperCommand) {
        let action = match cmd.action {
            GripperAction::Keep => 0,
            GripperAction::Open => 1,
            GripperAction::Close => 2,
        };
        self.put(action | (holding_code(cmd.grasp) << 2), cmd.width_m);
    }

    /// The newest gripper command.
    pub fn command(&self) -> Option<GripperCommand> {
        self.get().map(|(code, width_m)| GripperCommand {
            action: match code & 3 {
                1 => GripperAction::Open,
                2 => GripperAction::Close,
                _ => GripperAction::Keep,
            },
            width_m,
            grasp: holding_from(code >> 2),
        })
    }

    /// Posts the fingers' state.
    pub fn put_fingers(&self, f: FingerState) {
        self.put(holding_code(f.holding), f.width_m);
    }

    /// The newest finger state.
    pub fn fingers(&self) -> Option<FingerState> {
        self.get().map(|(code, width_m)| FingerState {
            width_m,
            holding: holding_from(code),
        })
    }
}

fn holding_code(h: Holding) -> u32 {
    match h {
        Holding::Nothing => 0,
        Holding::Stamp => 1,
        Holding::Part => 2,
    }
}

fn holding_from(code: u32) -> Holding {
    match code & 3 {
        1 => Holding::Stamp,
        2 => Holding::Part,
        _ => Holding::Nothing,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::config::RobotConfig;
    use softjig_shared::{FrameId, Pose};

    fn sample(x: f64) -> ArmSample {
        ArmSample {
            tcp_pose: [x, 0.0, 0.3, std::f64::consts::PI, 0.0, 0.0],
            ..Default::default()
        }
    }

    fn fingers() -> FingerState {
        FingerState {
            width_m: 0.05,
            holding: Holding::Nothing,
        }
    }

    #[test]
    fn it_holds_the_measured_pose_until_a_setpoint_then_follows_it() {
        let mut b = Bridge::new(BaseFrame::from_config(&RobotConfig::default()));
        let s = b.step(&sample(0.4), None, fingers(), 1);
        assert_eq!(s.target, Some(sample(0.4).tcp_pose));
        assert!((s.state.tcp.position_m[0] - 0.4).abs() < 1e-12);
        let mut tcp = Pose::identity(FrameId::World);
        tcp.position_m = [0.5, 0.1, 0.2];
        b.on_setpoint(&RobotSetpoint {
            seq: 1,
            stamp_ns: 0,
            tcp,
            velocity: [0.0; 6],
            acceleration: [0.0; 6],
            gripper: GripperCommand::KEEP,
        });
        let s = b.step(&sample(0.41), None, fingers(), 2);
        assert_eq!(s.target.map(|t| [t[0], t[1], t[2]]), Some([0.5, 0.1, 0.2]));
    }

    #[test]
    fn a_stop_is_reported_once_and_ends_the_targets() {
        let mut b = Bridge::new(BaseFrame::from_config(&RobotConfig::default()));
        let s = b.step(&sample(0.4), Some(StopCause::ProtectiveStop), fingers(), 1);
        assert_eq!(s.stopped, Some(StopCause::ProtectiveStop));
        assert_eq!(s.target, None);
        let s = b.step(&sample(0.4), Some(StopCause::ProtectiveStop), fingers(), 2);
        assert_eq!(s.stopped, None, "once");
        assert_eq!(s.target, None, "nothing restarts motion by itself");
        assert_eq!(b.lost("gone"), None, "already stopped");
    }

    #[test]
    fn the_mailbox_carries_commands_and_finger_states_whole() {
        let m = Mailbox::default();
        assert_eq!(m.command(), None);
        m.put_command(&GripperCommand::open(0.06));
        let c = m.command().unwrap();
        assert_eq!(c.action, GripperAction::Open);
        assert!((c.width_m - 0.06).abs() < 1e-7);
        m.put_command(&GripperCommand::close(Holding::Stamp));
        assert_eq!(m.command(), Some(GripperCommand::close(Holding::Stamp)));
        let f = Mailbox::default();
        f.put_fingers(FingerState {
            width_m: 0.02,
            holding: Holding::Stamp,
        });
        assert_eq!(f.fingers().unwrap().holding, Holding::Stamp);
    }
}
