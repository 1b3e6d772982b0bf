//! # grader
//!
//! The camera grader: the paper's two measurements (its Section V), online.
//!
//! * [`cloud`]: point clouds and their filters (crop, voxel downsampling, statistical outlier
//!   removal, normals), a KD-tree (kiddo).
//! * [`registration`]: Open3D-style evaluation and point-to-plane ICP, and the pipeline behind
//!   `grader register` (`fitness`, `inlier_rmse`, `transformation` as Open3D defines them).
//! * [`cavity`]: the planned cavity's surface and the cavity grade (three-plane RANSAC global
//!   step, then ICP).
//! * [`placement`]: the placement grade (the part model registered to the scene near the SPP).
//! * [`locate`]: calibration sightings (the held stamp, the undisturbed jig), camera frame.
//! * [`pick`]: a part lying on the pick table in one of its resting poses, found over its
//!   poses and yaw.
//! * [`ply`]: PLY in and out.
//! * [`service`]: the process: grade requests, clouds zero-copy from the camera topic, grades.

pub mod cavity;
pub mod cloud;
pub mod locate;
pub mod pick;
pub mod placement;
pub mod ply;
pub mod registration;
pub mod service;

#[cfg(test)]
mod tests;

use softjig_shared::ServiceId;

/// This process.
pub const SERVICE: ServiceId = ServiceId::Grader;
