//! `trajgen`: the trajectory-generator service, and `trajgen plan` for offline checks.

use clap::{Parser, Subcommand};
use softjig_shared::service::{self, CommonArgs};
use softjig_trajgen::limits::Limits;
use softjig_trajgen::offline::{self, State};
use std::process::ExitCode;

/// Turns motion commands into a jerk-limited 1 kHz TCP setpoint stream.
#[derive(Debug, Parser)]
#[command(name = "trajgen", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan one time-optimal, synchronised 6-DoF motion offline and print it.
    Plan {
        /// Start state: '{"position": [x, y, z, rx, ry, rz], "velocity": [...], "acceleration": [...]}'
        /// in m, rad, s (velocity and acceleration default to 0).
        #[arg(long, value_name = "JSON")]
        from: String,
        /// Target state, same form.
        #[arg(long, value_name = "JSON")]
        to: String,
        /// Limits: '{"max_velocity": [6], "max_acceleration": [6], "max_jerk": [6]}' (SI);
        /// default: the [motion] section of the cell config (`--topology`, `--config`).
        #[arg(long, value_name = "JSON")]
        limits: Option<String>,
        /// Sample period, s.
        #[arg(long, default_value_t = 0.01)]
        dt: f64,
        /// Print JSON (`duration_s`, `samples`: `t`, `position`, `velocity`, `acceleration`).
        #[arg(long)]
        json: bool,
    },
}

fn parse<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> Result<T, String> {
    serde_json::from_str(text).map_err(|e| format!("{what}: {e}"))
}

fn plan(
    from: &str,
    to: &str,
    limits: Option<&str>,
    common: &CommonArgs,
    dt: f64,
    json: bool,
) -> Result<(), String> {
    let from: State = parse("--from", from)?;
    let to: State = parse("--to", to)?;
    let limits = match limits {
        Some(text) => parse::<Limits>("--limits", text)?,
        None => {
            let (_, cell) = common.load_configs().map_err(|e| e.to_string())?;
            Limits::from_config(&cell.motion)
        }
    };
    let profile = offline::plan(&from, &to, &limits, dt)?;
    if json {
        println!(
            "{}",
            serde_json::to_string(&profile).map_err(|e| e.to_string())?
        );
    } else {
        println!(
            "duration {:.6} s, {} samples",
            profile.duration_s,
            profile.samples.len()
        );
        for s in &profile.samples {
            println!("t {:8.4}  p {:?}", s.t, s.position);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    match cli.command {
        Some(Command::Plan {
            from,
            to,
            limits,
            dt,
            json,
        }) => match plan(&from, &to, limits.as_deref(), &cli.common, dt, json) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => service::fail(&e, json, 2),
        },
        None => {
            service::init_logging();
            service::exit_code(
                softjig_trajgen::SERVICE,
                softjig_trajgen::service::run(&cli.common),
            )
        }
    }
}
