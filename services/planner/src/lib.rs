//! # planner
//!
//! The placement planner (the paper's Section III): for a part, the stamping depth D*, the
//! cavity frame C_f, the stable placement pose (SPP), the deterministic dropping pose (DDP) and
//! the regrasp.
//!
//! The pipeline, one module per step: [`part`] builds the part (the ten parametric models of
//! the paper's Table I, or a user mesh repaired by [`mesh`]); [`jig`] models the membrane and
//! the filleted stamp (and documents our reading of the paper's C_f); [`seat`] finds candidate
//! poses seated at their lowest COM and their contacts; [`stability`] is the two-stage test
//! (wrench space by a conic program, margin, support-polygon fallback); [`grasp`] samples
//! antipodal grasps and checks them with parry3d; [`plan`] scans the depths and picks D*,
//! checking the candidates by simulated drops ([`drop`](mod@drop), the model the twin drops parts with).
//! [`service`] answers plan requests over iceoryx2; [`cli`] is `planner plan|stability`.

pub mod cli;
pub mod drop;
pub mod grasp;
pub mod jig;
pub mod mesh;
pub mod part;
pub mod plan;
pub mod seat;
pub mod service;
pub mod stability;
pub mod telemetry;

use softjig_shared::ServiceId;

/// This process.
pub const SERVICE: ServiceId = ServiceId::Planner;
