//! Offline planning for the CLI (`trajgen plan`): the same Ruckig model as the online loop, on
//! raw six-DoF states (x, y, z in m; rx, ry, rz as a rotation vector in rad), sampled at a fixed
//! period for inspection.

use crate::limits::{DOF, Limits, Vec6};
use rsruckig::prelude::*;
use serde::{Deserialize, Serialize};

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

/// Plans from `from` to `to` within `limits`, synchronised across the DoF (time-optimal for the
/// slowest DoF), and samples it every `dt` s (at most [`MAX_SAMPLES`]).
pub fn plan(from: &State, to: &State, limits: &Limits, dt: f64) -> Result<Profile, String> {
    from.validate("--from")?;
    to.validate("--to")?;
    limits.validate()?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(format!("--dt {dt}: must be above 0"));
    }
    let mut input = InputParameter::<DOF>::new(None);
    for i in 0..DOF {
        input.current_position[i] = from.position[i];
        input.current_velocity[i] = from.velocity[i];
        input.current_acceleration[i] = from.acceleration[i];
        input.target_position[i] = to.position[i];
        input.target_velocity[i] = to.velocity[i];
        input.target_acceleration[i] = to.acceleration[i];
        input.max_velocity[i] = limits.max_velocity[i];
        input.max_acceleration[i] = limits.max_acceleration[i];
        input.max_jerk[i] = limits.max_jerk[i];
    }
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
        samples.push(Sample {
            t,
            position: get(&p),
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
