//! `simcell`: the twin as a process (see the library's docs), and `simcell campaign`.

use clap::{Parser, Subcommand, ValueEnum};
use softjig_shared::service::{self, CommonArgs};
use softjig_simcell::campaign;
use softjig_simcell::drop::WhatIf;
use std::path::PathBuf;
use std::process::ExitCode;

/// The digital twin of the cell's hardware: robot, jig, I/O module, depth camera and drop physics.
#[derive(Debug, Parser)]
#[command(name = "simcell", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The seed of the twin's random draws in a cell run (overrides `twin.seed`).
    #[arg(long, env = "SOFTJIG_SEED")]
    seed: Option<u64>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Remedy {
    None,
    Lubricated,
    Vibration,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Drop trials of catalog parts into cavities stamped at their planned D*.
    Campaign {
        /// Trials per part.
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// `all` or a comma-separated list of catalog ids.
        #[arg(long, default_value = "all")]
        parts: String,
        /// Seed of the trials.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where campaign.json, campaign.svg and the table go.
        #[arg(long)]
        run_dir: PathBuf,
        /// The paper's remedies (its Discussion).
        #[arg(long, value_enum, default_value = "none")]
        what_if: Remedy,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    let Some(Command::Campaign {
        trials,
        parts,
        seed,
        run_dir,
        what_if,
        threads,
    }) = cli.command
    else {
        return service::exit_code(
            softjig_simcell::SERVICE,
            softjig_simcell::run(&cli.common, cli.seed),
        );
    };
    let what_if = match what_if {
        Remedy::None => WhatIf::None,
        Remedy::Lubricated => WhatIf::Lubricated,
        Remedy::Vibration => WhatIf::Vibration,
    };
    match run_campaign(
        &cli.common,
        trials,
        &parts,
        seed,
        &run_dir,
        what_if,
        threads,
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("simcell campaign: {e}");
            ExitCode::from(2)
        }
    }
}

fn run_campaign(
    common: &CommonArgs,
    trials: usize,
    parts: &str,
    seed: u64,
    run_dir: &std::path::Path,
    what_if: WhatIf,
    threads: usize,
) -> Result<(), String> {
    if trials == 0 {
        return Err("--trials 0: at least one trial per part".into());
    }
    let (topology, cell) = common.load_configs().map_err(|e| e.to_string())?;
    let catalog = softjig_shared::config::PartCatalog::load_dir(&topology.parts_dir_path())
        .map_err(|e| e.to_string())?;
    let ids = catalog.select(parts)?;
    std::fs::create_dir_all(run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    let progress = |done: usize, total: usize| {
        let width = 40;
        let filled = done * width / total.max(1);
        eprint!(
            "\r[{}{}] {done}/{total} drops",
            "#".repeat(filled),
            ".".repeat(width - filled)
        );
        if done == total {
            eprintln!();
        }
    };
    let c = campaign::run(
        &cell, &catalog, &ids, trials, seed, what_if, threads, &progress,
    )?;
    let table = campaign::table(&c);
    print!("{table}");
    let write = |name: &str, text: &str| {
        let p = run_dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))
    };
    write(
        "campaign.json",
        &serde_json::to_string_pretty(&c).map_err(|e| e.to_string())?,
    )?;
    write("campaign.svg", &campaign::svg(&c))?;
    write("campaign.txt", &table)?;
    println!("wrote {}/campaign.json, campaign.svg", run_dir.display());
    Ok(())
}
