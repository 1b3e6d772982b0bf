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
use softjig_shared::{GripperAction, GripperCommand, Segment};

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

const KEEP: GripperCommand = GripperCommand {
    action: GripperAction::Keep,
    width_m: 0.0,
};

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
            gripper: GripperCommand {
                action: GripperAction::Open,
                width_m: open_width_m,
            },
            velocity_scale: speeds.contact,
        },
    ]
}
