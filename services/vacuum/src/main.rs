//! `vacuum`: see the library's docs.

use clap::Parser;
use softjig_shared::service::{self, CommonArgs};
use std::process::ExitCode;

/// The vacuum I/O driver: the jig's reset, jamming and release over Modbus TCP, with leak supervision.
#[derive(Debug, Parser)]
#[command(name = "vacuum", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    service::exit_code(softjig_vacuum::SERVICE, softjig_vacuum::run(&cli.common))
}
