//! The planner process: answers `softjig/plan/request` with `softjig/plan`.
//!
//! Planning takes seconds, longer than a heartbeat period, so it runs on worker threads; the
//! main thread keeps the heartbeat and the status replies going and publishes each finished
//! plan at its next wake-up (within one heartbeat period). Two workers: one for the plans the
//! cell waits for, at normal priority (on up to two threads), and one for the plans asked ahead,
//! at niceness [`WORKER_NICE`] on one thread, behind the control loop and the twin. A request
//! asked ahead and then asked again as urgent (the cell got to it first) is planned by the
//! urgent worker too; the first answer is sent, once. Each worker builds its parts once and
//! keeps them.

use crate::SERVICE;
use crate::plan::{Plan, Planner};
use crate::stability::Method;
use iceoryx2::prelude::*;
use softjig_model::part::Part;
use softjig_shared::config::{CellConfig, PartCatalog};
use softjig_shared::convert;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::msg::{
    CavityPlan, FrameId, Grasp, PlanRequest, Pose, StabilityTest, TableRest, TableRests, Text,
};
use softjig_shared::plan_file::PoseMm;
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::topics::{PlanRequests, Plans};
use std::collections::HashMap;
use std::sync::mpsc;

/// Why `plan` is infeasible, in one line; empty when it is feasible.
pub fn infeasible_reason(plan: &Plan) -> String {
    if plan.feasible {
        return String::new();
    }
    let why: Vec<&str> = plan.reasons.iter().map(|r| r.message.as_str()).collect();
    format!("infeasible: {}", why.join("; "))
}

/// The wire form of a plan (or of a failure).
pub fn to_wire(request: &PlanRequest, result: &Result<Plan, String>) -> CavityPlan {
    let jig = |p: &PoseMm| convert::isometry_to_pose(&p.to_iso(), FrameId::Jig);
    match result {
        Ok(plan) => CavityPlan {
            request_id: request.request_id,
            part: request.part,
            // An infeasible plan is no plan for the cell: the supervisor fails the cycle
            // before stamping, with the reasons.
            ok: plan.feasible,
            reason: Text::new(&infeasible_reason(plan)),
            d_star_m: plan.d_star_mm * 1e-3,
            lambda: plan.lambda,
            accepted_by: match plan.accepted_by {
                Method::Wrench => StabilityTest::Wrench,
                Method::Polygon => StabilityTest::Polygon,
                Method::None => StabilityTest::None,
            },
            margin: plan.margin,
            n_grasps: plan.n_grasps as u32,
            drop_height_m: plan.drop_height_mm * 1e-3,
            cavity_frame: jig(&plan.cavity_frame),
            spp: jig(&plan.spp),
            ddp: jig(&plan.ddp),
            regrasp: plan.regrasp.map_or(
                Grasp {
                    tcp: Pose::identity(FrameId::Jig),
                    width_m: 0.0,
                },
                |g| Grasp {
                    tcp: jig(&g.tcp),
                    width_m: g.width_mm * 1e-3,
                },
            ),
            table: table_to_wire(&plan.table_rests),
        },
        Err(reason) => CavityPlan {
            request_id: request.request_id,
            part: request.part,
            ok: false,
            reason: Text::new(reason),
            d_star_m: 0.0,
            lambda: request.lambda,
            accepted_by: StabilityTest::None,
            margin: 0.0,
            n_grasps: 0,
            drop_height_m: 0.0,
            cavity_frame: Pose::identity(FrameId::Jig),
            spp: Pose::identity(FrameId::Jig),
            ddp: Pose::identity(FrameId::Jig),
            regrasp: Grasp {
                tcp: Pose::identity(FrameId::Jig),
                width_m: 0.0,
            },
            table: TableRests::NONE,
        },
    }
}

/// The plan's resting poses on the pick table, as the wire carries them (the first
/// [`MAX_TABLE_RESTS`](softjig_shared::MAX_TABLE_RESTS)).
fn table_to_wire(rests: &[crate::pick::TableRestPlan]) -> TableRests {
    let mut out = TableRests::NONE;
    for (row, r) in out.rests.iter_mut().zip(rests) {
        *row = TableRest {
            rotation_wxyz: r.rotation_wxyz,
            tipping_rad: r.tipping_deg.to_radians(),
            pickable: r.pick.is_some(),
            pick: r.pick.as_ref().map_or(TableRest::NONE.pick, |p| Grasp {
                tcp: convert::isometry_to_pose(&p.tcp_part.to_iso(), FrameId::Part),
                width_m: p.width_mm * 1e-3,
            }),
            reason: Text::new(r.reason.as_deref().unwrap_or("")),
        };
        out.count += 1;
    }
    out
}

