//! `simcell`: the twin as a process (see the library's docs), and `simcell campaign`.

use clap::{Parser, Subcommand, ValueEnum};
use softjig_model::drop::WhatIf;
use softjig_shared::config::{CellConfig, PartConfig, PartSpec};
use softjig_shared::plan_file::PlanSummary;
use softjig_shared::service::{self, CommonArgs};
use softjig_simcell::campaign;
use std::path::{Path, PathBuf};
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
    /// The run directory: the twin appends its ground truth of every grasp (the part's in-hand
    /// error) to RUN_DIR/twin.jsonl, beside the supervisor's run log.
    #[arg(long, env = "SOFTJIG_RUN_DIR")]
    run_dir: Option<PathBuf>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Remedy {
    None,
    Lubricated,
    Vibration,
    /// The jig vibrated once a part has come to rest outside its seat (the paper's recovery).
    VibrationRecovery,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Drop trials of parts (catalog ids, part TOMLs, meshes) into cavities stamped at their
    /// planned D*.
    Campaign {
        /// A folder of plan files, `<part>.json` as `planner plan --json` writes them. Without
        /// it, each part is planned first by the planner binary (`--planner`) into
        /// RUN_DIR/plans/.
        #[arg(long, value_name = "DIR")]
        plans: Option<PathBuf>,
        /// The planner binary that plans the parts when `--plans` is not given.
        #[arg(long, value_name = "FILE")]
        planner: Option<PathBuf>,
        /// Trials per part.
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// `all` (the catalog) or a comma-separated list of catalog ids, part TOML files and
        /// meshes as `mesh:FILE@MASSg` (millimetres).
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
        /// A campaign per value of one cell-config field, for the planner and the twin alike:
        /// `section.field=V1,V2,…` (e.g. `stamp.corner_angle_deg=75.52,90,101.54`). Each value's
        /// campaign goes to RUN_DIR/<field>=<value>/; sweep.json, sweep.txt and sweep.svg
        /// compare them.
        #[arg(long, value_name = "FIELD=V1,V2,…", conflicts_with_all = ["plans", "sweep_plan", "lambda"])]
        sweep: Option<String>,
        /// As `--sweep`, for the planner's config only: the twin drops with the cell config as
        /// it is (what the drop check believes against what happens, e.g.
        /// `twin.membrane_stiffness_kpa_per_mm=42,60,78` or `planner.drop_check_trials=0,3`).
        #[arg(long, value_name = "FIELD=V1,V2,…", conflicts_with_all = ["plans", "lambda"])]
        sweep_plan: Option<String>,
        /// λ values to plan with: `--sweep-plan planner.lambda=L1,L2,…`.
        #[arg(long, value_name = "L1,L2,…", conflicts_with = "plans")]
        lambda: Option<String>,
        /// How much pick uncertainty the jig absorbs: a campaign per level of the in-hand error
        /// at the pick, σ of the position (mm; `twin.release_sigma_mm`), paired with
        /// `--pick-sigma-deg` level by level. The plans are made once (the planner does not
        /// read the twin's pick error) or taken from `--plans`. sweep.txt and sweep.json add
        /// each level's in-hand error after the regrasp; sweep-regrasp.svg plots it.
        #[arg(long, value_name = "MM1,MM2,…", requires = "pick_sigma_deg", conflicts_with_all = ["sweep", "sweep_plan", "lambda"])]
        pick_sigma_mm: Option<String>,
        /// σ of the orientation at each level, deg (`twin.release_sigma_deg`).
        #[arg(long, value_name = "DEG1,DEG2,…", requires = "pick_sigma_mm")]
        pick_sigma_deg: Option<String>,
    },
    /// The poses parts come to rest in on a flat table, and how often: each part dropped from
    /// uniformly random orientations (the twin's drop model), its rests grouped by the
    /// part-frame direction that points down.
    RestingPoses {
        /// `all` (the catalog) or a comma-separated list of catalog ids, part TOML files and
        /// meshes as `mesh:FILE@MASSg` (millimetres).
        #[arg(long, default_value = "all")]
        parts: String,
        /// Drops per part (1 to 10000).
        #[arg(long, default_value_t = 100)]
        drops: usize,
        /// Seed of the orientations.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print JSON (one object per part) instead of the table.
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
    if let Some(Command::RestingPoses {
        parts,
        drops,
        seed,
        json,
    }) = &cli.command
    {
        return match resting_poses(&cli.common, parts, *drops, *seed, *json) {
            Ok(()) => ExitCode::SUCCESS,
            Err((code, e)) => service::fail(&format!("simcell resting-poses: {e}"), *json, code),
        };
    }
    let Some(Command::Campaign {
        plans,
        planner,
        trials,
        parts,
        seed,
        run_dir,
        what_if,
        threads,
        sweep,
        sweep_plan,
        lambda,
        pick_sigma_mm,
        pick_sigma_deg,
    }) = cli.command
    else {
        return service::exit_code(
            softjig_simcell::SERVICE,
            softjig_simcell::run(&cli.common, cli.seed, cli.run_dir.as_deref()),
        );
    };
    let what_if = match what_if {
        Remedy::None => WhatIf::None,
        Remedy::Lubricated => WhatIf::Lubricated,
        Remedy::Vibration => WhatIf::Vibration,
        Remedy::VibrationRecovery => WhatIf::VibrationRecovery,
    };
    let sweep = match (sweep, sweep_plan, lambda, pick_sigma_mm.zip(pick_sigma_deg)) {
        (Some(s), ..) => Sweep::parse("--sweep", &s, Applies::Cell).map(Some),
        (_, Some(s), ..) => Sweep::parse("--sweep-plan", &s, Applies::Planner).map(Some),
        (_, _, Some(l), _) => {
            Sweep::parse("--lambda", &format!("planner.lambda={l}"), Applies::Planner).map(Some)
        }
        (.., Some((mm, deg))) => Sweep::pick_sigma(&mm, &deg).map(Some),
        _ => Ok(None),
    };
    let sweep = match sweep {
        Ok(s) => s,
        Err(e) => return service::fail(&format!("simcell campaign: {e}"), false, 2),
    };
    match run_campaign(
        &cli.common,
        Plans {
            dir: plans,
            planner,
        },
        trials,
        &parts,
        seed,
        &run_dir,
        what_if,
        threads,
        sweep,
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => service::fail(&format!("simcell campaign: {e}"), false, 2),
    }
}

/// The topology's cell config and part catalog (`--topology`, `--config`).
type Configs = (
    softjig_shared::config::Topology,
    CellConfig,
    softjig_shared::config::PartCatalog,
);

fn configs(common: &CommonArgs) -> Result<Configs, String> {
    let (topology, cell) = common.load_configs().map_err(|e| e.to_string())?;
    let catalog = softjig_shared::config::PartCatalog::load_dir(&topology.parts_dir_path())
        .map_err(|e| e.to_string())?;
    Ok((topology, cell, catalog))
}

/// `simcell resting-poses`: a table (or JSON) of each part's resting poses on a flat table.
/// An error is bad input (exit 2) or a drop that failed (exit 1).
fn resting_poses(
    common: &CommonArgs,
    parts: &str,
    drops: usize,
    seed: u64,
    json: bool,
) -> Result<(), (u8, String)> {
    let input = |e: String| (2, e);
    if !(1..=10_000).contains(&drops) {
        return Err(input(format!("--drops {drops}: must be 1 to 10000")));
    }
    let (_, cell, catalog) = configs(common).map_err(input)?;
    let params = softjig_model::drop::DropParams::from_config(&cell, WhatIf::None);
    let ring = 2.0 * cell.jig.ring_radius_mm * 1e-3;
    for (_, cfg) in catalog.select_specs(parts).map_err(input)? {
        let part =
            softjig_model::part::Part::build(&cfg, ring).map_err(|e| input(e.to_string()))?;
        let mut rng = softjig_shared::rng::Rng::new(seed);
        let found = softjig_model::resting::resting_poses(&part, &params, drops, &mut rng)
            .map_err(|e| (1, e))?;
        if json {
            let poses: Vec<_> = found
                .poses
                .iter()
                .map(|p| {
                    serde_json::json!({
                        "down_part": [p.down.x, p.down.y, p.down.z],
                        "drops": p.drops,
                        "rolling": p.rolling,
                        "fraction": p.fraction,
                        "com_height_mm": p.com_height_m * 1e3,
                    })
                })
                .collect();
            let out = serde_json::json!({
                "part": part.id, "drops": drops, "seed": seed,
                "unsettled": found.unsettled, "poses": poses,
            });
            println!("{out}");
        } else {
            println!(
                "part {} ({}): {drops} drops, {} unsettled",
                part.id, part.name, found.unsettled
            );
            println!("  share   drops  rolling   COM height   down (part frame)");
            for p in &found.poses {
                println!(
                    "  {:>4.0} %  {:>5}  {:>7}   {:>7.2} mm   ({:+.3}, {:+.3}, {:+.3})",
                    p.fraction * 100.0,
                    p.drops,
                    p.rolling,
                    p.com_height_m * 1e3,
                    p.down.x,
                    p.down.y,
                    p.down.z
                );
            }
        }
    }
    Ok(())
}

/// Where the campaign's plans come from.
struct Plans {
    /// Plan files already made.
    dir: Option<PathBuf>,
    /// The planner binary that makes them otherwise.
    planner: Option<PathBuf>,
}

/// Which side of a campaign a sweep's values reach.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Applies {
    /// The planner and the twin.
    Cell,
    /// The planner only: the twin drops with the cell config as it is.
    Planner,
    /// The twin only: the plans are made once, with the cell config as it is.
    Twin,
}

