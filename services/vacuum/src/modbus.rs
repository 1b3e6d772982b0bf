//! The I/O module behind a narrow seam: [`IoModule`] (read the pressure, read and write the two
//! valves), implemented over Modbus TCP by [`ModbusIo`] with tokio-modbus's blocking client.

use crate::driver::Valves;
use softjig_shared::config::{IoConfig, RegisterKind};
use std::net::{SocketAddr, ToSocketAddrs};
use std::time::Duration;
use tokio_modbus::Slave;
use tokio_modbus::client::sync::{self, Context, Reader, Writer};

/// An I/O failure: the connection, a timeout, or an exception from the module.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct IoError {
    /// What failed, for people.
    pub message: String,
    /// The module did not answer within the request timeout (it may only be late); otherwise
    /// the connection is gone or the module refused.
    pub timed_out: bool,
}

impl IoError {
    /// A failure that is not a timeout.
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            timed_out: false,
        }
    }
}

/// What the driver needs of an I/O module.
pub trait IoModule {
    /// The pressure sensor, gauge, Pa.
    fn read_pressure_pa(&mut self) -> Result<f64, IoError>;
    /// The valve coils as the module has them.
    fn read_valves(&mut self) -> Result<Valves, IoError>;
    /// Sets both valve coils.
    fn write_valves(&mut self, valves: Valves) -> Result<(), IoError>;
}

/// Where the module is and how its registers are laid out.
#[derive(Debug, Clone, PartialEq)]
pub struct ModbusTarget {
    /// host:port, resolved.
    pub addr: SocketAddr,
    /// Modbus unit id.
    pub unit: u8,
    /// Vacuum valve coil.
    pub vacuum_coil: u16,
    /// Reset valve coil.
    pub reset_coil: u16,
    /// Pressure register.
    pub pressure_register: u16,
    /// Input or holding register.
    pub kind: RegisterKind,
    /// kPa per count.
    pub scale_kpa_per_count: f64,
    /// kPa at count 0.
    pub offset_kpa: f64,
    /// Per-request timeout.
    pub timeout: Duration,
}

impl ModbusTarget {
    /// From `[io]`, with `host`/`port`/`unit` overrides (the `probe` command's flags).
    pub fn from_config(
        io: &IoConfig,
        host: Option<&str>,
        port: Option<u16>,
        unit: Option<u8>,
    ) -> Result<Self, IoError> {
        let host = host.unwrap_or(&io.host);
        let port = port.unwrap_or(io.port);
        let addr = (host, port)
            .to_socket_addrs()
            .map_err(|e| IoError::new(format!("cannot resolve {host}:{port}: {e}")))?
            .next()
            .ok_or_else(|| IoError::new(format!("{host}:{port} resolves to no address")))?;
        Ok(Self {
            addr,
            unit: unit.unwrap_or(io.unit_id),
            vacuum_coil: io.vacuum_valve_coil,
            reset_coil: io.reset_valve_coil,
            pressure_register: io.pressure_register,
            kind: io.pressure_register_kind,
            scale_kpa_per_count: io.pressure_scale_kpa_per_count,
            offset_kpa: io.pressure_offset_kpa,
            timeout: Duration::from_millis(io.request_timeout_ms),
        })
    }

    /// Raw count → gauge pressure, Pa.
    pub fn pressure_pa(&self, raw: u16) -> f64 {
        (raw as f64 * self.scale_kpa_per_count + self.offset_kpa) * 1e3
    }
}

/// The I/O module over Modbus TCP.
pub struct ModbusIo {
    target: ModbusTarget,
    ctx: Context,
}

impl core::fmt::Debug for ModbusIo {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ModbusIo")
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

fn flatten<T>(what: &str, r: tokio_modbus::Result<T>) -> Result<T, IoError> {
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(exception)) => Err(IoError::new(format!(
            "{what}: Modbus exception {exception:?}"
        ))),
        Err(e) => Err(IoError {
            timed_out: matches!(&e, tokio_modbus::Error::Transport(io)
                if io.kind() == std::io::ErrorKind::TimedOut),
            message: format!("{what}: {e}"),
        }),
    }
}

impl ModbusIo {
    /// Connects (with the target's timeout).
    pub fn connect(target: &ModbusTarget) -> Result<Self, IoError> {
        let ctx = sync::tcp::connect_slave_with_timeout(
            target.addr,
            Slave(target.unit),
            Some(target.timeout),
        )
        .map_err(|e| IoError {
            timed_out: e.kind() == std::io::ErrorKind::TimedOut,
            message: format!("cannot connect to {}: {e}", target.addr),
        })?;
        Ok(Self {
            target: target.clone(),
            ctx,
        })
    }
}

impl ModbusIo {
    /// The timeout of the requests that follow (a stall's remaining budget may be shorter than
    /// the configured request timeout).
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.ctx.set_timeout(Some(timeout));
    }
}

impl IoModule for ModbusIo {
    fn read_pressure_pa(&mut self) -> Result<f64, IoError> {
        let t = &self.target;
        let words = match t.kind {
            RegisterKind::Input => flatten(
                "read pressure",
                self.ctx.read_input_registers(t.pressure_register, 1),
            )?,
            RegisterKind::Holding => flatten(
                "read pressure",
                self.ctx.read_holding_registers(t.pressure_register, 1),
            )?,
        };
        let raw = *words
            .first()
            .ok_or_else(|| IoError::new("read pressure: empty response"))?;
        Ok(t.pressure_pa(raw))
    }

    fn read_valves(&mut self) -> Result<Valves, IoError> {
        let t = &self.target;
        let vacuum = flatten("read vacuum valve", self.ctx.read_coils(t.vacuum_coil, 1))?;
        let reset = flatten("read reset valve", self.ctx.read_coils(t.reset_coil, 1))?;
        match (vacuum.first(), reset.first()) {
            (Some(&vacuum), Some(&reset)) => Ok(Valves { vacuum, reset }),
            _ => Err(IoError::new("read valves: empty response")),
        }
    }

    fn write_valves(&mut self, valves: Valves) -> Result<(), IoError> {
        let t = self.target.clone();
        // Close before opening, so both valves are never commanded open together.
        let order = if valves.vacuum {
            [(t.reset_coil, valves.reset), (t.vacuum_coil, valves.vacuum)]
        } else {
            [(t.vacuum_coil, valves.vacuum), (t.reset_coil, valves.reset)]
        };
        for (coil, on) in order {
            flatten("write valve", self.ctx.write_single_coil(coil, on))?;
        }
        Ok(())
    }
}
