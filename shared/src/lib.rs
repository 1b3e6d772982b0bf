//! # softjig-shared: the cell's contract
//!
//! Every softjig process links this crate, and only this crate defines what crosses a process
//! boundary:
//!
//! * [`msg`]: the zero-copy message types (`#[repr(C)]`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend),
//!   plain arrays, no heap). SI units on the wire: m, rad, s, kg, Pa. Every pose names its frame.
//! * [`topics`]: the one table of iceoryx2 services: name, payload, producer, consumers and QoS.
//!   Processes open topics only through it, so no service name or payload type is spelled twice.
//! * [`ipc`]: nodes, per-topology isolation, publishers paired with notifiers, subscribers paired
//!   with listeners (waited on with a `WaitSet`), and dead-node cleanup.
//! * [`config`]: the TOML schema of the cell, the part catalog and the topologies, with defaults,
//!   units in every field name, and errors that name the file, the field and the value.
//! * [`service`]: the lifecycle every service binary shares (`configure`, `run`, `shutdown`):
//!   common flags, logging, heartbeat, status replies, SIGINT/SIGTERM.
//! * [`convert`]: the one place where wire types meet nalgebra.
//! * [`plan_file`]: the plan as `planner plan --json` writes it, read back by the twin's campaign.
//! * [`realtime`]: scheduling policy, CPU affinity, memory locking for real-time threads.
//! * [`telemetry`]: the rerun stream of a process (with the `rerun` feature), entity paths.
//! * [`wire`]: each message type's wire layout (fields, units, offsets): a bag's schemas.
//! * [`bag`]: the bag recorder's settings (which clouds it keeps).
//! * [`bench`]: the benchmark binaries' arguments (`--json FILE`).

pub mod bag;
pub mod bench;
pub mod config;
pub mod convert;
pub mod ipc;
pub mod msg;
pub mod plan_file;
pub mod progress;
pub mod realtime;
pub mod rng;
pub mod runlog;
pub mod service;
pub mod telemetry;
pub mod time;
pub mod topics;
pub mod wire;

pub use msg::*;
