//! Pick grasps for a part lying on the pick table in one of its resting poses, and the transfer
//! of each to the plan's DDP: the grasp the cell would pick a fed part with, before the jig
//! takes the uncertainty out (`planner pick`).
//!
//! The candidates are the planner's own antipodal grasps (part frame, [`grasp::sample`]), each
//! approach already checked free of the part. On the table, an approach is kept when every box
//! of the gripper (fingers and palm) stays [`TABLE_CLEARANCE`] above the table's plane (a box is
//! convex: its corners suffice) and the TCP's direction of travel is within [`MAX_TILT_DEG`] of
//! straight down (the arm reaches over the table). They are ranked as the regrasp is: most
//! nearly straight down first, then the grasp centre nearest the COM (less torque in the fingers
//! as the part is lifted).
//!
//! A pick must also tolerate the camera's error ([`tolerant`]): with the part located
//! [`LOCATE_SHIFT`] off in any of eight directions, or turned [`LOCATE_YAW_DEG`] either way, the
//! fingers ([`softjig_model::fingers`]) still stop at the planned width. A pick whose fingers
//! meet only a sliver of the part closes on nothing when the part lies a millimetre from where
//! it was found.
//!
//! The transfer: a part held by grasp G is dropped from the DDP with the TCP at `DDP · G`. It is
//! free when that TCP also points within [`MAX_TILT_DEG`] of down and no box of the open gripper
//! meets the jammed jig at D* ([`JigShape::hits`]). The best pick of a resting pose is the first
//! in rank whose transfer is free.
//!
//! Not modelled: the arm's joints and reach (only the TCP's tilt), and the fingers' sweep as
//! they open (the boxes are checked at the closed width).

use crate::grasp::{self, GraspCandidate, Gripper, JigShape};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use softjig_model::fingers::{Fingers, closing_width};
use softjig_model::jig::Jig;

/// The steepest approach the arm picks and drops with: the TCP's direction of travel within
/// this of straight down, degrees.
pub const MAX_TILT_DEG: f64 = 60.0;

/// How far every box of the gripper stays above the table, m.
pub const TABLE_CLEARANCE: f64 = 0.5e-3;

/// The camera's error a pick must tolerate: the part located this far off sideways, m ...
pub const LOCATE_SHIFT: f64 = 1.5e-3;

/// ... or turned this far about the vertical, degrees (the grader's fits on the table land
/// within about 1 mm and 2°).
pub const LOCATE_YAW_DEG: f64 = 3.0;

/// ... and the fingers still stop within this of the planned width, m.
pub const WIDTH_TOLERANCE: f64 = 1e-3;

/// One grasp of a part resting on the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Pick {
    /// The candidate, an index into the grasps given.
    pub grasp: usize,
    /// Its approach.
    pub approach: usize,
    /// The TCP at closing, table frame (the part at its rest), m.
    pub tcp: Isometry3<f64>,
    /// The TCP's direction of travel from straight down, degrees.
    pub tilt_deg: f64,
    /// The grasp centre's horizontal distance from the COM, m.
    pub com_offset: f64,
}

