//! Offline planning for the CLI (`trajgen plan`): the same Ruckig model as the online loop, on
//! six-DoF states (x, y, z in m; rx, ry, rz as a rotation vector in rad, world frame), sampled
//! at a fixed period for inspection.
//!
//! As the service does ([`crate::motion`]): a target outside the `[motion]` workspace box is
//! refused, the path stays inside it, and the rotation takes the short way — the rotational DoF
//! run from 0 to `Log(R_from⁻¹ · R_to)` (at most π), and a sample's orientation is the rotation
//! vector of `R_from · Exp(r(t))`. Rotational velocities and accelerations are those of `r`
//! (the body rates on a phase-synchronised path).

use crate::limits::{DOF, Limits, Vec6, Workspace};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rsruckig::prelude::*;
use serde::{Deserialize, Serialize};
use softjig_shared::plan_file::{PoseMm, not_unit};

/// A six-DoF kinematic state. Omitted velocity or acceleration is zero.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Position: x, y, z (m), rx, ry, rz (rad).
    pub position: Vec6,
    /// Velocity (m/s, rad/s).
    #[serde(default)]
    pub velocity: Vec6,
    /// Acceleration (m/s², rad/s²).
    #[serde(default)]
    pub acceleration: Vec6,
}

impl State {
    /// At rest at `pose` (mm, wxyz quaternion) of a frame placed by `frame_in_world` (m).
    pub fn at_pose(pose: &PoseMm, frame_in_world: &Isometry3<f64>) -> Result<Self, String> {
        if let Some(norm) = not_unit(&pose.quat_wxyz) {
            return Err(format!(
                "quat_wxyz {:?}: not a unit quaternion (norm {norm})",
                pose.quat_wxyz
            ));
        }
        let world = frame_in_world * pose.to_iso();
        let (t, r) = (world.translation.vector, world.rotation.scaled_axis());
        Ok(Self {
            position: [t.x, t.y, t.z, r.x, r.y, r.z],
            velocity: [0.0; 6],
            acceleration: [0.0; 6],
        })
    }

    /// Fails on a non-finite value, naming `what` (`--from`, `--to`), the field and the DoF.
    pub fn validate(&self, what: &str) -> Result<(), String> {
        for (name, v) in [
            ("position", &self.position),
            ("velocity", &self.velocity),
            ("acceleration", &self.acceleration),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(format!("{what}: {name}[{i}] = {}: must be finite", v[i]));
            }
        }
        Ok(())
    }
}

/// One sample of a planned profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// Time from the start, s.
    pub t: f64,
    /// Position.
    pub position: Vec6,
    /// Velocity.
    pub velocity: Vec6,
    /// Acceleration.
    pub acceleration: Vec6,
}

/// A planned profile: its duration and its samples (the last one at `duration_s`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    /// The time-optimal duration, s.
    pub duration_s: f64,
    /// Samples every `dt`, plus the final state.
    pub samples: Vec<Sample>,
}

/// Samples an offline plan may have (about 40 MB of JSON): a `--dt` that asks for more is an
/// error, not an allocation of gigabytes.
pub const MAX_SAMPLES: usize = 100_000;

fn rotation(v: &Vec6) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5]))
}

/// Plans from `from` to `to` within `limits` and `workspace`, synchronised across the DoF
/// (time-optimal for the slowest DoF), and samples it every `dt` s (at most [`MAX_SAMPLES`]).
pub fn plan(
    from: &State,
    to: &State,
    limits: &Limits,
    workspace: &Workspace,
    dt: f64,
) -> Result<Profile, String> {
    from.validate("--from")?;
    to.validate("--to")?;
    limits.validate()?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(format!("--dt {dt}: must be above 0"));
    }
    let target = [to.position[0], to.position[1], to.position[2]];
    if let Some((axis, value, min, max)) = workspace.violation(&target) {
        return Err(format!(
            "--to: {} = {value:.4} m is outside the workspace [{min:.4}, {max:.4}] m ([motion] \
             workspace_min_mm / workspace_max_mm)",
            ["x", "y", "z"][axis]
        ));
    }
    let reference = rotation(&from.position);
    let short = (reference.inverse() * rotation(&to.position)).scaled_axis();
    let mut input = InputParameter::<DOF>::new(None);
    for i in 0..DOF {
        let linear = i < 3;
        input.current_position[i] = if linear { from.position[i] } else { 0.0 };
        input.current_velocity[i] = from.velocity[i];
        input.current_acceleration[i] = from.acceleration[i];
        input.target_position[i] = if linear { to.position[i] } else { short[i - 3] };
        input.target_velocity[i] = to.velocity[i];
        input.target_acceleration[i] = to.acceleration[i];
        input.max_velocity[i] = limits.max_velocity[i];
        input.max_acceleration[i] = limits.max_acceleration[i];
        input.max_jerk[i] = limits.max_jerk[i];
    }
    let (lo, hi) = (workspace.min_m, workspace.max_m);
    let inf = f64::INFINITY;
    input.min_position = Some(DataArrayOrVec::Stack([
        lo[0], lo[1], lo[2], -inf, -inf, -inf,
    ]));
    input.max_position = Some(DataArrayOrVec::Stack([hi[0], hi[1], hi[2], inf, inf, inf]));
    let mut otg = Ruckig::<DOF, ThrowErrorHandler>::new(None, dt);
    let mut trajectory = Trajectory::<DOF>::new(None);
    let result = otg
        .calculate(&input, &mut trajectory)
        .map_err(|e| format!("no trajectory: {e}"))?;
    if result != RuckigResult::Working {
        return Err(format!("no trajectory: {result:?}"));
    }
    let duration_s = trajectory.get_duration();
    // The samples are bounded before anything is allocated for them.
    let steps = (duration_s / dt).floor();
    if steps >= MAX_SAMPLES as f64 {
        return Err(format!(
            "--dt {dt:e} s: the {duration_s:.3} s motion would be {steps:.0} samples, at most {MAX_SAMPLES} (--dt ≥ {:.3e} s)",
            duration_s / MAX_SAMPLES as f64
        ));
    }
    let n = steps as usize;
    let mut samples = Vec::with_capacity(n + 2);
    let mut at = |t: f64| {
        let mut p = DataArrayOrVec::<f64, DOF>::new(None, 0.0);
        let mut v = DataArrayOrVec::<f64, DOF>::new(None, 0.0);
        let mut a = DataArrayOrVec::<f64, DOF>::new(None, 0.0);
        trajectory.at_time(
            t,
            &mut Some(&mut p),
            &mut Some(&mut v),
            &mut Some(&mut a),
            &mut None,
            &mut None,
        );
        let get = |x: &DataArrayOrVec<f64, DOF>| core::array::from_fn(|k| x[k]);
        let mut position: Vec6 = get(&p);
        let r = (reference * rotation(&position)).scaled_axis();
        position[3..].copy_from_slice(r.as_slice());
        samples.push(Sample {
            t,
            position,
            velocity: get(&v),
            acceleration: get(&a),
        });
    };
    for k in 0..=n {
        at(k as f64 * dt);
    }
    if (n as f64 * dt) < duration_s {
        at(duration_s);
    }
    Ok(Profile {
        duration_s,
        samples,
    })
}
