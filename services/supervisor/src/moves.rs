//! The regrasp moves as waypoint sequences, in the paper's order: for the stamp — approach,
//! press to depth along C_f, hold while the jig jams, retract; for the part — transfer,
//! pre-drop, release at the drop height. The supervisor sends them one command at a time and
//! waits for `Done` (and, for `Hold`, for the jig to jam).
//!
//! Conventions: C_f's z axis is the stamp's axis, pointing out of the cavity (for the default
//! cube corner, straight up); the press moves the stamp's apex along −z of C_f onto C_f's origin.
//! `tcp_to_tool` is where the held tool's reference point (the stamp's apex, or the part's
//! frame) sits in the TCP frame, so the TCP targets are `tool target · tcp_to_tool⁻¹`.

use nalgebra::{Isometry3, Translation3, Vector3};
use softjig_shared::{GripperCommand, Segment};

/// One waypoint of a sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// The regrasp move it belongs to.
    pub segment: Segment,
    /// The TCP target, world frame.
    pub tcp: Isometry3<f64>,
    /// The gripper command applied on arrival.
    pub gripper: GripperCommand,
    /// Scale of the velocity limits for this move, in (0, 1].
    pub velocity_scale: f64,
}

const KEEP: GripperCommand = GripperCommand::KEEP;

/// Speeds of the stamping and dropping moves, as fractions of the configured limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveSpeeds {
    /// Free moves (approach, retract, transfer).
    pub free: f64,
    /// The press into the membrane and the final descent to the release pose.
    pub contact: f64,
}

impl Default for MoveSpeeds {
    fn default() -> Self {
        Self {
            free: 1.0,
            contact: 0.1,
        }
    }
}

/// Approach, press, hold, retract for stamping a cavity whose apex frame C_f (at depth D below
/// the membrane) is `cavity_frame` in the world frame; the stamp's apex starts `clearance_m`
/// above the membrane surface, i.e. `depth_m + clearance_m` above C_f along its axis.
pub fn stamp_sequence(
    cavity_frame: &Isometry3<f64>,
    tcp_to_apex: &Isometry3<f64>,
    depth_m: f64,
    clearance_m: f64,
    speeds: MoveSpeeds,
) -> [Waypoint; 4] {
    let up = cavity_frame.rotation * Vector3::z();
    let above = Translation3::from(up * (depth_m + clearance_m)) * cavity_frame;
    let tcp_above = above * tcp_to_apex.inverse();
    let tcp_at_depth = cavity_frame * tcp_to_apex.inverse();
    let wp = |segment, tcp, velocity_scale| Waypoint {
        segment,
        tcp,
        gripper: KEEP,
        velocity_scale,
    };
    [
        wp(Segment::Approach, tcp_above, speeds.free),
        wp(Segment::Press, tcp_at_depth, speeds.contact),
        wp(Segment::Hold, tcp_at_depth, speeds.contact),
        wp(Segment::Retract, tcp_above, speeds.contact),
    ]
}

/// Transfer, pre-drop, release for dropping the held part from the DDP (`ddp`: the part's pose
/// at the drop height, world frame). The transfer ends `clearance_m` above the DDP; the release
/// opens the gripper to `open_width_m` at the DDP.
pub fn drop_sequence(
    ddp: &Isometry3<f64>,
    tcp_to_part: &Isometry3<f64>,
    clearance_m: f64,
    open_width_m: f64,
    speeds: MoveSpeeds,
) -> [Waypoint; 3] {
    let tcp_at_ddp = ddp * tcp_to_part.inverse();
    let above = Translation3::new(0.0, 0.0, clearance_m) * tcp_at_ddp;
    [
        Waypoint {
            segment: Segment::Transfer,
            tcp: above,
            gripper: KEEP,
            velocity_scale: speeds.free,
        },
        Waypoint {
            segment: Segment::PreDrop,
            tcp: tcp_at_ddp,
            gripper: KEEP,
            velocity_scale: speeds.contact,
        },
        Waypoint {
            segment: Segment::Release,
            tcp: tcp_at_ddp,
            gripper: GripperCommand::open(open_width_m),
            velocity_scale: speeds.contact,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use softjig_shared::GripperAction;

    #[test]
    fn the_press_ends_with_the_apex_at_c_f_and_the_drop_releases_at_the_ddp() {
        // A C_f tilted 20° about x, 0.45 m ahead; the apex 0.12 m below the TCP.
        let cf = Isometry3::from_parts(
            Vector3::new(0.45, 0.0, 0.02).into(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians()),
        );
        let tcp_to_apex = Isometry3::from_parts(
            Vector3::new(0.0, 0.0, 0.12).into(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let seq = stamp_sequence(&cf, &tcp_to_apex, 0.02, 0.03, MoveSpeeds::default());
        assert_eq!(
            seq.map(|w| w.segment),
            [
                Segment::Approach,
                Segment::Press,
                Segment::Hold,
                Segment::Retract
            ]
        );
        // At the press target the apex is exactly at C_f ...
        let apex = seq[1].tcp * tcp_to_apex;
        assert!((apex.translation.vector - cf.translation.vector).norm() < 1e-12);
        assert!(apex.rotation.angle_to(&cf.rotation) < 1e-12);
        // ... and the approach is depth + clearance above it along C_f's axis, same orientation.
        let axis = cf.rotation * Vector3::z();
        let lift = seq[0].tcp.translation.vector - seq[1].tcp.translation.vector;
        assert!((lift - axis * 0.05).norm() < 1e-12);
        assert!(seq[0].tcp.rotation.angle_to(&seq[1].tcp.rotation) < 1e-12);
        assert_eq!(seq[3].tcp, seq[0].tcp);
        assert_eq!(seq[1].velocity_scale, MoveSpeeds::default().contact);

        let ddp = Isometry3::translation(0.45, 0.0, 0.06);
        let grasp = Isometry3::translation(0.0, 0.0, 0.01);
        let drop = drop_sequence(&ddp, &grasp, 0.05, 0.06, MoveSpeeds::default());
        assert_eq!(
            drop.map(|w| w.segment),
            [Segment::Transfer, Segment::PreDrop, Segment::Release]
        );
        assert!(((drop[2].tcp * grasp).translation.vector - ddp.translation.vector).norm() < 1e-12);
        assert_eq!(drop[2].gripper.action, GripperAction::Open);
        assert_eq!(drop[2].gripper.width_m, 0.06);
        assert!((drop[0].tcp.translation.z - drop[1].tcp.translation.z - 0.05).abs() < 1e-12);
    }
}
