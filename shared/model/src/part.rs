//! Parts: the paper's ten parametric models (its Table I) built as closed triangle meshes, and
//! user meshes, each with its mass properties.
//!
//! Parametric parts are solids of revolution (a closed (r, z) profile turned about z, where the
//! outer radius may follow a square or a toothed outline) or extrusions of a plane polygon. They
//! are built to the table's W × L × H and their density follows from the table's mass.

use crate::mesh::{self, Mesh, MeshError, VolumeMoments};
use nalgebra::{Matrix3, Point3};
use softjig_shared::config::{PartConfig, PartModel};
use std::f64::consts::{PI, TAU};

/// A part ready for planning: its surface, mass and mass properties in its own frame.
#[derive(Debug, Clone)]
pub struct Part {
    /// The catalog id.
    pub id: String,
    /// The human name.
    pub name: String,
    /// The closed, outward-wound surface, part frame, m (origin at the bounding box's centre
    /// for parametric parts; a mesh keeps its own origin).
    pub mesh: Mesh,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Volume, m³ (of the convex hull for open bodies).
    pub volume_m3: f64,
    /// Centre of mass, part frame, m (overridden when the part's TOML says so).
    pub com: Point3<f64>,
    /// Inertia about the COM, kg m².
    pub inertia: Matrix3<f64>,
    /// What was repaired or approximated on the way.
    pub warnings: Vec<String>,
}

/// The densities a part may have, kg/m³: from a foam (a hollow part over its hull's volume
/// is lighter than its material) to tungsten.
pub const DENSITY_KG_M3: (f64, f64) = (20.0, 20000.0);

impl Part {
    /// Builds the part from its catalog entry; `jig_diameter_m` bounds its size.
    pub fn build(cfg: &PartConfig, jig_diameter_m: f64) -> Result<Self, MeshError> {
        let source = cfg.source.as_path();
        let invalid = |reason: String| MeshError::Invalid {
            path: source.to_path_buf(),
            reason,
        };
        let mut mesh = match &cfg.model {
            PartModel::Mesh { file, unit } => mesh::load(file, unit.to_metres())?,
            model => parametric(
                model,
                size_m(cfg).ok_or_else(|| invalid("a parametric part needs size_mm".into()))?,
            )
            .map_err(invalid)?,
        };
        let (report, bodies) = mesh::repair(&mut mesh, 1e-6, source)?;
        let mut warnings = report.warnings();
        // Closed bodies by their own surface, open ones by their convex hull.
        let mut moments = VolumeMoments::zero();
        for (tris, closed) in &bodies {
            if *closed {
                moments = moments.plus(VolumeMoments::of_triangles(&mesh, tris.iter().copied()));
            } else {
                let pts: Vec<Point3<f64>> = tris.iter().flat_map(|&t| mesh.corners(t)).collect();
                let hull = mesh::convex_hull(&pts);
                moments = moments.plus(VolumeMoments::of_triangles(&hull, 0..hull.triangles.len()));
            }
        }
        let (lo, hi) = mesh.bounds();
        let extent = hi - lo;
        if moments.volume.is_nan() || moments.volume <= 1e-12 {
            return Err(invalid(format!(
                "zero or negative volume ({:.3e} m³): a flat or degenerate mesh",
                moments.volume
            )));
        }
        if extent.min() < 1e-4 {
            return Err(invalid(format!(
                "degenerate: thinner than 0.1 mm ({:.3} mm)",
                extent.min() * 1e3
            )));
        }
        if extent.max() > jig_diameter_m {
            return Err(invalid(format!(
                "larger than the jig: {:.1} mm across, the ring is {:.1} mm",
                extent.max() * 1e3,
                jig_diameter_m * 1e3
            )));
        }
        if let (Some(size), PartModel::Mesh { .. }) = (size_m(cfg), &cfg.model) {
            let mut want = size;
            let mut have = [extent.x, extent.y, extent.z];
            want.sort_by(f64::total_cmp);
            have.sort_by(f64::total_cmp);
            if want
                .iter()
                .zip(&have)
                .any(|(w, h)| (w - h).abs() > 0.05 * w)
            {
                return Err(invalid(format!(
                    "the mesh measures {:.1} x {:.1} x {:.1} mm, size_mm says {:.1} x {:.1} x {:.1} mm (5 % allowed)",
                    have[0] * 1e3,
                    have[1] * 1e3,
                    have[2] * 1e3,
                    want[0] * 1e3,
                    want[1] * 1e3,
                    want[2] * 1e3
                )));
            }
        }
        let mass_kg = cfg.mass_g * 1e-3;
        let density = mass_kg / moments.volume;
        if !(DENSITY_KG_M3.0..=DENSITY_KG_M3.1).contains(&density) {
            return Err(invalid(format!(
                "{} g over {:.3} cm³ is {density:.3e} kg/m³, outside what a solid part weighs \
                 ({}..{} kg/m³, foam to tungsten): is the mass or the mesh's unit wrong?",
                cfg.mass_g,
                moments.volume * 1e6,
                DENSITY_KG_M3.0,
                DENSITY_KG_M3.1
            )));
        }
        let mut com = moments.centroid();
        let inertia = moments.inertia_about_centroid(mass_kg);
        if let Some(c) = cfg.com_override_mm {
            let c = Point3::new(c[0], c[1], c[2]) * 1e-3;
            warnings.push(format!(
                "COM overridden: {:.1} mm from the geometric one",
                (c - com).norm() * 1e3
            ));
            com = c;
        }
        Ok(Self {
            id: cfg.id.clone(),
            name: cfg.name.clone(),
            mesh,
            mass_kg,
            volume_m3: moments.volume,
            com,
            inertia,
            warnings,
        })
    }

