//! # softjig-ur: the wire protocols of a Universal Robots cell
//!
//! What softjig's robot bridge speaks to a UR arm and a Robotiq gripper, and what the digital
//! twin serves on loopback so that the sim exercises the same protocol paths as the cell:
//!
//! * [`rtde`]: RTDE protocol v2 (port 30004): the controller's state at up to 500 Hz, and its
//!   input registers.
//! * [`dashboard`]: the dashboard server (port 29999): operator actions (power on, brake
//!   release, unlock a protective stop, close a popup) and status questions, one text line each.
//! * [`robotiq`]: the Robotiq URCap's gripper socket (port 63352): `SET`/`GET` of the
//!   activation, goal, position, speed, force, object detection and faults.
//!
//! * [`program`]: softjig's control program on the controller and the registers it shares
//!   with the bridge (the target, a sequence counter its watchdog follows).
//!
//! Every malformed input is an error that names what was wrong; nothing here panics on input.

pub mod dashboard;
pub mod program;
pub mod robotiq;
pub mod rtde;
