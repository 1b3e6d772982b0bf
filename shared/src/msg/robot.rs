//! The robot interface: setpoints from the trajectory generator, state from the robot (or twin).

use super::{GripperCommand, Pose};
use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// One control-cycle setpoint for the robot (1 kHz by default).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct RobotSetpoint {
    /// Counts cycles from trajgen's start.
    pub seq: u64,
    /// Cycle time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// The TCP pose to track, in the world frame.
    pub tcp: Pose,
    /// TCP twist: linear m/s (x, y, z), then angular rad/s (about x, y, z), world frame.
    pub velocity: [f64; 6],
    /// TCP acceleration: m/s² then rad/s², world frame.
    pub acceleration: [f64; 6],
    /// The gripper command.
    pub gripper: GripperCommand,
}

/// What the gripper holds, as the robot (or the twin) knows it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum Holding {
    /// Nothing between the fingers.
    Nothing,
    /// The triangular-pyramid stamp.
    Stamp,
    /// The part.
    Part,
}

/// The robot's measured state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct RobotState {
    /// Measurement time, `CLOCK_MONOTONIC` ns.
    pub stamp_ns: u64,
    /// The measured TCP pose, in the world frame.
    pub tcp: Pose,
    /// Measured finger opening, m.
    pub gripper_width_m: f64,
    /// What the gripper holds.
    pub holding: Holding,
}
