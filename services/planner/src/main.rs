//! `planner`: the placement-planner service, and `planner plan` / `planner stability` offline.

use clap::{Parser, Subcommand, ValueEnum};
use softjig_planner::cli;
use softjig_shared::config::{LengthUnit, PartSpec};
use softjig_shared::service::{self, CommonArgs};
use std::path::PathBuf;
use std::process::ExitCode;

/// The placement planner: picks the stamping depth D*, the stable placement pose (SPP), the
/// deterministic dropping pose (DDP) and the regrasp (the paper's Section III).
#[derive(Debug, Parser)]
#[command(name = "planner", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Unit {
    M,
    Cm,
    Mm,
    In,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan one part: a catalog id or a part TOML, or a bare mesh with its mass.
    Plan {
        /// Catalog id (a–j) or a part's TOML file.
        #[arg(long, conflicts_with = "mesh")]
        part: Option<String>,
        /// A mesh file (STL binary/ASCII or OBJ) instead of a catalog part.
        #[arg(long, requires = "mass_g")]
        mesh: Option<PathBuf>,
        /// The mesh's mass, g.
        #[arg(long, allow_negative_numbers = true)]
        mass_g: Option<f64>,
        /// The mesh's length unit.
        #[arg(long, value_enum, default_value = "mm")]
        unit: Unit,
        /// λ ∈ [0, 1]; default: the cell config's planner.lambda.
        #[arg(long, allow_negative_numbers = true)]
        lambda: Option<f64>,
        /// Print the plan as JSON (schema in the README).
        #[arg(long)]
        json: bool,
        /// Print where the plan's time went, per stage, on stderr.
        #[arg(long)]
        profile: bool,
        /// Also write the plan's scene into DIR (created): the part's mesh, the jammed
        /// surface at D* (mesh and grid) and the poses and contacts, in metres, for other tools.
        #[arg(long, value_name = "DIR")]
        export: Option<PathBuf>,
    },
    /// For each pose a part rests in on the pick table (found by drops, as `simcell
    /// resting-poses`), the best pick grasp and the TCP at the plan's DDP for it.
    Pick {
        /// Catalog id (a–j) or a part's TOML file.
        #[arg(long)]
        part: String,
        /// Drops from random orientations that find the resting poses.
        #[arg(long, default_value_t = 30)]
        drops: usize,
        /// The drops' seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print JSON: per resting pose its share, the picks free on the table, the best pick
        /// (`tcp_table`, mm and wxyz, the table at z = 0) and the TCP at the DDP (`tcp_jig`).
        #[arg(long)]
        json: bool,
    },
    /// Evaluate a given contact set (JSON, metres): {"contacts": [{"point", "normal"}], "com",
    /// "mass_kg", "mu", "torque_scale_m"}; normals point into the part, gravity is −z.
    Stability {
        /// The contact-set file.
        #[arg(long)]
        contacts: PathBuf,
        /// Print {"accepted_by", "margin", "margin_unit", "wrench_holds"} as JSON (the margin in
        /// mm for `polygon`, in units of the weight for `wrench`, as in a plan).
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    service::init_logging();
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    let json = matches!(
        cli.command,
        Some(
            Command::Plan { json: true, .. }
                | Command::Stability { json: true, .. }
                | Command::Pick { json: true, .. }
        )
    );
    let result = match cli.command {
        None => {
            return service::exit_code(
                softjig_planner::SERVICE,
                softjig_planner::service::run(&cli.common),
            );
        }
        Some(Command::Plan {
            part,
            mesh,
            mass_g,
            unit,
            lambda,
            json,
            profile,
            export,
        }) => {
            let unit = match unit {
                Unit::M => LengthUnit::Metre,
                Unit::Cm => LengthUnit::Centimetre,
                Unit::Mm => LengthUnit::Millimetre,
                Unit::In => LengthUnit::Inch,
            };
            let what = match (part, mesh) {
                (Some(_), None) if mass_g.is_some() => {
                    return service::fail(
                        "planner plan: --mass-g applies to --mesh only (a part's mass is its \
                         TOML's mass_g)",
                        json,
                        2,
                    );
                }
                (Some(p), None) if p.ends_with(".toml") => PartSpec::Toml(p.into()),
                (Some(p), None) => PartSpec::Catalog(p),
                (None, Some(m)) => PartSpec::Mesh {
                    file: m,
                    mass_g: mass_g.unwrap_or(f64::NAN),
                    unit,
                },
                _ => {
                    return service::fail(
                        "planner plan: give --part ID|FILE.toml or --mesh FILE --mass-g M",
                        json,
                        2,
                    );
                }
            };
            match cli::plan(&cli.common, what, lambda, json, profile, export.as_deref()) {
                // Printed, but not expected to work on this jig (the reasons are on stderr).
                Ok(false) => return ExitCode::from(3),
                other => other.map(|_| ()),
            }
        }
        Some(Command::Pick {
            part,
            drops,
            seed,
            json,
        }) => {
            let what = if part.ends_with(".toml") {
                PartSpec::Toml(part.into())
            } else {
                PartSpec::Catalog(part)
            };
            cli::pick(&cli.common, what, drops, seed, json)
        }
        Some(Command::Stability { contacts, json }) => cli
            .common
            .refuse_config("planner stability (the contact set carries μ and ρ)")
            .and_then(|()| cli::stability(&contacts, json)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => service::fail(&e, json, 2),
    }
}
