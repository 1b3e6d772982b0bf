//! The vacuum process: a `WaitSet` loop at the state rate over the driver and the I/O module.
//!
//! Each tick: (re)connect when due (backoff 100 ms doubling to 5 s), read the pressure, advance
//! the driver, write the valves it wants, read them back, publish the state. A command is applied
//! at once. A lost connection is reported in the same tick; after reconnecting the driver stays
//! in its fault until the next command. On SIGINT/SIGTERM the jig is vented (`vent_on_exit`).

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

/// The connection to the module, with reconnect backoff.
#[derive(Debug)]
struct Link {
    target: ModbusTarget,
    io: Option<ModbusIo>,
    backoff_ms: u64,
    next_attempt_ns: u64,
    written: Option<Valves>,
}

impl Link {
    fn connected(&mut self, now_ns: u64) -> Option<&mut ModbusIo> {
        if self.io.is_none() && now_ns >= self.next_attempt_ns {
            match ModbusIo::connect(&self.target) {
                Ok(io) => {
                    tracing::info!(
                        "vacuum: connected to the I/O module at {}",
                        self.target.addr
                    );
                    self.io = Some(io);
                    self.backoff_ms = BACKOFF_MIN_MS;
                    self.written = None;
                }
                Err(e) => self.retry_later(&e, now_ns),
            }
        }
        self.io.as_mut()
    }

    /// One exchange with the module; `None` (and a fault in the driver) when it failed.
    fn tick(&mut self, driver: &mut Driver, now_ns: u64) -> Option<Valves> {
        if self.connected(now_ns).is_none() {
            driver.connection_lost(&format!("no connection to {}", self.target.addr), now_ns);
            return None;
        }
        let io = self.io.as_mut()?;
        match exchange(io, driver, &mut self.written, now_ns) {
            Ok(v) => Some(v),
            Err(e) => {
                driver.connection_lost(&e.0, now_ns);
                self.retry_later(&e, now_ns);
                None
            }
        }
    }

    fn retry_later(&mut self, e: &IoError, now_ns: u64) {
        tracing::warn!("vacuum: {e}; retrying in {} ms", self.backoff_ms);
        self.io = None;
        self.next_attempt_ns = now_ns + self.backoff_ms * 1_000_000;
        self.backoff_ms = (self.backoff_ms * 2).min(BACKOFF_MAX_MS);
    }
}

/// One tick: read, decide, write, read back. Returns the measured valves.
fn exchange(
    io: &mut ModbusIo,
    driver: &mut Driver,
    written: &mut Option<Valves>,
    now_ns: u64,
) -> Result<Valves, IoError> {
    let pressure = io.read_pressure_pa()?;
    let want = driver.update(pressure, now_ns);
    if *written != Some(want) {
        io.write_valves(want)?;
        *written = Some(want);
    }
    io.read_valves()
}

/// configure → run → shutdown (vent).
pub fn run(args: &CommonArgs) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let io_cfg = rt.cell.io.clone();
    let target = ModbusTarget::from_config(&io_cfg, None, None, None)
        .map_err(|e| RuntimeError::Service(e.0))?;
    let commands = Sub::<VacuumCommands>::open(&rt.node)?;
    let states = Pub::<VacuumStates>::open(&rt.node)?;
    let mut driver = Driver::new(DriverConfig::from_cell(&rt.cell));
    let mut link = Link {
        target,
        io: None,
        backoff_ms: BACKOFF_MIN_MS,
        next_attempt_ns: 0,
        written: None,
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

    let mut failure: Option<RuntimeError> = None;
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
    let result = waitset
        .wait_and_process(|id| {
            let now = monotonic_ns();
            if let Err(e) = live.handle(&id) {
                return stop_with(&mut failure, e.into());
            }
            let r = if id.has_event_from(&cmd_guard) {
                commands.clear_events();
                let mut got = false;
                loop {
                    match commands.take() {
                        Ok(Some(cmd)) => {
                            tracing::info!("vacuum: command {} {:?}", cmd.command_id, cmd.action);
                            driver.command(&cmd, now);
                            got = true;
                        }
                        Ok(None) => break,
                        Err(e) => return stop_with(&mut failure, e.into()),
                    }
                }
                if got {
                    step(now, &mut driver, &mut link)
                } else {
                    Ok(())
                }
            } else if id.has_event_from(&tick) {
                step(now, &mut driver, &mut link)
            } else {
                Ok(())
            };
            match r {
                Ok(()) => CallbackProgression::Continue,
                Err(e) => stop_with(&mut failure, e),
            }
        })
        .map_err(ipc::waitset_error)?;

    if io_cfg.vent_on_exit {
        let now = monotonic_ns();
        link.next_attempt_ns = 0;
        let vented = link
            .connected(now)
            .map(|io| io.write_valves(Valves::default()));
        match vented {
            Some(Ok(())) => tracing::info!("vacuum: jig vented on exit"),
            Some(Err(e)) => tracing::error!("vacuum: could not vent on exit: {e}"),
            None => {
                tracing::error!("vacuum: could not vent on exit: no connection to the I/O module")
            }
        }
    }
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(result.into())
}

fn stop_with(slot: &mut Option<RuntimeError>, e: RuntimeError) -> CallbackProgression {
    *slot = Some(e);
    CallbackProgression::Stop
}
