//! The cycle over iceoryx2: moves messages between the services and [`Cycle`], watches the
//! critical services' heartbeats and the E-stop, writes the run log, and logs the states to
//! rerun. One `WaitSet` wakes it on every input and on a 20 ms tick (timeouts, heartbeat
//! deadlines).

use crate::cycle::{Command, Cycle, Event};
use crate::{SERVICE, StatePublisher};
use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::runlog::{Record, RunLog};
use softjig_shared::service::{Runtime, RuntimeError, Shutdown};
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{
    CavityGrades, EStops, GradeRequests, Heartbeats, MotionCommands, MotionStatuses,
    PlacementGrades, PlanRequests, Plans, RobotStates, Sightings, VacuumCommands, VacuumStates,
};
use softjig_shared::{CellState, ServiceId};
use std::collections::BTreeMap;
use std::time::Duration;

/// What the cycle run needs besides the runtime.
#[derive(Debug, Clone)]
pub struct CycleOptions {
    /// The parts, in cycle order.
    pub parts: Vec<String>,
    /// The run's seed (recorded).
    pub seed: u64,
    /// The run directory (`run.jsonl` goes there).
    pub run_dir: std::path::PathBuf,
    /// A calibration instead of cycles: `Some(check)`, and the file it writes (not for a
    /// check).
    pub calibrate: Option<(bool, Option<std::path::PathBuf>)>,
    /// What the run found of the cell's calibration (logged at the start).
    pub note: String,
}

struct Ports {
    heartbeats: Sub<Heartbeats>,
    estops: Sub<EStops>,
    plan_requests: Pub<PlanRequests>,
    plans: Sub<Plans>,
    motion: Pub<MotionCommands>,
    motion_status: Sub<MotionStatuses>,
    robot: Sub<RobotStates>,
    vacuum: Pub<VacuumCommands>,
    vacuum_state: Sub<VacuumStates>,
    grade_requests: Pub<GradeRequests>,
    cavity: Sub<CavityGrades>,
    placement: Sub<PlacementGrades>,
    sightings: Sub<Sightings>,
}

impl Ports {
    fn open(node: &iceoryx2::node::Node<Ipc>) -> Result<Self, ipc::IpcError> {
        Ok(Self {
            heartbeats: Sub::open(node)?,
            estops: Sub::open(node)?,
            plan_requests: Pub::open(node)?,
            plans: Sub::open(node)?,
            motion: Pub::open(node)?,
            motion_status: Sub::open(node)?,
            robot: Sub::open(node)?,
            vacuum: Pub::open(node)?,
            vacuum_state: Sub::open(node)?,
            grade_requests: Pub::open(node)?,
            cavity: Sub::open(node)?,
            placement: Sub::open(node)?,
            sightings: Sub::open(node)?,
        })
    }

    fn send(&self, c: &Command) -> Result<(), ipc::IpcError> {
        match c {
            Command::Plan(r) => self.plan_requests.send(*r),
            Command::Motion(m) => self.motion.send(*m),
            Command::Vacuum(v) => self.vacuum.send(*v),
            // Stamped now: the grader takes no frame from before the ask.
            Command::Grade(g) => self.grade_requests.send(softjig_shared::GradeRequest {
                stamp_ns: monotonic_ns(),
                ..*g
            }),
            Command::State(_) => Ok(0),
        }
        .map(|_| ())
    }
}

/// The log, the state topic and the terminal, fed the records of one step.
struct Sinks<'a> {
    log: RunLog,
    states: &'a StatePublisher,
    total: usize,
}

impl Sinks<'_> {
    fn write(&mut self, recs: &mut Vec<Record>) -> Result<(), RuntimeError> {
        for mut r in recs.drain(..) {
            if let Record::Transition { mono_ns, .. } = &mut r {
                *mono_ns = monotonic_ns();
            }
            self.log.append(&r).map_err(RuntimeError::Service)?;
            match &r {
                Record::Transition {
                    state,
                    reason,
                    cycle: n,
                    part,
                    ..
                } => println!(
                    "[supervisor] cycle {}/{} {part:<4} {state:<14} {reason}",
                    (*n as usize + 1).min(self.total),
                    self.total,
                ),
                Record::Cycle {
                    part,
                    success,
                    reason,
                    position_error_mm,
                    angle_error_deg,
                    duration_s,
                    ..
                } => println!(
                    "[supervisor] cycle of {part}: {} in {duration_s:.1} s (placement {} mm, {} deg){}{reason}",
                    if *success { "success" } else { "FAILED" },
                    position_error_mm.map_or("-".into(), |v| format!("{v:.1}")),
                    angle_error_deg.map_or("-".into(), |v| format!("{v:.1}")),
                    if reason.is_empty() { "" } else { ": " },
                ),
                _ => {}
            }
        }
        Ok(())
    }
}

