//! `vacuum`: the vacuum I/O driver, and `vacuum probe` for commissioning.

use clap::{Parser, Subcommand};
use softjig_shared::service::{self, CommonArgs};
use softjig_vacuum::modbus::{IoModule, ModbusIo, ModbusTarget};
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
    /// Re-simulate the driver's decisions from a bag (`cargo xtask sim --bag`): the recorded
    /// commands and pressure readings in, each state compared with the bag; exit 0 identical,
    /// 1 not, 2 a bag it cannot start from.
    Replay {
        /// The bag.
        bag: std::path::PathBuf,
        /// Write the comparison as JSON here.
        #[arg(long, value_name = "FILE")]
        report: Option<std::path::PathBuf>,
    },
    /// Read the pressure and the valves once and print them.
    Probe {
        /// The I/O module's host (default: [io] host of the config).
        #[arg(long)]
        host: Option<String>,
        /// Its Modbus TCP port (default: [io] port).
        #[arg(long)]
        port: Option<u16>,
        /// The Modbus unit id (default: [io] unit_id). `--unit` is a length unit in every
        /// other tool, so this one is `--unit-id`.
        #[arg(long = "unit-id", value_name = "ID")]
        unit: Option<u8>,
        /// Print `{"pressure_pa":…, "vacuum_valve":…, "reset_valve":…}`.
        #[arg(long)]
        json: bool,
    },
}

/// One read of the I/O module `target`.
fn probe(target: &ModbusTarget, json: bool) -> Result<(), String> {
    let mut io = ModbusIo::connect(target).map_err(|e| e.to_string())?;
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

/// `vacuum replay`: see [`softjig_vacuum::replay`].
fn replay(
    bag: &std::path::Path,
    report: Option<&std::path::Path>,
    common: &CommonArgs,
) -> ExitCode {
    use softjig_vacuum::replay::{TOPICS, resimulate};
    let wanted = |t: &str| TOPICS.contains(&t);
    let c = match softjig_shared::bag::resimulated(common, bag, wanted, "vacuum", resimulate) {
        Ok(c) => c,
        Err(code) => return code,
    };
    println!(
        "[vacuum] re-simulated {}: {} commands; {} of {} states identical",
        bag.display(),
        c.commands,
        c.identical,
        c.compared
    );
    for d in &c.differences {
        println!(
            "  state {} at {:.0} ms: {}",
            d.index,
            d.t_ms,
            d.fields.join("; ")
        );
    }
    if c.different > c.differences.len() {
        println!("  … and {} more", c.different - c.differences.len());
    }
    softjig_shared::bag::resimulation_exit("vacuum", report, &c, c.different)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    match cli.command {
        Some(Command::Replay { bag, report }) => replay(&bag, report.as_deref(), &cli.common),
        Some(Command::Probe {
            host,
            port,
            unit,
            json,
        }) => {
            // The config and the flags are input (exit 2); the module's answer is not (exit 1).
            let target = cli
                .common
                .load_configs()
                .map_err(|e| e.to_string())
                .and_then(|(_, cell)| {
                    ModbusTarget::from_config(&cell.io, host.as_deref(), port, unit)
                        .map_err(|e| e.to_string())
                });
            let fail = |e: String, code: u8| service::fail(&e, json, code);
            match target {
                Err(e) => fail(e, 2),
                Ok(target) => {
                    probe(&target, json).map_or_else(|e| fail(e, 1), |()| ExitCode::SUCCESS)
                }
            }
        }
        None => {
            service::init_logging();
            service::exit_code(
                softjig_vacuum::SERVICE,
                softjig_vacuum::service::run(&cli.common),
            )
        }
    }
}
