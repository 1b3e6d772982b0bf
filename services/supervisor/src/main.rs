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
    /// Run the cycles on a calibration the cell refuses (too old, residuals above their
    /// thresholds, or none where `calibration.required`); the override is logged.
    #[arg(long)]
    accept_calibration: bool,
    /// `--mode replay`: the bag of the run to re-simulate (`cargo xtask sim --bag`).
    #[arg(long, value_name = "PATH.mcap")]
    bag: Option<PathBuf>,
    /// `--mode replay`: write the comparison as JSON here.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
}

/// `--mode replay`: the bag re-simulated ([`softjig_supervisor::replay`]), the comparison
/// printed (and written to `--report`); exit 0 identical, 1 not, 2 a bag it cannot start from.
fn replay(cli: &Cli) -> ExitCode {
    use softjig_supervisor::replay::{INPUTS, OUTPUTS, resimulate};
    let Some(bag) = &cli.bag else {
        return service::fail("--mode replay: --bag PATH.mcap is required", false, 2);
    };
    let wanted = |t: &str| INPUTS.contains(&t) || OUTPUTS.contains(&t);
    let c = match softjig_shared::bag::resimulated(
        &cli.common,
        bag,
        wanted,
        "supervisor",
        resimulate,
    ) {
        Ok(c) => c,
        Err(code) => return code,
    };
    println!(
        "[supervisor] re-simulated {} (parts {}): {} inputs on the bag's clock; {} of {} messages identical",
        bag.display(),
        c.parts.join(","),
        c.inputs,
        c.identical,
        c.compared,
    );
    for l in &c.lags {
        println!(
            "  {}: sent live {:.1} ms after the re-simulation on average, {:.0} ms at worst",
            l.topic, l.mean_ms, l.worst_ms
        );
    }
    const SHOWN: usize = 20;
    for d in c.differences.iter().take(SHOWN) {
        println!("  {}[{}]: {}", d.topic, d.index, d.fields.join("; "));
    }
    if c.differences.len() > SHOWN {
        println!("  … and {} more", c.differences.len() - SHOWN);
    }
    softjig_shared::bag::resimulation_exit(
        "supervisor",
        cli.report.as_deref(),
        &c,
        c.differences.len(),
    )
}

/// The cell's calibration as a run finds it: a note for the log, or the refusal.
fn calibration_note(
    cli: &Cli,
    cell: &softjig_shared::config::CellConfig,
) -> Result<String, String> {
    let now = softjig_shared::time::unix_secs();
    let refusal = match &cell.calibrated {
        Some(c) => c.data.refusal(&cell.calibration, now).map(|why| {
            format!("{why} ({})", c.file.display())
        }),
        None if cell.calibration.required => Some(
            "no calibration, and calibration.required is set: calibrate first (cargo xtask calibrate)"
                .into(),
        ),
        None => None,
    };
    let note = match (&cell.calibrated, refusal) {
        (_, Some(why)) if cli.accept_calibration => {
            format!("calibration refused but accepted (--accept-calibration): {why}")
        }
        (_, Some(why)) => {
            return Err(format!(
                "{why}; calibrate again (cargo xtask calibrate) or run with --accept-calibration"
            ));
        }
        (Some(c), None) => format!(
            "calibration of {} ({}): camera residual {:.2} mm over {} views, jig residual {:.2} mm",
            c.data.date,
            c.file.display(),
            c.data.camera_rmse_mm,
            c.data.views_used,
            c.data.jig_rmse_mm
        ),
        (None, None) => "uncalibrated: the typed poses of [camera] and [jig]".into(),
    };
    Ok(note)
}

fn cycle_options(cli: &Cli) -> Result<CycleOptions, String> {
    let (topology, cell) = cli.common.load_configs().map_err(|e| e.to_string())?;
    let cell_path = topology.cell_path(cli.common.config.as_deref());
    if matches!(cli.mode, Mode::Calibrate | Mode::CalibrateCheck) {
        let secs = softjig_shared::time::unix_secs();
        return Ok(CycleOptions {
            parts: Vec::new(),
            seed: cli.seed,
            run_dir: cli
                .run_dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("runs/calibration-{secs}"))),
            calibrate: Some((
                cli.mode == Mode::CalibrateCheck,
                cell.calibration_path(&cell_path),
            )),
            note: String::new(),
        });
    }
    let note = calibration_note(cli, &cell)?;
    println!("[supervisor] {note}");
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
        calibrate: None,
        note,
    })
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    if cli.mode == Mode::Replay {
        return replay(&cli);
    }
    if cli.bag.is_some() || cli.report.is_some() {
        return service::fail("--bag and --report are for --mode replay", false, 2);
    }
    let opts = if matches!(
        cli.mode,
        Mode::Cycle | Mode::Calibrate | Mode::CalibrateCheck
    ) {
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
            calibrate: None,
            note: String::new(),
        }
    };
    service::exit_code(
        softjig_supervisor::SERVICE,
        softjig_supervisor::run(&cli.common, cli.mode, &opts),
    )
}
