//! `link`: one host's end of the link between the hosts of a topology (iceoryx2's zenoh
//! tunnel); the library says how.

use clap::Parser;
use softjig_shared::ServiceId;
use softjig_shared::service::{self, CommonArgs, Runtime};
use std::process::ExitCode;

/// Relays the topology's `[link] topics` between this host and the others.
#[derive(Debug, Parser)]
#[command(name = "link", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// This host, as the topology names it (the launcher sets SOFTJIG_HOST).
    #[arg(long, env = "SOFTJIG_HOST", value_name = "NAME")]
    host: String,
}

fn main() -> ExitCode {
    service::quiet_broken_pipe();
    service::init_logging();
    let cli = Cli::parse();
    let result = Runtime::configure(ServiceId::Link, &cli.common)
        .and_then(|rt| softjig_link::run::run(&rt, &cli.host));
    service::exit_code(ServiceId::Link, result)
}