/// The angle between the TCP's direction of travel and straight down, degrees.
pub fn tilt_deg(tcp: &Isometry3<f64>) -> f64 {
    let down = -(tcp.rotation * Vector3::z()).z;
    down.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The grasps of `grasps` free on the table with the part at `rest` (part frame → table frame,
/// the table at z = 0), best first; `com` is the part's COM in the part frame.
pub fn on_table(
    grasps: &[GraspCandidate],
    gripper: &Gripper,
    rest: &Isometry3<f64>,
    com: &Point3<f64>,
) -> Vec<Pick> {
    let com = rest * com;
    let mut out = Vec::new();
    for (i, g) in grasps.iter().enumerate() {
        for k in 0..g.approaches.len() {
            if !g.free_of_part[k] {
                continue;
            }
            let tcp = rest * g.frame(k);
            let tilt = tilt_deg(&tcp);
            if tilt > MAX_TILT_DEG || !above_table(gripper, g.width(), &tcp) {
                continue;
            }
            let c = tcp.translation.vector;
            out.push(Pick {
                grasp: i,
                approach: k,
                tcp,
                tilt_deg: tilt,
                com_offset: (c.xy() - com.coords.xy()).norm(),
            });
        }
    }
    // Most nearly straight down first (in steps of 5°, so that a grasp nearer the COM wins
    // among the near-vertical), then nearest the COM.
    out.sort_by(|a, b| {
        let bin = |p: &Pick| (p.tilt_deg / 5.0).floor() as i64;
        bin(a)
            .cmp(&bin(b))
            .then(a.com_offset.total_cmp(&b.com_offset))
    });
    out
}

/// Whether the fingers closing with the TCP at `tcp` (table frame) on the part (its collision
/// shape, part frame) at `rest` stop within [`WIDTH_TOLERANCE`] of `width`, also with the part
/// [`LOCATE_SHIFT`] off in any of eight directions sideways or turned [`LOCATE_YAW_DEG`] either
/// way about its COM's vertical (`com`, part frame).
pub fn tolerant(
    shape: &parry3d::shape::TriMesh,
    fingers: &Fingers,
    rest: &Isometry3<f64>,
    com: &Point3<f64>,
    tcp: &Isometry3<f64>,
    width: f64,
) -> bool {
    let c = (rest * com).coords;
    let yaw = LOCATE_YAW_DEG.to_radians();
    let about_com = |a: f64| {
        Translation3::new(c.x, c.y, 0.0)
            * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
            * Translation3::new(-c.x, -c.y, 0.0)
    };
    // Eight directions sideways, and the two turns.
    let mut offsets = (0..8)
        .map(|k| {
            let a = std::f64::consts::FRAC_PI_4 * k as f64;
            Isometry3::translation(LOCATE_SHIFT * a.cos(), LOCATE_SHIFT * a.sin(), 0.0)
        })
        .chain([Isometry3::identity(), about_com(yaw), about_com(-yaw)]);
    offsets.all(|off| {
        let part = off * rest;
        closing_width(shape, fingers, &(part.inverse() * tcp))
            .is_some_and(|w| (w - width).abs() <= WIDTH_TOLERANCE)
    })
}

/// Whether every box of the gripper closed to `width` at `tcp` (table frame) stays
/// [`TABLE_CLEARANCE`] above the table.
fn above_table(gripper: &Gripper, width: f64, tcp: &Isometry3<f64>) -> bool {
    gripper.boxes(width).iter().all(|(c, half)| {
        let iso = tcp * Translation3::from(*c);
        grasp::corners(&iso, half).all(|p| p.z >= TABLE_CLEARANCE)
    })
}

/// The TCP at the DDP for a part held by `g`'s approach `k`, in the cavity frame C_f, when the
/// transfer is free (see the module); `ddp` is the part frame → C_f at the DDP, `shape` the
/// jig at D*. Otherwise why not.
pub fn transfer(
    g: &GraspCandidate,
    k: usize,
    gripper: &Gripper,
    jig: &Jig,
    shape: &JigShape,
    ddp: &Isometry3<f64>,
) -> Result<Isometry3<f64>, String> {
    let tcp = ddp * g.frame(k);
    let tilt = tilt_deg(&tcp);
    if tilt > MAX_TILT_DEG {
        return Err(format!(
            "at the DDP the TCP would point {tilt:.0}° from straight down (at most {MAX_TILT_DEG:.0}°)"
        ));
    }
    let hit = gripper
        .boxes(g.width())
        .iter()
        .any(|(c, half)| shape.hits(jig, &(tcp * Translation3::from(*c)), half));
    if hit {
        return Err("at the DDP the gripper would meet the jammed jig".into());
    }
    Ok(tcp)
}

/// The best pick of a part at `rest` that tolerates the camera's error ([`tolerant`], on
/// `shape`, the part's collision shape) and has a free transfer to the DDP, and how many picks
/// are free on the table; `Err` says why none is, when none is.
pub fn best(
    grasps: &[GraspCandidate],
    gripper: &Gripper,
    shape: &parry3d::shape::TriMesh,
    rest: &Isometry3<f64>,
    com: &Point3<f64>,
    transfer_to: impl Fn(&GraspCandidate, usize) -> Result<Isometry3<f64>, String>,
) -> (Result<(Pick, Isometry3<f64>), String>, usize) {
    let picks = on_table(grasps, gripper, rest, com);
    let n = picks.len();
    let fingers = gripper.fingers();
    let mut why = None;
    for p in picks {
        if !tolerant(shape, &fingers, rest, com, &p.tcp, grasps[p.grasp].width()) {
            continue;
        }
        match transfer_to(&grasps[p.grasp], p.approach) {
            Ok(tcp) => return (Ok((p, tcp)), n),
            Err(e) => {
                why.get_or_insert(e);
            }
        }
    }
    let why = match why {
        Some(e) => format!("{n} picks clear the table, none the DDP: {e}"),
        None if n > 0 => format!(
            "{n} picks clear the table, none closes on the part {:.1} mm / {LOCATE_YAW_DEG:.0}° off",
            LOCATE_SHIFT * 1e3
        ),
        None => format!("no grasp clears the table (of {} candidates)", grasps.len()),
    };
    (Err(why), n)
}

/// A static rest of the part on the pick table and its pick (the plan's `table_rests`,
/// `supervisor.pick_from = "table"`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TableRestPlan {
    /// The part frame's rotation to the table frame in this rest (one yaw of it), wxyz.
    pub rotation_wxyz: [f64; 4],
    /// The part-frame direction pointing down.
    pub down: [f64; 3],
    /// How far it tilts before it tips off, degrees.
    pub tipping_deg: f64,
    /// The pick with a free transfer, or null.
    pub pick: Option<TablePickMm>,
    /// Why there is none, or null.
    pub reason: Option<String>,
}

/// A pick grasp of a resting part.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TablePickMm {
    /// The TCP at closing in the part frame (the grasp the part is carried in), mm.
    pub tcp_part: softjig_shared::plan_file::PoseMm,
    /// The fingers' closed width on the part, mm.
    pub width_mm: f64,
    /// The TCP's tilt from straight down on the table, degrees.
    pub tilt_deg: f64,
    /// The TCP at the DDP carrying the part so, jig frame, mm.
    pub tcp_at_ddp: softjig_shared::plan_file::PoseMm,
}

