//! `grader`: the camera-grader service, and `grader register` / `grader sample-cavity` for
//! offline checks.

use clap::{Parser, Subcommand, ValueEnum};
use nalgebra::Isometry3;
use softjig_grader::cavity::CavityModel;
use softjig_grader::cloud::Cloud;
use softjig_grader::ply;
use softjig_grader::registration::{self, RegisterParams};
use softjig_shared::service::{self, CommonArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Points `grader sample-cavity` writes at most (about 120 MB of PLY).
const MAX_CAVITY_SAMPLES: f64 = 5e6;

/// Grades the cavity and the placement from depth-camera clouds.
#[derive(Debug, Parser)]
#[command(name = "grader", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Unit {
    /// Metres (REP-103).
    M,
    /// Millimetres.
    Mm,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Register SOURCE onto TARGET (global step + point-to-plane ICP) and print the result.
    Register {
        /// The cloud to move (PLY, ASCII or binary little-endian).
        #[arg(long)]
        source: PathBuf,
        /// The cloud to align to.
        #[arg(long)]
        target: PathBuf,
        /// Voxel edge for downsampling, mm.
        #[arg(long, default_value_t = 2.0)]
        voxel_mm: f64,
        /// Correspondence distance, mm.
        #[arg(long, default_value_t = 5.0)]
        max_distance_mm: f64,
        /// The PLY files' length unit.
        #[arg(long, value_enum, default_value = "m")]
        unit: Unit,
        /// Print JSON: {"transform": 4x4 row-major (m), "fitness", "inlier_rmse_mm", "correspondences"}.
        #[arg(long)]
        json: bool,
    },
    /// Write points sampled on a planned cavity (C_f frame, metres) as PLY.
    SampleCavity {
        /// Stamping depth, mm.
        #[arg(long)]
        depth_mm: f64,
        /// Angle between the pyramid's edges at the apex, deg.
        #[arg(long, default_value_t = 90.0)]
        corner_angle_deg: f64,
        /// Sample spacing, mm.
        #[arg(long, default_value_t = 1.0)]
        spacing_mm: f64,
        /// Output PLY.
        #[arg(long)]
        out: PathBuf,
    },
}

fn register(
    source: &Path,
    target: &Path,
    voxel_mm: f64,
    max_distance_mm: f64,
    unit: Unit,
    json: bool,
) -> Result<(), Failure> {
    for (name, v) in [
        ("--voxel-mm", voxel_mm),
        ("--max-distance-mm", max_distance_mm),
    ] {
        if !(v.is_finite() && v >= 0.0) || (name == "--max-distance-mm" && v == 0.0) {
            return Err(format!("{name} {v}: must be a positive number").into());
        }
    }
    let scale = if unit == Unit::Mm { 1e-3 } else { 1.0 };
    let src = Cloud::new(ply::read(source, scale).map_err(|e| e.to_string())?);
    let tgt = Cloud::new(ply::read(target, scale).map_err(|e| e.to_string())?);
    let params = RegisterParams {
        voxel: voxel_mm * 1e-3,
        max_distance: max_distance_mm * 1e-3,
        global: true,
    };
    for (what, c) in [("source", &src), ("target", &tgt)] {
        if let Some(why) = registration::undetermined(what, c) {
            return Err(Failure::Input(why));
        }
    }
    let r = registration::register(&src, &tgt, &Isometry3::identity(), &params).ok_or(
        Failure::Input("registration needs at least 3 points in each cloud".into()),
    )?;
    // Too few correspondences decide nothing: no RMSE is reported as if it measured a fit.
    let min = MIN_CORRESPONDENCES.max(src.len() / 100);
    let failed = (r.correspondences < min).then(|| {
        format!(
            "{} of {} source points within --max-distance-mm {max_distance_mm} of the target \
             after registration (at least {min} needed): the clouds do not overlap (in \
             millimetres read as metres? --unit mm)",
            r.correspondences,
            src.len()
        )
    });
    let m = r.transformation.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| m[(i, j)]).collect())
        .collect();
    if json {
        println!(
            "{}",
            serde_json::json!({
                "converged": failed.is_none(),
                "reason": failed,
                "transform": failed.is_none().then_some(&rows),
                "fitness": r.fitness,
                "inlier_rmse_mm": failed.is_none().then_some(r.inlier_rmse * 1e3),
                "correspondences": r.correspondences,
            })
        );
    } else if failed.is_none() {
        println!(
            "fitness {:.4}, inlier_rmse {:.3} mm, {} correspondences\ntransform (source → target, m):",
            r.fitness,
            r.inlier_rmse * 1e3,
            r.correspondences
        );
        for row in rows {
            println!("  {row:?}");
        }
    }
    let why = failed.map(|why| format!("registration did not converge: {why}"));
    match (why, json) {
        // The JSON above says so already (`converged: false`, its reason).
        (Some(why), true) => Err(Failure::Reported(why)),
        (Some(why), false) => Err(Failure::Runtime(why)),
        (None, _) => Ok(()),
    }
}

