//! `config/cell.toml`: the physical cell (jig, stamp, gripper, camera, motion limits, I/O
//! addresses, timing). Every section and field may be left out and then takes the default
//! documented here; the defaults describe the paper's cell.

mod calibration;
mod camera;
mod grader;
mod gripper;
mod io;
mod jig;
mod motion;
mod planner;
mod robot;
mod stamp;
mod supervisor;
mod timing;
mod twin;

pub use calibration::*;
pub use camera::*;
pub use grader::*;
pub use gripper::*;
pub use io::*;
pub use jig::*;
pub use motion::*;
pub use planner::*;
pub use robot::*;
pub use stamp::*;
pub use supervisor::*;
pub use timing::*;
pub use twin::*;

use super::{Check, ConfigError, load_toml};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Standard atmosphere, kPa: a gauge pressure below −101.325 kPa is impossible.
pub const ATMOSPHERE_KPA: f64 = 101.325;

/// The whole cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CellConfig {
    /// The soft jig.
    pub jig: JigConfig,
    /// The triangular-pyramid stamp.
    pub stamp: StampConfig,
    /// The two-finger gripper.
    pub gripper: GripperConfig,
    /// The depth camera.
    pub camera: CameraConfig,
    /// Cartesian motion limits and the control loop.
    pub motion: MotionConfig,
    /// The I/O module (Modbus TCP) and the pneumatics.
    pub io: IoConfig,
    /// Heartbeats and timeouts.
    pub timing: TimingConfig,
    /// The camera grader.
    pub grader: GraderConfig,
    /// The robot (its model in the twin, and its home pose).
    pub robot: RobotConfig,
    /// The placement planner (the paper's Section III).
    pub planner: PlannerConfig,
    /// The digital twin's models (sim only).
    pub twin: TwinConfig,
    /// The regrasp cycle: stations, speeds, dwell, timeouts and retries.
    pub supervisor: SupervisorConfig,
    /// The cell's calibration: how it is measured, where it is kept, when a run refuses it.
    pub calibration: CalibrationConfig,
    /// The calibration file's contents, when `[calibration] file` exists (not a TOML field:
    /// loaded with the config).
    #[serde(skip)]
    pub calibrated: Option<Calibrated>,
}

impl CellConfig {
    /// Loads and validates `cell.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let mut cfg: CellConfig = load_toml(path)?;
        cfg.validate(path)?;
        cfg.load_calibration(path)?;
        Ok(cfg)
    }

    /// This config with one field changed from a command line: `key` is `section.field`
    /// (`planner.lambda`), `raw` its value as TOML (`0.3`, `true`; a bare word is a string).
    /// Checked as the file's own field would be, with `origin` (the flag) named in the error;
    /// the calibration loaded with the config is kept.
    pub fn with_field(&self, key: &str, raw: &str, origin: &Path) -> Result<Self, ConfigError> {
        let invalid = |reason: String| ConfigError::Invalid {
            file: origin.to_path_buf(),
            field: key.to_string(),
            value: raw.to_string(),
            reason,
        };
        let (section, field) = key
            .split_once('.')
            .ok_or_else(|| invalid("must be section.field, e.g. planner.lambda".into()))?;
        let mut table = toml::Table::try_from(self).map_err(|e| invalid(e.to_string()))?;
        let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.to_string()));
        let Some(toml::Value::Table(into)) = table.get_mut(section) else {
            return Err(invalid(format!(
                "the cell config has no section [{section}]"
            )));
        };
        if !into.contains_key(field) {
            return Err(invalid(format!("is not a field of [{section}]")));
        }
        into.insert(field.to_string(), value);
        let mut cell: CellConfig = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| invalid(e.inner().message().trim().to_string()))?;
        cell.validate(origin)?;
        cell.calibrated = self.calibrated.clone();
        Ok(cell)
    }

    /// Checks every value against its physical meaning; `file` is named in the error.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check::new(file);
        self.jig.validate(&c, self)?;
        self.stamp.validate(&c, self)?;
        self.gripper.validate(&c, self)?;
        self.camera.validate(&c, self)?;
        self.motion.validate(&c, self)?;
        self.io.validate(&c, self)?;
        self.grader.validate(&c, self)?;
        self.planner.validate(&c, self)?;
        self.twin.validate(&c, self)?;
        self.supervisor.validate(&c, self)?;
        self.robot.validate(&c, self)?;
        self.timing.validate(&c, self)?;
        self.calibration.validate(&c, self)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_field_changes_as_the_file_would_change_it() {
        let cell = CellConfig::default();
        let flag = Path::new("--sweep");
        let c = cell.with_field("planner.lambda", "0.3", flag).unwrap();
        assert_eq!(c.planner.lambda, 0.3);
        assert_eq!(c.twin, cell.twin, "nothing else changed");
        let c = cell
            .with_field("supervisor.regrasp_at", "plan", flag)
            .unwrap();
        assert_eq!(format!("{:?}", c.supervisor.regrasp_at), "Plan");
        // The default cell picks from the table as it is: its camera sees the station.
        let table = cell
            .with_field("supervisor.pick_from", "table", flag)
            .unwrap();
        assert_eq!(table.supervisor.pick_from, PickFrom::Table);
        // The drop check off: the count of landings it would need is not held against it.
        let off = cell
            .with_field("planner.drop_check_trials", "0", flag)
            .unwrap();
        assert_eq!(off.planner.drop_check_trials, 0);
        for (key, raw, says) in [
            ("planner.lambda", "1.5", "planner.lambda"),
            ("planner.nope", "1", "is not a field of [planner]"),
            ("nope.lambda", "1", "no section [nope]"),
            ("lambda", "1", "section.field"),
            ("planner.lambda", "fast", "planner.lambda"),
        ] {
            let e = cell.with_field(key, raw, flag).unwrap_err().to_string();
            assert!(
                e.contains(says) && e.contains("--sweep"),
                "{key}={raw}: {e}"
            );
        }
    }
}
