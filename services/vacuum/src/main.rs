//! `vacuum`: the vacuum I/O driver, and `vacuum probe` for commissioning.

use clap::{Parser, Subcommand};
use softjig_shared::config::CellConfig;
use softjig_shared::service::{self, CommonArgs};
use softjig_vacuum::modbus::{IoModule, ModbusIo, ModbusTarget};
use std::path::PathBuf;
use std::process::ExitCode;

/// The jig's pneumatics over Modbus TCP: reset, jam, release, with leak supervision.
#[derive(Debug, Parser)]
#[command(name = "vacuum", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read the pressure and the valves once and print them.
    Probe {
        /// The I/O module's host (default: [io] host of the config).
        #[arg(long)]
        host: Option<String>,
        /// Its Modbus TCP port (default: [io] port).
        #[arg(long)]
        port: Option<u16>,
        /// The Modbus unit id (default: [io] unit_id).
        #[arg(long)]
        unit: Option<u8>,
        /// The cell config with the register map.
        #[arg(long, value_name = "FILE", default_value = "config/cell.toml")]
        config: PathBuf,
        /// Print `{"pressure_pa":…, "vacuum_valve":…, "reset_valve":…}`.
        #[arg(long)]
        json: bool,
    },
}

fn probe(
    host: Option<&str>,
    port: Option<u16>,
    unit: Option<u8>,
    config: &std::path::Path,
    json: bool,
) -> Result<(), String> {
    let cell = CellConfig::load(config).map_err(|e| e.to_string())?;
    let target =
        ModbusTarget::from_config(&cell.io, host, port, unit).map_err(|e| e.to_string())?;
    let mut io = ModbusIo::connect(&target).map_err(|e| e.to_string())?;
    let pressure = io.read_pressure_pa().map_err(|e| e.to_string())?;
    let valves = io.read_valves().map_err(|e| e.to_string())?;
    if json {
        println!(
            "{}",
            serde_json::json!({"pressure_pa": pressure, "vacuum_valve": valves.vacuum, "reset_valve": valves.reset})
        );
    } else {
        println!(
            "{}: pressure {:.1} kPa (gauge), vacuum valve {}, reset valve {}",
            target.addr,
            pressure * 1e-3,
            if valves.vacuum { "on" } else { "off" },
            if valves.reset { "on" } else { "off" }
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    match cli.command {
        Some(Command::Probe {
            host,
            port,
            unit,
            config,
            json,
        }) => match probe(host.as_deref(), port, unit, &config, json) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        None => {
            service::init_logging();
            service::exit_code(
                softjig_vacuum::SERVICE,
                softjig_vacuum::service::run(&cli.common),
            )
        }
    }
}
