//! The poses a part comes to rest in on a flat table, and how often: what a tray or a conveyor
//! presents to the arm when the part arrives in no particular orientation (the paper's
//! "randomly oriented target part").
//!
//! Found by dropping, not by geometry alone: the part is released in uniformly random
//! orientations 2 mm above a flat table (its lowest point) and dropped with the twin's drop
//! model ([`crate::drop`]); the poses it settles in are grouped by the part-frame direction that
//! points down (within [`GROUP_RAD`]), so a pose is "which way down", whatever its yaw and
//! position. The quasi-static answer (the hull faces whose COM projection lies inside them,
//! weighted by the solid angle that rolls onto each) gives the same poses; the drops also give
//! how often a real release reaches each, bounce and roll included. An axisymmetric part
//! ([`Part::symmetry_axis`]) is told apart by the angle between down and its axis alone (a turn
//! about the axis is no other pose), and one still rolling when the drop's 4 s run out (a
//! shaft on its side: the viscous contact has little rolling resistance) rests in that pose,
//! counted as rolling. **Limits**: the table is the membrane's contact law (a soft pad, not a
//! hard plate), the drop is short, and any other part still moving after 4 s is counted apart.

use crate::drop::{DropParams, PartSurface, drop_part};
use crate::part::Part;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use softjig_shared::rng::Rng;

/// Two rests whose down directions (part frame) are within this are one pose, rad (10°).
pub const GROUP_RAD: f64 = 0.175;

/// One resting pose of a part on a flat table.
#[derive(Debug, Clone, PartialEq)]
pub struct RestingPose {
    /// The part-frame direction that points down in it (unit; for an axisymmetric part, one
    /// rest's, the pose being its angle to the axis).
    pub down: Vector3<f64>,
    /// The drops that ended in it.
    pub drops: usize,
    /// Of those, how many were still rolling about the axis when the drop ended (an
    /// axisymmetric part only).
    pub rolling: usize,
    /// Its share of the drops that came to rest (rolling included).
    pub fraction: f64,
    /// The COM's height above the table, m (lower is more stable).
    pub com_height_m: f64,
    /// One drop's rest in it (part frame → table frame, the table at z = 0).
    pub example: Isometry3<f64>,
}

/// What [`resting_poses`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct RestingPoses {
    /// The poses, most frequent first.
    pub poses: Vec<RestingPose>,
    /// Drops that had not settled when the drop model stopped (and were not rolling on a
    /// pose of an axisymmetric part).
    pub unsettled: usize,
}

/// Drops `part` `drops` times onto a flat table, each from a uniformly random orientation drawn
/// from `rng` with its lowest point 2 mm up, and groups where it rests.
pub fn resting_poses(
    part: &Part,
    params: &DropParams,
    drops: usize,
    rng: &mut Rng,
) -> Result<RestingPoses, String> {
    let surface = PartSurface::new(part)?;
    let table = crate::drop::table(part.radius_about_com() * 4.0 + 0.02);
    let axis = part.symmetry_axis();
    let mut poses: Vec<RestingPose> = Vec::new();
    let mut unsettled = 0;
    for _ in 0..drops {
        let q = Quaternion::new(rng.normal(), rng.normal(), rng.normal(), rng.normal());
        let r = UnitQuaternion::from_quaternion(q);
        let lowest = part.mesh.lowest(&r);
        let release = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.002 - lowest), r);
        let rest = drop_part(&table, part, &surface, &release, params, rng)?;
        let down = rest.pose.rotation.inverse() * -Vector3::z();
        let com_height = (rest.pose * part.com).z;
        // Still moving when the drop's time ran out: an axisymmetric part rolling on the table
        // rests in its pose; anything else (or a part that fell off, which ends a drop early)
        // is unsettled.
        let rolling = !rest.settled && axis.is_some() && rest.time_s >= 3.99;
        if !rest.settled && !rolling {
            unsettled += 1;
            continue;
        }
        let same = |p: &RestingPose| match axis {
            Some(a) => (p.down.angle(&a) - down.angle(&a)).abs() < GROUP_RAD,
            None => p.down.angle(&down) < GROUP_RAD,
        };
        match poses.iter_mut().find(|p| same(p)) {
            Some(p) => {
                // The running mean of the group's heights (and directions, where a turn
                // about an axis does not make them differ by the turn).
                let n = p.drops as f64;
                if axis.is_none() {
                    p.down = (p.down * n + down).normalize();
                }
                p.com_height_m = (p.com_height_m * n + com_height) / (n + 1.0);
                p.drops += 1;
                p.rolling += usize::from(rolling);
            }
            None => poses.push(RestingPose {
                down,
                drops: 1,
                rolling: usize::from(rolling),
                fraction: 0.0,
                com_height_m: com_height,
                example: rest.pose,
            }),
        }
    }
    let settled: usize = poses.iter().map(|p| p.drops).sum();
    for p in &mut poses {
        p.fraction = p.drops as f64 / settled.max(1) as f64;
    }
    poses.sort_by_key(|p| std::cmp::Reverse(p.drops));
    Ok(RestingPoses { poses, unsettled })
}