/// Cell-config fields and the levels a campaign is run at (one field, or fields paired level
/// by level).
struct Sweep {
    /// The flag it came from, for errors.
    flag: &'static str,
    /// `section.field`, each.
    fields: Vec<String>,
    /// Per level, each field's value as given (TOML).
    levels: Vec<Vec<String>>,
    applies: Applies,
}

fn split_values(flag: &str, text: &str, values: &str) -> Result<Vec<String>, String> {
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    if values.iter().any(String::is_empty) {
        return Err(format!("{flag} {text:?}: an empty value"));
    }
    Ok(values)
}

impl Sweep {
    fn parse(flag: &'static str, text: &str, applies: Applies) -> Result<Self, String> {
        let (field, values) = text.split_once('=').ok_or_else(|| {
            format!("{flag} {text:?}: must be FIELD=V1,V2,… (planner.lambda=0.3,0.5)")
        })?;
        Ok(Self {
            flag,
            fields: vec![field.trim().to_string()],
            levels: (split_values(flag, text, values)?.into_iter())
                .map(|v| vec![v])
                .collect(),
            applies,
        })
    }

    /// `--pick-sigma-mm` with `--pick-sigma-deg`: the twin's pick error, level by level.
    fn pick_sigma(mm: &str, deg: &str) -> Result<Self, String> {
        let flag = "--pick-sigma-mm/--pick-sigma-deg";
        let (mm, deg) = (
            split_values("--pick-sigma-mm", mm, mm)?,
            split_values("--pick-sigma-deg", deg, deg)?,
        );
        if mm.len() != deg.len() {
            return Err(format!(
                "{flag}: {} position levels and {} angle levels; they are paired level by level",
                mm.len(),
                deg.len()
            ));
        }
        Ok(Self {
            flag,
            fields: vec![
                "twin.release_sigma_mm".into(),
                "twin.release_sigma_deg".into(),
            ],
            levels: mm.into_iter().zip(deg).map(|(a, b)| vec![a, b]).collect(),
            applies: Applies::Twin,
        })
    }

