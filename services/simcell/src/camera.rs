//! The depth camera: a D455-like pinhole (`[camera]` intrinsics and pose) that ray-casts the
//! jig's height field and the part into a depth image and turns it into a point cloud in its
//! optical frame (z forward, x right, y down).
//!
//! **Noise model.** Depth noise σ(z) = k·z² (`twin.depth_noise_mm_per_m2`, the quadratic growth
//! of stereo depth error), Gaussian and independent per pixel; a fraction
//! `twin.dropout_fraction` of pixels is dropped at random; depths outside
//! [`min_depth_mm`, `max_depth_mm`] are invalid. Pixels are omitted from the cloud rather than
//! sent as NaN. **Limits:** no stereo shadows, no multipath, no motion blur; the table around the
//! jig is the plane z = 0 of the jig frame.

use crate::jig::JigModel;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use softjig_shared::config::CellConfig;
use softjig_shared::msg::CloudPoint;
use softjig_shared::rng::Rng;

/// The camera's model.
#[derive(Debug, Clone)]
pub struct Camera {
    /// Image size, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Focal lengths and principal point, px.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// The optical frame in the world, m.
    pub pose: Isometry3<f64>,
    /// The jig frame in the world, m.
    pub jig: Vector3<f64>,
    /// Valid depth range, m.
    pub range: (f64, f64),
    /// k of σ = k·z², 1/m.
    pub noise_k: f64,
    /// Fraction of pixels dropped.
    pub dropout: f64,
}