/// Hull triangles whose normals are within this are one face, rad.
const COPLANAR_RAD: f64 = 1e-3;

/// A rest of a part on a flat table found from its shape alone: a face of its convex hull with
/// the COM's vertical projection inside it. Every pose a part can rest in on a plane stands on
/// such a face (the plane touches the part at its hull), so these are all the rests there are;
/// [`resting_poses`] says how often drops reach each.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticRest {
    /// The part frame's rotation to the table frame standing on the face (one yaw of it).
    pub rotation: UnitQuaternion<f64>,
    /// The part-frame direction that points down (the face's outward normal).
    pub down: Vector3<f64>,
    /// How far the part must tilt to tip off the face: atan(the COM's projection's distance
    /// to the face's nearest edge / the COM's height), rad.
    pub tipping_rad: f64,
    /// The COM's height above the table, m.
    pub com_height_m: f64,
}

/// Every static rest of `part`, the most stable (largest tipping angle) first, one per pose:
/// faces whose down directions are within [`GROUP_RAD`] are one pose (a CAD mesh's hull breaks
/// a flat face into slivers), and so are the faces of an axisymmetric part
/// ([`Part::symmetry_axis`]) at the same angle to its axis (a cylinder's side facets).
pub fn static_rests(part: &Part) -> Vec<StaticRest> {
    let hull = crate::mesh::convex_hull(&part.mesh.vertices);
    let com = part.com;
    // Group the hull's triangles into faces by their normals.
    let mut faces: Vec<(Vector3<f64>, Vec<usize>)> = Vec::new();
    for t in 0..hull.triangles.len() {
        let n = hull.scaled_normal(t);
        if n.norm() < 1e-15 {
            continue;
        }
        let n = n.normalize();
        match faces.iter_mut().find(|(m, _)| m.angle(&n) < COPLANAR_RAD) {
            Some((_, ts)) => ts.push(t),
            None => faces.push((n, vec![t])),
        }
    }
    let axis = part.symmetry_axis();
    let mut rests: Vec<StaticRest> = Vec::new();
    for (n, ts) in &faces {
        let corners = |t: usize| hull.triangles[t].map(|i| hull.vertices[i as usize]);
        let a0 = corners(ts[0])[0];
        let height = n.dot(&(a0 - com));
        if height <= 0.0 {
            continue;
        }
        // The COM's projection on the face's plane, and its distance inside the face's
        // boundary (the edges of its triangles that no other of its triangles shares).
        let q = com + n * height;
        let edge = |a: u32, b: u32| (a.min(b), a.max(b));
        let mut count: std::collections::BTreeMap<(u32, u32), usize> = Default::default();
        for &t in ts {
            let [i, j, k] = hull.triangles[t];
            for e in [edge(i, j), edge(j, k), edge(k, i)] {
                *count.entry(e).or_default() += 1;
            }
        }
        let mut inside = f64::INFINITY;
        for &t in ts {
            let [i, j, k] = hull.triangles[t];
            for (a, b, c) in [(i, j, k), (j, k, i), (k, i, j)] {
                if count[&edge(a, b)] != 1 {
                    continue;
                }
                let (pa, pb, pc) = (
                    hull.vertices[a as usize],
                    hull.vertices[b as usize],
                    hull.vertices[c as usize],
                );
                let along = pb - pa;
                if along.norm() < 1e-12 {
                    continue;
                }
                let mut inward = n.cross(&along).normalize();
                if inward.dot(&(pc - pa)) < 0.0 {
                    inward = -inward;
                }
                inside = inside.min(inward.dot(&(q - pa)));
            }
        }
        if !(inside > 0.0 && inside.is_finite()) {
            continue;
        }
        let down = *n;
        let rotation =
            UnitQuaternion::rotation_between(&down, &-Vector3::z()).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            });
        let rest = StaticRest {
            rotation,
            down,
            tipping_rad: (inside / height).atan(),
            com_height_m: height,
        };
        let same = |r: &StaticRest| match axis {
            Some(a) => (r.down.angle(&a) - down.angle(&a)).abs() < GROUP_RAD,
            None => r.down.angle(&down) < GROUP_RAD,
        };
        match rests.iter_mut().find(|r| same(r)) {
            Some(r) if r.tipping_rad < rest.tipping_rad => *r = rest,
            Some(_) => {}
            None => rests.push(rest),
        }
    }
    rests.sort_by(|a, b| b.tipping_rad.total_cmp(&a.tipping_rad));
    rests
}

