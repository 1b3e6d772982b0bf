//! The twin's world in the running cell: the jig, the part on its way through the cycle, and
//! the injected faults. The world thread feeds it the robot's state, the supervisor's state,
//! the plans and the pneumatic pressure; it decides what the camera sees.
//!
//! **The part's path.** A *feeder* presents the part of the current cycle at
//! `supervisor.pick_station_mm` (its frame's origin) when the supervisor enters `PickPart` and no part is in
//! the world: in the orientation of the part's planned SPP (a fixture holding it as it will be
//! dropped), perturbed by the grasp uncertainty `twin.release_sigma_mm` / `release_sigma_deg`, so
//! the robot's grasp carries that error to the DDP — the uncertainty the jig is there to remove.
//! The robot's fingers grasp it ([`crate::robot`]); while held it moves rigidly with the TCP;
//! released over the jig it falls under [`crate::drop`] onto the jammed surface and rests where
//! the physics leaves it (the drop runs to rest in the world thread, ~0.5 s of CPU, while the
//! camera waits); released anywhere else it is handed off and leaves the world. A part a failed
//! cycle leaves lying is cleared when the next cycle begins (in the cell, an operator's job).
//!
//! **Faults** (`twin.fault_*_cycles`, for the supervisor's tests): a *bad cavity* makes the
//! first press of that cycle stall 10 mm short of its depth; a *failed drop* makes the first
//! release of that cycle slip 15 mm sideways; a *leak* opens `twin.fault_leak_kpa_s` once the
//! jig has jammed in that cycle (closed again by the next reset); an *I/O stall* freezes the I/O
//! module for `twin.fault_io_stall_ms` once the jig has jammed; an *I/O reset* turns the
//! module's outputs off once the jig has jammed (a module that rebooted without dropping the
//! connection). "Jammed" is the jig's phase *and* the supervisor past `Jam`: the vacuum driver
//! has seen the threshold too. On the jig's phase alone, a leak opening the moment the twin saw
//! -90 kPa could keep the driver, sampling a few milliseconds later, from ever seeing it: a
//! threshold timeout instead of the leak under test. The robot's faults start as the stamp goes down in `Press` in their cycle: a
//! *protective stop*, an *emergency stop*, the *RTDE connection dropped*, the controller
//! *stalled* (no RTDE data packages for `twin.fault_rtde_stall_ms`).

use crate::jig::{JigModel, Phase};
use crate::robot::Graspable;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d::shape::TriMesh;
use softjig_model::drop::{self, DropParams, WhatIf};
use softjig_model::part::Part;
use softjig_shared::config::{CellConfig, PartCatalog, PickFrom};
use softjig_shared::convert::{mm_to_m, pose_to_isometry, vec3};
use softjig_shared::rng::Rng;
use softjig_shared::runlog::GraspAt;
use softjig_shared::{
    CavityPlan, CellState, GradeKind, GradeOutcome, Holding, RobotState, Sighting, SupervisorState,
};
use std::collections::{BTreeMap, BTreeSet};

/// How far a faulted press stops short of its depth, m.
pub const STALL_M: f64 = 0.010;
/// How far a faulted release slips sideways (+x), m.
pub const SLIP_M: f64 = 0.015;

/// Where the part is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PartState {
    /// In the fingers: its pose in the TCP frame.
    Held(Isometry3<f64>),
    /// At rest (on the feeder or the jig): its pose in the jig frame.
    Resting(Isometry3<f64>),
}

/// The part in the world.
#[derive(Debug, Clone)]
pub struct PartInWorld {
    /// The part (mesh, mass properties).
    pub part: Part,
    /// Its mesh for the camera's ray cast.
    pub mesh: TriMesh,
    /// Its surface patches for the drop.
    pub patches: drop::PartSurface,
    /// Where it is.
    pub state: PartState,
}

/// Something the world did, for the twin's log.
#[derive(Debug, Clone, PartialEq)]
pub enum Happening {
    /// The feeder presented a part (jig frame).
    Presented(String, Isometry3<f64>),
    /// The fingers closed on it (the part slipped as they did): which grasp, in which cycle,
    /// and how far its true pose in the fingers is from the one the cell believes, (m, rad), when
    /// the twin has the part's plan.
    Grasped {
        /// The part.
        part: String,
        /// The supervisor's cycle.
        cycle: u32,
        /// Which grasp.
        at: GraspAt,
        /// The in-hand error: the part's [`Part::pose_error_up_to`] its own symmetries, in the
        /// TCP frame.
        error: Option<(f64, f64)>,
    },
    /// It fell and came to rest (jig frame); `settled` false when it still moved at the limit.
    Dropped(String, Isometry3<f64>, bool),
    /// Released away from the jig: handed off.
    HandedOff(String),
    /// Left behind by a failed cycle and cleared when the next one began.
    Cleared(String),
    /// A fault was injected.
    Fault(String),
}

