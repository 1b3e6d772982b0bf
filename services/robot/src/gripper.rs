//! A Robotiq 2F gripper over the URCap's socket: the opening softjig commands ↔ `POS`, and what
//! the fingers hold from `OBJ`.
//!
//! The opening is taken as linear in `POS` (0 = `gripper.stroke_mm` open, 255 = closed),
//! Robotiq's nominal mapping; a gripper whose fingertips differ is calibrated by the stroke.
//! A gripper tells only that its fingers stopped on an object, not which: what it holds is what
//! the last close was for ([`GripperCommand::grasp`]).

use softjig_shared::config::RobotConfig;
use softjig_shared::{GripperAction, GripperCommand, Holding};
use softjig_ur::robotiq::{Status, Var};

/// The mapping of one gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fingers {
    /// Opening at `POS 0`, m.
    pub stroke_m: f64,
    /// `SPE`.
    pub speed: u8,
    /// `FOR`.
    pub force: u8,
}

impl Fingers {
    /// From `[robot]` and the stroke (`gripper.stroke_mm`).
    pub fn from_config(cfg: &RobotConfig, stroke_mm: f64) -> Self {
        Self {
            stroke_m: stroke_mm * 1e-3,
            speed: cfg.gripper_speed,
            force: cfg.gripper_force,
        }
    }

    /// `POS` for an opening (clamped to the stroke).
    pub fn position_for(&self, width_m: f64) -> u8 {
        let open = (width_m / self.stroke_m).clamp(0.0, 1.0);
        ((1.0 - open) * 255.0).round() as u8
    }

    /// The opening at `POS`, m.
    pub fn width_at(&self, position: u8) -> f64 {
        self.stroke_m * (1.0 - f64::from(position) / 255.0)
    }

    /// The `SET` a command asks for (`None` for `Keep`): goal, speed, force, go.
    pub fn set_for(&self, cmd: &GripperCommand) -> Option<[(Var, u8); 4]> {
        let pos = match cmd.action {
            GripperAction::Keep => return None,
            GripperAction::Open => self.position_for(cmd.width_m),
            GripperAction::Close => 255,
        };
        Some([
            (Var::Pos, pos),
            (Var::Spe, self.speed),
            (Var::For, self.force),
            (Var::Gto, 1),
        ])
    }

    /// What the fingers hold: stopped on an object, what the last close was for (`grasp`; a
    /// close that named nothing: the part); else nothing.
    pub fn holding(s: &Status, grasp: Holding) -> Holding {
        match (s.holds_object(), grasp) {
            (false, _) => Holding::Nothing,
            (true, Holding::Nothing) => Holding::Part,
            (true, what) => what,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fingers() -> Fingers {
        Fingers {
            stroke_m: 0.085,
            speed: 255,
            force: 100,
        }
    }

    #[test]
    fn openings_map_to_positions_and_back_within_one_count() {
        let f = fingers();
        assert_eq!(f.position_for(0.085), 0);
        assert_eq!(f.position_for(0.2), 0, "clamped");
        assert_eq!(f.position_for(0.0), 255);
        let w = 0.04;
        assert!((f.width_at(f.position_for(w)) - w).abs() <= 0.085 / 255.0);
        let close = GripperCommand::close(Holding::Stamp);
        assert_eq!(f.set_for(&close).map(|s| s[0]), Some((Var::Pos, 255)));
        assert_eq!(f.set_for(&GripperCommand::KEEP), None);
        assert_eq!(
            f.set_for(&GripperCommand::open(0.085)).map(|s| s[0]),
            Some((Var::Pos, 0))
        );
    }

    #[test]
    fn an_object_is_what_the_close_was_for_and_no_object_nothing() {
        let status = |position, object| Status {
            activation: 3,
            position,
            object,
            fault: 0,
        };
        assert_eq!(
            Fingers::holding(&status(195, 2), Holding::Stamp),
            Holding::Stamp
        );
        assert_eq!(
            Fingers::holding(&status(160, 2), Holding::Part),
            Holding::Part
        );
        assert_eq!(
            Fingers::holding(&status(160, 1), Holding::Nothing),
            Holding::Part
        );
        assert_eq!(
            Fingers::holding(&status(255, 3), Holding::Stamp),
            Holding::Nothing,
            "closed on nothing"
        );
        assert_eq!(
            Fingers::holding(&status(0, 0), Holding::Part),
            Holding::Nothing,
            "moving"
        );
    }
}
