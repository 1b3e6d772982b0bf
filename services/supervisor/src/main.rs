//! `supervisor`: see the library's docs.

use clap::Parser;
use softjig_shared::config::PartCatalog;
use softjig_shared::service::{self, CommonArgs};
use softjig_supervisor::Mode;
use softjig_supervisor::driver::CycleOptions;
use std::path::PathBuf;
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
    /// The parts to cycle: `all` (the catalog, in its order) or a comma-separated list of ids.
    #[arg(long, env = "SOFTJIG_PARTS", default_value = "all")]
    parts: String,
    /// Cycles of each part (the parts take turns).
    #[arg(long, env = "SOFTJIG_CYCLES", default_value_t = 1)]
    cycles: u32,
    /// The run's seed (recorded in the run log; the twin seeds its draws with it).
    #[arg(long, env = "SOFTJIG_SEED", default_value_t = 1)]
    seed: u64,
    /// The run directory; default `runs/run-<unix time>` under the current directory.
    #[arg(long, env = "SOFTJIG_RUN_DIR")]
    run_dir: Option<PathBuf>,
}

fn cycle_options(cli: &Cli) -> Result<CycleOptions, String> {
    let topology = cli.common.load_configs().map_err(|e| e.to_string())?.0;
    let catalog = PartCatalog::load_dir(&topology.parts_dir_path()).map_err(|e| e.to_string())?;
    let ids = catalog.select(&cli.parts)?;
    if cli.cycles == 0 {
        return Err("--cycles 0: at least one cycle".into());
    }
    let parts = (0..cli.cycles).flat_map(|_| ids.iter().cloned()).collect();
    let run_dir = cli.run_dir.clone().unwrap_or_else(|| {
        let secs = softjig_shared::time::unix_secs();
        PathBuf::from(format!("runs/run-{secs}"))
    });
    Ok(CycleOptions {
        parts,
        seed: cli.seed,
        run_dir,
    })
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    let opts = if cli.mode == Mode::Cycle {
        match cycle_options(&cli) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("supervisor: {e}");
                return ExitCode::from(2);
            }
        }
    } else {
        CycleOptions {
            parts: Vec::new(),
            seed: cli.seed,
            run_dir: PathBuf::new(),
        }
    };
    service::exit_code(
        softjig_supervisor::SERVICE,
        softjig_supervisor::run(&cli.common, cli.mode, &opts),
    )
}
