//! The plan as a file: what `planner plan --json` writes (the whole schema is in
//! `docs/planner.md`), and the part of it other tools read back. The twin's drop campaign
//! (`simcell campaign --plans DIR`) drops parts at the plans in `DIR/<part>.json`, so it needs
//! the planner's answers, not the planner's code.
//!
//! Poses are in the jig frame, positions in mm (the units people read), orientations as unit
//! quaternions (w, x, y, z). Numbers are written as the shortest decimal that reads back to the
//! same `f64` and read back exactly, so a plan that went through a file is bit-for-bit the plan.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A pose as a plan file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseMm {
    /// Position, mm.
    pub position_mm: [f64; 3],
    /// Orientation quaternion (w, x, y, z).
    pub quat_wxyz: [f64; 4],
}

/// The norm of the (w, x, y, z) quaternion `q` when it is not a unit one (within 1e-6, or not
/// finite); `None` when it is. One check for every file and flag that carries an orientation.
pub fn not_unit(q: &[f64; 4]) -> Option<f64> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    (!(n.is_finite() && (n - 1.0).abs() <= 1e-6)).then_some(n)
}

impl PoseMm {
    /// From an isometry in metres.
    pub fn from_iso(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector * 1e3;
        let q = iso.rotation.quaternion();
        Self {
            position_mm: [t.x, t.y, t.z],
            quat_wxyz: [q.w, q.i, q.j, q.k],
        }
    }

    /// As an isometry in metres.
    pub fn to_iso(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.quat_wxyz;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.position_mm) * 1e-3),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// What the drop campaign reads of a plan file; the file's other fields are not looked at.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PlanSummary {
    /// The part's catalog id.
    pub part: String,
    /// D*, mm.
    pub d_star_mm: f64,
    /// The stable placement pose of the part frame, jig frame.
    pub spp: PoseMm,
    /// The deterministic dropping pose (the SPP raised by 2·D*), jig frame.
    pub ddp: PoseMm,
    /// Whether the planner expects the plan to work (true in files from before the field).
    #[serde(default = "yes")]
    pub feasible: bool,
    /// Why not, when not.
    #[serde(default)]
    pub reasons: Vec<ReasonSummary>,
    /// The regrasp at D*: the TCP at closing, jig frame (null when no grasp is free).
    #[serde(default)]
    pub regrasp: Option<RegraspSummary>,
}

/// The regrasp as a plan file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct RegraspSummary {
    /// The TCP at closing (z = approach direction), jig frame.
    pub tcp: PoseMm,
    /// The opening before closing, mm.
    pub width_mm: f64,
}

fn yes() -> bool {
    true
}

/// An infeasibility reason as a plan file gives it (`code`, `message`; the rest is not read).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ReasonSummary {
    /// The kind, e.g. `no_landing_seat`.
    pub code: String,
    /// What was found.
    pub message: String,
}

impl PlanSummary {
    /// Reads a plan file; an error names the file and, for a wrong field, its path and value.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let plan: Self = serde_path_to_error::deserialize(de)
            .map_err(|e| format!("{}: field `{}`: {}", path.display(), e.path(), e.inner()))?;
        let finite = plan.d_star_mm.is_finite()
            && [plan.spp, plan.ddp].iter().all(|p| {
                p.position_mm
                    .iter()
                    .chain(&p.quat_wxyz)
                    .all(|v| v.is_finite())
            });
        if !finite || plan.d_star_mm <= 0.0 {
            return Err(format!(
                "{}: d_star_mm = {} and the poses must be finite, D* above 0",
                path.display(),
                plan.d_star_mm
            ));
        }
        for (field, p) in [("spp", &plan.spp), ("ddp", &plan.ddp)] {
            if let Some(n) = not_unit(&p.quat_wxyz) {
                return Err(format!(
                    "{}: field `{field}.quat_wxyz` = {:?}: not a unit quaternion (norm {n})",
                    path.display(),
                    p.quat_wxyz
                ));
            }
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_survives_the_file_bit_for_bit() {
        let iso = Isometry3::from_parts(
            Translation3::new(
                0.0020928008999359466,
                -0.003686247604717526,
                0.04165652938386874,
            ),
            UnitQuaternion::from_euler_angles(0.3, -1.1, 2.9),
        );
        let pose = PoseMm::from_iso(&iso);
        let text = serde_json::to_string(&pose).unwrap();
        let back: PoseMm = serde_json::from_str(&text).unwrap();
        assert_eq!(back, pose);
        assert_eq!(back.to_iso(), pose.to_iso());
    }

    #[test]
    fn a_bad_plan_file_names_the_file_and_the_field() {
        let dir = std::env::temp_dir().join(format!("sj-plan-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("g.json");
        let pose = r#"{"position_mm": [0, 0, 40], "quat_wxyz": [1, 0, 0, 0]}"#;
        for (text, wanted) in [
            (
                format!(r#"{{"part": "g", "d_star_mm": "x", "spp": {pose}, "ddp": {pose}}}"#),
                "d_star_mm",
            ),
            (
                format!(r#"{{"part": "g", "d_star_mm": 12, "ddp": {pose}}}"#),
                "spp",
            ),
            (
                format!(
                    r#"{{"part": "g", "d_star_mm": 12, "spp": {pose}, "ddp": {{"position_mm": [0, 0, 1], "quat_wxyz": [2, 0, 0, 0]}}}}"#
                ),
                "ddp.quat_wxyz",
            ),
            (
                format!(r#"{{"part": "g", "d_star_mm": -1, "spp": {pose}, "ddp": {pose}}}"#),
                "d_star_mm = -1",
            ),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = PlanSummary::load(&path).unwrap_err();
            assert!(e.contains("g.json") && e.contains(wanted), "{e}");
        }
        let good = format!(
            r#"{{"part": "g", "d_star_mm": 12, "spp": {pose}, "ddp": {pose}, "scan": []}}"#
        );
        std::fs::write(&path, good).unwrap();
        assert_eq!(PlanSummary::load(&path).unwrap().d_star_mm, 12.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