    /// A solid of uniform `density_kg_m3` bounded by the closed `mesh` (repaired, then moved so
    /// that its COM is the part frame's origin): for tests and studies of shapes that are not
    /// in the catalog.
    pub fn solid(id: &str, mut mesh: Mesh, density_kg_m3: f64) -> Result<Self, MeshError> {
        mesh::repair(&mut mesh, 1e-9, std::path::Path::new(id))?;
        let m = VolumeMoments::of_triangles(&mesh, 0..mesh.triangles.len());
        mesh.translate(-m.centroid().coords);
        let m = VolumeMoments::of_triangles(&mesh, 0..mesh.triangles.len());
        let mass_kg = m.volume * density_kg_m3;
        Ok(Self {
            id: id.into(),
            name: id.into(),
            mesh,
            mass_kg,
            volume_m3: m.volume,
            com: Point3::origin(),
            inertia: m.inertia_about_centroid(mass_kg),
            warnings: vec![],
        })
    }

    /// The density implied by the mass and the volume, kg/m³.
    pub fn density(&self) -> f64 {
        self.mass_kg / self.volume_m3
    }

    /// The axis of an axisymmetric part (two principal moments of inertia within 2 %), part
    /// frame; `None` for a part without one. A turn about it is neither visible nor a
    /// misplacement, so placement errors compare this axis.
    pub fn symmetry_axis(&self) -> Option<nalgebra::Vector3<f64>> {
        let eig = self.inertia.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let m = order.map(|k| eig.eigenvalues[k]);
        let close = |a: f64, b: f64| (a - b).abs() <= 0.02 * a.abs().max(b.abs());
        if close(m[0], m[1]) && !close(m[1], m[2]) {
            Some(eig.eigenvectors.column(order[2]).into_owned())
        } else if close(m[1], m[2]) && !close(m[0], m[1]) {
            Some(eig.eigenvectors.column(order[0]).into_owned())
        } else {
            None
        }
    }