/// Finished plans by (part, λ's bits), shared by the workers. A plan depends only on the cell
/// config, the part and λ (seeded draws; the same on one thread or two), all fixed for a
/// process: a part planned once, ahead or at start-up, is answered at once the next time.
pub type PlanCache = std::sync::Arc<std::sync::Mutex<HashMap<(String, u64), Plan>>>;

/// Plans requests as they come, caching built parts and finished plans.
#[derive(Debug)]
pub struct Worker {
    planner: Planner,
    /// The planner's threads for a plan the cell waits for.
    threads: usize,
    catalog: PartCatalog,
    parts: HashMap<String, Result<Part, String>>,
    plans: PlanCache,
}

impl Worker {
    /// A worker for `cell` and its catalog, sharing `plans` with the other workers.
    pub fn new(cell: &CellConfig, catalog: PartCatalog, plans: PlanCache) -> Self {
        let planner = Planner::new(cell);
        Self {
            threads: planner.threads,
            planner,
            catalog,
            parts: HashMap::new(),
            plans,
        }
    }

    /// Answers one request, logging the plan to `rec` when given.
    pub fn answer(
        &mut self,
        r: &PlanRequest,
        rec: Option<&softjig_shared::telemetry::RecordingStream>,
    ) -> Result<Plan, String> {
        let id = r.part.as_str().to_string();
        // A plan asked ahead leaves a core to the cell: on a 2-core PC (and a VM whose host
        // throttles it once both cores are busy) a planner on both stalls the control loop,
        // however low its priority.
        self.planner.threads = if r.ahead { 1 } else { self.threads };
        let lambda = if r.lambda.is_nan() {
            self.planner.cell.planner.lambda
        } else {
            r.lambda
        };
        if !(0.0..=1.0).contains(&lambda) {
            return Err(format!("lambda {lambda} outside [0, 1]"));
        }
        let key = (id.clone(), lambda.to_bits());
        if let Some(plan) = self.plans.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(plan);
        }
        let diameter = 2.0 * self.planner.jig.ring_radius;
        let catalog = &self.catalog;
        let part = self.parts.entry(id.clone()).or_insert_with(|| {
            let cfg = catalog
                .get(&id)
                .ok_or_else(|| format!("no part {id:?} in the catalog"))?;
            Part::build(cfg, diameter).map_err(|e| e.to_string())
        });
        let part = part.as_ref().map_err(|e| e.clone())?;
        let plan = self.planner.plan(part, lambda).map_err(|e| e.to_string())?;
        if let Ok(mut c) = self.plans.lock() {
            c.insert(key, plan.clone());
        }
        if let Some(rec) = rec
            && let Err(e) =
                crate::telemetry::log_plan(rec, &self.planner.cell, &self.planner.jig, part, &plan)
        {
            tracing::warn!("planner: rerun: {e}");
        }
        Ok(plan)
    }
}

/// The request id of the start-up plan of the run's first part (never a supervisor's: its ids
/// count up from 1).
const PREFETCH: u64 = u64::MAX;

/// How long a stop waits for a plan in progress before it abandons it.
const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// The niceness of the worker that plans ahead: the supervisor asks for the next parts' plans
/// while the current part cycles, so that planning shares the cores with the motion's control
/// loop and the twin, and must yield to them. (A thread cannot lower its niceness again without
/// CAP_SYS_NICE, so the plans the cell waits for have a worker of their own.)
pub const WORKER_NICE: i32 = 10;

