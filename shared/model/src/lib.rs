//! # softjig-model: the cell's physical model
//!
//! What more than one process must agree on about the physical cell, in one crate with no IPC
//! and no telemetry, so that the planner, the grader and the twin share a model without linking
//! each other:
//!
//! * [`mesh`]: triangle meshes — STL/OBJ import, repair, mass properties, the convex hull, and
//!   the one conversion to parry3d's collision shapes.
//! * [`part`]: a part of the catalog built as a closed mesh (the ten parametric models of the
//!   paper's Table I, or a user mesh) with its mass, COM and inertia.
//! * [`resting`]: the poses a part comes to rest in on a flat table, and how often.
//! * [`sampling`]: points on a part's surface defined by its shape, not its triangulation
//!   (what the planner seats and grips on, and the drop model's patches).
//! * [`jig`]: the membrane's dome, the filleted triangular-pyramid stamp, the cavity it leaves,
//!   C_f, and the height fields ([`jig::Grid`]) the jammed surface is tabulated on.
//! * [`drop`](mod@drop): a rigid part falling onto the compliant jammed membrane and settling;
//!   the planner's drop check and the twin's drops run this same model.
//!
//! Units are SI (m, kg, s, rad) throughout; frames are the jig frame J and the part frame.

pub mod drop;
pub mod fingers;
pub mod jig;
pub mod mesh;
pub mod part;
pub mod resting;
pub mod sampling;