    /// Position and angle error of `actual` against `planned` (part frame → jig frame), with
    /// the angle taken between symmetry axes for an axisymmetric part.
    pub fn pose_error(
        &self,
        planned: &nalgebra::Isometry3<f64>,
        actual: &nalgebra::Isometry3<f64>,
    ) -> (f64, f64) {
        let position = (actual * self.com - planned * self.com).norm();
        let angle = match self.symmetry_axis() {
            Some(a) => (planned.rotation * a).angle(&(actual.rotation * a)),
            None => (planned.rotation.inverse() * actual.rotation).angle(),
        };
        (position, angle)
    }

    /// The turns about the COM that map the part's mesh onto itself (part frame, the identity
    /// first): half turns about its principal axes and its frame's axes, and quarter turns
    /// about a principal axis whose other two moments are equal and about its frame's axes,
    /// kept when its vertices land within 0.3 mm of its surface on average. A block turned end for end, a pulley face down or up: the camera and the fingers
    /// cannot tell those apart, and neither should an error that judges what the cell believes.
    /// A body of revolution's turns about its axis are [`symmetry_axis`](Self::symmetry_axis)'s.
    pub fn discrete_symmetries(&self) -> Vec<nalgebra::Isometry3<f64>> {
        use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion};
        let eig = self.inertia.symmetric_eigen();
        let close = |a: f64, b: f64| (a - b).abs() <= 0.02 * a.abs().max(b.abs());
        let about_com = |r: UnitQuaternion<f64>| {
            Translation3::from(self.com.coords) * r * Translation3::from(-self.com.coords)
        };
        let mut candidates: Vec<UnitQuaternion<f64>> = Vec::new();
        let mut add = |q: UnitQuaternion<f64>| {
            if !candidates.iter().any(|c| c.angle_to(&q) < 1e-6) {
                candidates.push(q);
            }
        };
        let turns = |axis: &Unit<nalgebra::Vector3<f64>>, quarter: bool| {
            let fractions: &[f64] = if quarter { &[1.0, 0.5, 1.5] } else { &[1.0] };
            fractions
                .iter()
                .map(|f| UnitQuaternion::from_axis_angle(axis, f * std::f64::consts::PI))
                .collect::<Vec<_>>()
        };
        for k in 0..3 {
            let axis = Unit::new_normalize(eig.eigenvectors.column(k).into_owned());
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            for q in turns(&axis, close(eig.eigenvalues[i], eig.eigenvalues[j])) {
                add(q);
            }
        }
        // The part frame's own axes too: where the moments are all equal (a cube) the
        // principal axes are any three, and a modelled part is drawn along its frame's.
        for axis in [
            nalgebra::Vector3::x_axis(),
            nalgebra::Vector3::y_axis(),
            nalgebra::Vector3::z_axis(),
        ] {
            for q in turns(&axis, true) {
                add(q);
            }
        }
        let Some(shape) = self.mesh.trimesh() else {
            return vec![Isometry3::identity()];
        };
        // At most 2000 vertices, each turned and measured to the surface (the mesh's BVH).
        let v = &self.mesh.vertices;
        let stride = v.len() / 2000 + 1;
        let maps_onto_itself = |t: &Isometry3<f64>| {
            use parry3d::query::PointQuery;
            let (mut sum, mut n) = (0.0, 0usize);
            for p in v.iter().step_by(stride) {
                let q = t * p;
                let at = parry3d::math::Vector::new(q.x as f32, q.y as f32, q.z as f32);
                sum += f64::from(shape.distance_to_local_point(at, false));
                n += 1;
            }
            sum / n.max(1) as f64 <= 3e-4
        };
        std::iter::once(Isometry3::identity())
            .chain(
                candidates
                    .into_iter()
                    .map(about_com)
                    .filter(maps_onto_itself),
            )
            .collect()
    }

    /// [`pose_error`](Self::pose_error) up to `symmetries` ([`discrete_symmetries`](Self::discrete_symmetries)):
    /// the least error of `actual` against `planned` turned by any of them.
    pub fn pose_error_up_to(
        &self,
        symmetries: &[nalgebra::Isometry3<f64>],
        planned: &nalgebra::Isometry3<f64>,
        actual: &nalgebra::Isometry3<f64>,
    ) -> (f64, f64) {
        symmetries
            .iter()
            .map(|s| self.pose_error(&(planned * s), actual))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.total_cmp(&b.0)))
            .unwrap_or_else(|| self.pose_error(planned, actual))
    }

    /// The largest distance of a vertex from the COM, m (the default torque scale).
    pub fn radius_about_com(&self) -> f64 {
        self.mesh
            .vertices
            .iter()
            .map(|v| (v - self.com).norm())
            .fold(0.0, f64::max)
    }
}

