//! `trajgen`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use std::process::ExitCode;

/// The trajectory generator: turns motion commands into a jerk-limited 1 kHz TCP setpoint stream.
#[derive(Debug, Parser)]
#[command(name = "trajgen", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(softjig_trajgen::SERVICE, softjig_trajgen::run(&cli.common))
}