/// A rest of a plan's on the pick table: its rotation (part frame → table), and the part in
/// the TCP frame of its pick (None: no pick).
type TablePick = (UnitQuaternion<f64>, Option<Isometry3<f64>>);

/// A part as built once: the part, its ray-cast mesh, its drop patches.
type Built = (Part, TriMesh, drop::PartSurface);

/// The world model.
#[derive(Debug)]
pub struct Scene {
    /// The jig's membrane.
    pub jig: JigModel,
    /// The part, if one is in the world.
    pub part: Option<PartInWorld>,
    cell: CellConfig,
    catalog: PartCatalog,
    origin: Vector3<f64>,
    spp: BTreeMap<String, UnitQuaternion<f64>>,
    /// Per part, where the cell believes it holds the part: its plan's SPP in the TCP frame of
    /// its regrasp.
    belief: BTreeMap<String, Isometry3<f64>>,
    /// Per part, its plan's rests on the pick table: each rest's rotation, and the part in the
    /// TCP frame of its pick (None: no pick).
    table_picks: BTreeMap<String, Vec<TablePick>>,
    /// Where the grader located the part on the pick table (world frame, as the cell
    /// believes it), since the feeder presented it: what the cell believes it picks.
    located: Option<Isometry3<f64>>,
    built: BTreeMap<String, Built>,
    /// Per part, the turns that map it onto itself ([`Part::discrete_symmetries`]): an in-hand
    /// error is judged up to them, as the camera and the fingers cannot tell them apart.
    symmetries: BTreeMap<String, Vec<Isometry3<f64>>>,
    state: Option<SupervisorState>,
    stamped: BTreeSet<u32>,
    released: BTreeSet<u32>,
    leaked: BTreeSet<u32>,
    leak_on: bool,
    io_stalled: BTreeSet<u32>,
    io_reset: BTreeSet<u32>,
    robot_faulted: BTreeSet<u32>,
    tcp: Isometry3<f64>,
    /// The gripper's fingers, as they close on a part.
    fingers: softjig_model::fingers::Fingers,
    holding: Holding,
    rng: Rng,
    /// The grasps' slips draw from their own stream: the other draws stay as they were.
    slip_rng: Rng,
}

impl Scene {
    /// An empty world: the dome at rest, no part.
    pub fn new(cell: &CellConfig, catalog: PartCatalog) -> Self {
        Self {
            jig: JigModel::new(cell),
            part: None,
            cell: cell.clone(),
            catalog,
            // Where the jig really is (the twin's calibration error included).
            origin: vec3(cell.twin.true_jig_position_m(&cell.jig)),
            spp: BTreeMap::new(),
            belief: BTreeMap::new(),
            table_picks: BTreeMap::new(),
            located: None,
            built: BTreeMap::new(),
            symmetries: BTreeMap::new(),
            state: None,
            stamped: BTreeSet::new(),
            released: BTreeSet::new(),
            leaked: BTreeSet::new(),
            leak_on: false,
            io_stalled: BTreeSet::new(),
            io_reset: BTreeSet::new(),
            robot_faulted: BTreeSet::new(),
            tcp: Isometry3::identity(),
            fingers: softjig_model::fingers::Fingers::from_config(&cell.gripper),
            holding: Holding::Nothing,
            rng: Rng::new(cell.twin.seed ^ 0xFEED),
            slip_rng: Rng::new(cell.twin.seed ^ 0x511F),
        }
    }

    /// A plan: the feeder presents that part in its SPP's orientation.
    pub fn on_plan(&mut self, plan: &CavityPlan) {
        if plan.ok {
            let spp = pose_to_isometry(&plan.spp);
            let id = plan.part.as_str().to_string();
            let regrasp = pose_to_isometry(&plan.regrasp.tcp);
            self.belief.insert(id.clone(), regrasp.inverse() * spp);
            let rests = plan
                .table
                .filled()
                .iter()
                .map(|r| {
                    (
                        softjig_shared::convert::wxyz_to_rotation(r.rotation_wxyz),
                        r.pickable.then(|| pose_to_isometry(&r.pick.tcp).inverse()),
                    )
                })
                .collect();
            self.table_picks.insert(id.clone(), rests);
            self.spp.insert(id, spp.rotation);
        }
    }

