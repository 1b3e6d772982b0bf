//! `[calibration]`: how the cell measures its camera's and its jig's pose (`supervisor --mode
//! calibrate`, `cargo xtask calibrate`), where the result is kept, and when a run refuses it.
//!
//! The typed poses (`[camera] position_mm, look_at_mm`, `[jig] position_mm`) are the nominal
//! cell, as drawn. A calibration file (written by the calibration, never by hand) holds the
//! measured ones; once loaded, [`CellConfig::camera_frame`] and [`CellConfig::jig_position_mm`]
//! return them, and every service reads the poses through those two. The twin's true cell is
//! the nominal one moved by `[twin] *_error_*`, so a calibration never moves the twin.

use super::CellConfig;
use crate::config::{Check, ConfigError, load_toml};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The calibration's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// The calibration file, relative to the cell config's folder ("" = none: the typed poses
    /// are used). Written by `supervisor --mode calibrate`; a missing file is no calibration.
    pub file: String,
    /// A run (`--mode cycle`) refuses to start without a calibration (or with a refused one).
    pub required: bool,
    /// A run refuses a calibration older than this, days.
    pub max_age_days: f64,
    /// The camera's fit is refused above this RMS residual over its good views, mm.
    pub max_camera_rmse_mm: f64,
    /// The jig's fit is refused above this inlier RMSE, mm.
    pub max_jig_rmse_mm: f64,
    /// Views of the held stamp the arm makes.
    pub views: u32,
    /// Good views the camera fit needs, at least 4.
    pub min_views: u32,
    /// A view whose residual exceeds this after the fit is dropped and the fit redone, mm.
    pub view_outlier_mm: f64,
    /// Depth range of the stamp's apex in the camera's view, mm (from the camera, along its
    /// axis): the nearest must be beyond `camera.min_depth_mm`.
    pub view_depth_mm: [f64; 2],
    /// The views spread this far each side of the view's centre, across (x) and along (y) the
    /// image, mm.
    pub view_spread_mm: [f64; 2],
    /// The stamp's axis is tilted this far off the line of sight, in turn, deg (up to 25: the
    /// three faces must stay in view).
    pub view_tilt_deg: f64,
    /// The stamp and the gripper's palm keep this far from the table and the jig, mm.
    pub view_clearance_mm: f64,
    /// The arm rests this long at a view before the frame is taken, ms.
    pub view_settle_ms: u64,
    /// `calibrate check`: a camera or jig that moved more than this is drifted, mm.
    pub check_position_mm: f64,
    /// ... or a camera turned by more than this, deg.
    pub check_angle_deg: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            file: "calibration.toml".into(),
            required: false,
            max_age_days: 30.0,
            max_camera_rmse_mm: 1.5,
            max_jig_rmse_mm: 1.5,
            views: 12,
            min_views: 6,
            view_outlier_mm: 3.0,
            view_depth_mm: [410.0, 440.0],
            view_spread_mm: [200.0, 60.0],
            view_tilt_deg: 15.0,
            view_clearance_mm: 20.0,
            view_settle_ms: 400,
            check_position_mm: 2.0,
            check_angle_deg: 0.5,
        }
    }
}

impl CalibrationConfig {
    /// Checks the section against its physical meaning.
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let k = self;
        c.positive("calibration.max_age_days", k.max_age_days)?;
        c.positive("calibration.max_camera_rmse_mm", k.max_camera_rmse_mm)?;
        c.positive("calibration.max_jig_rmse_mm", k.max_jig_rmse_mm)?;
        c.positive("calibration.view_outlier_mm", k.view_outlier_mm)?;
        c.that(
            k.min_views >= 4,
            "calibration.min_views",
            k.min_views,
            "must be at least 4 (a pose from fewer stamp views is not over-determined)",
        )?;
        c.that(
            k.views >= k.min_views && k.views <= 64,
            "calibration.views",
            k.views,
            "must be at least calibration.min_views and at most 64",
        )?;
        c.positive_all("calibration.view_depth_mm", &k.view_depth_mm)?;
        c.that(
            k.view_depth_mm[0] <= k.view_depth_mm[1]
                && k.view_depth_mm[0] > cell.camera.min_depth_mm
                && k.view_depth_mm[1] < cell.camera.max_depth_mm,
            "calibration.view_depth_mm",
            format!("{:?}", k.view_depth_mm),
            "must be [near, far], near <= far, inside camera.min_depth_mm..camera.max_depth_mm",
        )?;
        c.positive_all("calibration.view_spread_mm", &k.view_spread_mm)?;
        c.that(
            (0.0..=25.0).contains(&k.view_tilt_deg),
            "calibration.view_tilt_deg",
            k.view_tilt_deg,
            "must be in 0..=25 (beyond, a face of the stamp turns away from the camera)",
        )?;
        c.that(
            k.view_clearance_mm.is_finite() && k.view_clearance_mm >= 0.0,
            "calibration.view_clearance_mm",
            k.view_clearance_mm,
            "must be a finite number >= 0",
        )?;
        c.positive("calibration.check_position_mm", k.check_position_mm)?;
        c.positive("calibration.check_angle_deg", k.check_angle_deg)?;
        Ok(())
    }
}

/// One view of the stamp as the calibration used it (kept in the file: the data it was
/// fitted from).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationView {
    /// The measured TCP, world frame, mm and unit quaternion (w, x, y, z); absent when no
    /// robot state had come when the view was asked for (the view is then skipped).
    pub tcp_mm: Option<[f64; 3]>,
    /// See `tcp_mm`.
    pub tcp_wxyz: Option<[f64; 4]>,
    /// The stamp's apex frame as the camera saw it, optical frame, mm and (w, x, y, z); absent
    /// when the view was skipped.
    pub seen_mm: Option<[f64; 3]>,
    /// See `seen_mm`.
    pub seen_wxyz: Option<[f64; 4]>,
    /// RMS distance of the view's model points after the fit, mm (absent when skipped).
    pub residual_mm: Option<f64>,
    /// Used in the fit.
    pub used: bool,
    /// Why it was skipped or dropped; the fit's numbers otherwise.
    pub note: String,
}

