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
use nalgebra::{Isometry3, Point3, Vector3};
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
    /// The optical frame in the world as it really is (`[camera]` moved by the twin's
    /// calibration errors), m: what the camera renders from.
    pub pose: Isometry3<f64>,
    /// The optical frame the cell believes (`[camera]`): what a cloud's header says.
    pub believed: Isometry3<f64>,
    /// The jig frame in the world as it really is, m.
    pub jig: Vector3<f64>,
    /// Valid depth range, m.
    pub range: (f64, f64),
    /// k of σ = k·z², 1/m.
    pub noise_k: f64,
    /// Fraction of pixels dropped.
    pub dropout: f64,
    noise: NoiseTable,
}

/// The number of N(0, 1) draws the depth noise is read from, more than a frame's pixels.
const NOISE_TABLE: usize = 1 << 20;

/// The depth noise's N(0, 1) draws (seeded from `twin.seed`).
#[derive(Clone)]
struct NoiseTable(std::sync::Arc<[f32]>);

impl std::fmt::Debug for NoiseTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "NoiseTable({} draws)", self.0.len())
    }
}

impl Camera {
    /// From the cell's `[camera]`, `[jig]` and `[twin]`.
    pub fn new(cell: &CellConfig) -> Self {
        let c = &cell.camera;
        Self {
            width: c.width_px as usize,
            height: c.height_px as usize,
            fx: c.fx_px,
            fy: c.fy_px,
            cx: c.cx_px,
            cy: c.cy_px,
            pose: cell.twin.true_camera_frame(c),
            believed: cell.camera_frame(),
            jig: Vector3::from(cell.twin.true_jig_position_m(&cell.jig)),
            range: (c.min_depth_mm * 1e-3, c.max_depth_mm * 1e-3),
            noise_k: cell.twin.depth_noise_mm_per_m2 * 1e-3,
            dropout: cell.twin.dropout_fraction,
            noise: {
                let mut rng = Rng::new(cell.twin.seed ^ 0x0015_E0DE);
                NoiseTable((0..NOISE_TABLE).map(|_| rng.normal() as f32).collect())
            },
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
        let d = self.ray(u, v); // p(s) = o + s d, s = depth
        let o = self.pose.translation.vector;
        let mut best = self.jig_hit(jig, &(o - self.jig), &d);
        if let Some((mesh, pose)) = part {
            let inv = pose.inverse();
            if let Some(s) = part_hit(mesh, &inv, &(inv * Point3::from(o - self.jig)), &d)
                && best.is_none_or(|b| s < b)
            {
                best = Some(s);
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

    /// Renders one frame: the organized cloud (a point per pixel, row-major, NaN where the
    /// pixel has no return or was dropped), in the optical frame, noisy.
    pub fn render(
        &self,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
        rng: &mut Rng,
        out: &mut Vec<CloudPoint>,
    ) {
        self.render_with(&mut DepthImage::default(), jig, part, rng, out);
    }

    /// [`render`](Self::render), keeping the noiseless depth image in `image` between frames
    /// ([`update`](Self::update)). The frame is the one `render` gives with the same `rng`, bit
    /// for bit.
    pub fn render_with(
        &self,
        image: &mut DepthImage,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
        rng: &mut Rng,
        out: &mut Vec<CloudPoint>,
    ) {
        self.update(image, jig, part);
        out.clear();
        let mut exposure = self.exposure(rng);
        out.extend((0..self.width * self.height).map(|k| exposure.point(image, k)));
    }

    /// Brings the noiseless depth image up to the scene: only what changed since the last
    /// frame is ray-cast again (the pixels that see the part of the membrane that moved, and
    /// those that see the part). A still scene costs nothing here.
    pub fn update(
        &self,
        image: &mut DepthImage,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
    ) {
        let n_px = self.width * self.height;
        let o_jig = self.pose.translation.vector - self.jig;
        let fresh = image.jig_hit.len() != n_px || image.surface.len() != jig.surface.z.len();
        let moved = if fresh {
            image.jig_hit = vec![f64::INFINITY; n_px];
            Some((0..self.height, 0..self.width))
        } else {
            self.seeing_change(&image.surface, jig)
        };
        if let Some((rows, cols)) = moved.clone() {
            for v in rows {
                for u in cols.clone() {
                    let d = self.ray(u as f64, v as f64);
                    image.jig_hit[v * self.width + u] =
                        self.jig_hit(jig, &o_jig, &d).unwrap_or(f64::INFINITY);
                }
            }
            image.surface.clone_from(&jig.surface.z);
        }
        let key = part.map(|(mesh, pose)| {
            let b = mesh.local_aabb();
            let aabb = [b.mins.x, b.mins.y, b.mins.z, b.maxs.x, b.maxs.y, b.maxs.z];
            (*pose, aabb, mesh.vertices().len())
        });
        if moved.is_some() || key != image.part_key {
            image.depth.resize(n_px, f64::INFINITY);
            // The membrane alone where it moved and where the part was, then the part.
            for (rows, cols) in [moved.unwrap_or_default(), image.part_px.clone()] {
                for v in rows {
                    for u in cols.clone() {
                        let k = v * self.width + u;
                        image.depth[k] = self.valid(image.jig_hit[k]);
                    }
                }
            }
            image.part_px = Default::default();
            if let Some((mesh, pose)) = part {
                let inv = pose.inverse();
                let ol = inv * Point3::from(o_jig);
                let b = mesh.local_aabb();
                let f = |v: Vector| [v.x, v.y, v.z].map(f64::from);
                let box_corners = corners(f(b.mins), f(b.maxs));
                let (rows, cols) = self.project(box_corners.map(|c| pose * c));
                for v in rows.clone() {
                    for u in cols.clone() {
                        let d = self.ray(u as f64, v as f64);
                        if let Some(s) = part_hit(mesh, &inv, &ol, &d) {
                            let k = v * self.width + u;
                            image.depth[k] = self.valid(image.jig_hit[k].min(s));
                        }
                    }
                }
                image.part_px = (rows, cols);
            }
            image.part_key = key;
        }
    }

    /// The pixels whose rays can meet the membrane where it differs from `before`: the box over
    /// the changed nodes and their cells (bilinear interpolation reads a node's neighbours),
    /// from 1 cm below the lowest height to the top the march starts at; `None` if none did.
    fn seeing_change(&self, before: &[f64], jig: &JigModel) -> Option<Pixels> {
        let g = &jig.surface;
        let (mut i0, mut i1, mut j0, mut j1) = (usize::MAX, 0, usize::MAX, 0);
        let mut lo = f64::MAX;
        for (k, (a, b)) in before.iter().zip(&g.z).enumerate() {
            if a != b {
                let (i, j) = (k / g.n, k % g.n);
                (i0, i1, j0, j1) = (i0.min(i), i1.max(i), j0.min(j), j1.max(j));
                lo = lo.min(*a).min(*b);
            }
        }
        if i0 == usize::MAX {
            return None;
        }
        let last = g.n - 1;
        let (x0, x1) = (g.coord(j0.saturating_sub(1)), g.coord((j1 + 1).min(last)));
        let (y0, y1) = (g.coord(i0.saturating_sub(1)), g.coord((i1 + 1).min(last)));
        let (z0, z1) = (lo - 0.01, jig.jig.dome_top + 0.005);
        Some(self.project(corners([x0, y0, z0], [x1, y1, z1])))
    }

    /// One frame's exposure: dropouts and depth noise drawn pixel by pixel, in row-major order
    /// (the frame is the same whoever asks: a cloud written in place, a Vec, a depth image).
    /// The noise comes from [`NOISE_TABLE`] N(0, 1) draws made once, a frame reading them in
    /// order from a random start: within a frame every pixel has its own draw; drawing ~400k
    /// normals per frame at 30 Hz cost the twin a third of a core.
    pub fn exposure<'a>(&'a self, rng: &'a mut Rng) -> Exposure<'a> {
        let next = rng.below(self.noise.0.len());
        Exposure {
            cam: self,
            rng,
            next,
        }
    }

    /// The point of pixel `k` (row-major) at depth `z`, optical frame.
    fn point(&self, k: usize, z: f64) -> CloudPoint {
        let (uf, vf) = ((k % self.width) as f64, (k / self.width) as f64);
        CloudPoint {
            xyz_m: [
                ((uf - self.cx) / self.fx * z) as f32,
                ((vf - self.cy) / self.fy * z) as f32,
                z as f32,
            ],
        }
    }

    /// Pixel (u, v)'s ray direction in the world (jig axes), depth-parametrised.
    fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        self.pose.rotation * Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// A depth inside the valid range, or infinity (no return).
    fn valid(&self, s: f64) -> f64 {
        if (self.range.0..=self.range.1).contains(&s) {
            s
        } else {
            f64::INFINITY
        }
    }

    /// The pixels that can see a convex body with these corners (jig frame): the image
    /// rectangle around their projections, with a pixel of margin for the f32 rays and
    /// rounding, or the whole image when a corner is not in front of the camera.
    fn project(&self, corners: impl IntoIterator<Item = Point3<f64>>) -> Pixels {
        let to_camera = self.pose.inverse();
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in corners {
            let c = to_camera * (p + self.jig);
            if c.z <= 1e-6 {
                return (0..self.height, 0..self.width);
            }
            let (u, v) = (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy);
            (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
        }
        let clamp = |x: f64, n: usize| x.clamp(0.0, n as f64) as usize;
        (
            clamp(v0.floor() - 1.0, self.height)..clamp(v1.ceil() + 2.0, self.height),
            clamp(u0.floor() - 1.0, self.width)..clamp(u1.ceil() + 2.0, self.width),
        )
    }
}

/// Image rows and columns.
type Pixels = (std::ops::Range<usize>, std::ops::Range<usize>);

/// The eight corners of the axis-aligned box from `lo` to `hi`.
fn corners(lo: [f64; 3], hi: [f64; 3]) -> [Point3<f64>; 8] {
    std::array::from_fn(|i| {
        let pick = |axis: usize| {
            if i >> axis & 1 == 0 {
                lo[axis]
            } else {
                hi[axis]
            }
        };
        Point3::new(pick(0), pick(1), pick(2))
    })
}

/// The depth at which the ray from `origin` along `d` (jig frame, depth-parametrised) meets
/// the part, whose pose in the jig frame `inv` inverts (`origin` already in the part's frame).
fn part_hit(
    mesh: &TriMesh,
    inv: &Isometry3<f64>,
    origin: &Point3<f64>,
    d: &Vector3<f64>,
) -> Option<f64> {
    let dl = inv.rotation * d;
    let ray = Ray::new(
        Vector::new(origin.x as f32, origin.y as f32, origin.z as f32),
        Vector::new(dl.x as f32, dl.y as f32, dl.z as f32),
    );
    mesh.cast_local_ray(&ray, 10.0, true).map(f64::from)
}

/// A dropped pixel.
pub const NO_POINT: CloudPoint = CloudPoint {
    xyz_m: [f32::NAN; 3],
};

/// One frame's draws of dropouts and noise ([`Camera::exposure`]); pixels are asked for in
/// row-major order, each once.
#[derive(Debug)]
pub struct Exposure<'a> {
    cam: &'a Camera,
    rng: &'a mut Rng,
    next: usize,
}

impl Exposure<'_> {
    /// The next pixel's noisy depth from its noiseless one, m; `None` when dropped or without
    /// a return.
    pub fn depth(&mut self, noiseless: Option<f64>) -> Option<f64> {
        let cam = self.cam;
        if self.rng.uniform() < cam.dropout {
            return None;
        }
        let z = noiseless?;
        let table = &cam.noise.0;
        let z = z + cam.noise_k * z * z * f64::from(table[self.next]);
        self.next = (self.next + 1) % table.len();
        Some(z)
    }

    /// Pixel `k` of `image` as a point of the organized cloud (NaN: no point).
    #[inline]
    pub fn point(&mut self, image: &DepthImage, k: usize) -> CloudPoint {
        match self.depth(image.noiseless(k)) {
            Some(z) => self.cam.point(k, z),
            None => NO_POINT,
        }
    }

    /// Pixel `k` of `image` as a Z16 depth in `units_m` (0: no depth), as a RealSense reports
    /// it.
    pub fn z16(&mut self, image: &DepthImage, k: usize, units_m: f64) -> u16 {
        match self.depth(image.noiseless(k)) {
            Some(z) => (z / units_m).round().clamp(1.0, f64::from(u16::MAX)) as u16,
            None => 0,
        }
    }
}

/// The camera's noiseless depth image of the scene it last rendered: what
/// [`Camera::render_with`] keeps between frames so that a still scene costs only its noise.
#[derive(Debug, Clone, Default)]
pub struct DepthImage {
    /// The membrane's heights the image was cast against.
    surface: Vec<f64>,
    /// Per pixel (row-major): the ray's depth to the membrane or the table, m (∞: none).
    jig_hit: Vec<f64>,
    /// The part it was cast with: its pose, bounding box and vertex count.
    part_key: Option<(Isometry3<f64>, [f32; 6], usize)>,
    /// The pixels the part's cast covered.
    part_px: Pixels,
    /// Per pixel: the first surface's depth inside the valid range, m (∞: no return).
    depth: Vec<f64>,
}

impl DepthImage {
    /// Pixel `k`'s noiseless depth, m, if it has a return.
    #[inline]
    pub fn noiseless(&self, k: usize) -> Option<f64> {
        self.depth.get(k).copied().filter(|z| z.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The frame as the camera sees it pixel by pixel through [`Camera::depth`], nothing kept.
    fn reference(
        cam: &Camera,
        jig: &JigModel,
        part: Option<(&TriMesh, &Isometry3<f64>)>,
        rng: &mut Rng,
    ) -> Vec<CloudPoint> {
        let mut e = cam.exposure(rng);
        (0..cam.width * cam.height)
            .map(|k| {
                let z = cam.depth(jig, part, (k % cam.width) as f64, (k / cam.width) as f64);
                e.depth(z).map_or(NO_POINT, |z| cam.point(k, z))
            })
            .collect()
    }

    #[test]
    fn a_kept_depth_image_gives_the_frames_a_fresh_cast_gives() {
        let cell = CellConfig::default();
        let mut cam = Camera::new(&cell);
        // A quarter of the resolution, the same field of view.
        (cam.width, cam.height) = (cam.width / 4, cam.height / 4);
        (cam.fx, cam.fy, cam.cx, cam.cy) = (cam.fx / 4.0, cam.fy / 4.0, cam.cx / 4.0, cam.cy / 4.0);
        let (v, t) = parry3d::shape::Cuboid::new(Vector::new(0.02, 0.01, 0.005)).to_trimesh();
        let block = TriMesh::new(v, t).unwrap();
        let (v, t) = parry3d::shape::Cuboid::new(Vector::new(0.01, 0.01, 0.01)).to_trimesh();
        let cube = TriMesh::new(v, t).unwrap();
        let above = Isometry3::translation(0.0, 0.0, 0.08);
        let tilted = Isometry3::new(Vector3::new(0.01, -0.02, 0.06), Vector3::new(0.3, 0.1, 0.5));
        let mut jig = JigModel::new(&cell);
        let top = jig.jig.dome_top;
        let edge = jig.surface.half - 0.01;
        let (jam, reset) = (
            cell.jig.jam_threshold_kpa - 5.0,
            cell.twin.reset_pressure_kpa + 1.0,
        );
        type Scene<'a> = (
            Option<(f64, Option<[f64; 3]>)>,
            Option<(&'a TriMesh, &'a Isometry3<f64>)>,
        );
        // Still, the part arriving and moving, a soft press (a local change) made deeper,
        // the jam (everywhere), the part swapped for another at the same pose, the reset, a
        // press at the grid's edge, the part gone.
        let scenes: [Scene; 11] = [
            (None, None),
            (None, None),
            (None, Some((&block, &above))),
            (None, Some((&block, &tilted))),
            (
                Some((0.0, Some([0.03, 0.01, top - 0.008]))),
                Some((&block, &tilted)),
            ),
            (
                Some((0.0, Some([0.03, 0.01, top - 0.015]))),
                Some((&block, &tilted)),
            ),
            (Some((jam, None)), Some((&block, &tilted))),
            (None, Some((&cube, &tilted))),
            (Some((reset, None)), Some((&cube, &tilted))),
            (Some((0.0, Some([edge, -0.02, 0.0]))), Some((&cube, &above))),
            (None, None),
        ];
        let (mut a, mut b) = (Rng::new(11), Rng::new(11));
        let (mut image, mut kept) = (DepthImage::default(), Vec::new());
        for (k, (step, part)) in scenes.into_iter().enumerate() {
            if let Some((kpa, stamp)) = step {
                jig.step(0.01, kpa, stamp);
            }
            cam.render_with(&mut image, &jig, part, &mut a, &mut kept);
            let fresh = reference(&cam, &jig, part, &mut b);
            let valid = |f: &[CloudPoint]| f.iter().filter(|p| p.xyz_m[2].is_finite()).count();
            assert!(valid(&fresh) > cam.width * cam.height / 2, "scene {k}");
            // Bit for bit, NaN pixels included.
            let bits = |f: &[CloudPoint]| -> Vec<[u32; 3]> {
                f.iter().map(|p| p.xyz_m.map(f32::to_bits)).collect()
            };
            assert!(
                bits(&kept) == bits(&fresh),
                "scene {k}: {} vs {} points",
                valid(&kept),
                valid(&fresh)
            );
        }
    }

    #[test]
    fn cloud_of_the_undisturbed_dome_matches_the_analytic_surface_within_its_noise() {
        let cell = CellConfig::default();
        let jig = JigModel::new(&cell);
        let cam = Camera::new(&cell);
        let mut rng = Rng::new(3);
        let mut pts = Vec::new();
        cam.render(&jig, None, &mut rng, &mut pts);
        let n_px = cam.width * cam.height;
        assert_eq!(pts.len(), n_px, "organized: a point per pixel");
        pts.retain(|p| p.xyz_m[2].is_finite());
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