/// Lowers the calling thread's priority to [`WORKER_NICE`] (Linux: per thread, and inherited
/// by the threads it spawns). A failure only costs latency elsewhere, so it is logged.
fn background() {
    // SAFETY: setpriority has no memory effects; `who` 0 is the calling thread.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, WORKER_NICE) };
    if rc != 0 {
        tracing::warn!(
            "planner: could not lower the worker's priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// A plan, or why there is none, for the request it answers.
type Answer = (PlanRequest, Result<Plan, String>);

/// Starts a worker thread that plans the requests of `jobs` (skipping those `answered` already
/// holds) and sends each answer to `done`.
fn spawn_worker(
    name: &str,
    ahead: bool,
    mut worker: Worker,
    jobs: mpsc::Receiver<PlanRequest>,
    done: mpsc::Sender<Answer>,
    answered: std::sync::Arc<std::sync::Mutex<std::collections::HashSet<u64>>>,
    rec: Option<softjig_shared::telemetry::RecordingStream>,
) -> Result<std::thread::JoinHandle<()>, RuntimeError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            if ahead {
                background();
            }
            for r in jobs {
                let taken = answered
                    .lock()
                    .map(|a| a.contains(&r.request_id))
                    .unwrap_or(false);
                if taken {
                    continue;
                }
                tracing::info!(
                    "planner: planning part {} (request {}{})",
                    r.part.as_str(),
                    r.request_id,
                    if ahead { ", ahead" } else { "" }
                );
                let started = std::time::Instant::now();
                if let Some(rec) = &rec {
                    softjig_shared::telemetry::set_time(rec, softjig_shared::time::monotonic_ns());
                }
                let result = worker.answer(&r, rec.as_ref());
                match &result {
                    Ok(p) => tracing::info!(
                        "planner: part {} D* {:.1} mm ({:?}, margin {:.4}, N_g {}) in {} ms",
                        p.part,
                        p.d_star_mm,
                        p.accepted_by,
                        p.margin,
                        p.n_grasps,
                        started.elapsed().as_millis()
                    ),
                    Err(e) => tracing::warn!("planner: request {}: {e}", r.request_id),
                }
                if done.send((r, result)).is_err() {
                    break;
                }
            }
        })
        .map_err(|e| RuntimeError::Service(format!("worker thread: {e}")))
}

