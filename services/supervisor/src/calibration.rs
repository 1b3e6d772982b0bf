//! The cell's calibration without IPC: where the arm shows the stamp, and the fits.
//!
//! **Camera (eye-to-hand).** The arm holds the stamp by its handle and shows its apex and its
//! three faces to the camera from `calibration.views` poses. For view i the arm's measured TCP
//! gives the stamp's apex frame in the world, Wᵢ = TCPᵢ · `stamp.tcp_to_apex`, and the grader's
//! sighting gives it in the camera's optical frame, Cᵢ. The camera's pose X satisfies
//! Wᵢ = X · Cᵢ; it is fitted by least squares (Kabsch, an SVD) over four points of every view's
//! apex frame (its origin and 40 mm along each axis), so positions and orientations both count.
//! A view whose residual exceeds `calibration.view_outlier_mm` is dropped and the fit redone
//! (worst first, down to `calibration.min_views`); a view the grader could not locate (out of
//! view, occluded, no fit) is skipped with its reason.
//!
//! **Jig.** With the camera known, the undisturbed dome and ring are located in the camera's
//! frame (translation only) and mapped to the world by X.
//!
//! **Views.** Apex positions on a grid across the image (`view_spread_mm`) and through the
//! depth range (`view_depth_mm`), the stamp's axis along the line of sight tilted by
//! `view_tilt_deg` in turn to four sides and turned about itself; a view is kept only when the
//! stamp's body and the gripper's palm keep `view_clearance_mm` from the table and the jig and
//! the TCP is inside the workspace. **Not checked:** the arm's links and the path between views
//! (straight lines at the free speed): a first calibration on a new cell is watched at reduced
//! speed (docs/calibration.md).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use softjig_shared::config::{Calibration, CalibrationView, CellConfig};

/// A view: where the stamp's apex frame should be, and the TCP that puts it there (world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The stamp's apex frame, world.
    pub apex: Isometry3<f64>,
    /// The TCP target, world.
    pub tcp: Isometry3<f64>,
}

/// One view as made: the measured TCP and what the camera saw, or why nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The measured TCP when the frame was asked for, world; None when no robot state had
    /// come (the view is then skipped, and the file says so instead of recording a TCP).
    pub tcp: Option<Isometry3<f64>>,
    /// The stamp's apex frame in the camera frame, or why the grader found none.
    pub seen: Result<Isometry3<f64>, String>,
}

/// The camera fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFit {
    /// The optical frame in the world.
    pub frame: Isometry3<f64>,
    /// RMS residual over the views used, m.
    pub rmse: f64,
    /// Per observation: its residual (m) when seen, and whether it was used.
    pub residuals: Vec<Option<(f64, bool)>>,
}

/// The rigid points of an apex frame the fit compares (its origin and 40 mm along each axis).
const PROBES: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.04, 0.0, 0.0],
    [0.0, 0.04, 0.0],
    [0.0, 0.0, 0.04],
];

fn probes(frame: &Isometry3<f64>) -> impl Iterator<Item = Point3<f64>> + '_ {
    PROBES.iter().map(move |p| frame * Point3::from(*p))
}

