//! # recorder: every topic of a run into an MCAP bag
//!
//! * [`bag`]: the MCAP writer: one channel per topic, its wire layout as the schema, chunks
//!   compressed with lz4 and closed every second (so a killed recorder leaves a readable file);
//!   a write error stops the bag, not the run.
//! * [`clouds`]: which point clouds go in (`--clouds graded|all|off|N`).
//! * [`gaps`]: samples a publisher numbered that the recorder never saw (`missed`).
//! * [`info`]: reading a bag back, also a truncated one: topics, counts, rates, sizes.
//! * [`play`]: replay's logic: what it feeds, in which order, and the diff of the answers.
//! * [`replay`]: the replay process (`recorder play`): feeds the services, compares.
//! * [`to_rerun`]: a bag as a rerun recording, on the live run's entity paths.
//! * [`service`]: the process: subscribes every topic of the table with its own buffers and
//!   hands the samples to a writer thread through a bounded queue, dropping (and counting)
//!   rather than making a publisher wait.

pub mod bag;
pub mod clouds;
pub mod gaps;
pub mod info;
pub mod play;
pub mod replay;
pub mod service;
pub mod to_rerun;
