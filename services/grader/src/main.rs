//! `grader`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use std::process::ExitCode;

/// The camera grader: the cavity's shape (RANSAC + ICP residual) and the part's placement, from depth clouds.
#[derive(Debug, Parser)]
#[command(name = "grader", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(softjig_grader::SERVICE, softjig_grader::run(&cli.common))
}
