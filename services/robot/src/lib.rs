//! # softjig-robot: the robot bridge
//!
//! The process between trajgen and the arm. It streams trajgen's setpoints
//! (`softjig/robot/setpoint`) to the arm's controller and publishes what the arm measured
//! (`softjig/robot/state`), the gripper's state included; every safety stop the controller
//! reports, a stopped control program or a lost connection becomes an event on
//! `softjig/safety/estop` at once. Nothing here restarts motion after a stop: the operator's
//! actions go through the dashboard (`robot dashboard ...`).
//!
//! * [`driver`]: the seam, [`driver::RobotDriver`]: what a vendor's arm must offer (a sample per
//!   controller cycle, a target per cycle). UR is the one implemented ([`ur`]).
//! * [`safety`]: a sample's safety words → the reason to stop, if any.
//! * [`frames`]: the world frame of the cell ↔ the robot's base frame (RTDE's poses).
//! * [`gripper`]: a Robotiq 2F over the URCap's socket: opening ↔ `POS`, what the fingers hold.
//! * [`bridge`]: one controller cycle of the bridge, without IPC (unit-tested here).
//! * [`service`]: the process's threads over iceoryx2; [`stats`]: its cycle timing.
//!
//! **Rate.** The bridge writes one target per RTDE data package, at the controller's rate
//! (`robot.rtde_frequency_hz`: 500 Hz e-Series, 125 Hz CB3), the newest setpoint trajgen
//! published by then; trajgen's 1 kHz stream is decimated, not resampled, because its
//! setpoints lie on a jerk-limited trajectory sampled finer than the controller's cycle, so
//! the newest one is the exact target for the next cycle and `servoj` interpolates in between.

pub mod bridge;
pub mod driver;
pub mod frames;
pub mod gripper;
pub mod safety;
pub mod service;
pub mod stats;
pub mod ur;