/// The part's static rests on a flat table ([`softjig_model::resting::static_rests`], the
/// [`MAX_TABLE_RESTS`](softjig_shared::MAX_TABLE_RESTS) most stable first), each with its best
/// pick ([`best`]) whose transfer to the DDP is free: the part comes with its collision shape,
/// `cf` is C_f in the jig frame, `ddp` the part frame's pose at the DDP in C_f, `shape` the jig
/// at D*.
pub fn table_rests(
    (part, part_shape): (&softjig_model::part::Part, &parry3d::shape::TriMesh),
    grasps: &[GraspCandidate],
    gripper: &Gripper,
    jig: &Jig,
    shape: &JigShape,
    cf: &Isometry3<f64>,
    ddp: &Isometry3<f64>,
) -> Vec<TableRestPlan> {
    use softjig_shared::plan_file::PoseMm;
    softjig_model::resting::static_rests(part)
        .into_iter()
        .take(softjig_shared::MAX_TABLE_RESTS)
        .map(|r| {
            let rest = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, -part.mesh.lowest(&r.rotation)),
                r.rotation,
            );
            let to_ddp = |g: &GraspCandidate, k| transfer(g, k, gripper, jig, shape, ddp);
            // Short enough for the wire's reason (120 bytes): the count and the best's reason.
            let (found, _) = best(grasps, gripper, part_shape, &rest, &part.com, to_ddp);
            let q = r.rotation.into_inner();
            let (pick, reason) = match found {
                Ok((p, at_ddp)) => (
                    Some(TablePickMm {
                        tcp_part: PoseMm::from_iso(&(rest.inverse() * p.tcp)),
                        width_mm: grasps[p.grasp].width() * 1e3,
                        tilt_deg: p.tilt_deg,
                        tcp_at_ddp: PoseMm::from_iso(&(cf * at_ddp)),
                    }),
                    None,
                ),
                Err(why) => (None, Some(why)),
            };
            TableRestPlan {
                rotation_wxyz: [q.w, q.i, q.j, q.k],
                down: [r.down.x, r.down.y, r.down.z],
                tipping_deg: r.tipping_rad.to_degrees(),
                pick,
                reason,
            }
        })
        .collect()
}