/// Which of `rests` (each a part frame → table rotation) the part at `rotation` lies in: the
/// one whose down direction is nearest its own, or, for a body of revolution ([`Part::symmetry_axis`]),
/// whose down direction makes the nearest angle with the axis (a turn about the axis is no other
/// rest). `None` for no rests.
pub fn nearest_rest(
    part: &Part,
    rests: &[UnitQuaternion<f64>],
    rotation: &UnitQuaternion<f64>,
) -> Option<usize> {
    let down = rotation.inverse() * -Vector3::z();
    let axis = part.symmetry_axis();
    let off = |q: &UnitQuaternion<f64>| {
        let d = q.inverse() * -Vector3::z();
        match axis {
            Some(a) => (d.angle(&a) - down.angle(&a)).abs(),
            None => d.angle(&down),
        }
    };
    (0..rests.len()).min_by(|&a, &b| off(&rests[a]).total_cmp(&off(&rests[b])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;
    use softjig_shared::config::CellConfig;

    #[test]
    fn a_box_rests_on_its_faces_and_most_often_on_its_largest() {
        // 40 x 24 x 8 mm of aluminium: a plate that lands on its broad faces more often than
        // on its sides and ends.
        let (sx, sy, sz) = (0.04, 0.024, 0.008);
        let part = Part::solid("plate", Mesh::cuboid([sx, sy, sz]), 2700.0).unwrap();
        let params = DropParams::from_config(&CellConfig::default(), crate::drop::WhatIf::None);
        let found = resting_poses(&part, &params, 24, &mut Rng::new(3)).unwrap();
        let settled: usize = found.poses.iter().map(|p| p.drops).sum();
        assert!(settled >= 20, "{found:?}");
        for p in &found.poses {
            // Face down: the down direction is a face normal, the COM half the face's
            // thickness up.
            let axis = p.down.iamax();
            assert!(
                p.down[axis].abs() > 0.99,
                "{:?} is no face's normal",
                p.down
            );
            let half = [sx, sy, sz][axis] / 2.0;
            assert!(
                (p.com_height_m - half).abs() < 1e-3,
                "resting on the face normal to {axis}: COM {:.2} mm up, not {:.2}",
                p.com_height_m * 1e3,
                half * 1e3
            );
        }
        let broad: f64 = found
            .poses
            .iter()
            .filter(|p| p.down.iamax() == 2)
            .map(|p| p.fraction)
            .sum();
        assert!(
            broad > 0.5,
            "on its broad faces {broad:.2} of the time: {found:?}"
        );
        assert!((found.poses.iter().map(|p| p.fraction).sum::<f64>() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_box_stands_on_each_of_its_six_faces_the_broad_ones_the_most_stable() {
        let (sx, sy, sz) = (0.04, 0.024, 0.008);
        let part = Part::solid("plate", Mesh::cuboid([sx, sy, sz]), 2700.0).unwrap();
        let rests = static_rests(&part);
        assert_eq!(rests.len(), 6, "{rests:?}");
        for r in &rests[..2] {
            assert!(r.down.z.abs() > 0.999, "the broad faces first: {rests:?}");
            // atan((12 mm to the nearest edge) / (4 mm up)).
            assert!((r.tipping_rad - (0.012f64 / 0.004).atan()).abs() < 1e-6);
            assert!((r.com_height_m - 0.004).abs() < 1e-6);
            // Standing on it: the face points down, the COM its height over the table.
            let down = r.rotation * r.down;
            assert!((down + Vector3::z()).norm() < 1e-9, "{down:?}");
        }
        // The ends, 40 mm apart, are the least stable: atan(4 mm / 20 mm).
        let last = rests.last().unwrap();
        assert!(last.down.x.abs() > 0.999, "{rests:?}");
        assert!((last.tipping_rad - (0.004f64 / 0.02).atan()).abs() < 1e-6);
    }

    /// A leaning block, its top 30 mm over from its base: the COM overhangs both, so neither
    /// is a rest; it lies on its sides.
    #[test]
    fn a_face_the_com_overhangs_is_no_rest() {
        let mut mesh = Mesh::cuboid([0.01, 0.01, 0.05]);
        for v in &mut mesh.vertices {
            v.x += 0.6 * v.z;
        }
        let part = Part::solid("leaning", mesh, 2700.0).unwrap();
        let rests = static_rests(&part);
        assert!(!rests.is_empty());
        for r in &rests {
            assert!(
                r.down.z.abs() < 0.9,
                "it cannot stand on its base or top: {r:?}"
            );
            assert!(r.tipping_rad > 0.0 && r.com_height_m > 0.0, "{r:?}");
        }
    }

    #[test]
    fn a_shaft_rests_rolling_on_its_side() {
        let cfg = crate::part::tests::catalog()
            .into_iter()
            .find(|c| c.id == "g")
            .unwrap();
        let shaft = Part::build(&cfg, 0.2).unwrap();
        let axis = shaft.symmetry_axis().expect("a shaft has an axis");
        let params = DropParams::from_config(&CellConfig::default(), crate::drop::WhatIf::None);
        let found = resting_poses(&shaft, &params, 8, &mut Rng::new(5)).unwrap();
        let side = &found.poses[0];
        assert!(
            (side.down.angle(&axis) - std::f64::consts::FRAC_PI_2).abs() < GROUP_RAD,
            "most often on its side: {found:?}"
        );
        // On its side the COM is the radius up (5 mm), and it was counted, rolling or not.
        assert!((side.com_height_m - 0.005).abs() < 0.5e-3, "{found:?}");
        assert!(side.drops >= 6 && found.unsettled <= 2, "{found:?}");
    }
}
