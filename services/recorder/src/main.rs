//! `recorder`: every topic of a run into an MCAP bag (`cargo xtask sim --bag PATH.mcap`), and
//! `recorder info BAG` (what `cargo xtask bag info` runs).

use clap::{Parser, Subcommand};
use softjig_recorder::clouds::CloudPolicy;
use softjig_recorder::{info, play, replay, service};
use softjig_shared::service::{self as runtime, CommonArgs};
use std::path::PathBuf;
use std::process::ExitCode;

/// Records every topic of the instance into an MCAP bag until SIGINT/SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "recorder", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The bag to write (its folder is created).
    #[arg(long, value_name = "PATH.mcap", env = "SOFTJIG_BAG")]
    bag: Option<PathBuf>,
    /// Which point clouds: graded (those a grade can have used, and 1 a second), all, off, or
    /// a rate in Hz (5, 5_hz).
    #[arg(
        long,
        value_name = "POLICY",
        env = "SOFTJIG_BAG_CLOUDS",
        default_value = "graded"
    )]
    clouds: CloudPolicy,
    /// Write the closing figures (CPU, bytes, drops per topic) as JSON here.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay a bag into live services (what `cargo xtask replay` runs beside them): feed them
    /// the topics they consume, compare what they answer with the bag; exit 0 when identical,
    /// 1 when not (each difference in the log, by field).
    Play {
        /// The bag.
        bag: PathBuf,
        /// The services running live: grader, planner or both.
        #[arg(long, default_value = "grader,planner")]
        only: String,
        /// max (lock-step, as fast as they answer) or a factor of the recorded pace (1).
        #[arg(long, default_value = "max")]
        speed: play::Speed,
        /// Also write what they published into this bag.
        #[arg(long, value_name = "OUT.mcap")]
        bag_out: Option<PathBuf>,
        /// Write the comparison as JSON here.
        #[arg(long, value_name = "FILE")]
        report: Option<PathBuf>,
        /// How long to wait for one answer, s.
        #[arg(long, default_value_t = 120.0)]
        answer_timeout_s: f64,
    },
    /// A bag as a rerun recording (.rrd), on the entity paths of a live run.
    Rerun {
        /// The bag.
        bag: PathBuf,
        /// The recording to write.
        out: PathBuf,
    },
    /// Topics, message counts, rates, duration and size of a bag (also of an unfinished one).
    Info {
        /// The bag.
        bag: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The offline commands read a bag, never the cell config: a given --config is refused.
    let offline = match &cli.command {
        Some(Command::Info { .. }) => Some("recorder info"),
        Some(Command::Rerun { .. }) => Some("recorder rerun"),
        _ => None,
    };
    if let Some(command) = offline
        && let Err(e) = cli.common.refuse_config(command)
    {
        return runtime::fail(&e, false, 2);
    }
    match cli.command {
        Some(Command::Play {
            bag,
            only,
            speed,
            bag_out,
            report,
            answer_timeout_s,
        }) => {
            runtime::init_logging();
            if !(answer_timeout_s.is_finite() && answer_timeout_s > 0.0) {
                return runtime::fail(
                    &format!("--answer-timeout-s {answer_timeout_s}: above 0"),
                    false,
                    2,
                );
            }
            let only = match play::parse_live(&only) {
                Ok(o) => o,
                Err(e) => return runtime::fail(&e, false, 2),
            };
            let opts = replay::Options {
                bag,
                only,
                speed,
                bag_out,
                report,
                answer_timeout: std::time::Duration::from_secs_f64(answer_timeout_s),
            };
            runtime::exit_code(service::SERVICE, replay::run(&cli.common, &opts))
        }
        Some(Command::Rerun { bag, out }) => {
            match softjig_recorder::to_rerun::convert(&bag, &out) {
                Ok(c) => {
                    println!(
                        "{}: {} messages into {}{}",
                        bag.display(),
                        c.messages,
                        out.display(),
                        c.truncated
                            .map(|t| format!(" (the bag was not finished: {t})"))
                            .unwrap_or_default()
                    );
                    for (path, n) in &c.entities {
                        println!("  {path}: {n}");
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => runtime::fail(&e, false, 1),
            }
        }
        Some(Command::Info { bag, json }) => {
            runtime::quiet_broken_pipe();
            match info::read(&bag) {
                Ok(i) if json => {
                    println!("{}", serde_json::to_string_pretty(&i).unwrap_or_default());
                    ExitCode::SUCCESS
                }
                Ok(i) => {
                    print!("{}", i.table());
                    ExitCode::SUCCESS
                }
                Err(e) => runtime::fail(&e, json, 2),
            }
        }
        None => {
            runtime::init_logging();
            let Some(bag) = cli.bag else {
                return runtime::fail("--bag PATH.mcap (or SOFTJIG_BAG) is required", false, 2);
            };
            let opts = service::Options {
                bag,
                clouds: cli.clouds,
                stats: cli.stats,
            };
            runtime::exit_code(service::SERVICE, service::run(&cli.common, &opts))
        }
    }
}