/// The views, in the order the arm makes them (`calibration.views` of them, or fewer if the
/// cell leaves no room: then the error says so).
pub fn views(cell: &CellConfig) -> Result<Vec<View>, String> {
    let k = &cell.calibration;
    let camera = cell.camera_frame();
    let tcp_to_apex = cell.stamp.tcp_to_apex();
    let jig = Vector3::from(cell.jig_position_mm()) * 1e-3;
    let ring = cell.jig.ring_radius_mm * 1e-3;
    let dome_r = cell.jig.dome_radius_mm * 1e-3;
    let dome_top = dome_r - (dome_r * dome_r - ring * ring).max(0.0).sqrt();
    let clear = k.view_clearance_mm * 1e-3;
    let (lo, hi) = (
        Vector3::from(cell.motion.workspace_min_mm) * 1e-3,
        Vector3::from(cell.motion.workspace_max_mm) * 1e-3,
    );
    // The stamp's extent: its top corners lie at most this far from its axis.
    let h = cell.stamp.height_mm * 1e-3;
    // Each edge rises at φ with cos²φ = ⅔(1 − cos α) (the model crate's stamp).
    let cos2phi = (2.0 / 3.0) * (1.0 - cell.stamp.corner_angle_deg.to_radians().cos());
    let spread_top = h * (cos2phi / (1.0 - cos2phi).max(1e-6)).sqrt();
    let palm = cell.gripper.palm_depth_mm * 1e-3 + cell.gripper.finger_length_mm * 1e-3;
    let free = |v: &View| -> bool {
        let axis = v.apex.rotation * Vector3::z();
        // The body: the apex, the top's rim (sampled), the palm behind the TCP.
        let (ex, ey) = (
            v.apex.rotation * Vector3::x(),
            v.apex.rotation * Vector3::y(),
        );
        let top = v.apex.translation.vector + axis * h;
        let mut pts = vec![v.apex.translation.vector, top + axis * palm];
        for i in 0..12 {
            let a = i as f64 * std::f64::consts::TAU / 12.0;
            pts.push(top + (ex * a.cos() + ey * a.sin()) * spread_top);
        }
        let inside = |p: &Vector3<f64>| (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i]);
        inside(&v.tcp.translation.vector)
            && pts.iter().all(|p| {
                let r = (p - jig).xy().norm();
                let floor = if r <= ring + clear { dome_top } else { 0.0 };
                p.z - jig.z >= floor + clear
            })
    };
    let [d0, d1] = k.view_depth_mm.map(|v| v * 1e-3);
    let [sx, sy] = k.view_spread_mm.map(|v| v * 1e-3);
    let tilt = k.view_tilt_deg.to_radians();
    let mut out = Vec::new();
    let mut candidates = 0;
    // A 5 × 3 grid across the image, three depths, cycling through tilts and turns.
    'grid: for depth_i in 0..3 {
        for row in 0..3 {
            for col in 0..5 {
                let n = candidates;
                candidates += 1;
                let depth = d0 + (d1 - d0) * depth_i as f64 / 2.0;
                let x = sx * (col as f64 / 2.0 - 1.0);
                let y = sy * (row as f64 - 1.0);
                // The apex on the ray through (x, y) at `depth`, optical frame.
                let at = Vector3::new(x, y, depth);
                let sight = at.normalize();
                // Tilted up the image (raising the gripper behind the stamp off the table),
                // straight or 45° to either side.
                let side = std::f64::consts::FRAC_PI_4 * ((n % 3) as f64 - 1.0);
                let d = Vector3::new(side.sin(), -side.cos(), 0.0);
                let d = (d - sight * sight.dot(&d)).normalize();
                let axis = sight * tilt.cos() + d * tilt.sin();
                let turn = 0.6 * (n % 4) as f64 - 0.9;
                // Apex frame in the camera frame: z along `axis` (away from the camera), x
                // turned about it.
                let r = Rotation3::face_towards(&axis, &-Vector3::y());
                let r = UnitQuaternion::from_rotation_matrix(&r)
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn);
                let apex = camera * Isometry3::from_parts(Translation3::from(at), r);
                let view = View {
                    apex,
                    tcp: apex * tcp_to_apex.inverse(),
                };
                if free(&view) {
                    out.push(view);
                    if out.len() == k.views as usize {
                        break 'grid;
                    }
                }
            }
        }
    }
    if out.len() < k.min_views as usize {
        return Err(format!(
            "only {} of {candidates} candidate views keep calibration.view_clearance_mm {} from \
             the table and the jig inside the workspace (calibration.min_views {}): move \
             calibration.view_spread_mm or view_depth_mm away from the jig",
            out.len(),
            k.view_clearance_mm,
            k.min_views
        ));
    }
    Ok(out)
}

