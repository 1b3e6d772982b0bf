//! # planner
//!
//! The placement planner (the paper's Section III): for a part, the stamping depth D*, the
//! cavity frame C_f, the stable placement pose (SPP), the deterministic dropping pose (DDP) and
//! the regrasp.
//!
//! The pipeline, one module per step, over the cell's physical model (`softjig_model`: the
//! part and its mesh, the membrane and the filleted stamp with our reading of the paper's C_f,
//! the drop physics): [`seat`] finds candidate poses seated at their lowest COM and their
//! contacts; [`stability`] is the two-stage test (wrench space by a conic program, margin,
//! support-polygon fallback); [`grasp`] samples antipodal grasps and checks them with parry3d;
//! [`plan`] scans the depths and picks D*, checking the candidates by simulated drops (the
//! model the twin drops parts with). Both cores share the work: the shallow seats and the
//! choice per depth as [`flow`] hands them out, the drops in the order [`dropcheck`] gives.
//! [`service`] answers plan requests over iceoryx2; [`cli`] is `planner plan|stability`, and
//! [`export`] writes a plan's scene for other tools; [`telemetry`] logs a plan to rerun.

pub mod cli;
pub mod dropcheck;
pub mod export;
pub mod flow;
pub mod grasp;
pub mod pick;
pub mod plan;
pub mod seat;
pub mod service;
pub mod stability;
pub mod telemetry;

use softjig_shared::ServiceId;

/// This process.
pub const SERVICE: ServiceId = ServiceId::Planner;
