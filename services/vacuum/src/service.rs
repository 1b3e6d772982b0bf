//! The vacuum process: a `WaitSet` loop at the state rate over the driver and the I/O module.
//!
//! Each tick: (re)connect when due (backoff 100 ms doubling to 5 s), read the pressure, advance
//! the driver, read the valves back and write them again where the module's differ from what
//! the driver wants, publish the state. A command is applied at once.
//!
//! **Late is not lost.** A request the module does not answer within `io.request_timeout_ms` is
//! a stall, not a lost module: the connection is reopened (a cancelled request leaves the stream
//! mid-frame) and the next tick asks again, until the module has been silent for
//! `io.stall_budget_ms`; only then is it `ConnectionLost`. A closed or refused connection is
//! lost at once. A stall costs the loop one request timeout per tick, so the heartbeat keeps
//! going. After reconnecting from a lost connection the driver stays in its fault until the
//! next command. On SIGINT/SIGTERM the jig is vented (`vent_on_exit`).

use crate::SERVICE;
use crate::driver::{Driver, DriverConfig, Valves};
use crate::modbus::{IoError, IoModule, ModbusIo, ModbusTarget};
use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::telemetry;
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{VacuumCommands, VacuumStates};
use std::time::Duration;

const BACKOFF_MIN_MS: u64 = 100;
const BACKOFF_MAX_MS: u64 = 5_000;

/// The connection to the module, with reconnect backoff and the stall budget.
#[derive(Debug)]
struct Link {
    target: ModbusTarget,
    io: Option<ModbusIo>,
    backoff_ms: u64,
    next_attempt_ns: u64,
    /// What the driver last wrote to the module (kept across reconnects: a module found with
    /// other valves has changed them under the driver).
    written: Option<Valves>,
    /// When the first request of a stall in progress was sent.
    stall_since: Option<u64>,
    stall_budget_ns: u64,
}

impl Link {
    /// Connects when due; whether a connection is open.
    fn connect(&mut self, now_ns: u64) -> Result<bool, IoError> {
        if self.io.is_none() && now_ns >= self.next_attempt_ns {
            let io = ModbusIo::connect(&self.target)?;
            if self.stall_since.is_none() {
                tracing::info!(
                    "vacuum: connected to the I/O module at {}",
                    self.target.addr
                );
            }
            self.io = Some(io);
            self.backoff_ms = BACKOFF_MIN_MS;
        }
        Ok(self.io.is_some())
    }

    /// One exchange with the module; `None` when it did not answer (a fault in the driver once
    /// the connection is lost, nothing within a stall's budget).
    fn tick(&mut self, driver: &mut Driver, now_ns: u64) -> Option<Valves> {
        // Within a stall, no request outlasts the budget: the module is lost when the budget
        // is spent, not a request timeout later.
        let timeout = match self.stall_since {
            Some(since) => {
                let left = self
                    .stall_budget_ns
                    .saturating_sub(monotonic_ns().saturating_sub(since));
                self.target
                    .timeout
                    .min(Duration::from_nanos(left.max(1_000_000)))
            }
            None => self.target.timeout,
        };
        let result = match (self.connect(now_ns), self.io.as_mut()) {
            (Ok(true), Some(io)) => {
                io.set_timeout(timeout);
                exchange(io, driver, &mut self.written, now_ns)
            }
            (Ok(_), _) => {
                driver.connection_lost(&format!("no connection to {}", self.target.addr), now_ns);
                return None;
            }
            (Err(e), _) => Err(e),
        };
        match result {
            Ok(v) => {
                if let Some(since) = self.stall_since.take() {
                    let ms = monotonic_ns().saturating_sub(since) / 1_000_000;
                    let n = driver.stall_survived();
                    tracing::warn!(
                        "vacuum: the I/O module answered again after {ms} ms without a reply \
                         (within io.stall_budget_ms; stall {n} survived)"
                    );
                }
                Some(v)
            }
            Err(e) if e.timed_out => {
                // Reopen for the next try: the timed-out request may still be answered on this
                // stream, out of step with the next one.
                self.io = None;
                let since = *self.stall_since.get_or_insert(now_ns);
                let silent_ns = monotonic_ns().saturating_sub(since);
                if silent_ns >= self.stall_budget_ns {
                    let why = format!(
                        "no reply for {} ms (stall budget {} ms): {e}",
                        silent_ns / 1_000_000,
                        self.stall_budget_ns / 1_000_000
                    );
                    driver.connection_lost(&why, now_ns);
                    self.stall_since = None;
                    self.retry_later(&why, now_ns);
                } else if silent_ns < self.target.timeout.as_nanos() as u64 * 2 {
                    tracing::warn!("vacuum: the I/O module is late ({e}); asking again");
                }
                None
            }
            Err(e) => {
                driver.connection_lost(&e.message, now_ns);
                self.stall_since = None;
                self.retry_later(&e.message, now_ns);
                None
            }
        }
    }

