//! # xtask: the project's automation, as a library the tests drive too
//!
//! * [`launch`]: runs a topology file's processes (start order, readiness by first heartbeat,
//!   restart policy, critical processes, teardown, iceoryx2 cleanup).
//! * [`bench`]: the benchmarks' figures against their targets, and `docs/benchmarks.md`.
//! * [`inspect`]: a read-only look into a running instance (`cargo xtask nodes`, `topics
//!   list|echo|hz`).
//! * [`install`]: the topology as systemd units on the cell PC (install, uninstall).
//! * [`paths`]: where the workspace, the target folder and the binaries are.
//! * [`ports`]: loopback ports for peers we start, outside the kernel's ephemeral range.
//! * [`realsense`]: librealsense from PyPI and recordings of depth frames, without a camera.
//! * [`soak`]: the sim under load and with a peer frozen for a moment (`cargo xtask soak`).
//!
//! xtask stays light to build: it links the contract crate (for the heartbeat topic and the
//! iceoryx2 cleanup) but none of the services' heavy dependencies.

pub mod bench;
pub mod inspect;
pub mod install;
pub mod launch;
pub mod paths;
pub mod ports;
pub mod realsense;
pub mod rerun_peer;
pub mod soak;
pub mod testrun;