/// A calibration file: the measured camera and jig, when, how well, from what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// When it was measured, seconds since the Unix epoch.
    pub unix_s: u64,
    /// The same, readable (UTC).
    pub date: String,
    /// The camera's optical frame in the world: its centre, mm ...
    pub camera_position_mm: [f64; 3],
    /// ... and its orientation, unit quaternion (w, x, y, z).
    pub camera_wxyz: [f64; 4],
    /// RMS residual of the camera fit over the views used, mm.
    pub camera_rmse_mm: f64,
    /// Views used in the camera fit, and made.
    pub views_used: u32,
    /// See `views_used`.
    pub views_made: u32,
    /// The jig frame's origin in the world, mm.
    pub jig_position_mm: [f64; 3],
    /// Inlier RMSE of the dome-and-ring fit, mm.
    pub jig_rmse_mm: f64,
    /// Every view, used or not.
    #[serde(default, rename = "view")]
    pub views: Vec<CalibrationView>,
}

/// A calibration loaded with the cell config.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    /// Where it came from.
    pub file: PathBuf,
    /// What it says.
    pub data: Calibration,
}

impl Calibration {
    /// The camera's optical frame in the world, m.
    pub fn camera_frame(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.camera_wxyz;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.camera_position_mm) * 1e-3),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// Reads and checks a calibration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cal: Calibration = load_toml(path)?;
        let c = Check::new(path);
        c.finite_all("camera_position_mm", &cal.camera_position_mm)?;
        c.finite_all("jig_position_mm", &cal.jig_position_mm)?;
        let q = cal.camera_wxyz;
        c.that(
            crate::plan_file::not_unit(&q).is_none(),
            "camera_wxyz",
            format!("{q:?}"),
            "must be a unit quaternion (w, x, y, z)",
        )?;
        c.that(
            cal.camera_rmse_mm.is_finite() && cal.camera_rmse_mm >= 0.0,
            "camera_rmse_mm",
            cal.camera_rmse_mm,
            "must be a finite number >= 0",
        )?;
        c.that(
            cal.jig_rmse_mm.is_finite() && cal.jig_rmse_mm >= 0.0,
            "jig_rmse_mm",
            cal.jig_rmse_mm,
            "must be a finite number >= 0",
        )?;
        Ok(cal)
    }

    /// Writes the file (a header comment, then the fields).
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let body = toml::to_string(self).map_err(|e| e.to_string())?;
        let text = format!(
            "# The cell's calibration, measured by `supervisor --mode calibrate` \
             (cargo xtask calibrate) on {}.\n# Written by the calibration: do not edit; \
             calibrate again instead. Units: mm, quaternions (w, x, y, z).\n{body}",
            self.date
        );
        let tmp = path.with_extension("toml.tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Why a run should refuse it now (`now_unix_s`), if it should.
    pub fn refusal(&self, cfg: &CalibrationConfig, now_unix_s: u64) -> Option<String> {
        let age_days = now_unix_s.saturating_sub(self.unix_s) as f64 / 86_400.0;
        if age_days > cfg.max_age_days {
            return Some(format!(
                "the calibration of {} is {age_days:.1} days old (calibration.max_age_days {})",
                self.date, cfg.max_age_days
            ));
        }
        if self.camera_rmse_mm > cfg.max_camera_rmse_mm {
            return Some(format!(
                "the calibration's camera residual {:.2} mm is above calibration.max_camera_rmse_mm {}",
                self.camera_rmse_mm, cfg.max_camera_rmse_mm
            ));
        }
        if self.jig_rmse_mm > cfg.max_jig_rmse_mm {
            return Some(format!(
                "the calibration's jig residual {:.2} mm is above calibration.max_jig_rmse_mm {}",
                self.jig_rmse_mm, cfg.max_jig_rmse_mm
            ));
        }
        None
    }
}

impl CellConfig {
    /// The camera's optical frame in the world, m: the calibration's, else the typed one.
    pub fn camera_frame(&self) -> Isometry3<f64> {
        self.calibrated
            .as_ref()
            .map_or_else(|| self.camera.optical_frame(), |c| c.data.camera_frame())
    }

    /// The jig frame's origin in the world, mm: the calibration's, else `jig.position_mm`.
    pub fn jig_position_mm(&self) -> [f64; 3] {
        self.calibrated
            .as_ref()
            .map_or(self.jig.position_mm, |c| c.data.jig_position_mm)
    }

    /// The calibration file's path for a cell config at `cell_path` (`None`: no file named).
    pub fn calibration_path(&self, cell_path: &Path) -> Option<PathBuf> {
        (!self.calibration.file.is_empty()).then(|| {
            let f = Path::new(&self.calibration.file);
            if f.is_absolute() {
                f.to_path_buf()
            } else {
                cell_path.parent().unwrap_or(Path::new(".")).join(f)
            }
        })
    }

    /// Loads the calibration file named by `[calibration] file`, if it exists.
    pub(crate) fn load_calibration(&mut self, cell_path: &Path) -> Result<(), ConfigError> {
        self.calibrated = None;
        if let Some(path) = self.calibration_path(cell_path)
            && path.exists()
        {
            let data = Calibration::load(&path)?;
            self.calibrated = Some(Calibrated { file: path, data });
        }
        Ok(())
    }
}