    /// The fields as one label: `a+b`.
    fn field(&self) -> String {
        self.fields.join("+")
    }

    /// Each level as one label: `1/2`.
    fn values(&self) -> Vec<String> {
        self.levels.iter().map(|l| l.join("/")).collect()
    }

    /// `cell` at level `i`.
    fn at(&self, cell: &CellConfig, i: usize) -> Result<CellConfig, String> {
        let mut out = cell.clone();
        for (field, value) in self.fields.iter().zip(&self.levels[i]) {
            out =
                (out.with_field(field, value, Path::new(self.flag))).map_err(|e| e.to_string())?;
        }
        Ok(out)
    }
}

/// `sweep.json`: the campaigns of a sweep, one per level.
#[derive(serde::Serialize)]
struct SweepResult<'a> {
    /// The swept cell-config fields, as one label (`a+b` when they are paired).
    field: &'a str,
    /// `cell` (planner and twin), `planner` (the planner's config only) or `twin` (the twin's
    /// only; the plans made once).
    applies_to: &'static str,
    /// The levels, as labels (`1/2` when fields are paired).
    values: &'a [String],
    /// The swept fields, each.
    fields: &'a [String],
    /// Per level, each field's value as given.
    levels: &'a [Vec<String>],
    /// One campaign per level, in order (each also in RUN_DIR/<field>=<value>/).
    campaigns: &'a [campaign::Campaign],
}

