//! `trajgen`: the trajectory-generator service, and `trajgen plan` for offline checks.

use clap::{Parser, Subcommand};
use nalgebra::Isometry3;
use softjig_shared::config::CellConfig;
use softjig_shared::plan_file::{PlanSummary, PoseMm};
use softjig_shared::service::{self, CommonArgs};
use softjig_trajgen::limits::{Limits, Workspace};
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
    /// Re-simulate the control loop recorded in a bag (`cargo xtask sim --bag`): the same
    /// commands at the cycles that took them, every setpoint and status compared with the bag;
    /// exit 0 identical, 1 not, 2 a bag it cannot start from.
    Replay {
        /// The bag.
        bag: std::path::PathBuf,
        /// Write the comparison as JSON here.
        #[arg(long, value_name = "FILE")]
        report: Option<std::path::PathBuf>,
    },
    /// Plan one time-optimal, synchronised 6-DoF motion offline and print it.
    Plan {
        /// Start state: '{"position": [x, y, z, rx, ry, rz], "velocity": [...], "acceleration": [...]}'
        /// in m, rad, s (velocity and acceleration default to 0), world frame; or a pose at rest,
        /// '{"position_mm": [x, y, z], "quat_wxyz": [w, x, y, z]}' (world frame).
        #[arg(long, value_name = "JSON")]
        from: String,
        /// Target state or pose, same forms.
        #[arg(long, value_name = "JSON", required_unless_present = "to_plan")]
        to: Option<String>,
        /// Target: the regrasp TCP of a plan (`planner plan --json` output; jig frame, placed
        /// in the world by [jig] position_mm of the cell config).
        #[arg(long, value_name = "PLAN.json", conflicts_with = "to")]
        to_plan: Option<std::path::PathBuf>,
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

/// A state, or a pose at rest (it has `position_mm`), world frame.
fn state(what: &str, text: &str) -> Result<State, String> {
    let value: serde_json::Value = parse(what, text)?;
    if value.get("position_mm").is_some() {
        let pose: PoseMm = parse(what, text)?;
        State::at_pose(&pose, &Isometry3::identity()).map_err(|e| format!("{what}: {e}"))
    } else {
        parse(what, text)
    }
}

/// The regrasp TCP of the plan in `path`, world frame.
fn plan_target(path: &std::path::Path, cell: &CellConfig) -> Result<State, String> {
    let plan = PlanSummary::load(path)?;
    if !plan.feasible {
        let why: Vec<&str> = plan.reasons.iter().map(|r| r.message.as_str()).collect();
        return Err(format!(
            "{}: the plan of part {} is infeasible ({})",
            path.display(),
            plan.part,
            why.join("; ")
        ));
    }
    let regrasp = plan.regrasp.ok_or_else(|| {
        format!(
            "{}: the plan of part {} has no regrasp",
            path.display(),
            plan.part
        )
    })?;
    let jig = Isometry3::translation(
        cell.jig.position_mm[0] * 1e-3,
        cell.jig.position_mm[1] * 1e-3,
        cell.jig.position_mm[2] * 1e-3,
    );
    State::at_pose(&regrasp.tcp, &jig).map_err(|e| format!("{}: regrasp.tcp: {e}", path.display()))
}

struct Request<'a> {
    from: &'a str,
    to: Option<&'a str>,
    to_plan: Option<&'a std::path::Path>,
    limits: Option<&'a str>,
    dt: f64,
    json: bool,
}

fn plan(r: &Request, common: &CommonArgs) -> Result<(), String> {
    // The cell config is read always: its workspace bounds every offline plan as the service's.
    let (_, cell) = common.load_configs().map_err(|e| e.to_string())?;
    let from = state("--from", r.from)?;
    let to = match (r.to, r.to_plan) {
        (Some(text), _) => state("--to", text)?,
        (None, Some(path)) => plan_target(path, &cell)?,
        (None, None) => return Err("--to or --to-plan is needed".into()),
    };
    let limits = match r.limits {
        Some(text) => parse::<Limits>("--limits", text)?,
        None => Limits::from_config(&cell.motion),
    };
    let workspace = Workspace::from_config(&cell.motion);
    let profile = offline::plan(&from, &to, &limits, &workspace, r.dt)?;
    if r.json {
        println!(
            "{}",
            serde_json::to_string(&profile).map_err(|e| e.to_string())?
        );
    } else {
        println!(
            "duration {:.6} s, {} samples (t s; x y z m; rx ry rz rad)",
            profile.duration_s,
            profile.samples.len()
        );
        for s in &profile.samples {
            let p = s.position;
            println!(
                "t {:8.4}  {:9.5} {:9.5} {:9.5}  {:8.5} {:8.5} {:8.5}",
                s.t, p[0], p[1], p[2], p[3], p[4], p[5]
            );
        }
    }
    Ok(())
}

/// `trajgen replay`: see [`softjig_trajgen::replay`].
fn replay(
    bag: &std::path::Path,
    report: Option<&std::path::Path>,
    common: &CommonArgs,
) -> ExitCode {
    use softjig_trajgen::replay::{TOPICS, resimulate};
    let wanted = |t: &str| TOPICS.contains(&t);
    let c = match softjig_shared::bag::resimulated(common, bag, wanted, "trajgen", resimulate) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let lags: Vec<f64> = c.inputs.iter().map(|t| t.after_log_ms).collect();
    println!(
        "[trajgen] re-simulated {}: {} inputs, each taken by the cycle that reproduces the setpoints ({:.1} to {:.1} ms from the recorder's log time); {} of {} setpoints and {} of {} statuses identical",
        bag.display(),
        c.inputs.len(),
        lags.iter().copied().fold(f64::INFINITY, f64::min),
        lags.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        c.setpoints_identical,
        c.setpoints_compared,
        c.statuses_identical,
        c.statuses_compared
    );
    for d in &c.differences {
        println!("  {} cycle {}: {}", d.topic, d.cycle, d.fields.join("; "));
    }
    if c.different > c.differences.len() {
        println!("  … and {} more", c.different - c.differences.len());
    }
    softjig_shared::bag::resimulation_exit("trajgen", report, &c, c.different)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    match cli.command {
        Some(Command::Replay { bag, report }) => replay(&bag, report.as_deref(), &cli.common),
        Some(Command::Plan {
            from,
            to,
            to_plan,
            limits,
            dt,
            json,
        }) => match plan(
            &Request {
                from: &from,
                to: to.as_deref(),
                to_plan: to_plan.as_deref(),
                limits: limits.as_deref(),
                dt,
                json,
            },
            &cli.common,
        ) {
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