fn size_m(cfg: &PartConfig) -> Option<[f64; 3]> {
    cfg.size_mm.map(|s| s.map(|v| v * 1e-3))
}

/// How the outer radius of a lathe profile vertex follows the angle.
#[derive(Debug, Clone, Copy)]
enum Outline {
    Circle,
    /// A square of half-side r (corners on the diagonals).
    Square,
    /// `n` rounded teeth of `depth` (m) cut into the radius.
    Teeth(u32, f64),
}

impl Outline {
    fn radius(self, r: f64, theta: f64) -> f64 {
        match self {
            Outline::Circle => r,
            Outline::Square => r / theta.cos().abs().max(theta.sin().abs()),
            Outline::Teeth(n, depth) => r - depth * 0.5 * (1.0 - (n as f64 * theta).cos()),
        }
    }
}

/// A solid of revolution about z from a closed (r, z, outline) profile; r = 0 vertices are poles.
fn lathe(profile: &[(f64, f64, Outline)], segments: usize) -> Mesh {
    let mut mesh = Mesh::default();
    let mut rings: Vec<Vec<u32>> = Vec::new();
    for &(r, z, outline) in profile {
        if r <= 0.0 {
            mesh.vertices.push(Point3::new(0.0, 0.0, z));
            rings.push(vec![(mesh.vertices.len() - 1) as u32; segments]);
            continue;
        }
        let ring = (0..segments)
            .map(|j| {
                let th = TAU * j as f64 / segments as f64;
                let rr = outline.radius(r, th);
                mesh.vertices
                    .push(Point3::new(rr * th.cos(), rr * th.sin(), z));
                (mesh.vertices.len() - 1) as u32
            })
            .collect();
        rings.push(ring);
    }
    for k in 0..profile.len() {
        let (a, b) = (&rings[k], &rings[(k + 1) % profile.len()]);
        for j in 0..segments {
            let jn = (j + 1) % segments;
            for tri in [[a[j], a[jn], b[jn]], [a[j], b[jn], b[j]]] {
                if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
                    mesh.triangles.push(tri);
                }
            }
        }
    }
    mesh
}