#[allow(clippy::too_many_arguments)] // the subcommand's flags, once
fn run_campaign(
    common: &CommonArgs,
    plans: Plans,
    trials: usize,
    parts: &str,
    seed: u64,
    run_dir: &Path,
    what_if: WhatIf,
    threads: usize,
    sweep: Option<Sweep>,
) -> Result<(), String> {
    if trials == 0 {
        return Err("--trials 0: at least one trial per part".into());
    }
    let (topology, cell, catalog) = configs(common)?;
    let selected = catalog.select_specs(parts)?;
    std::fs::create_dir_all(run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    let Some(sweep) = sweep else {
        let c = one_campaign(
            common, plans, &cell, &selected, trials, seed, run_dir, what_if, threads,
        )?;
        print!("{}", campaign::table(&c));
        println!("wrote {}/campaign.json, campaign.svg", run_dir.display());
        return Ok(());
    };
    // Every value checked before the first campaign starts.
    let changed: Vec<CellConfig> = (0..sweep.levels.len())
        .map(|i| sweep.at(&cell, i))
        .collect::<Result<_, _>>()?;
    let (field, values) = (sweep.field(), sweep.values());
    // A sweep of the twin alone: the plans do not change with it, so they are made once.
    let shared_plans = match (sweep.applies, &plans.dir) {
        (Applies::Twin, Some(dir)) => Some(dir.clone()),
        (Applies::Twin, None) => {
            let dir = run_dir.join("plans");
            plan_parts(common, plans.planner.clone(), &selected, &dir)?;
            Some(dir)
        }
        _ => None,
    };
    let mut campaigns = Vec::new();
    for (value, changed) in values.iter().zip(&changed) {
        let dir = run_dir.join(format!("{field}={}", value.replace('/', "+")));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        eprintln!("campaign at {field}={value}");
        // (the planner's arguments, where the plans come from, the twin's config)
        let (planner_args, level_plans, twin) = match &shared_plans {
            Some(plan_dir) => (
                common.clone(),
                Plans {
                    dir: Some(plan_dir.clone()),
                    planner: None,
                },
                changed,
            ),
            None => {
                // The planner is another process: it reads the changed config from a file,
                // which the topology's own overrides must leave as it is.
                let file = dir.join("planner-cell.toml");
                let text = softjig_shared::config::to_toml(changed)?;
                std::fs::write(&file, &text).map_err(|e| format!("{}: {e}", file.display()))?;
                let read = topology.load_cell(Some(&file)).map_err(|e| e.to_string())?;
                if softjig_shared::config::to_toml(&read)? != text {
                    return Err(format!(
                        "{} {field}={value}: the topology {} overrides it (cell_overrides)",
                        sweep.flag,
                        common.topology.display()
                    ));
                }
                let mut planner_args = common.clone();
                planner_args.config = Some(file);
                let plans = Plans {
                    dir: None,
                    planner: plans.planner.clone(),
                };
                let twin = if sweep.applies == Applies::Cell {
                    changed
                } else {
                    &cell
                };
                (planner_args, plans, twin)
            }
        };
        campaigns.push(one_campaign(
            &planner_args,
            level_plans,
            twin,
            &selected,
            trials,
            seed,
            &dir,
            what_if,
            threads,
        )?);
    }
    let mut table = campaign::sweep_table(&field, &values, &campaigns);
    if sweep.applies == Applies::Twin {
        table += &campaign::sweep_regrasp_table(&field, &values, &campaigns);
    }
    print!("{table}");
    let result = SweepResult {
        field: &field,
        applies_to: match sweep.applies {
            Applies::Cell => "cell",
            Applies::Planner => "planner",
            Applies::Twin => "twin",
        },
        values: &values,
        fields: &sweep.fields,
        levels: &sweep.levels,
        campaigns: &campaigns,
    };
    write_files(
        run_dir,
        [
            ("sweep.json", json(&result)?),
            ("sweep.txt", table),
            (
                "sweep.svg",
                campaign::sweep_svg(&field, &values, &campaigns),
            ),
            (
                "sweep-regrasp.svg",
                campaign::sweep_regrasp_svg(&field, &values, &campaigns),
            ),
        ],
    )?;
    println!(
        "wrote {}/sweep.json, sweep.txt, sweep.svg, sweep-regrasp.svg",
        run_dir.display()
    );
    Ok(())
}

/// Plans `selected` (unless `plans.dir` holds the plans) and drops them in the twin of `cell`
/// into `run_dir` (campaign.json, .svg, .txt).
#[allow(clippy::too_many_arguments)] // the subcommand's flags, once
fn one_campaign(
    common: &CommonArgs,
    plans: Plans,
    cell: &CellConfig,
    selected: &[(PartSpec, PartConfig)],
    trials: usize,
    seed: u64,
    run_dir: &Path,
    what_if: WhatIf,
    threads: usize,
) -> Result<campaign::Campaign, String> {
    let plan_dir = match plans.dir {
        Some(dir) => dir,
        None => {
            let dir = run_dir.join("plans");
            plan_parts(common, plans.planner, selected, &dir)?;
            dir
        }
    };
    let parts: Vec<PartConfig> = selected.iter().map(|(_, c)| c.clone()).collect();
    let plans = parts
        .iter()
        .map(|p| &p.id)
        .map(|id| {
            let plan = PlanSummary::load(&plan_dir.join(format!("{id}.json")))?;
            if plan.part != *id {
                return Err(format!(
                    "{}: the plan is for part {:?}, not {id:?}",
                    plan_dir.join(format!("{id}.json")).display(),
                    plan.part
                ));
            }
            Ok(plan)
        })
        .collect::<Result<Vec<_>, String>>()?;
    // A bar on a terminal; piped or logged, nothing (a log would hold every redraw).
    let bar = softjig_shared::progress::Progress::new("campaign");
    let progress = |done: usize, total: usize| bar.update("drops", done, total);
    let c = campaign::run(
        cell, &parts, &plans, trials, seed, what_if, threads, &progress,
    )?;
    bar.finish();
    write_files(
        run_dir,
        [
            ("campaign.json", json(&c)?),
            ("campaign.svg", campaign::svg(&c)),
            ("campaign.txt", campaign::table(&c)),
        ],
    )?;
    Ok(c)
}

fn json(value: &impl serde::Serialize) -> Result<String, String> {
    serde_json::to_string_pretty(value).map_err(|e| e.to_string())
}

/// Writes each (name, text) into `dir`.
fn write_files<const N: usize>(dir: &Path, files: [(&str, String); N]) -> Result<(), String> {
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

/// Plans each part with the planner binary (`planner plan --part ID|FILE --json` or `--mesh`,
/// the same topology and cell config) into `dir/<id>.json`: the plans the campaign then drops
/// are on disk with it. An infeasible plan (the planner's exit code 3) is kept: the campaign
/// reports it.
fn plan_parts(
    common: &CommonArgs,
    planner: Option<PathBuf>,
    parts: &[(PartSpec, PartConfig)],
    dir: &Path,
) -> Result<(), String> {
    let planner = match planner {
        Some(p) => p,
        None => std::env::current_exe()
            .map_err(|e| format!("cannot find this executable's folder: {e}"))?
            .with_file_name("planner"),
    };
    if !planner.is_file() {
        return Err(format!(
            "{}: no planner binary (build it with `cargo build -p softjig-planner`, or pass \
             --planner FILE or --plans DIR)",
            planner.display()
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for (spec, cfg) in parts {
        let id = &cfg.id;
        eprintln!("planning part {id} ({})", planner.display());
        let mut cmd = std::process::Command::new(&planner);
        cmd.arg("--topology").arg(&common.topology);
        if let Some(cfg) = &common.config {
            cmd.arg("--config").arg(cfg);
        }
        cmd.arg("plan").args(spec.planner_args()).arg("--json");
        let out = cmd
            .stderr(std::process::Stdio::inherit())
            .output()
            .map_err(|e| format!("{}: cannot run: {e}", planner.display()))?;
        if !out.status.success() && out.status.code() != Some(3) {
            return Err(format!("planning part {id} failed ({})", out.status));
        }
        let path = dir.join(format!("{id}.json"));
        std::fs::write(&path, &out.stdout).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
