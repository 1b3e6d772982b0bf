//! `supervisor`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use softjig_supervisor::Mode;
use std::process::ExitCode;

/// The cell's conductor.
#[derive(Debug, Parser)]
#[command(name = "supervisor", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// What to do.
    #[arg(long, value_enum, default_value = "round-trip")]
    mode: Mode,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(
        softjig_supervisor::SERVICE,
        softjig_supervisor::run(&cli.common, cli.mode),
    )
}
