//! # supervisor
//!
//! The cell's conductor. Every mode first runs the **status round trip**: wait for the first
//! heartbeat of every service of the topology, ask them all for their status over iceoryx2
//! ([`StatusRequests`] → [`StatusReports`]) and print the answers. `--mode round-trip` then
//! exits 0 (the topology marks the supervisor `ends_run`, so the launcher stops the rest);
//! `--mode cycle` runs the regrasp cycle ([`cycle`], its waypoints from [`moves`], over iceoryx2
//! in [`driver`]) for the parts asked and exits 0 when every cycle ran, non-zero in the safe
//! state.
//!
//! The logic ([`RoundTrip`], [`cycle::Cycle`]) is plain data in, decisions out, and is
//! unit-tested without IPC; [`run`] only moves messages between it and iceoryx2.

pub mod calibration;
pub mod cycle;
pub mod driver;
pub mod moves;
pub mod replay;

use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, IpcError, Pub, Sub};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::telemetry;
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{Heartbeats, StatusReports, StatusRequests, SupervisorStates};
use softjig_shared::{
    CellState, Heartbeat, ServiceId, StatusReport, StatusRequest, SupervisorState, Text,
};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Supervisor;

/// What the supervisor does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Ask every service for its status, print the answers, exit 0.
    RoundTrip,
    /// The round trip, then the regrasp cycles.
    Cycle,
    /// Stay alive (heartbeat, status) until SIGINT/SIGTERM.
    Serve,
    /// The round trip, then the cell's calibration: written to `[calibration] file`.
    Calibrate,
    /// The round trip, then the calibration's measurement, compared with the current poses:
    /// nothing written; exit 1 when drifted beyond `calibration.check_*`.
    CalibrateCheck,
    /// No IPC: the run recorded in `--bag` re-simulated on the bag's clock ([`replay`]),
    /// compared with what the bag holds; exit 0 when identical, 1 when not.
    Replay,
}

/// The round trip's progress: which services have beaten, which have answered.
#[derive(Debug, Clone)]
pub struct RoundTrip {
    expected: Vec<ServiceId>,
    alive: BTreeMap<ServiceId, u32>,
    answers: BTreeMap<ServiceId, StatusReport>,
    request_id: Option<u64>,
}

/// What the round trip needs next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Keep waiting.
    Wait,
    /// Everyone is alive: send the status request with this id.
    SendRequest(u64),
    /// Everyone answered.
    Done,
}

impl RoundTrip {
    /// A round trip over `expected` (the supervisor itself is left out).
    pub fn new(expected: impl IntoIterator<Item = ServiceId>) -> Self {
        let mut expected: Vec<_> = expected.into_iter().filter(|s| *s != SERVICE).collect();
        expected.sort();
        expected.dedup();
        Self {
            expected,
            alive: BTreeMap::new(),
            answers: BTreeMap::new(),
            request_id: None,
        }
    }

    /// Takes a heartbeat into account.
    pub fn on_heartbeat(&mut self, hb: &Heartbeat) -> Next {
        if self.expected.contains(&hb.service) {
            self.alive.insert(hb.service, hb.pid);
        }
        self.next()
    }

    /// Takes a status report into account; reports to other requests are ignored.
    pub fn on_report(&mut self, report: &StatusReport) -> Next {
        if Some(report.request_id) == self.request_id && self.expected.contains(&report.service) {
            self.answers.insert(report.service, *report);
        }
        self.next()
    }

    fn next(&mut self) -> Next {
        match self.request_id {
            None if self.expected.iter().all(|s| self.alive.contains_key(s)) => {
                // Unique per run: the low bits of the clock; zero is never used.
                let id = monotonic_ns() | 1;
                self.request_id = Some(id);
                Next::SendRequest(id)
            }
            None => Next::Wait,
            Some(_) if self.expected.iter().all(|s| self.answers.contains_key(s)) => Next::Done,
            Some(_) => Next::Wait,
        }
    }

    /// The services that have not yet done what the current phase waits for.
    pub fn missing(&self) -> Vec<ServiceId> {
        let done: &dyn Fn(&ServiceId) -> bool = match self.request_id {
            None => &|s| self.alive.contains_key(s),
            Some(_) => &|s| self.answers.contains_key(s),
        };
        self.expected.iter().copied().filter(|s| !done(s)).collect()
    }

    /// The answers, by service.
    pub fn answers(&self) -> impl Iterator<Item = &StatusReport> {
        self.answers.values()
    }

    /// The answers as a table for the terminal.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<11} {:>7} {:>9} {:>7}  {:<12} detail\n",
            "service", "pid", "uptime_s", "beats", "lifecycle"
        );
        for r in self.answers() {
            out.push_str(&format!(
                "{:<11} {:>7} {:>9.2} {:>7}  {:<12} {}\n",
                r.service.name(),
                r.pid,
                r.uptime_s,
                r.heartbeats,
                format!("{:?}", r.lifecycle),
                r.detail
            ));
        }
        out
    }
}