    /// A sighting: the part located on the pick table is what the cell believes it will pick.
    pub fn on_sighting(&mut self, s: &Sighting) {
        if s.kind == GradeKind::Part && s.outcome == GradeOutcome::Pass {
            self.located = Some(pose_to_isometry(&s.estimated));
        }
    }

    /// The supervisor's state: the feeder and the faults follow the cycle.
    pub fn on_supervisor(&mut self, s: &SupervisorState) -> Result<Option<Happening>, String> {
        let prev = self.state.replace(*s);
        if prev.is_some_and(|p| p.state == s.state && p.cycle == s.cycle) {
            return Ok(None);
        }
        if s.state == CellState::RetractStamp {
            self.stamped.insert(s.cycle);
        }
        // The fixture presents the part as it is picked; on the table it lies there before
        // the camera looks for it.
        let presents = match self.cell.supervisor.pick_from {
            PickFrom::Fixture => CellState::PickPart,
            PickFrom::Table => CellState::LocatePart,
        };
        if s.state == presents && self.part.is_none() {
            self.located = None;
            return self.present(s.part.as_str()).map(Some);
        }
        // The feeder shakes the part it presented into another rest: dropped again, from a
        // random orientation, as a flexible feeder does.
        if s.state == CellState::Refeed
            && let Some(p) = &self.part
            && matches!(p.state, PartState::Resting(_))
        {
            self.located = None;
            return self.present(s.part.as_str()).map(Some);
        }
        // A new cycle: a part a failed cycle left behind is cleared (the operator's job).
        if s.state == CellState::RequestPlan
            && let Some(p) = &self.part
            && matches!(p.state, PartState::Resting(_))
        {
            let id = p.part.id.clone();
            self.part = None;
            return Ok(Some(Happening::Cleared(id)));
        }
        Ok(None)
    }

    fn in_fault(&self, cycles: &[u32], done: &BTreeSet<u32>) -> Option<u32> {
        let s = self.state?;
        (cycles.contains(&s.cycle) && !done.contains(&s.cycle)).then_some(s.cycle)
    }

    fn build(&mut self, id: &str) -> Result<Built, String> {
        if let Some(b) = self.built.get(id) {
            return Ok(b.clone());
        }
        let cfg = self
            .catalog
            .get(id)
            .ok_or_else(|| format!("feeder: no part {id:?} in the catalog"))?;
        let part = Part::build(cfg, 2.0 * self.cell.jig.ring_radius_mm * 1e-3)
            .map_err(|e| format!("feeder: part {id}: {e}"))?;
        let mesh = part
            .mesh
            .trimesh()
            .ok_or_else(|| format!("feeder: part {id}: no triangle mesh"))?;
        let patches = drop::PartSurface::new(&part)?;
        self.symmetries
            .insert(id.to_string(), part.discrete_symmetries());
        let built = (part, mesh, patches);
        self.built.insert(id.to_string(), built.clone());
        Ok(built)
    }

