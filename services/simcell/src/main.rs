//! `simcell`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use std::process::ExitCode;

/// The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
#[derive(Debug, Parser)]
#[command(name = "simcell", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(softjig_simcell::SERVICE, softjig_simcell::run(&cli.common))
}