/// Kabsch: the rigid X minimising Σ |X·aᵢ − bᵢ|².
fn kabsch(pairs: &[(Point3<f64>, Point3<f64>)]) -> Isometry3<f64> {
    let n = pairs.len().max(1) as f64;
    let ca = pairs
        .iter()
        .fold(Vector3::zeros(), |s, (a, _)| s + a.coords)
        / n;
    let cb = pairs
        .iter()
        .fold(Vector3::zeros(), |s, (_, b)| s + b.coords)
        / n;
    let h = pairs.iter().fold(Matrix3::zeros(), |s, (a, b)| {
        s + (a.coords - ca) * (b.coords - cb).transpose()
    });
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(vt.transpose() * d * u.transpose());
    let r = UnitQuaternion::from_rotation_matrix(&r);
    Isometry3::from_parts(Translation3::from(cb - r * ca), r)
}

fn residual(x: &Isometry3<f64>, world: &Isometry3<f64>, seen: &Isometry3<f64>) -> f64 {
    let sum: f64 = probes(seen)
        .zip(probes(world))
        .map(|(c, w)| (x * c - w).norm_squared())
        .sum();
    (sum / PROBES.len() as f64).sqrt()
}

/// Fits the camera's optical frame to the observations (see the module's docs).
pub fn fit_camera(cell: &CellConfig, obs: &[Observation]) -> Result<CameraFit, String> {
    let k = &cell.calibration;
    let tcp_to_apex = cell.stamp.tcp_to_apex();
    // Each view's apex frame as the robot put it (world) and as the camera saw it.
    let sighted: Vec<Option<(Isometry3<f64>, Isometry3<f64>)>> = obs
        .iter()
        .map(|o| Some((o.tcp? * tcp_to_apex, *o.seen.as_ref().ok()?)))
        .collect();
    let mut used: Vec<bool> = sighted.iter().map(Option::is_some).collect();
    let skipped: Vec<String> = obs
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            o.seen
                .as_ref()
                .err()
                .map(|e| format!("view {}: {e}", i + 1))
        })
        .collect();
    let too_few = |n: usize, why: &str| {
        format!(
            "too few good views: {n} of {} (calibration.min_views {}){why}{}",
            obs.len(),
            k.min_views,
            if skipped.is_empty() {
                String::new()
            } else {
                format!("; skipped: {}", skipped.join("; "))
            }
        )
    };
    loop {
        let n_used = used.iter().filter(|u| **u).count();
        if n_used < k.min_views as usize {
            return Err(too_few(n_used, ""));
        }
        let pairs: Vec<(Point3<f64>, Point3<f64>)> = (sighted.iter().zip(&used))
            .filter(|(_, u)| **u)
            .filter_map(|(s, _)| s.as_ref())
            .flat_map(|(w, seen)| probes(seen).zip(probes(w)).collect::<Vec<_>>())
            .collect();
        let x = kabsch(&pairs);
        let residuals: Vec<Option<f64>> = (sighted.iter())
            .map(|s| s.as_ref().map(|(w, seen)| residual(&x, w, seen)))
            .collect();
        let worst = residuals
            .iter()
            .enumerate()
            .filter(|(i, _)| used[*i])
            .filter_map(|(i, r)| r.map(|r| (i, r)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match worst {
            Some((i, r)) if r > k.view_outlier_mm * 1e-3 => {
                if n_used <= k.min_views as usize {
                    return Err(too_few(
                        n_used - 1,
                        &format!(
                            " after dropping view {} (residual {:.2} mm > calibration.view_outlier_mm {})",
                            i + 1,
                            r * 1e3,
                            k.view_outlier_mm
                        ),
                    ));
                }
                used[i] = false;
            }
            _ => {
                let (sum, n) = residuals
                    .iter()
                    .zip(&used)
                    .filter(|(_, u)| **u)
                    .filter_map(|(r, _)| *r)
                    .fold((0.0, 0), |(s, n), r| (s + r * r, n + 1));
                return Ok(CameraFit {
                    frame: x,
                    rmse: (sum / n.max(1) as f64).sqrt(),
                    residuals: residuals
                        .iter()
                        .zip(&used)
                        .map(|(r, u)| r.map(|r| (r, *u)))
                        .collect(),
                });
            }
        }
    }
}

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

fn mm(v: &Vector3<f64>) -> [f64; 3] {
    [v.x * 1e3, v.y * 1e3, v.z * 1e3]
}

/// The calibration file's contents: the camera fit, the jig (its frame in the camera frame,
/// and the fit's inlier RMSE, m), the observations, made at `unix_s`.
pub fn calibration(
    fit: &CameraFit,
    jig_in_camera: &Isometry3<f64>,
    jig_rmse: f64,
    obs: &[Observation],
    unix_s: u64,
) -> Calibration {
    let jig = fit.frame * Point3::from(jig_in_camera.translation.vector);
    let views = obs
        .iter()
        .zip(&fit.residuals)
        .map(|(o, r)| {
            let note = match (&o.seen, r) {
                (Err(e), _) => format!("skipped: {e}"),
                (Ok(_), Some((r, false))) => format!(
                    "dropped: residual {:.2} mm above calibration.view_outlier_mm",
                    r * 1e3
                ),
                _ => "used".into(),
            };
            CalibrationView {
                tcp_mm: o.tcp.map(|t| mm(&t.translation.vector)),
                tcp_wxyz: o.tcp.map(|t| wxyz(&t.rotation)),
                seen_mm: o.seen.as_ref().ok().map(|s| mm(&s.translation.vector)),
                seen_wxyz: o.seen.as_ref().ok().map(|s| wxyz(&s.rotation)),
                residual_mm: r.map(|(r, _)| r * 1e3),
                used: matches!(r, Some((_, true))),
                note,
            }
        })
        .collect::<Vec<_>>();
    Calibration {
        unix_s,
        date: format!("{} UTC", softjig_shared::time::utc(unix_s)),
        camera_position_mm: mm(&fit.frame.translation.vector),
        camera_wxyz: wxyz(&fit.frame.rotation),
        camera_rmse_mm: fit.rmse * 1e3,
        views_used: views.iter().filter(|v| v.used).count() as u32,
        views_made: obs.len() as u32,
        jig_position_mm: mm(&jig.coords),
        jig_rmse_mm: jig_rmse * 1e3,
        views,
    }
}

/// How far a new calibration is from the cell's current poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    /// The camera's centre moved, mm.
    pub camera_mm: f64,
    /// The camera turned, deg.
    pub camera_deg: f64,
    /// The jig moved, mm.
    pub jig_mm: f64,
}