/// The candidates `planner pick` ranks: the planner's own ([`grasp::sample`]).
pub fn candidates(
    part: &softjig_model::part::Part,
    gripper: &Gripper,
    cfg: &softjig_shared::config::PlannerConfig,
) -> Result<Vec<GraspCandidate>, String> {
    let shape = part
        .mesh
        .trimesh()
        .ok_or_else(|| format!("part {}: its mesh is not a collision shape", part.id))?;
    Ok(grasp::sample(&part.mesh, &shape, gripper, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_model::part::Part;
    use softjig_shared::config::CellConfig;

    /// A plate 60 × 40 × `t` mm of aluminium lying on its broad face.
    fn plate(t: f64) -> (Part, Isometry3<f64>) {
        let mesh = softjig_model::mesh::Mesh::cuboid([0.06, 0.04, t * 1e-3]);
        let part = Part::solid("plate", mesh, 2700.0).unwrap();
        let (lo, _) = part.mesh.bounds();
        (part, Isometry3::translation(0.0, 0.0, -lo.z))
    }

    #[test]
    fn a_plate_on_the_table_is_picked_from_above_by_its_sides_and_never_through_the_table() {
        let cell = CellConfig::default();
        let gripper = Gripper::from_config(&cell.gripper, &cell.planner);
        let (part, rest) = plate(20.0);
        let grasps = candidates(&part, &gripper, &cell.planner).unwrap();
        let picks = on_table(&grasps, &gripper, &rest, &part.com);
        assert!(!picks.is_empty());
        let best = &picks[0];
        assert!(best.tilt_deg < 5.0, "{best:?}");
        // Every box above the table, for every pick kept.
        for p in &picks {
            assert!(above_table(&gripper, grasps[p.grasp].width(), &p.tcp));
            assert!(p.tilt_deg <= MAX_TILT_DEG);
        }
        // A grasp from below (through the table) is among the candidates but not kept.
        let from_below = grasps.iter().enumerate().any(|(i, g)| {
            (0..g.approaches.len()).any(|k| {
                g.free_of_part[k]
                    && tilt_deg(&(rest * g.frame(k))) > 120.0
                    && !picks.iter().any(|p| p.grasp == i && p.approach == k)
            })
        });
        assert!(from_below);
    }

    #[test]
    fn a_plate_thinner_than_the_fingertips_reach_cannot_be_picked_by_its_sides() {
        let cell = CellConfig::default();
        let gripper = Gripper::from_config(&cell.gripper, &cell.planner);
        // 4 mm thick: side contacts at 2 mm, the tips 3 mm past them, below the table.
        let (part, rest) = plate(4.0);
        let grasps = candidates(&part, &gripper, &cell.planner).unwrap();
        let picks = on_table(&grasps, &gripper, &rest, &part.com);
        for p in &picks {
            let g = &grasps[p.grasp];
            let axis = (rest.rotation * (g.b - g.a)).normalize();
            assert!(
                axis.z.abs() > 0.5,
                "a side grasp of a 4 mm plate was kept: {p:?}"
            );
        }
        let shape = part.mesh.trimesh().unwrap();
        let (chosen, n) = best(&grasps, &gripper, &shape, &rest, &part.com, |_, _| {
            Ok(Isometry3::identity())
        });
        assert_eq!(n, picks.len());
        if n == 0 {
            assert!(chosen.unwrap_err().contains("no grasp clears the table"));
        }
    }

    /// Fingers that reach only the plate's edge close on nothing once the camera has located
    /// the plate 1.5 mm off: such a pick is not taken; one across its middle is.
    #[test]
    fn a_pick_that_the_cameras_error_would_close_on_nothing_is_not_taken() {
        let cell = CellConfig::default();
        let gripper = Gripper::from_config(&cell.gripper, &cell.planner);
        let (part, rest) = plate(20.0);
        let shape = part.mesh.trimesh().unwrap();
        let fingers = gripper.fingers();
        // TCP straight down, tips 10 mm above the table, closing across the plate's 40 mm.
        let down =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let at = |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 0.01), down);
        assert!(tolerant(&shape, &fingers, &rest, &part.com, &at(0.0), 0.04));
        // The 20 mm fingers over the plate's end (x = 30 mm) by 1 mm: nominally they stop at
        // 40 mm, but not with the plate 1.5 mm further away.
        let edge = at(0.030 + fingers.width / 2.0 - 0.001);
        let w = closing_width(&shape, &fingers, &(rest.inverse() * edge)).expect("nominal");
        assert!((w - 0.04).abs() < 1e-6, "{w}");
        assert!(!tolerant(&shape, &fingers, &rest, &part.com, &edge, 0.04));
        // The planned width must be the width the fingers stop at.
        assert!(!tolerant(
            &shape,
            &fingers,
            &rest,
            &part.com,
            &at(0.0),
            0.03
        ));
        // What `best` picks is tolerant.
        let grasps = candidates(&part, &gripper, &cell.planner).unwrap();
        let (chosen, _) = best(&grasps, &gripper, &shape, &rest, &part.com, |_, _| {
            Ok(Isometry3::identity())
        });
        let (p, _) = chosen.expect("a pick");
        assert!(tolerant(
            &shape,
            &fingers,
            &rest,
            &part.com,
            &p.tcp,
            grasps[p.grasp].width()
        ));
    }
}
