//! The twin's I/O module: a Modbus TCP server on loopback with the cell's register map, driving
//! the [`Pneumatics`] model. The vacuum driver talks to it exactly
//! as to the real module, so its protocol path runs in sim too.
//!
//! Register map (addresses from `[io]` in `cell.toml`): two coils (vacuum valve, reset valve,
//! read/write), the pressure sensor as a 16-bit register (`raw = (p_kPa − offset) / scale`),
//! served both as an input register and as a holding register at the same address. The model
//! advances on wall-clock time at every request. Test hooks and fault injection: inject a leak,
//! override the raw sensor value, stall (answer nothing for a while, as a frozen module: the
//! requests are answered when it ends), reset the outputs (a module that rebooted without
//! dropping the connection: both valves off), stop and restart the server on the same port.

use crate::pneumatics::{PneumaticParams, Pneumatics};
use softjig_shared::config::IoConfig;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio_modbus::prelude::*;
use tokio_modbus::server::tcp::{Server, accept_tcp_connection};

/// The register map of the I/O module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegisterMap {
    /// Coil of the vacuum valve.
    pub vacuum_coil: u16,
    /// Coil of the reset valve.
    pub reset_coil: u16,
    /// Register of the pressure sensor.
    pub pressure_register: u16,
    /// kPa per count.
    pub scale_kpa_per_count: f64,
    /// kPa at count 0.
    pub offset_kpa: f64,
}

impl RegisterMap {
    /// The map of `[io]`.
    pub fn from_config(io: &IoConfig) -> Self {
        Self {
            vacuum_coil: io.vacuum_valve_coil,
            reset_coil: io.reset_valve_coil,
            pressure_register: io.pressure_register,
            scale_kpa_per_count: io.pressure_scale_kpa_per_count,
            offset_kpa: io.pressure_offset_kpa,
        }
    }

    /// The sensor's raw count for a gauge pressure (clamped to the register's range).
    pub fn raw_for(&self, pressure_pa: f64) -> u16 {
        ((pressure_pa * 1e-3 - self.offset_kpa) / self.scale_kpa_per_count)
            .round()
            .clamp(0.0, u16::MAX as f64) as u16
    }
}

#[derive(Debug)]
struct State {
    model: Pneumatics,
    updated: Instant,
    raw_override: Option<u16>,
    /// No request is answered before this (a stalled module).
    stall_until: Option<Instant>,
}

#[derive(Debug, Clone)]
struct Shared(Arc<Mutex<State>>);

/// Reads the pneumatic model's pressure from any thread.
#[derive(Debug, Clone)]
pub struct PressureProbe(Shared);

impl PressureProbe {
    /// The bag's gauge pressure now, Pa.
    pub fn pressure_pa(&self) -> f64 {
        self.0.advanced().model.pressure_pa
    }

    /// Injects a leak, Pa/s (0 to stop it): the twin's fault injection.
    pub fn set_leak(&self, leak_pa_s: f64) {
        self.0.advanced().model.leak_pa_s = leak_pa_s;
    }

    /// Answers no request for `d` (a frozen module); the requests are answered when it ends.
    pub fn stall(&self, d: Duration) {
        self.0.lock().stall_until = Some(Instant::now() + d);
    }

    /// Both outputs off, as a module that rebooted keeps no output: the vacuum valve vents.
    pub fn reset_outputs(&self) {
        let mut s = self.0.advanced();
        s.model.vacuum_valve = false;
        s.model.reset_valve = false;
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock leaves a consistent model; keep serving.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn advanced(&self) -> MutexGuard<'_, State> {
        let mut s = self.lock();
        let now = Instant::now();
        let dt = now.duration_since(s.updated).as_secs_f64();
        s.model.step(dt);
        s.updated = now;
        s
    }
}

struct ModbusService {
    map: RegisterMap,
    state: Shared,
}

impl tokio_modbus::server::Service for ModbusService {
    type Request = Request<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = Pin<Box<dyn Future<Output = Result<Response, ExceptionCode>> + Send>>;

    fn call(&self, req: Request<'static>) -> Self::Future {
        let (map, state) = (self.map, self.state.clone());
        let stall = state.lock().stall_until.filter(|t| *t > Instant::now());
        Box::pin(async move {
            if let Some(until) = stall {
                tokio::time::sleep_until(until.into()).await;
            }
            answer(&map, &state, req)
        })
    }
}

