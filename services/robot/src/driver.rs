//! The seam between the bridge and a vendor's arm. The bridge needs a sample per controller
//! cycle and takes one target per cycle; how they travel (RTDE for UR) is the driver's.

use crate::safety::StopCause;

/// What the controller reported in one cycle. Poses in the robot's base frame: x, y, z (m) and
/// an axis-angle rotation vector (rad), as UR reports them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmSample {
    /// The controller's clock, s.
    pub controller_time_s: f64,
    /// The measured TCP pose.
    pub tcp_pose: [f64; 6],
    /// The measured TCP speed, m/s and rad/s.
    pub tcp_speed: [f64; 6],
    /// The joint positions, rad.
    pub q: [f64; 6],
    /// `robot_mode`.
    pub robot_mode: i32,
    /// `safety_mode`.
    pub safety_mode: i32,
    /// `safety_status_bits`.
    pub safety_bits: u32,
    /// `runtime_state`.
    pub runtime_state: u32,
    /// `robot_status_bits`.
    pub robot_bits: u32,
    /// The control program's state register (`softjig_ur::program::ProgramState` code).
    pub program_state: i32,
}

/// A driver that failed: the connection, the protocol, or the controller refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DriverError(pub String);

/// An arm the bridge can drive.
pub trait RobotDriver {
    /// Waits for the controller's next cycle and returns what it measured. An error (the
    /// connection lost, the controller silent for the configured periods) ends the run.
    fn next_sample(&mut self) -> Result<ArmSample, DriverError>;

    /// Sends the target for the next cycle, base frame, and advances the program's watchdog
    /// counter. Called once per sample; not calling it lets the program stop the arm.
    fn send_target(&mut self, tcp_pose: &[f64; 6]) -> Result<(), DriverError>;

    /// Asks the program to stop the arm (`stopl`) and end.
    fn stop(&mut self) -> Result<(), DriverError>;

    /// Why this sample must stop the cell, if it must ([`crate::safety::classify`] for UR).
    fn stop_cause(&self, sample: &ArmSample) -> Option<StopCause>;
}