/// configure → run → shutdown.
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let catalog = rt.parts()?;
    let requests = Sub::<PlanRequests>::open(&rt.node)?;
    let plans = Pub::<Plans>::open(&rt.node)?;
    rt.set_detail(&format!(
        "ready; {} parts in the catalog",
        catalog.parts.len()
    ));

    let (to_now, now_jobs) = mpsc::channel::<PlanRequest>();
    let (to_ahead, ahead_jobs) = mpsc::channel::<PlanRequest>();
    let (done, results) = mpsc::channel::<Answer>();
    let answered = std::sync::Arc::new(std::sync::Mutex::new(std::collections::HashSet::new()));
    let rec =
        softjig_shared::telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?;
    let main_rec = rec.clone();
    let cache = PlanCache::default();
    // The run's first part (the launcher tells every process the run's parts in
    // SOFTJIG_PARTS): planned as soon as the planner is up, so that the supervisor's first
    // request, the one plan the cell waits for, finds it done or under way. Its answer is only
    // cached, not sent.
    let first = std::env::var("SOFTJIG_PARTS")
        .ok()
        .and_then(|spec| catalog.select(&spec).ok())
        .and_then(|ids| ids.into_iter().next());
    let threads = [
        spawn_worker(
            "planner-now",
            false,
            Worker::new(&rt.cell, catalog.clone(), cache.clone()),
            now_jobs,
            done.clone(),
            answered.clone(),
            rec.clone(),
        )?,
        spawn_worker(
            "planner-ahead",
            true,
            Worker::new(&rt.cell, catalog, cache),
            ahead_jobs,
            done,
            answered.clone(),
            rec,
        )?,
    ];

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let req_guard = waitset
        .attach_notification(requests.listener())
        .map_err(ipc::waitset_error)?;
    if let Some(part) = first {
        let prefetch = PlanRequest {
            request_id: PREFETCH,
            part: Text::new(&part),
            lambda: f64::NAN,
            ahead: false,
        };
        to_now
            .send(prefetch)
            .map_err(|_| RuntimeError::Service("a planning thread stopped".into()))?;
    }
    if let Some(how) = live.start()? {
        drop((to_now, to_ahead));
        for t in threads {
            let _ = t.join();
        }
        return Ok(how);
    }
    // (request id, asked ahead) already handed to a worker, and the answers already sent.
    let mut seen: std::collections::VecDeque<(u64, bool)> = std::collections::VecDeque::new();
    let mut sent: std::collections::VecDeque<CavityPlan> = std::collections::VecDeque::new();
    let mut handle = |id: WaitSetAttachmentId<Ipc>| -> Result<(), RuntimeError> {
        live.handle(&id)?;
        if id.has_event_from(&req_guard) {
            requests.clear_events();
        }
        while let Some(r) = requests.take()? {
            // Answered already (a requester that missed it asks again): the same answer.
            if let Some(p) = sent.iter().find(|p| p.request_id == r.request_id) {
                plans.send(*p)?;
                continue;
            }
            // Each (id, urgency) is planned once: a requester may re-send until answered, and
            // a plan asked ahead may be asked again as urgent.
            if seen.contains(&(r.request_id, r.ahead)) {
                continue;
            }
            if seen.len() == 64 {
                seen.pop_front();
            }
            seen.push_back((r.request_id, r.ahead));
            if r.ahead { &to_ahead } else { &to_now }
                .send(r)
                .map_err(|_| RuntimeError::Service("a planning thread stopped".into()))?;
        }
        while let Ok((r, result)) = results.try_recv() {
            if r.request_id == PREFETCH || sent.iter().any(|p| p.request_id == r.request_id) {
                continue;
            }
            let wire = to_wire(&r, &result);
            if let Ok(mut a) = answered.lock() {
                a.insert(r.request_id);
            }
            plans.send(wire)?;
            if sent.len() == 16 {
                sent.pop_front();
            }
            sent.push_back(wire);
        }
        Ok(())
    };
    let result = ipc::process(&waitset, |id| handle(id).map(|()| true));
    drop((to_now, to_ahead));
    // A plan takes seconds and cannot be interrupted: a stop does not wait for it (the
    // launcher would escalate to SIGKILL); what was logged is flushed and the plan abandoned.
    // The worker has ended once its results channel is closed; an answer still arriving is
    // for nobody now.
    let grace = std::time::Instant::now() + SHUTDOWN_GRACE;
    loop {
        let left = grace.saturating_duration_since(std::time::Instant::now());
        match results.recv_timeout(left) {
            Ok(_) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                for t in threads {
                    let _ = t.join();
                }
                break;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                tracing::warn!("planner: stopped during a plan; the plan is abandoned");
                if let Some(rec) = &main_rec {
                    let _ = rec.flush_blocking();
                }
                break;
            }
        }
    }
    Ok(result?.into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_model::part::Part;
    use softjig_shared::config::{CellConfig, PartCatalog};

    #[test]
    fn an_infeasible_plan_goes_out_as_no_plan_with_its_reasons() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut cell = CellConfig::load(&root.join("config/cell.toml")).unwrap();
        // Part d's best seat lands 2 of its 3 drops: asked for 3, with no other seat tried.
        cell.planner.drop_check_min_landed = 3;
        cell.planner.drop_check_alternatives = 0;
        let catalog = PartCatalog::load_dir(&root.join("config/parts")).unwrap();
        let planner = Planner::new(&cell);
        let part = Part::build(catalog.get("d").unwrap(), 2.0 * planner.jig.ring_radius).unwrap();
        let plan = planner.plan(&part, 0.5).unwrap();
        assert!(!plan.feasible);
        let request = PlanRequest {
            request_id: 7,
            part: Text::new("d"),
            lambda: 0.5,
            ahead: false,
        };
        let wire = to_wire(&request, &Ok(plan.clone()));
        assert!(!wire.ok, "the supervisor must not stamp for it");
        let reason = wire.reason.as_str();
        assert!(
            reason.starts_with("infeasible: no seat lands 3 of 3 drops (best 2 at"),
            "{reason}"
        );
        assert!(
            reason.len() < 120,
            "not cut to the wire's 120 bytes: {reason}"
        );
        // The plan's numbers still go out, for the record.
        assert_eq!(wire.d_star_m, plan.d_star_mm * 1e-3);
        let mut ok = plan;
        ok.feasible = true;
        ok.reasons.clear();
        let wire = to_wire(&request, &Ok(ok));
        assert!(wire.ok && wire.reason.as_str().is_empty());
    }
}