impl Camera {
    /// From the cell's `[camera]`, `[jig]` and `[twin]`.
    pub fn new(cell: &CellConfig) -> Self {
        let c = &cell.camera;
        let mm = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]) * 1e-3;
        let (pos, at) = (mm(c.position_mm), mm(c.look_at_mm));
        let z = (at - pos).normalize();
        let x = {
            let x = z.cross(&Vector3::z());
            if x.norm() < 1e-9 {
                Vector3::x()
            } else {
                x.normalize()
            }
        };
        let y = z.cross(&x);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Self {
            width: c.width_px as usize,
            height: c.height_px as usize,
            fx: c.fx_px,
            fy: c.fy_px,
            cx: c.cx_px,
            cy: c.cy_px,
            pose: Isometry3::from_parts(
                Translation3::from(pos),
                UnitQuaternion::from_rotation_matrix(&r),
            ),
            jig: mm(cell.jig.position_mm),
            range: (c.min_depth_mm * 1e-3, c.max_depth_mm * 1e-3),
            noise_k: cell.twin.depth_noise_mm_per_m2 * 1e-3,
            dropout: cell.twin.dropout_fraction,
        }
    }

    /// The depth (along the optical axis) of the first surface along pixel (u, v)'s ray, m.
    pub fn depth(
        &self,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
        u: f64,
        v: f64,
    ) -> Option<f64> {
        let dir_c = Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0);
        let d = self.pose.rotation * dir_c; // p(s) = o + s d, s = depth
        let o = self.pose.translation.vector;
        let mut best = self.jig_hit(jig, &(o - self.jig), &d);
        if let Some((mesh, pose)) = part {
            // The part's pose is in the jig frame; the ray in the part's own frame.
            let inv = pose.inverse();
            let (ol, dl) = (inv * Point3::from(o - self.jig), inv.rotation * d);
            let ray = Ray::new(
                Vector::new(ol.x as f32, ol.y as f32, ol.z as f32),
                Vector::new(dl.x as f32, dl.y as f32, dl.z as f32),
            );
            if let Some(s) = mesh.cast_local_ray(&ray, 10.0, true) {
                let s = s as f64;
                if best.is_none_or(|b| s < b) {
                    best = Some(s);
                }
            }
        }
        best.filter(|s| (self.range.0..=self.range.1).contains(s))
    }

    /// Marches the ray (jig frame, depth-parametrised) to the height field, or the table.
    fn jig_hit(&self, jig: &JigModel, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        if d.z >= 0.0 {
            return None;
        }
        let top = jig.jig.dome_top + 0.005;
        let half = jig.surface.half;
        let gap = |s: f64| {
            let p = o + d * s;
            let h = if p.x.abs() <= half && p.y.abs() <= half {
                jig.height(p.x, p.y)
            } else {
                0.0
            };
            p.z - h
        };
        // Enter the slab below `top`, then step by half the vertical gap (at least 0.2 mm of
        // depth), and refine a sign change by bisection.
        let mut s = ((top - o.z) / d.z).max(0.0);
        let mut g = gap(s);
        for _ in 0..4000 {
            if g <= 0.0 {
                let (mut lo, mut hi) = ((s - 2e-4).max(0.0), s);
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    if gap(mid) > 0.0 { lo = mid } else { hi = mid }
                }
                return Some(hi);
            }
            let step = (0.5 * g / -d.z).max(2e-4);
            s += step;
            g = gap(s);
            if s > self.range.1 {
                return None;
            }
        }
        None
    }

    /// Renders one frame: points in the optical frame, noisy, with dropouts.
    pub fn render(
        &self,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
        rng: &mut Rng,
        out: &mut Vec<CloudPoint>,
    ) {
        out.clear();
        for v in 0..self.height {
            for u in 0..self.width {
                if rng.uniform() < self.dropout {
                    continue;
                }
                let (uf, vf) = (u as f64, v as f64);
                let Some(z) = self.depth(jig, part, uf, vf) else {
                    continue;
                };
                let z = z + self.noise_k * z * z * rng.normal();
                out.push(CloudPoint {
                    xyz_m: [
                        ((uf - self.cx) / self.fx * z) as f32,
                        ((vf - self.cy) / self.fy * z) as f32,
                        z as f32,
                    ],
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cloud_of_the_undisturbed_dome_matches_the_analytic_surface_within_its_noise() {
        let cell = CellConfig::default();
        let jig = JigModel::new(&cell);
        let cam = Camera::new(&cell);
        let mut rng = Rng::new(3);
        let mut pts = Vec::new();
        cam.render(&jig, None, &mut rng, &mut pts);
        let n_px = cam.width * cam.height;
        // Pixels nearer than min_depth (the image's bottom rows) are invalid.
        assert!(pts.len() > n_px / 2, "{} of {n_px}", pts.len());
        // Residuals along the depth axis against the analytic dome, for points on the dome.
        let (mut sum2, mut sigma2, mut n) = (0.0, 0.0, 0usize);
        for p in &pts {
            let pc = Point3::new(p.xyz_m[0] as f64, p.xyz_m[1] as f64, p.xyz_m[2] as f64);
            let w = cam.pose * pc - cam.jig;
            let r = (w.x * w.x + w.y * w.y).sqrt();
            if r > jig.jig.ring_radius * 0.8 {
                continue;
            }
            // Exact depth of the analytic dome along this pixel's ray.
            let u = p.xyz_m[0] as f64 / p.xyz_m[2] as f64 * cam.fx + cam.cx;
            let v = p.xyz_m[1] as f64 / p.xyz_m[2] as f64 * cam.fy + cam.cy;
            let dir =
                cam.pose.rotation * Vector3::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0);
            let o = cam.pose.translation.vector - cam.jig;
            let (mut lo, mut hi) = (0.2, 1.0);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                let q = o + dir * mid;
                if q.z > jig.jig.dome(q.x, q.y) {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            let e = p.xyz_m[2] as f64 - hi;
            sum2 += e * e;
            sigma2 += (cam.noise_k * hi * hi).powi(2);
            n += 1;
        }
        assert!(n > 2000, "{n} dome points");
        let (rms, expected) = ((sum2 / n as f64).sqrt(), (sigma2 / n as f64).sqrt());
        // The 1 mm grid's chords add a little to the noise; within 25 %.
        assert!(
            (rms - expected).abs() < 0.25 * expected,
            "rms {rms} vs noise model {expected}"
        );
    }
}