impl Drift {
    /// `new` against the cell's current camera and jig (calibrated or typed).
    pub fn of(cell: &CellConfig, new: &Calibration) -> Self {
        let (now, then) = (new.camera_frame(), cell.camera_frame());
        let jig = Vector3::from(new.jig_position_mm) - Vector3::from(cell.jig_position_mm());
        Self {
            camera_mm: (now.translation.vector - then.translation.vector).norm() * 1e3,
            camera_deg: now.rotation.angle_to(&then.rotation).to_degrees(),
            jig_mm: jig.norm(),
        }
    }

    /// Within `calibration.check_*`.
    pub fn within(&self, cell: &CellConfig) -> bool {
        let k = &cell.calibration;
        self.camera_mm <= k.check_position_mm
            && self.jig_mm <= k.check_position_mm
            && self.camera_deg <= k.check_angle_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell() -> CellConfig {
        CellConfig::default()
    }

    /// Observations of `views` by a camera truly at `truth`, the sightings noisy by `noise` m.
    fn observe(cell: &CellConfig, views: &[View], truth: &Isometry3<f64>) -> Vec<Observation> {
        let tcp_to_apex = cell.stamp.tcp_to_apex();
        views
            .iter()
            .map(|v| Observation {
                tcp: Some(v.tcp),
                seen: Ok(truth.inverse() * v.tcp * tcp_to_apex),
            })
            .collect()
    }

    #[test]
    fn views_are_in_view_clear_of_the_jig_and_in_the_workspace() {
        let cell = cell();
        let views = views(&cell).unwrap();
        assert_eq!(views.len(), cell.calibration.views as usize);
        let camera = cell.camera_frame();
        for v in &views {
            let c = camera.inverse() * v.apex;
            // In front of the camera in the depth range, the stamp's axis away from it.
            let depth = c.translation.z * 1e3;
            assert!(
                (cell.calibration.view_depth_mm[0] - 1.0..=cell.calibration.view_depth_mm[1] + 1.0)
                    .contains(&depth),
                "{depth}"
            );
            let axis = c.rotation * Vector3::z();
            let sight = c.translation.vector.normalize();
            assert!(axis.dot(&sight) > (cell.calibration.view_tilt_deg + 0.5).to_radians().cos());
        }
        // Spread out: across the image by more than 200 mm.
        let xs: Vec<f64> = views
            .iter()
            .map(|v| (camera.inverse() * v.apex).translation.x)
            .collect();
        let span = xs.iter().cloned().fold(f64::MIN, f64::max)
            - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 0.2, "{span}");
    }

