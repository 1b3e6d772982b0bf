//! Zero-copy message types.
//!
//! Rules for everything in here, so that a sample can live in shared memory and be read by another
//! process without a copy or a parse:
//! * `#[repr(C)]`, `ZeroCopySend` and [`WireLayout`](crate::wire::WireLayout) (what a bag's
//!   schema says of it); plain arrays, no `Vec`, `String`, `Box`, or references.
//! * SI units on the wire (m, rad, s, kg, Pa; time in `CLOCK_MONOTONIC` ns), and each field's
//!   doc says which. Field names carry the unit where it is not obvious (`_m`, `_pa`, `_ns`).
//! * Every pose says in which [`FrameId`] it is expressed.
//! * Text (reasons, part ids) is a bounded [`Text`], truncated at a character boundary.

mod cloud;
mod common;
mod grade;
mod heartbeat;
mod motion;
mod plan;
mod robot;
mod supervisor;
mod vacuum;

pub use cloud::*;
pub use common::*;
pub use grade::*;
pub use heartbeat::*;
pub use motion::*;
pub use plan::*;
pub use robot::*;
pub use supervisor::*;
pub use vacuum::*;