    fn retry_later(&mut self, why: &str, now_ns: u64) {
        tracing::warn!("vacuum: {why}; retrying in {} ms", self.backoff_ms);
        self.io = None;
        self.next_attempt_ns = now_ns + self.backoff_ms * 1_000_000;
        self.backoff_ms = (self.backoff_ms * 2).min(BACKOFF_MAX_MS);
    }
}

/// One tick: read, decide, read back, write where the module differs (and read back again).
/// Returns the measured valves.
fn exchange(
    io: &mut ModbusIo,
    driver: &mut Driver,
    written: &mut Option<Valves>,
    now_ns: u64,
) -> Result<Valves, IoError> {
    let pressure = io.read_pressure_pa()?;
    let want = driver.update(pressure, now_ns);
    let have = io.read_valves()?;
    if have == want {
        *written = Some(want);
        return Ok(have);
    }
    if *written == Some(want) {
        // The driver had set them: someone or something else changed them.
        let n = driver.valves_reasserted();
        tracing::warn!(
            "vacuum: the module's valves read {have:?}, not the {want:?} written: written again \
             (re-assert {n})"
        );
    }
    io.write_valves(want)?;
    *written = Some(want);
    io.read_valves()
}

/// configure → run → shutdown (vent).
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let io_cfg = rt.cell.io.clone();
    let target = ModbusTarget::from_config(&io_cfg, None, None, None)
        .map_err(|e| RuntimeError::Service(e.to_string()))?;
    let commands = Sub::<VacuumCommands>::open(&rt.node)?;
    let states = Pub::<VacuumStates>::open(&rt.node)?;
    let mut driver = Driver::new(DriverConfig::from_cell(&rt.cell));
    let mut link = Link {
        target,
        io: None,
        backoff_ms: BACKOFF_MIN_MS,
        next_attempt_ns: 0,
        written: None,
        stall_since: None,
        stall_budget_ns: io_cfg.stall_budget_ms * 1_000_000,
    };
    rt.set_detail(&format!("I/O module {}", link.target.addr));

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let tick = waitset
        .attach_interval(Duration::from_secs_f64(1.0 / io_cfg.state_rate_hz))
        .map_err(ipc::waitset_error)?;
    let cmd_guard = waitset
        .attach_notification(commands.listener())
        .map_err(ipc::waitset_error)?;
    if let Some(how) = live.start()? {
        return Ok(how);
    }

    let rec = telemetry::open(SERVICE, &args.rerun).map_err(RuntimeError::Service)?;
    let step = |now: u64, driver: &mut Driver, link: &mut Link| -> Result<(), RuntimeError> {
        let measured = link.tick(driver, now);
        let state = driver.state(now, measured);
        states.send(state)?;
        if let Some(rec) = &rec {
            // At the state rate, off any real-time path: the pressure and the valves as plots.
            telemetry::set_time(rec, now);
            let _ = rec.log(
                telemetry::paths::VACUUM_PRESSURE,
                &rerun::Scalars::single(state.pressure_pa),
            );
            let _ = rec.log(
                telemetry::paths::VACUUM_VALVES,
                &rerun::Scalars::new([
                    state.vacuum_valve as u8 as f64,
                    state.reset_valve as u8 as f64,
                ]),
            );
        }
        Ok(())
    };
    // A failure ends the loop; the jig is still vented below before it is returned.
    let result = ipc::process(&waitset, |id| -> Result<bool, RuntimeError> {
        let now = monotonic_ns();
        live.handle(&id)?;
        if id.has_event_from(&cmd_guard) {
            commands.clear_events();
            let mut got = false;
            while let Some(cmd) = commands.take()? {
                tracing::info!("vacuum: command {} {:?}", cmd.command_id, cmd.action);
                driver.command(&cmd, now);
                got = true;
            }
            if got {
                step(now, &mut driver, &mut link)?;
            }
        } else if id.has_event_from(&tick) {
            step(now, &mut driver, &mut link)?;
        }
        Ok(true)
    });

    if io_cfg.vent_on_exit {
        let now = monotonic_ns();
        link.next_attempt_ns = 0;
        match (link.connect(now), link.io.as_mut()) {
            (Ok(true), Some(io)) => match io.write_valves(Valves::default()) {
                Ok(()) => tracing::info!("vacuum: jig vented on exit"),
                Err(e) => tracing::error!("vacuum: could not vent on exit: {e}"),
            },
            (Ok(_), _) => {
                tracing::error!("vacuum: could not vent on exit: no connection to the I/O module")
            }
            (Err(e), _) => tracing::error!("vacuum: could not vent on exit: {e}"),
        }
    }
    Ok(result?.into())
}