    /// The feeder puts part `id` at the pick station: in a fixture, SPP-oriented; or on the
    /// table, dropped from a random orientation 2 mm above it (its lowest point) within
    /// `twin.feeder_spread_mm` of the station, where it comes to rest under the drop model (the
    /// table is the membrane's contact law on the plane z = 0: a soft pad, not a hard plate).
    pub fn present(&mut self, id: &str) -> Result<Happening, String> {
        let (part, mesh, patches) = self.build(id)?;
        if self.cell.supervisor.pick_from == PickFrom::Table {
            let spread = self.cell.twin.feeder_spread_mm * 1e-3;
            let station = vec3(mm_to_m(self.cell.supervisor.pick_station_mm)) - self.origin;
            let (dx, dy) = (
                (self.rng.uniform() * 2.0 - 1.0) * spread,
                (self.rng.uniform() * 2.0 - 1.0) * spread,
            );
            let q = nalgebra::Quaternion::new(
                self.rng.normal(),
                self.rng.normal(),
                self.rng.normal(),
                self.rng.normal(),
            );
            let r = UnitQuaternion::from_quaternion(q);
            let release =
                Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.002 - part.mesh.lowest(&r)), r);
            let reach = part.radius_about_com() * 4.0 + 0.02;
            let table = drop::table(reach);
            let params = DropParams::from_config(&self.cell, WhatIf::None);
            let rest = drop::drop_part(&table, &part, &patches, &release, &params, &mut self.rng)?;
            let pose = Translation3::new(station.x + dx, station.y + dy, 0.0) * rest.pose;
            self.part = Some(PartInWorld {
                part,
                mesh,
                patches,
                state: PartState::Resting(pose),
            });
            return Ok(Happening::Presented(id.to_string(), pose));
        }
        let rot = self
            .spp
            .get(id)
            .copied()
            .unwrap_or_else(UnitQuaternion::identity);
        let t = &self.cell.twin;
        let (sm, sr) = (t.release_sigma_mm * 1e-3, t.release_sigma_deg.to_radians());
        let at = vec3(mm_to_m(self.cell.supervisor.pick_station_mm)) - self.origin;
        let station = Isometry3::from_parts(Translation3::from(at), rot);
        let pose = drop::perturbed(&station, sm, sr, &mut self.rng);
        self.part = Some(PartInWorld {
            part,
            mesh,
            patches,
            state: PartState::Resting(pose),
        });
        Ok(Happening::Presented(id.to_string(), pose))
    }

    /// The part's pose in the jig frame, wherever it is.
    pub fn part_pose(&self) -> Option<Isometry3<f64>> {
        self.part.as_ref().map(|p| match p.state {
            PartState::Held(rel) => Translation3::from(-self.origin) * self.tcp * rel,
            PartState::Resting(pose) => pose,
        })
    }

    /// What the fingers can close on: the resting part, and its width between the fingers
    /// ([`softjig_model::fingers::closing_width`] with the TCP where the robot last was);
    /// `None` when they would close on nothing.
    pub fn graspable(&self) -> Option<Graspable> {
        let p = self.part.as_ref()?;
        let PartState::Resting(pose) = p.state else {
            return None;
        };
        let tcp_in_part = pose.inverse() * Translation3::from(-self.origin) * self.tcp;
        let width = softjig_model::fingers::closing_width(&p.mesh, &self.fingers, &tcp_in_part)?;
        Some(Graspable {
            com: (pose * p.part.com).coords + self.origin,
            radius: p.part.radius_about_com(),
            width,
        })
    }

    /// The robot's state: grasps and releases (a release over the jig runs the drop).
    pub fn on_robot(&mut self, r: &RobotState) -> Result<Option<Happening>, String> {
        self.tcp = pose_to_isometry(&r.tcp);
        let was = std::mem::replace(&mut self.holding, r.holding);
        match (was, r.holding) {
            (Holding::Nothing, Holding::Part) => {
                let tcp_jig = Translation3::from(-self.origin) * self.tcp;
                let ring = self.cell.jig.ring_radius_mm * 1e-3;
                let (cycle, state) = self.state.map_or((0, None), |s| (s.cycle, Some(s.state)));
                let t = &self.cell.twin;
                let (sm, sr) = (t.grip_slip_mm * 1e-3, t.grip_slip_deg.to_radians());
                let Some(p) = self.part.as_mut() else {
                    return Ok(None);
                };
                let PartState::Resting(pose) = p.state else {
                    return Ok(None);
                };
                let at = match state {
                    Some(CellState::Regrasp) => GraspAt::Regrasp,
                    _ if pose.translation.vector.xy().norm() < ring => GraspAt::RePick,
                    _ => GraspAt::Pick,
                };
                let slipped = drop::slipped(&p.part, &pose, sm, sr, &mut self.slip_rng);
                let held = tcp_jig.inverse() * slipped;
                p.state = PartState::Held(held);
                // Picked from the table, the cell believes the part is where the grader
                // located it (in its world, the TCP's too); without a sighting, as the pick of
                // the rest it lies in (the grader's rule: `resting::nearest_rest`).
                let from_table = (at == GraspAt::Pick
                    && self.cell.supervisor.pick_from == PickFrom::Table)
                    .then(|| {
                        if let Some(located) = self.located {
                            return Some(self.tcp.inverse() * located);
                        }
                        let rests = self.table_picks.get(&p.part.id)?;
                        let rotations: Vec<_> = rests.iter().map(|r| r.0).collect();
                        let k = softjig_model::resting::nearest_rest(
                            &p.part,
                            &rotations,
                            &pose.rotation,
                        )?;
                        rests[k].1
                    })
                    .flatten();
                let belief = from_table.or_else(|| self.belief.get(&p.part.id).copied());
                let symmetries = self
                    .symmetries
                    .get(&p.part.id)
                    .map_or(&[][..], Vec::as_slice);
                let error = belief.map(|b| p.part.pose_error_up_to(symmetries, &b, &held));
                Ok(Some(Happening::Grasped {
                    part: p.part.id.clone(),
                    cycle,
                    at,
                    error,
                }))
            }
            (Holding::Part, Holding::Nothing) => self.release(),
            _ => Ok(None),
        }
    }

    fn release(&mut self) -> Result<Option<Happening>, String> {
        let Some(mut pose) = self.part_pose() else {
            return Ok(None);
        };
        let r = self.cell.jig.ring_radius_mm * 1e-3;
        let over_jig = pose.translation.vector.xy().norm() < r;
        let mut fault = None;
        if over_jig
            && let Some(c) = self.in_fault(&self.cell.twin.fault_failed_drop_cycles, &self.released)
        {
            pose.translation.vector.x += SLIP_M;
            fault = Some(c);
        }
        if let Some(s) = self.state {
            self.released.insert(s.cycle);
        }
        let Some(p) = self.part.as_mut() else {
            return Ok(None);
        };
        if !over_jig {
            let id = p.part.id.clone();
            self.part = None;
            return Ok(Some(Happening::HandedOff(id)));
        }
        let params = DropParams::from_config(&self.cell, WhatIf::None);
        let out = drop::drop_part(
            &self.jig.surface,
            &p.part,
            &p.patches,
            &pose,
            &params,
            &mut self.rng,
        )?;
        p.state = PartState::Resting(out.pose);
        if fault.is_some() {
            return Ok(Some(Happening::Fault(format!(
                "failed drop: the release slipped 15 mm; {} came to rest at {:?} (jig frame)",
                p.part.id, out.pose
            ))));
        }
        Ok(Some(Happening::Dropped(
            p.part.id.clone(),
            out.pose,
            out.settled,
        )))
    }

    /// Where the held stamp presses (its apex, jig frame), with the bad-cavity fault applied.
    pub fn stamp_in_jig(&mut self, apex_world: Option<Vector3<f64>>) -> Option<[f64; 3]> {
        let a = apex_world? - self.origin;
        let pressing = self
            .state
            .is_some_and(|s| matches!(s.state, CellState::Press | CellState::Jam));
        let stall = pressing
            && self
                .in_fault(&self.cell.twin.fault_bad_cavity_cycles, &self.stamped)
                .is_some();
        Some([a.x, a.y, a.z + if stall { STALL_M } else { 0.0 }])
    }

    /// Advances the jig by `dt_s` at `pressure_kpa`; returns what to do to the I/O module
    /// (the injected faults that start now).
    pub fn step(&mut self, dt_s: f64, pressure_kpa: f64, stamp: Option<[f64; 3]>) -> ModuleFaults {
        self.jig.step(dt_s, pressure_kpa, stamp);
        let tw = &self.cell.twin;
        let mut out = ModuleFaults::default();
        if self.leak_on && pressure_kpa >= tw.reset_pressure_kpa {
            self.leak_on = false;
            out.leak_pa_s = Some(0.0);
        }
        let pressing = self.state.is_some_and(|s| s.state == CellState::Press);
        if pressing && stamp.is_some() {
            let cycle = self.state.map(|s| s.cycle);
            if let Some(c) = cycle.filter(|c| !self.robot_faulted.contains(c)) {
                let on = |cycles: &[u32]| cycles.contains(&c);
                out.robot = RobotFaults {
                    protective_stop: on(&tw.fault_protective_stop_cycles),
                    emergency_stop: on(&tw.fault_estop_cycles),
                    rtde_drop: on(&tw.fault_rtde_drop_cycles),
                    rtde_stall_ms: on(&tw.fault_rtde_stall_cycles)
                        .then_some(tw.fault_rtde_stall_ms),
                };
                self.robot_faulted.insert(c);
            }
        }
        let jam_confirmed = self.state.is_some_and(|s| {
            matches!(
                s.state,
                CellState::RetractStamp
                    | CellState::GradeCavity
                    | CellState::PickPart
                    | CellState::MoveToDdp
                    | CellState::Release
                    | CellState::GradePlacement
                    | CellState::Regrasp
                    | CellState::HandOff
            )
        });
        if self.jig.phase != Phase::Jammed || !jam_confirmed {
            return out;
        }
        if !self.leak_on
            && let Some(c) = self.in_fault(&tw.fault_leak_cycles, &self.leaked)
        {
            self.leaked.insert(c);
            self.leak_on = true;
            out.leak_pa_s = Some(tw.fault_leak_kpa_s * 1e3);
        }
        if let Some(c) = self.in_fault(&tw.fault_io_stall_cycles, &self.io_stalled) {
            self.io_stalled.insert(c);
            out.stall_ms = Some(tw.fault_io_stall_ms);
        }
        if let Some(c) = self.in_fault(&tw.fault_io_reset_cycles, &self.io_reset) {
            self.io_reset.insert(c);
            out.reset_outputs = true;
        }
        out
    }
}