/// The module's answer to one request, from the model as it is now.
fn answer(
    map: &RegisterMap,
    state: &Shared,
    req: Request<'static>,
) -> Result<Response, ExceptionCode> {
    let map = *map;
    let mut s = state.advanced();
    let coil = |s: &State, addr: u16| -> Result<bool, ExceptionCode> {
        if addr == map.vacuum_coil {
            Ok(s.model.vacuum_valve)
        } else if addr == map.reset_coil {
            Ok(s.model.reset_valve)
        } else {
            Err(ExceptionCode::IllegalDataAddress)
        }
    };
    match req {
        Request::ReadCoils(addr, n) => (addr..addr.saturating_add(n))
            .map(|a| coil(&s, a))
            .collect::<Result<Vec<_>, _>>()
            .map(Response::ReadCoils),
        Request::WriteSingleCoil(addr, value) => {
            if addr == map.vacuum_coil {
                s.model.vacuum_valve = value;
                Ok(Response::WriteSingleCoil(addr, value))
            } else if addr == map.reset_coil {
                s.model.reset_valve = value;
                Ok(Response::WriteSingleCoil(addr, value))
            } else {
                Err(ExceptionCode::IllegalDataAddress)
            }
        }
        Request::ReadInputRegisters(addr, 1) | Request::ReadHoldingRegisters(addr, 1)
            if addr == map.pressure_register =>
        {
            let raw = s
                .raw_override
                .unwrap_or_else(|| map.raw_for(s.model.pressure_pa));
            Ok(match req {
                Request::ReadInputRegisters(..) => Response::ReadInputRegisters(vec![raw]),
                _ => Response::ReadHoldingRegisters(vec![raw]),
            })
        }
        Request::ReadInputRegisters(..) | Request::ReadHoldingRegisters(..) => {
            Err(ExceptionCode::IllegalDataAddress)
        }
        _ => Err(ExceptionCode::IllegalFunction),
    }
}

/// A running I/O-module server. Dropping it stops it.
#[derive(Debug)]
pub struct IoModuleServer {
    addr: SocketAddr,
    map: RegisterMap,
    state: Shared,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl IoModuleServer {
    /// Starts serving on `addr` (port 0 picks a free port; see [`addr`](Self::addr)).
    pub fn start(
        addr: SocketAddr,
        map: RegisterMap,
        params: PneumaticParams,
    ) -> std::io::Result<Self> {
        let state = Shared(Arc::new(Mutex::new(State {
            model: Pneumatics::new(params),
            updated: Instant::now(),
            raw_override: None,
            stall_until: None,
        })));
        Self::serve(addr, map, state)
    }

    fn serve(addr: SocketAddr, map: RegisterMap, state: Shared) -> std::io::Result<Self> {
        let std_listener = std::net::TcpListener::bind(addr)?;
        std_listener.set_nonblocking(true)?;
        let addr = std_listener.local_addr()?;
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<std::io::Result<()>>();
        let served = state.clone();
        let thread = std::thread::Builder::new()
            .name("io-module".into())
            .spawn(move || {
                let runtime = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                runtime.block_on(async move {
                    let listener = match tokio::net::TcpListener::from_std(std_listener) {
                        Ok(l) => l,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    let _ = ready_tx.send(Ok(()));
                    let server = Server::new(listener);
                    let on_connected = |stream, socket_addr| {
                        let state = served.clone();
                        let new_service = move |_| {
                            Ok(Some(ModbusService {
                                map,
                                state: state.clone(),
                            }))
                        };
                        async move { accept_tcp_connection(stream, socket_addr, new_service) }
                    };
                    let _ = server
                        .serve_until(&on_connected, |_err| {}, async move {
                            let _ = stop_rx.await;
                        })
                        .await;
                });
            })?;
        ready_rx
            .recv()
            .map_err(|_| std::io::Error::other("I/O-module thread ended early"))??;
        Ok(Self {
            addr,
            map,
            state,
            stop: Some(stop_tx),
            thread: Some(thread),
        })
    }

    /// The address it serves on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The model's gauge pressure now, Pa.
    pub fn pressure_pa(&self) -> f64 {
        self.state.advanced().model.pressure_pa
    }

    /// A handle that reads the pressure from another thread (the jig model's).
    pub fn probe(&self) -> PressureProbe {
        PressureProbe(self.state.clone())
    }

    /// The valves now (vacuum, reset).
    pub fn valves(&self) -> (bool, bool) {
        let s = self.state.lock();
        (s.model.vacuum_valve, s.model.reset_valve)
    }

    /// Injects a leak, Pa/s (0 to stop it).
    pub fn set_leak(&self, leak_pa_s: f64) {
        self.state.advanced().model.leak_pa_s = leak_pa_s;
    }

    /// Answers no request for `d` (see [`PressureProbe::stall`]).
    pub fn stall(&self, d: Duration) {
        self.probe().stall(d);
    }

    /// Both outputs off (see [`PressureProbe::reset_outputs`]).
    pub fn reset_outputs(&self) {
        self.probe().reset_outputs();
    }

    /// Makes the sensor read `raw` (a broken sensor); `None` restores the model.
    pub fn override_sensor(&self, raw: Option<u16>) {
        self.state.lock().raw_override = raw;
    }

    /// Stops serving (open connections are dropped); the model keeps its state.
    pub fn stop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Stops and serves again on the same port, with the same model (a module that rebooted
    /// its network stack).
    pub fn restart(&mut self) -> std::io::Result<()> {
        self.stop();
        let again = Self::serve(self.addr, self.map, self.state.clone())?;
        *self = again;
        Ok(())
    }
}

impl Drop for IoModuleServer {
    fn drop(&mut self) {
        self.stop();
    }
}