    #[test]
    fn the_fit_recovers_a_camera_5_mm_and_1_degree_off_and_drops_a_bad_view() {
        let cell = cell();
        let views = views(&cell).unwrap();
        let truth = Translation3::new(0.004, -0.003, 0.002)
            * cell.camera_frame()
            * UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.012, 0.008));
        let mut obs = observe(&cell, &views, &truth);
        // One view 8 mm off (a bad fit the grader did not catch), one not seen.
        obs[2].seen = obs[2]
            .seen
            .clone()
            .map(|s| Translation3::new(0.008, 0.0, 0.0) * s);
        obs[5].seen = Err("12 points near the expected stamp: out of view or occluded".into());
        let fit = fit_camera(&cell, &obs).unwrap();
        assert!((fit.frame.translation.vector - truth.translation.vector).norm() < 1e-9);
        assert!(fit.frame.rotation.angle_to(&truth.rotation) < 1e-9);
        assert_eq!(fit.residuals[2].map(|r| r.1), Some(false), "dropped");
        assert_eq!(fit.residuals[5], None, "skipped");
        let jig_in_camera = truth.inverse() * Isometry3::translation(0.451, 0.002, -0.001);
        let cal = calibration(&fit, &jig_in_camera, 4e-4, &obs, 1_797_000_000);
        assert!(
            (Vector3::from(cal.jig_position_mm) - Vector3::new(451.0, 2.0, -1.0)).norm() < 1e-6
        );
        assert_eq!(cal.views_used as usize, views.len() - 2);
        assert!(cal.views[5].note.starts_with("skipped: 12 points"));
        assert!(cal.views[2].note.starts_with("dropped"));
        let drift = Drift::of(&cell, &cal);
        assert!(
            (drift.camera_mm
                - (0.004f64.powi(2) + 0.003f64.powi(2) + 0.002f64.powi(2)).sqrt() * 1e3)
                .abs()
                < 1e-6
        );
        assert!(!drift.within(&cell));
    }

    #[test]
    fn too_few_good_views_fail_with_the_reasons() {
        let cell = cell();
        let views = views(&cell).unwrap();
        let mut obs = observe(&cell, &views, &cell.camera_frame());
        for o in obs.iter_mut().skip(3) {
            o.seen = Err("out of view".into());
        }
        let e = fit_camera(&cell, &obs).unwrap_err();
        assert!(e.starts_with("too few good views: 3 of 12"), "{e}");
        assert!(e.contains("view 4: out of view"), "{e}");
    }
}