/// What the twin does to its I/O module this frame: the injected faults that start now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModuleFaults {
    /// Set the leak, Pa/s (0: it closes).
    pub leak_pa_s: Option<f64>,
    /// Answer nothing for this long, ms.
    pub stall_ms: Option<u64>,
    /// Turn both outputs off.
    pub reset_outputs: bool,
    /// What the robot controller does.
    pub robot: RobotFaults,
}

/// The robot controller's injected faults that start now (the stamp going down in `Press`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RobotFaults {
    /// A protective stop.
    pub protective_stop: bool,
    /// The emergency stop pressed.
    pub emergency_stop: bool,
    /// The RTDE connections dropped.
    pub rtde_drop: bool,
    /// No RTDE data packages for this long, ms.
    pub rtde_stall_ms: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::{FrameId, Text};

    fn catalog() -> PartCatalog {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/parts");
        PartCatalog::load_dir(&dir).expect("catalog")
    }

    fn sv(state: CellState, cycle: u32) -> SupervisorState {
        SupervisorState {
            stamp_ns: 0,
            state,
            cycle,
            part: Text::new("f"),
            attempt: 0,
            reason: Text::empty(),
        }
    }

    fn robot(tcp: Isometry3<f64>, holding: Holding) -> RobotState {
        RobotState {
            stamp_ns: 0,
            tcp: softjig_shared::convert::isometry_to_pose(&tcp, FrameId::World),
            gripper_width_m: 0.02,
            holding,
        }
    }

    #[test]
    fn the_part_is_presented_carried_dropped_onto_the_jig_and_handed_off() {
        let mut cell = CellConfig::default();
        // Fingers that hold the part where they close: the carried COM is checked exactly.
        (cell.twin.grip_slip_mm, cell.twin.grip_slip_deg) = (0.0, 0.0);
        let mut scene = Scene::new(&cell, catalog());
        assert!(
            scene
                .on_supervisor(&sv(CellState::Press, 0))
                .unwrap()
                .is_none()
        );
        let Some(Happening::Presented(id, at)) =
            scene.on_supervisor(&sv(CellState::PickPart, 0)).unwrap()
        else {
            panic!("the feeder should present the part");
        };
        assert_eq!(id, "f");
        let station = vec3(mm_to_m(cell.supervisor.pick_station_mm));
        let error = at.translation.vector + scene.origin - station;
        assert!(error.norm() < 6.0 * cell.twin.release_sigma_mm * 1e-3);
        let com = (at * scene.part.as_ref().unwrap().part.com).coords + scene.origin;
        // The TCP at the COM: graspable, narrower than its diameter.
        let tcp = Isometry3::translation(com.x, com.y, com.z);
        scene.on_robot(&robot(tcp, Holding::Nothing)).unwrap();
        let g = scene.graspable().expect("graspable on the feeder");
        assert!((g.com - com).norm() < 1e-9 && g.radius > 0.0);
        assert!(g.width > 0.0 && g.width <= 2.0 * g.radius + 1e-9, "{g:?}");
        // Grasped there and carried over the jig: the part moves with it.
        assert_eq!(
            scene.on_robot(&robot(tcp, Holding::Part)).unwrap(),
            Some(Happening::Grasped {
                part: "f".into(),
                cycle: 0,
                at: GraspAt::Pick,
                error: None
            })
        );
        assert!(scene.graspable().is_none());
        let over = Isometry3::translation(scene.origin.x, scene.origin.y, 0.08);
        scene.on_robot(&robot(over, Holding::Part)).unwrap();
        let held = scene.part_pose().unwrap();
        let held_com = (held * scene.part.as_ref().unwrap().part.com).coords;
        assert!((held_com - Vector3::new(0.0, 0.0, 0.08 - scene.origin.z)).norm() < 1e-9);
        // Released 80 mm over a 25 mm cavity (a disc on the bare dome rolls off it): it falls
        // and rests in it, below the release.
        let apex = scene.jig.jig.apex(0.025);
        scene.jig.press_and_jam([apex.x, apex.y, apex.z]);
        let Some(Happening::Dropped(_, rest, _)) =
            scene.on_robot(&robot(over, Holding::Nothing)).unwrap()
        else {
            panic!("a release over the jig drops the part");
        };
        assert!(rest.translation.z < held.translation.z - 0.02, "{rest:?}");
        // Picked again and released away from the jig: handed off.
        let at = scene.graspable().unwrap().com;
        let tcp = Isometry3::translation(at.x, at.y, at.z);
        scene.on_robot(&robot(tcp, Holding::Nothing)).unwrap();
        assert!(scene.graspable().is_some());
        scene.on_robot(&robot(tcp, Holding::Part)).unwrap();
        let away = Isometry3::translation(0.3, 0.2, 0.15);
        scene.on_robot(&robot(away, Holding::Part)).unwrap();
        assert_eq!(
            scene.on_robot(&robot(away, Holding::Nothing)).unwrap(),
            Some(Happening::HandedOff("f".into()))
        );
        assert!(scene.part.is_none());
        // A part left on the jig by a failed cycle is cleared when the next cycle begins.
        scene.on_supervisor(&sv(CellState::PickPart, 1)).unwrap();
        assert_eq!(
            scene.on_supervisor(&sv(CellState::RequestPlan, 2)).unwrap(),
            Some(Happening::Cleared("f".into()))
        );
        assert!(scene.part.is_none());
    }

    #[test]
    fn on_the_table_the_feeder_presents_the_part_as_it_is_looked_for_and_again_on_a_refeed() {
        let mut cell = CellConfig::default();
        cell.supervisor.pick_from = PickFrom::Table;
        let mut scene = Scene::new(&cell, catalog());
        let presented = |h: Option<Happening>| match h {
            Some(Happening::Presented(id, at)) => (id, at),
            other => panic!("the feeder should present the part: {other:?}"),
        };
        let (id, first) = presented(scene.on_supervisor(&sv(CellState::LocatePart, 0)).unwrap());
        assert_eq!(id, "f");
        assert_eq!(scene.part_pose(), Some(first));
        // A re-feed: dropped anew.
        let again = scene.on_supervisor(&sv(CellState::Refeed, 0)).unwrap();
        let (_, second) = presented(again);
        assert!(
            (second.translation.vector - first.translation.vector).norm() > 1e-6
                || second.rotation.angle_to(&first.rotation) > 1e-6,
            "dropped anew: {first:?} then {second:?}"
        );
        // Looked for again: the part stays where it lies.
        assert!(
            scene
                .on_supervisor(&sv(CellState::LocatePart, 0))
                .unwrap()
                .is_none(),
            "a part on the table is not presented twice"
        );
        assert_eq!(scene.part_pose(), Some(second));
        // It rests on the table within the feeder's spread of the station.
        let station = nalgebra::Vector3::from(cell.supervisor.pick_station_mm) * 1e-3;
        let off = second.translation.vector - (station - scene.origin);
        let spread = cell.twin.feeder_spread_mm * 1e-3 + 0.05;
        assert!(off.x.abs() < spread && off.y.abs() < spread, "{off:?}");
    }

    #[test]
    fn the_part_slips_in_the_fingers_as_they_close_and_the_twin_says_by_how_much() {
        let mut cell = CellConfig::default();
        (cell.twin.grip_slip_mm, cell.twin.grip_slip_deg) = (1.0, 2.0);
        let mut scene = Scene::new(&cell, catalog());
        let Some(Happening::Presented(_, at)) =
            scene.on_supervisor(&sv(CellState::PickPart, 3)).unwrap()
        else {
            panic!("presented");
        };
        let tcp = Translation3::from(scene.origin) * at * Isometry3::translation(0.0, 0.0, 0.05);
        let tcp_jig = Translation3::from(-scene.origin) * tcp;
        // The cell believes the part sits in the fingers exactly as it rests now.
        scene.belief.insert("f".into(), tcp_jig.inverse() * at);
        let n = 400;
        let (mut pe, mut ae) = (0.0, 0.0);
        for _ in 0..n {
            // Put back where it was, the fingers open (not a release: it would hand it off).
            scene.part.as_mut().unwrap().state = PartState::Resting(at);
            scene.holding = Holding::Nothing;
            let Some(Happening::Grasped {
                cycle,
                at: GraspAt::Pick,
                error: Some((p, a)),
                ..
            }) = scene.on_robot(&robot(tcp, Holding::Part)).unwrap()
            else {
                panic!("a pick with its in-hand error");
            };
            assert_eq!(cycle, 3);
            (pe, ae) = (pe + p, ae + a);
        }
        // σ = 1 mm along each axis: the mean distance is σ·√(8/π) = 1.60 mm.
        let mean_mm = pe / f64::from(n) * 1e3;
        assert!((1.45..1.75).contains(&mean_mm), "{mean_mm} mm");
        let mean_deg = (ae / f64::from(n)).to_degrees();
        assert!((0.5..3.0).contains(&mean_deg), "{mean_deg}°");
        // Without the slip the fingers hold it where the cell believes.
        scene.cell.twin.grip_slip_mm = 0.0;
        scene.cell.twin.grip_slip_deg = 0.0;
        scene.part.as_mut().unwrap().state = PartState::Resting(at);
        scene.holding = Holding::Nothing;
        let Some(Happening::Grasped {
            error: Some((p, a)),
            ..
        }) = scene.on_robot(&robot(tcp, Holding::Part)).unwrap()
        else {
            panic!("grasped");
        };
        assert!(p < 1e-12 && a < 1e-9, "{p} {a}");
        // From the jig: a re-pick, or, in the supervisor's Regrasp, the regrasp.
        let on_jig = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.01), at.rotation);
        for (state, want) in [
            (CellState::PickPart, GraspAt::RePick),
            (CellState::Regrasp, GraspAt::Regrasp),
        ] {
            scene.on_supervisor(&sv(state, 3)).unwrap();
            scene.part.as_mut().unwrap().state = PartState::Resting(on_jig);
            scene.holding = Holding::Nothing;
            let Some(Happening::Grasped { at, .. }) =
                scene.on_robot(&robot(tcp, Holding::Part)).unwrap()
            else {
                panic!("grasped");
            };
            assert_eq!(at, want);
        }
    }

    #[test]
    fn faults_fire_only_in_their_cycles_and_only_once() {
        let mut cell = CellConfig::default();
        cell.twin.fault_bad_cavity_cycles = vec![1];
        cell.twin.fault_leak_cycles = vec![1];
        cell.twin.fault_io_stall_cycles = vec![1];
        cell.twin.fault_io_reset_cycles = vec![1];
        let mut scene = Scene::new(&cell, catalog());
        let apex = Some(scene.origin + Vector3::new(0.0, 0.0, -0.01));
        scene.on_supervisor(&sv(CellState::Press, 0)).unwrap();
        assert_eq!(scene.stamp_in_jig(apex).unwrap()[2], -0.01);
        scene.on_supervisor(&sv(CellState::Press, 1)).unwrap();
        assert!((scene.stamp_in_jig(apex).unwrap()[2] - (-0.01 + STALL_M)).abs() < 1e-12);
        // Jammed in cycle 1 but the jam not yet seen by the supervisor (still in Jam): nothing
        // yet. Once it is (RetractStamp): the leak opens once, the I/O module stalls and resets
        // once; a reset of the membrane closes the leak.
        scene.on_supervisor(&sv(CellState::Jam, 1)).unwrap();
        assert_eq!(scene.step(0.01, -95.0, None), ModuleFaults::default());
        scene
            .on_supervisor(&sv(CellState::RetractStamp, 1))
            .unwrap();
        assert_eq!(
            scene.step(0.01, -95.0, None),
            ModuleFaults {
                leak_pa_s: Some(20_000.0),
                stall_ms: Some(cell.twin.fault_io_stall_ms),
                reset_outputs: true,
                robot: RobotFaults::default(),
            }
        );
        assert_eq!(scene.step(0.01, -95.0, None), ModuleFaults::default());
        assert_eq!(scene.step(0.01, 20.0, None).leak_pa_s, Some(0.0));
        scene
            .on_supervisor(&sv(CellState::RetractStamp, 1))
            .unwrap();
        scene.on_supervisor(&sv(CellState::Press, 1)).unwrap();
        assert_eq!(
            scene.stamp_in_jig(apex).unwrap()[2],
            -0.01,
            "re-stamp is clean"
        );
        assert_eq!(
            scene.step(0.01, -95.0, None),
            ModuleFaults::default(),
            "one of each per cycle"
        );
    }

    #[test]
    fn robot_faults_start_once_as_the_held_stamp_goes_down_in_their_cycle() {
        let mut cell = CellConfig::default();
        cell.twin.fault_protective_stop_cycles = vec![1];
        cell.twin.fault_rtde_stall_cycles = vec![1];
        let mut scene = Scene::new(&cell, catalog());
        let stamp = Some([0.0, 0.0, 0.01]);
        scene.on_supervisor(&sv(CellState::Press, 0)).unwrap();
        assert_eq!(scene.step(0.01, 0.0, stamp).robot, RobotFaults::default());
        scene.on_supervisor(&sv(CellState::PickStamp, 1)).unwrap();
        assert_eq!(
            scene.step(0.01, 0.0, stamp).robot,
            RobotFaults::default(),
            "not before Press"
        );
        scene.on_supervisor(&sv(CellState::Press, 1)).unwrap();
        assert_eq!(
            scene.step(0.01, 0.0, None).robot,
            RobotFaults::default(),
            "not without the stamp"
        );
        let f = scene.step(0.01, 0.0, stamp).robot;
        assert!(f.protective_stop && !f.emergency_stop && !f.rtde_drop);
        assert_eq!(f.rtde_stall_ms, Some(cell.twin.fault_rtde_stall_ms));
        assert_eq!(
            scene.step(0.01, 0.0, stamp).robot,
            RobotFaults::default(),
            "once"
        );
    }
}