/// The fewest correspondences a registration must end with to report a fit.
const MIN_CORRESPONDENCES: usize = 10;

/// How a command failed: bad input (exit 2) or a run that could not succeed (exit 1), the
/// latter possibly with its JSON answer printed already.
#[derive(Debug)]
enum Failure {
    Input(String),
    Runtime(String),
    Reported(String),
}

impl From<String> for Failure {
    fn from(s: String) -> Self {
        Failure::Input(s)
    }
}

impl From<&str> for Failure {
    fn from(s: &str) -> Self {
        Failure::Input(s.into())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    let json = matches!(cli.command, Some(Command::Register { json: true, .. }));
    let result = match cli.command {
        // The offline commands read no cell config: a given --config is refused.
        Some(Command::Register { .. } | Command::SampleCavity { .. })
            if cli.common.config.is_some() =>
        {
            (cli.common)
                .refuse_config("grader register|sample-cavity")
                .map_err(Failure::Input)
        }
        Some(Command::Register {
            source,
            target,
            voxel_mm,
            max_distance_mm,
            unit,
            json,
        }) => register(&source, &target, voxel_mm, max_distance_mm, unit, json),
        Some(Command::SampleCavity {
            depth_mm,
            corner_angle_deg,
            spacing_mm,
            out,
        }) => {
            if !(depth_mm > 0.0
                && spacing_mm > 0.0
                && corner_angle_deg > 20.0
                && corner_angle_deg < 119.0)
            {
                Err(Failure::Input(
                    "--depth-mm and --spacing-mm must be above 0, --corner-angle-deg in (20, 119)"
                        .into(),
                ))
            } else {
                let model = CavityModel {
                    corner_angle: corner_angle_deg.to_radians(),
                    depth: depth_mm * 1e-3,
                };
                // Bounded before anything is allocated: a spacing of a micrometre is gigabytes.
                let count = model.sample_count(spacing_mm * 1e-3);
                if count > MAX_CAVITY_SAMPLES {
                    Err(Failure::Input(format!(
                        "--spacing-mm {spacing_mm}: {count:.3e} points, at most {MAX_CAVITY_SAMPLES:.0} (a coarser --spacing-mm)"
                    )))
                } else {
                    ply::write(&out, &model.sample(spacing_mm * 1e-3).points)
                        .map_err(|e| Failure::Runtime(format!("{}: {e}", out.display())))
                }
            }
        }
        None => {
            service::init_logging();
            return service::exit_code(
                softjig_grader::SERVICE,
                softjig_grader::service::run(&cli.common),
            );
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => service::fail(&e, json, 2),
        Err(Failure::Runtime(e)) => service::fail(&e, json, 1),
        Err(Failure::Reported(e)) => service::fail(&e, false, 1),
    }
}