/// Publishes the supervisor's state and logs it to rerun (a timeline of states, the reasons as
/// text logs).
pub struct StatePublisher {
    states: Pub<SupervisorStates>,
    rec: Option<telemetry::RecordingStream>,
}

impl core::fmt::Debug for StatePublisher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StatePublisher")
            .field("rerun", &self.rec.is_some())
            .finish_non_exhaustive()
    }
}

impl StatePublisher {
    /// Publishes `s`, stamped now.
    pub fn publish(&self, mut s: SupervisorState) -> Result<(), IpcError> {
        s.stamp_ns = monotonic_ns();
        if let Some(rec) = &self.rec {
            telemetry::set_time(rec, s.stamp_ns);
            let level = if s.state == CellState::Safe {
                "ERROR"
            } else {
                "INFO"
            };
            let _ = rec.log(
                telemetry::paths::SUPERVISOR_STATE,
                &rerun::TextLog::new(format!(
                    "cycle {} {} {:?}: {}",
                    s.cycle, s.part, s.state, s.reason
                ))
                .with_level(level),
            );
            let _ = rec.log(
                format!("{}/index", telemetry::paths::SUPERVISOR_STATE),
                &rerun::Scalars::new([s.state as u8 as f64]),
            );
        }
        self.states.send(s).map(|_| ())
    }

    fn simple(&self, state: CellState, reason: &str) -> Result<(), IpcError> {
        self.publish(SupervisorState {
            stamp_ns: 0,
            state,
            cycle: 0,
            part: Text::empty(),
            attempt: 0,
            reason: Text::new(reason),
        })
    }
}

struct Ports<'a> {
    heartbeats: Sub<Heartbeats>,
    requests: Pub<StatusRequests>,
    reports: Sub<StatusReports>,
    states: &'a StatePublisher,
}

impl Ports<'_> {
    fn publish_state(&self, state: CellState, reason: &str) -> Result<(), IpcError> {
        self.states.simple(state, reason)
    }
}

/// configure → run (the mode) → shutdown.
pub fn run(
    args: &CommonArgs,
    mode: Mode,
    cycles: &driver::CycleOptions,
) -> Result<Shutdown, RuntimeError> {
    if mode == Mode::Replay {
        return Err(RuntimeError::Service(
            "--mode replay runs without IPC (softjig_supervisor::replay), not as a service".into(),
        ));
    }
    let rt = Runtime::configure(SERVICE, args)?;
    if mode == Mode::Serve {
        rt.set_detail("serving (no cycle)");
        return rt.run_until_stopped();
    }
    let states = StatePublisher {
        states: Pub::open(&rt.node)?,
        rec: telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?,
    };
    let trip = round_trip(&rt, &states, mode == Mode::RoundTrip)?;
    if mode == Mode::RoundTrip || trip != Shutdown::Finished {
        return Ok(trip);
    }
    rt.set_detail(&match cycles.calibrate {
        Some((true, _)) => "calibration check".to_string(),
        Some((false, _)) => "calibration".to_string(),
        None => format!("regrasp cycle over {} parts", cycles.parts.len()),
    });
    let out = driver::run_cycles(&rt, &states, cycles);
    if let Some(rec) = &states.rec {
        let _ = rec.flush_blocking();
    }
    out
}

/// How long the status round trip waits for answers before it asks again.
const REASK: Duration = Duration::from_millis(500);