/// Why the cell stops when `service`'s heartbeat is `silent_ms` late. In a topology over several
/// hosts, a service on another host than the supervisor's beats over the link, and a silence is
/// the link's as likely as the service's: both are named, the host first.
pub fn lost_heartbeat(
    topology: &softjig_shared::config::Topology,
    service: ServiceId,
    silent_ms: u64,
) -> String {
    let host = |name: &str| topology.process(name).and_then(|p| p.host.clone());
    match (host(service.name()), host(SERVICE.name())) {
        (Some(there), here) if here.as_deref() != Some(there.as_str()) => format!(
            "link to {there} lost, or {} on it: no heartbeat for {silent_ms} ms",
            service.name()
        ),
        _ => format!(
            "lost the heartbeat of {} ({silent_ms} ms without one)",
            service.name()
        ),
    }
}

/// Runs the cycles; returns when they are done, on the safe state, or on SIGINT/SIGTERM.
pub fn run_cycles(
    rt: &Runtime,
    states: &StatePublisher,
    opts: &CycleOptions,
) -> Result<Shutdown, RuntimeError> {
    let ports = Ports::open(&rt.node)?;
    let log = RunLog::create(&opts.run_dir).map_err(RuntimeError::Service)?;
    println!("[supervisor] run log: {}", log.path().display());
    let mut sinks = Sinks {
        log,
        states,
        total: opts.parts.len(),
    };
    let mut cycle = match opts.calibrate {
        Some((check, _)) => Cycle::calibrate(&rt.cell, check).map_err(RuntimeError::Service)?,
        None => Cycle::new(&rt.cell, opts.parts.clone()),
    };
    let t0 = monotonic_ns();
    let now_ms = || (monotonic_ns() - t0) / 1_000_000;
    let (mut cmds, mut recs) = (Vec::new(), Vec::new());
    recs.push(Record::Start {
        t_s: 0.0,
        parts: opts.parts.clone(),
        seed: opts.seed,
    });
    if !opts.note.is_empty() {
        recs.push(Record::Calibration {
            t_s: 0.0,
            note: opts.note.clone(),
        });
    }

    // The critical services' heartbeats: a deadline each (the topology's `critical` list).
    let timeout_ns = rt.cell.timing.heartbeat_timeout_ms * 1_000_000;
    let critical: Vec<ServiceId> = rt
        .topology
        .processes
        .iter()
        .filter(|p| p.critical)
        .filter_map(|p| ServiceId::ALL.into_iter().find(|s| s.name() == p.name))
        // Every host's link beats as `link`, so one deadline could not tell whose fell silent;
        // a lost link shows as the silence of the services beyond it (`lost_heartbeat`), and
        // this host's own link is the launcher's to watch.
        .filter(|s| *s != SERVICE && *s != ServiceId::Link)
        .collect();
    let mut last_beat: BTreeMap<ServiceId, u64> =
        critical.iter().map(|s| (*s, monotonic_ns())).collect();
    // iceoryx2's dead-node detection: a critical service whose node turns dead (SIGKILL, a
    // crash) is noticed once its heartbeat is overdue, before its heartbeat deadline; nodes
    // already dead at the start (an earlier run's) do not count.
    let stale: Vec<String> = ipc::dead_nodes(&rt.instance)?
        .into_iter()
        .map(|(id, _)| id)
        .collect();
    let died = || -> Result<Option<String>, ipc::IpcError> {
        Ok(ipc::dead_nodes(&rt.instance)?
            .into_iter()
            .filter(|(id, _)| !stale.contains(id))
            .find(|(_, name)| critical.iter().any(|s| s.name() == name))
            .map(|(_, name)| format!("{name} died (its iceoryx2 node is dead)")))
    };
    // A heartbeat this late sends the supervisor to iceoryx2's node list (listing on every
    // tick cost it a third of a core).
    let overdue_ns = rt.cell.timing.heartbeat_period_ms * 1_000_000 * 3 / 2;

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let tick = waitset
        .attach_interval(Duration::from_millis(crate::replay::TICK_MS))
        .map_err(ipc::waitset_error)?;
    let listeners = [
        ports.heartbeats.listener(),
        ports.estops.listener(),
        ports.plans.listener(),
        ports.motion_status.listener(),
        ports.robot.listener(),
        ports.vacuum_state.listener(),
        ports.cavity.listener(),
        ports.placement.listener(),
        ports.sightings.listener(),
    ];
    let mut guards = Vec::new();
    for l in listeners {
        guards.push(waitset.attach_notification(l).map_err(ipc::waitset_error)?);
    }
    if let Some(how) = live.start()? {
        return Ok(how);
    }
    cycle.start(now_ms(), &mut cmds, &mut recs);
    flush(&ports, &mut sinks, &mut cmds, &mut recs)?;

    let result = ipc::process(&waitset, |id| {
        live.handle(&id)?;
        let now = now_ms();
        // Drain every input; each is an event of the machine.
        let mut feed = |ev: Event, cycle: &mut Cycle| cycle.on(&ev, now, &mut cmds, &mut recs);
        macro_rules! drain {
            ($sub:expr, $ev:expr) => {{
                $sub.clear_events();
                while let Some(m) = $sub.take()? {
                    feed($ev(m), &mut cycle);
                }
            }};
        }
        drain!(ports.plans, Event::Plan);
        drain!(ports.motion_status, Event::Motion);
        drain!(ports.robot, Event::Robot);
        drain!(ports.vacuum_state, Event::Vacuum);
        drain!(ports.cavity, Event::Cavity);
        drain!(ports.placement, Event::Placement);
        drain!(ports.sightings, Event::Sighting);
        ports.heartbeats.clear_events();
        let recv = monotonic_ns();
        while let Some(hb) = ports.heartbeats.take()? {
            if let Some(t) = last_beat.get_mut(&hb.service) {
                *t = recv;
            }
        }
        ports.estops.clear_events();
        while let Some(e) = ports.estops.take()? {
            cycle.on_estop(&e, now, &mut cmds, &mut recs);
        }
        if id.has_event_from(&tick) {
            let recv = monotonic_ns();
            if last_beat.values().any(|t| recv - t > overdue_ns)
                && let Some(why) = died()?
            {
                cycle.fault(&why, now, &mut cmds, &mut recs);
            }
            if let Some((s, t)) = last_beat.iter().find(|(_, t)| recv - **t > timeout_ns) {
                // Every service's silence, for telling a host gone quiet (all beyond a link)
                // from one service.
                let silences: Vec<String> = (last_beat.iter())
                    .map(|(s, t)| format!("{} {} ms", s.name(), (recv - t) / 1_000_000))
                    .collect();
                tracing::warn!("heartbeats at the timeout: {}", silences.join(", "));
                let why = lost_heartbeat(&rt.topology, *s, (recv - t) / 1_000_000);
                cycle.fault(&why, now, &mut cmds, &mut recs);
            }
            cycle.on(&Event::Tick, now, &mut cmds, &mut recs);
        }
        flush(&ports, &mut sinks, &mut cmds, &mut recs)?;
        Ok::<_, RuntimeError>(cycle.ended().is_none())
    })?;

    let how: Shutdown = result.into();
    let (ok, state, reason) = match cycle.ended() {
        Some((ok, reason)) => (*ok, format!("{:?}", cycle.state), reason.clone()),
        None if let Some(why) = died()? => {
            // Stopped because a critical service died (the launcher tears down after a death):
            // that is the safe state, not a clean stop.
            cycle.fault(&why, now_ms(), &mut cmds, &mut recs);
            flush(&ports, &mut sinks, &mut cmds, &mut recs)?;
            (false, format!("{:?}", cycle.state), why)
        }
        None => {
            // SIGINT/SIGTERM: end the current step cleanly (a jerk-limited stop), exit 0.
            let _ = ports.motion.send(crate::cycle::stop_command(u64::MAX));
            (
                true,
                format!("{:?}", cycle.state),
                format!("{how:?}: stopped in {:?}", cycle.state),
            )
        }
    };
    sinks
        .log
        .append(&Record::End {
            t_s: now_ms() as f64 * 1e-3,
            ok,
            state: state.clone(),
            reason: reason.clone(),
            control_overruns: cycle.control_loop().overruns,
            control_late_cycles: cycle.control_loop().late_cycles,
            control_cycles: cycle.control_loop().cycles,
            worst_motion_late: cycle.worst_motion_late(),
        })
        .map_err(RuntimeError::Service)?;
    if let Some(cal) = &cycle.calibration {
        return finish_calibration(rt, cal, opts, how, ok, &reason);
    }
    println!(
        "[supervisor] {} of {} cycles succeeded; ended {state}: {reason} (the table: cargo xtask report {})",
        cycle.successes,
        cycle.cycles_done,
        opts.run_dir.display()
    );
    match (cycle.ended(), ok) {
        (None, _) => Ok(how),
        (Some(_), true) => Ok(Shutdown::Finished),
        (Some(_), false) if cycle.state == CellState::Safe => {
            Err(RuntimeError::Service(format!("safe state: {reason}")))
        }
        (Some(_), false) => Err(RuntimeError::Service(reason)),
    }
}