/// Extrudes the simple polygon `outline` (in the (y, z) plane) along x over `width`.
fn extrude_x(outline: &[[f64; 2]], width: f64) -> Result<Mesh, String> {
    let n = outline.len();
    let mut mesh = Mesh::default();
    for x in [0.0, width] {
        for p in outline {
            mesh.vertices.push(Point3::new(x, p[0], p[1]));
        }
    }
    let caps = ear_clip(outline)?;
    for [a, b, c] in &caps {
        mesh.triangles.push([*a, *b, *c]);
        mesh.triangles
            .push([*a + n as u32, *c + n as u32, *b + n as u32]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        let (a, b, c, d) = (i as u32, j as u32, (j + n) as u32, (i + n) as u32);
        mesh.triangles.push([a, d, c]);
        mesh.triangles.push([a, c, b]);
    }
    Ok(mesh)
}

/// Triangulates a simple polygon by ear clipping (any winding).
fn ear_clip(poly: &[[f64; 2]]) -> Result<Vec<[u32; 3]>, String> {
    let area: f64 = (0..poly.len())
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum();
    let sign = area.signum();
    let cross = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    let mut idx: Vec<usize> = (0..poly.len()).collect();
    let mut out = Vec::new();
    while idx.len() > 3 {
        let m = idx.len();
        let ear = (0..m).find(|&k| {
            let (a, b, c) = (
                poly[idx[(k + m - 1) % m]],
                poly[idx[k]],
                poly[idx[(k + 1) % m]],
            );
            if cross(a, b, c) * sign <= 1e-15 {
                return false;
            }
            idx.iter().all(|&o| {
                let p = poly[o];
                p == a
                    || p == b
                    || p == c
                    || !(cross(a, b, p) * sign >= 0.0
                        && cross(b, c, p) * sign >= 0.0
                        && cross(c, a, p) * sign >= 0.0)
            })
        });
        let Some(k) = ear else {
            return Err("outline is not a simple polygon".into());
        };
        out.push([
            idx[(k + m - 1) % m] as u32,
            idx[k] as u32,
            idx[(k + 1) % m] as u32,
        ]);
        idx.remove(k);
    }
    out.push([idx[0] as u32, idx[1] as u32, idx[2] as u32]);
    Ok(out)
}

/// Builds a parametric part to `size` (W, L, H in m), centred on its bounding box.
fn parametric(model: &PartModel, size: [f64; 3]) -> Result<Mesh, String> {
    use Outline::{Circle, Square, Teeth};
    let [w, l, h] = size;
    let mm = 1e-3;
    let need = |ok: bool, what: &str| if ok { Ok(()) } else { Err(what.to_string()) };
    let r = w.min(l) / 2.0;
    let mut mesh = match *model {
        PartModel::Sprocket { teeth, bore_mm } => {
            need(teeth >= 3, "sprocket: teeth must be at least 3")?;
            let (rb, plate, hub) = (bore_mm * mm / 2.0, (h / 3.0).min(6.0 * mm), r / 2.0);
            need(rb < hub * 0.9, "sprocket: bore larger than the hub")?;
            let tooth = (PI * 2.0 * r / teeth as f64 * 0.5).min(4.0 * mm);
            let t = Teeth(teeth, tooth);
            lathe(
                &[
                    (rb, 0.0, Circle),
                    (r, 0.0, t),
                    (r, plate, t),
                    (hub, plate, Circle),
                    (hub, h, Circle),
                    (rb, h, Circle),
                ],
                (teeth as usize * 4).max(64),
            )
        }
        PartModel::BearingHolder {
            flange_thickness_mm,
            bore_mm,
        } => {
            let (rb, t, boss) = (bore_mm * mm / 2.0, flange_thickness_mm * mm, r * 0.75);
            need(
                t < h && rb < boss * 0.9,
                "bearing holder: flange or bore too large",
            )?;
            lathe(
                &[
                    (rb, 0.0, Circle),
                    (r, 0.0, Square),
                    (r, t, Square),
                    (boss, t, Circle),
                    (boss, h, Circle),
                    (rb, h, Circle),
                ],
                64,
            )
        }
        PartModel::TimingPulley {
            teeth,
            flange_thickness_mm,
            bore_mm,
        } => {
            let (rb, t) = (bore_mm * mm / 2.0, flange_thickness_mm * mm);
            let body = r - 2.0 * mm;
            need(
                teeth >= 3 && 2.0 * t < h && rb < body * 0.8,
                "timing pulley: bad proportions",
            )?;
            let tt = Teeth(teeth, 1.0 * mm);
            lathe(
                &[
                    (rb, 0.0, Circle),
                    (r, 0.0, Circle),
                    (r, t, Circle),
                    (body, t, tt),
                    (body, h - t, tt),
                    (r, h - t, Circle),
                    (r, h, Circle),
                    (rb, h, Circle),
                ],
                (teeth as usize * 4).max(64),
            )
        }
        PartModel::TerminalBlock { poles } => {
            need(
                (1..=24).contains(&poles),
                "terminal block: poles must be 1..=24",
            )?;
            // Cross-section in (y, z): a bar with one screw well per pole cut into its top.
            let pitch = l / poles as f64;
            let (well, depth) = (pitch * 0.6, h * 0.3);
            let mut outline = vec![[0.0, 0.0], [l, 0.0]];
            for k in (0..poles).rev() {
                let c = (k as f64 + 0.5) * pitch;
                let (hi_x, lo_x) = (c + well / 2.0, c - well / 2.0);
                if k + 1 == poles {
                    outline.push([l, h]);
                }
                outline.extend([[hi_x, h], [hi_x, h - depth], [lo_x, h - depth], [lo_x, h]]);
            }
            outline.push([0.0, h]);
            extrude_x(&outline, w)?
        }
        PartModel::LBracket { thickness_mm } => {
            let t = thickness_mm * mm;
            need(
                t < l.min(h) / 2.0,
                "L-bracket: plate thicker than half its size",
            )?;
            extrude_x(&[[0.0, 0.0], [l, 0.0], [l, t], [t, t], [t, h], [0.0, h]], w)?
        }
        PartModel::IdlerPulley { bore_mm } => {
            let rb = bore_mm * mm / 2.0;
            need(rb < r * 0.8, "idler pulley: bore too large")?;
            let lip = (h * 0.15).min(1.5 * mm);
            lathe(
                &[
                    (rb, 0.0, Circle),
                    (r - lip, 0.0, Circle),
                    (r, lip, Circle),
                    (r, h - lip, Circle),
                    (r - lip, h, Circle),
                    (rb, h, Circle),
                ],
                64,
            )
        }
        PartModel::Shaft => lathe(
            &[
                (0.0, 0.0, Circle),
                (r, 0.0, Circle),
                (r, h, Circle),
                (0.0, h, Circle),
            ],
            48,
        ),
        PartModel::GearedMotor {
            shaft_diameter_mm,
            shaft_length_mm,
        } => {
            // Along y (L): a can and gearbox of the table's diameter, then the output shaft.
            let (rs, ls) = (shaft_diameter_mm * mm / 2.0, shaft_length_mm * mm);
            let rr = w.min(h) / 2.0;
            need(
                rs < rr && ls < l * 0.5,
                "geared motor: shaft larger than the body",
            )?;
            let mut m = lathe(
                &[
                    (0.0, 0.0, Circle),
                    (rr, 0.0, Circle),
                    (rr, l - ls, Circle),
                    (rs, l - ls, Circle),
                    (rs, l, Circle),
                    (0.0, l, Circle),
                ],
                48,
            );
            for v in &mut m.vertices {
                *v = Point3::new(v.x, v.z, -v.y);
            }
            m
        }
        PartModel::RoundBeltPulley {
            groove_depth_mm,
            bore_mm,
        } => {
            let (rb, g) = (bore_mm * mm / 2.0, groove_depth_mm * mm);
            need(
                rb < (r - g) * 0.8 && g < h / 2.0,
                "round-belt pulley: bad proportions",
            )?;
            let (z1, z2) = (h / 2.0 - g, h / 2.0 + g);
            lathe(
                &[
                    (rb, 0.0, Circle),
                    (r, 0.0, Circle),
                    (r, z1, Circle),
                    (r - g, h / 2.0, Circle),
                    (r, z2, Circle),
                    (r, h, Circle),
                    (rb, h, Circle),
                ],
                72,
            )
        }
        PartModel::Mesh { .. } => return Err("not a parametric model".into()),
    };
    // Exactly the table's box (outlines like an odd tooth count fall a fraction short of it).
    let (lo, hi) = mesh.bounds();
    let centre = (lo.coords + hi.coords) / 2.0;
    let extent = hi - lo;
    for v in &mut mesh.vertices {
        for i in 0..3 {
            v[i] = (v[i] - centre[i]) * size[i] / extent[i];
        }
    }
    // The builders wind consistently; turn the whole surface outward when the profile ran the
    // other way round.
    if VolumeMoments::of_triangles(&mesh, 0..mesh.triangles.len()).volume < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    Ok(mesh)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::path::Path;

    pub(crate) fn catalog() -> Vec<PartConfig> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/parts");
        softjig_shared::config::PartCatalog::load_dir(&dir)
            .unwrap()
            .parts
    }

    /// A box maps onto itself by its three half turns; a cube by its quarter turns too; a
    /// box with one corner pulled up by none but the identity. An error up to them is the turn left after the best.
    #[test]
    fn a_part_turned_by_its_own_symmetry_is_no_error_up_to_it() {
        use nalgebra::{Isometry3, UnitQuaternion, Vector3};
        let plate = Part::solid("plate", Mesh::cuboid([0.04, 0.024, 0.008]), 2700.0).unwrap();
        assert_eq!(plate.discrete_symmetries().len(), 4);
        let cube = Part::solid("cube", Mesh::cuboid([0.02, 0.02, 0.02]), 2700.0).unwrap();
        // Its frame's half and quarter turns, and whichever other turns its (arbitrary, all
        // moments equal) principal axes happen to be.
        assert!(cube.discrete_symmetries().len() >= 10);
        // One corner of a box pulled up 5 mm: no turn maps it onto itself.
        let mut mesh = Mesh::cuboid([0.03, 0.02, 0.01]);
        let corner = (0..mesh.vertices.len())
            .max_by(|&a, &b| {
                let s = |v: &nalgebra::Point3<f64>| v.x + v.y + v.z;
                s(&mesh.vertices[a]).total_cmp(&s(&mesh.vertices[b]))
            })
            .unwrap();
        mesh.vertices[corner].z += 0.005;
        let pulled = Part::solid("pulled", mesh, 2700.0).unwrap();
        assert_eq!(pulled.discrete_symmetries().len(), 1, "only the identity");
        let sym = plate.discrete_symmetries();
        let planned = Isometry3::translation(0.1, 0.0, 0.0);
        let turned = planned
            * Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI + 0.03),
            );
        let (_, plain) = plate.pose_error(&planned, &turned);
        let (moved, left) = plate.pose_error_up_to(&sym, &planned, &turned);
        assert!(plain > 3.0, "{plain}");
        assert!(
            (left - 0.03).abs() < 1e-9 && moved < 1e-12,
            "{left} {moved}"
        );
    }

    #[test]
    fn the_ten_catalog_parts_are_closed_and_match_table_one() {
        let cat = catalog();
        assert_eq!(cat.len(), 10);
        for cfg in cat {
            let part = Part::build(&cfg, 0.11).unwrap();
            assert!(
                part.warnings.is_empty(),
                "{}: a generated part needs no repair: {:?}",
                cfg.id,
                part.warnings
            );
            let (lo, hi) = part.mesh.bounds();
            let size = cfg.size_mm.unwrap();
            for i in 0..3 {
                let got = (hi[i] - lo[i]) * 1e3;
                assert!(
                    (got - size[i]).abs() < 0.05,
                    "{} axis {i}: {got} vs {}",
                    cfg.id,
                    size[i]
                );
            }
            assert!((part.mass_kg - cfg.mass_g * 1e-3).abs() < 1e-12);
            // Plausible solids: between a light polymer and a heavy brass.
            let rho = part.density();
            assert!((500.0..12000.0).contains(&rho), "{}: density {rho}", cfg.id);
            assert!(part.inertia.symmetric_eigenvalues().min() > 0.0);
        }
    }

    #[test]
    fn shaft_mass_properties_match_the_cylinder() {
        let cat = catalog();
        let cfg = cat.iter().find(|c| c.id == "g").unwrap();
        let part = Part::build(cfg, 0.11).unwrap();
        // 48-gon inscribed in r = 5 mm: area = 24 r² sin(2π/48).
        let area = 24.0 * 0.005f64.powi(2) * (TAU / 48.0).sin();
        assert!((part.volume_m3 - area * 0.075).abs() < 1e-12);
        assert!(part.com.coords.norm() < 1e-9);
        let ixx = part.mass_kg * (3.0 * 0.005f64.powi(2) + 0.075f64.powi(2)) / 12.0;
        assert!((part.inertia[(0, 0)] - ixx).abs() / ixx < 0.01);
    }
}
