//! `planner`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use std::process::ExitCode;

/// The placement planner: picks the stamping depth D*, the stable placement pose (SPP), the deterministic dropping pose (DDP) and the regrasp (the paper's Section III).
#[derive(Debug, Parser)]
#[command(name = "planner", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(softjig_planner::SERVICE, softjig_planner::run(&cli.common))
}