/// Reports a calibration's result; writes the file, or compares for a check.
fn finish_calibration(
    rt: &Runtime,
    cal: &crate::cycle::CalibrationRun,
    opts: &CycleOptions,
    how: Shutdown,
    ok: bool,
    reason: &str,
) -> Result<Shutdown, RuntimeError> {
    let made = match (&cal.result, ok) {
        (Some(Ok(c)), true) => c,
        (Some(Err(e)), _) => return Err(RuntimeError::Service(e.clone())),
        _ if how != Shutdown::Finished => return Ok(how),
        _ => return Err(RuntimeError::Service(reason.to_string())),
    };
    println!("[supervisor] {reason}");
    println!(
        "[supervisor] {:>4} {:>8} {:>12}  note",
        "view", "used", "residual_mm"
    );
    for (i, v) in made.views.iter().enumerate() {
        println!(
            "[supervisor] {:>4} {:>8} {:>12}  {}",
            i + 1,
            v.used,
            v.residual_mm.map_or("-".into(), |r| format!("{r:.3}")),
            v.note
        );
    }
    let drift = crate::calibration::Drift::of(&rt.cell, made);
    let against = match &rt.cell.calibrated {
        Some(c) => format!("the calibration of {} ({})", c.data.date, c.file.display()),
        None => "the typed poses ([camera], [jig])".into(),
    };
    println!(
        "[supervisor] against {against}: camera moved {:.2} mm and turned {:.3} deg, jig moved {:.2} mm",
        drift.camera_mm, drift.camera_deg, drift.jig_mm
    );
    let (check, file) = opts.calibrate.clone().unwrap_or_default();
    if check {
        let k = &rt.cell.calibration;
        return if drift.within(&rt.cell) {
            println!(
                "[supervisor] calibration check: within {} mm and {} deg",
                k.check_position_mm, k.check_angle_deg
            );
            Ok(Shutdown::Finished)
        } else {
            Err(RuntimeError::Service(format!(
                "calibration check: drifted beyond calibration.check_position_mm {} / check_angle_deg {} (camera {:.2} mm, {:.3} deg; jig {:.2} mm): calibrate again",
                k.check_position_mm,
                k.check_angle_deg,
                drift.camera_mm,
                drift.camera_deg,
                drift.jig_mm
            )))
        };
    }
    let Some(file) = file else {
        return Err(RuntimeError::Service(
            "no calibration file: [calibration] file is \"\"".into(),
        ));
    };
    made.save(&file).map_err(RuntimeError::Service)?;
    println!("[supervisor] calibration written to {}", file.display());
    Ok(Shutdown::Finished)
}