fn round_trip(rt: &Runtime, states: &StatePublisher, last: bool) -> Result<Shutdown, RuntimeError> {
    rt.set_detail("status round trip");
    let ports = Ports {
        heartbeats: Sub::open(&rt.node)?,
        requests: Pub::open(&rt.node)?,
        reports: Sub::open(&rt.node)?,
        states,
    };
    let mut trip = RoundTrip::new(rt.topology.services());
    let started = Instant::now();
    let wait_alive = Duration::from_millis(rt.topology.ready_timeout_ms);
    let wait_answers = Duration::from_millis(rt.cell.timing.status_timeout_ms);
    let mut asked_at: Option<Instant> = None;
    let mut last_ask = Instant::now();
    ports.publish_state(CellState::Startup, "waiting for every service's heartbeat")?;

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let hb_guard = waitset
        .attach_notification(ports.heartbeats.listener())
        .map_err(ipc::waitset_error)?;
    let report_guard = waitset
        .attach_notification(ports.reports.listener())
        .map_err(ipc::waitset_error)?;
    if let Some(how) = live.start()? {
        return Ok(how);
    }

    let mut outcome: Option<Result<(), RuntimeError>> = None;
    let mut noted = Instant::now();
    // Sends the status request `request_id`; when it was sent.
    let ask = |request_id| -> Result<Instant, RuntimeError> {
        ports.requests.send(StatusRequest {
            request_id,
            stamp_ns: monotonic_ns(),
            from: SERVICE,
        })?;
        Ok(Instant::now())
    };
    let mut step = |id: WaitSetAttachmentId<Ipc>| -> Result<bool, RuntimeError> {
        let mut next = Next::Wait;
        live.handle(&id)?;
        if live.is_beat(&id) {
            let (phase, limit, since) = match asked_at {
                None => ("heartbeat", wait_alive, started),
                Some(t) => ("status report", wait_answers, t),
            };
            let (overdue, due) = (
                since.elapsed() > limit,
                noted.elapsed() >= Duration::from_secs(1),
            );
            // A request is asked again while answers are missing: one sent across a link in
            // the moment before the other host's subscriber was known there is lost (zenoh
            // delivers to the subscribers it knows), and the services answer every request.
            if let Some(request_id) = trip.request_id
                && last_ask.elapsed() >= REASK
                && !trip.missing().is_empty()
            {
                last_ask = ask(request_id)?;
            }
            // Who is still awaited, named only when it is said (not on every beat).
            let missing: Vec<_> = if overdue || due {
                trip.missing().iter().map(|s| s.name()).collect()
            } else {
                Vec::new()
            };
            if overdue {
                return Err(RuntimeError::Service(format!(
                    "no {phase} within {} ms from: {}",
                    limit.as_millis(),
                    missing.join(", ")
                )));
            }
            // Once a second, who is still awaited: in the log and in the cell's state text.
            if !missing.is_empty() && due {
                noted = Instant::now();
                let waited = since.elapsed().as_secs_f64();
                tracing::info!(waiting_for = %missing.join(", "), waited_s = waited, "no {phase} yet");
                let state = if asked_at.is_none() {
                    CellState::Startup
                } else {
                    CellState::StatusRoundTrip
                };
                ports.publish_state(
                    state,
                    &format!(
                        "waiting {waited:.0} s for the {phase} of {}",
                        missing.join(", ")
                    ),
                )?;
            }
        }
        if id.has_event_from(&hb_guard) {
            ports.heartbeats.clear_events();
            while let Some(hb) = ports.heartbeats.take()? {
                next = trip.on_heartbeat(&hb);
                if next != Next::Wait {
                    break;
                }
            }
        }
        if id.has_event_from(&report_guard) {
            ports.reports.clear_events();
            while let Some(r) = ports.reports.take()? {
                next = trip.on_report(&r);
            }
        }
        match next {
            Next::SendRequest(request_id) => {
                ports.publish_state(CellState::StatusRoundTrip, "asking every service")?;
                asked_at = Some(Instant::now());
                last_ask = ask(request_id)?;
                Ok(false)
            }
            Next::Done => Ok(true),
            Next::Wait => Ok(false),
        }
    };
    let result = ipc::process(&waitset, |id| match step(id) {
        Ok(false) => Ok::<_, RuntimeError>(true),
        Ok(true) => {
            outcome = Some(Ok(()));
            Ok(false)
        }
        Err(e) => {
            outcome = Some(Err(e));
            Ok(false)
        }
    })?;
    match outcome {
        Some(Ok(())) => {
            let ms = asked_at
                .map(|t| t.elapsed().as_secs_f64() * 1e3)
                .unwrap_or(0.0);
            println!(
                "status round trip: {} of {} services answered over iceoryx2 in {ms:.1} ms\n{}",
                trip.answers().count(),
                trip.expected.len(),
                trip.table()
            );
            if last {
                ports.publish_state(CellState::Done, "status round trip complete")?;
            }
            Ok(Shutdown::Finished)
        }
        Some(Err(e)) => {
            ports.publish_state(CellState::Safe, &e.to_string())?;
            Err(e)
        }
        None => Ok(result.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::Lifecycle;

    fn hb(service: ServiceId) -> Heartbeat {
        Heartbeat {
            service,
            pid: 7,
            seq: 0,
            stamp_ns: 0,
            lifecycle: Lifecycle::Running,
        }
    }

    fn report(service: ServiceId, request_id: u64) -> StatusReport {
        StatusReport {
            request_id,
            service,
            pid: 7,
            uptime_s: 1.0,
            heartbeats: 3,
            lifecycle: Lifecycle::Running,
            stamp_ns: 0,
            detail: Text::new("ok"),
        }
    }

    #[test]
    fn asks_only_when_all_are_alive_and_finishes_when_all_answer() {
        let mut trip = RoundTrip::new([ServiceId::Planner, ServiceId::Vacuum, SERVICE]);
        assert_eq!(trip.missing(), vec![ServiceId::Planner, ServiceId::Vacuum]);
        assert_eq!(trip.on_heartbeat(&hb(ServiceId::Planner)), Next::Wait);
        assert_eq!(
            trip.on_heartbeat(&hb(ServiceId::Grader)),
            Next::Wait,
            "not expected"
        );
        let Next::SendRequest(id) = trip.on_heartbeat(&hb(ServiceId::Vacuum)) else {
            panic!("should ask once everyone beats");
        };
        assert_eq!(
            trip.on_report(&report(ServiceId::Planner, id ^ 2)),
            Next::Wait,
            "stale"
        );
        assert_eq!(trip.on_report(&report(ServiceId::Planner, id)), Next::Wait);
        assert_eq!(trip.missing(), vec![ServiceId::Vacuum]);
        assert_eq!(trip.on_report(&report(ServiceId::Vacuum, id)), Next::Done);
        assert!(trip.table().contains("planner"));
    }
}