fn flush(
    ports: &Ports,
    sinks: &mut Sinks<'_>,
    cmds: &mut Vec<Command>,
    recs: &mut Vec<Record>,
) -> Result<(), RuntimeError> {
    // Records first: a crash while sending still leaves the transition on disk.
    sinks.write(recs)?;
    for c in cmds.drain(..) {
        match c {
            Command::State(s) => sinks.states.publish(s)?,
            c => ports.send(&c)?,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::config::Topology;

    fn sim() -> Topology {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        Topology::load(&dir.join("../../config/topologies/sim.toml")).unwrap()
    }

    #[test]
    fn a_silent_service_on_another_host_names_the_link_to_it() {
        let mut t = sim();
        assert_eq!(
            lost_heartbeat(&t, ServiceId::Grader, 1200),
            "lost the heartbeat of grader (1200 ms without one)"
        );
        for p in &mut t.processes {
            p.host = Some(if p.name == "grader" { "lab" } else { "cell" }.into());
        }
        assert_eq!(
            lost_heartbeat(&t, ServiceId::Grader, 1200),
            "link to lab lost, or grader on it: no heartbeat for 1200 ms"
        );
        assert_eq!(
            lost_heartbeat(&t, ServiceId::Trajgen, 900),
            "lost the heartbeat of trajgen (900 ms without one)"
        );
    }
}
