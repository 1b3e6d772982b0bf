//! The drop campaign (`simcell campaign`, `cargo xtask campaign`): for each catalog part, take
//! its plan, stamp and jam the twin's jig at its D*, and drop it `trials` times from its DDP with
//! the release perturbed by the grasp uncertainty (`twin.release_sigma_mm`,
//! `twin.release_sigma_deg`). A trial succeeds when the part settled within the grader's limits
//! of its SPP (5 mm and 5° by default; an axisymmetric part's angle is that of its axis). The
//! paper's placement figure is the model; nothing is tuned per part.
//!
//! The plans are the planner's answers as files ([`PlanSummary`], what `planner plan --json`
//! writes): the twin evaluates plans, it does not make them.
//!
//! Every trial draws from its own generator seeded by (seed, part, trial), so the result does not
//! depend on how trials are spread over threads: same seed, same campaign.
//!
//! **What the jig removes.** Each trial also measures the part's in-hand error, the twin's truth
//! against what the cell believes it holds: *after the pick*, the release's error from the DDP
//! (the feeder's presentation, `twin.release_sigma_*`, and the fingers' slip as they close,
//! `twin.grip_slip_*`); *after the regrasp*, for a trial that landed, the part taken from where
//! it came to rest, with another slip, against its SPP: the paper's open loop, the planned
//! regrasp trusting the jig alone (the cell's default regrasps where the camera saw the part,
//! `supervisor.regrasp_at`; the sim's run log measures that).

use crate::jig::JigModel;
use nalgebra::Isometry3;
use serde::Serialize;
use softjig_model::drop::{
    DropParams, PartSurface, WhatIf, drop_part, perturbed, shake_from_rest, slipped,
};
use softjig_model::part::Part;
use softjig_shared::config::{CellConfig, PartConfig};
use softjig_shared::plan_file::PlanSummary;
use softjig_shared::rng::Rng;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One part's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PartResult {
    /// Catalog id.
    pub part: String,
    /// Trials run.
    pub trials: usize,
    /// Trials within the limits.
    pub successes: usize,
    /// successes / trials.
    pub rate: f64,
    /// The planned depth, mm.
    pub d_star_mm: f64,
    /// Mean position error of all trials, mm.
    pub mean_position_error_mm: f64,
    /// Mean angle error of all trials, deg.
    pub mean_angle_error_deg: f64,
    /// Trials that had not settled after the time limit.
    pub unsettled: usize,
    /// With `--what-if vibration-recovery`: the trials that came to rest outside the limits and
    /// were shaken from there ...
    pub shaken: usize,
    /// ... and of them, those that then landed (counted in `successes` too).
    pub recovered: usize,
    /// The in-hand error after the pick (the release against the DDP), mean of all trials,
    /// mm ...
    pub pick_position_error_mm: f64,
    /// ... and deg.
    pub pick_angle_error_deg: f64,
    /// The in-hand error after a blind regrasp of a landed part (against its SPP, with the
    /// slip), mean of the landed trials, mm (null when none landed) ...
    pub regrasp_position_error_mm: Option<f64>,
    /// ... and deg.
    pub regrasp_angle_error_deg: Option<f64>,
    /// The planner's reasons when it found the part infeasible on this jig (then nothing is
    /// dropped: the cell would not stamp for it); null otherwise.
    pub infeasible: Option<String>,
    /// Each drop's in-hand errors, in trial order.
    pub drops: Vec<DropErrors>,
}

/// One drop's in-hand errors: after the pick, and after a blind regrasp when it landed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DropErrors {
    /// The trial, from 0.
    pub trial: usize,
    /// Within the limits.
    pub landed: bool,
    /// After the pick, mm ...
    pub pick_mm: f64,
    /// ... and deg.
    pub pick_deg: f64,
    /// After the regrasp, mm (null when it did not land) ...
    pub regrasp_mm: Option<f64>,
    /// ... and deg.
    pub regrasp_deg: Option<f64>,
}

/// The campaign's result (campaign.json).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Campaign {
    /// Per part.
    pub parts: Vec<PartResult>,
    /// Trials per part.
    pub trials: usize,
    /// The seed.
    pub seed: u64,
    /// The remedy tried.
    pub what_if: String,
}

/// One trial's outcome; errors in m and rad.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    /// Within the limits.
    landed: bool,
    /// The rest's error from the SPP.
    error: (f64, f64),
    settled: bool,
    shaken: bool,
    /// The release's from the DDP.
    pick: (f64, f64),
    /// The regrasped part's from the SPP, when it landed.
    regrasp: Option<(f64, f64)>,
}
/// One trial's job index, part index and outcome.
type Trial = (usize, usize, Result<Outcome, String>);

struct Prepared {
    part: Part,
    spp: Isometry3<f64>,
    ddp: Isometry3<f64>,
    d_star_mm: f64,
    surface: softjig_model::jig::Grid,
    patches: PartSurface,
}

/// A stable per-part number for seeding.
fn part_key(id: &str) -> u64 {
    id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Runs the campaign over `plans` (one per part of `parts`, in order) on `threads` threads;
/// `progress(done, total)` after each trial. A plan the planner found infeasible is reported,
/// not dropped.
#[allow(clippy::too_many_arguments)] // one call site per front end; a struct would only rename them
pub fn run(
    cell: &CellConfig,
    parts: &[PartConfig],
    plans: &[PlanSummary],
    trials: usize,
    seed: u64,
    what_if: WhatIf,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Campaign, String> {
    let ring_diameter = 2.0 * cell.jig.ring_radius_mm * 1e-3;
    if parts.len() != plans.len() {
        return Err(format!("{} parts, {} plans", parts.len(), plans.len()));
    }
    let mut prepared = Vec::with_capacity(plans.len());
    let mut infeasible: Vec<(usize, &PlanSummary)> = Vec::new();
    for (i, (cfg, plan)) in parts.iter().zip(plans).enumerate() {
        let id = &plan.part;
        if *id != cfg.id {
            return Err(format!("the plan is for part {id:?}, not {:?}", cfg.id));
        }
        if !plan.feasible {
            infeasible.push((i, plan));
            continue;
        }
        let part = Part::build(cfg, ring_diameter).map_err(|e| e.to_string())?;
        let mut tw = cell.clone();
        tw.twin.seed = seed ^ part_key(id);
        let mut jig = JigModel::new(&tw);
        let apex = jig.jig.apex(plan.d_star_mm * 1e-3);
        jig.press_and_jam([apex.x, apex.y, apex.z]);
        prepared.push(Prepared {
            spp: plan.spp.to_iso(),
            ddp: plan.ddp.to_iso(),
            d_star_mm: plan.d_star_mm,
            surface: jig.surface.clone(),
            patches: PartSurface::new(&part)?,
            part,
        });
    }
    let jobs: Vec<(usize, usize)> = (0..prepared.len())
        .flat_map(|p| (0..trials).map(move |t| (p, t)))
        .collect();
    let total = jobs.len();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let params = DropParams::from_config(cell, what_if);
    let (sigma_m, sigma_rad) = (
        cell.twin.release_sigma_mm * 1e-3,
        cell.twin.release_sigma_deg.to_radians(),
    );
    let (slip_m, slip_rad) = (
        cell.twin.grip_slip_mm * 1e-3,
        cell.twin.grip_slip_deg.to_radians(),
    );
    let (lim_m, lim_rad) = (
        cell.grader.placement_position_mm * 1e-3,
        cell.grader.placement_angle_deg.to_radians(),
    );
    let outcomes: Vec<Vec<Trial>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&(p, t)) = jobs.get(k) else { break };
                        let pr = &prepared[p];
                        let key = seed
                            ^ part_key(&pr.part.id)
                            ^ (t as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                        let mut rng = Rng::new(key);
                        // The slips draw from their own stream: the drops' draws stay as they
                        // were without them.
                        let mut slip_rng = Rng::new(key ^ 0x511F);
                        let (surface, part, patches) = (&pr.surface, &pr.part, &pr.patches);
                        let presented = perturbed(&pr.ddp, sigma_m, sigma_rad, &mut rng);
                        let release = slipped(part, &presented, slip_m, slip_rad, &mut slip_rng);
                        let pick = part.pose_error(&pr.ddp, &release);
                        let mut judge = |out: &softjig_model::drop::DropResult, shaken: bool| {
                            let error = part.pose_error(&pr.spp, &out.pose);
                            let landed = out.settled && error.0 <= lim_m && error.1 <= lim_rad;
                            let regrasp = landed.then(|| {
                                let held =
                                    slipped(part, &out.pose, slip_m, slip_rad, &mut slip_rng);
                                part.pose_error(&pr.spp, &held)
                            });
                            Outcome {
                                landed,
                                error,
                                settled: out.settled,
                                shaken,
                                pick,
                                regrasp,
                            }
                        };
                        let r = drop_part(surface, part, patches, &release, &params, &mut rng)
                            .and_then(|out| match judge(&out, false) {
                                // At rest outside its seat: the recovery shake.
                                o if !o.landed
                                    && o.settled
                                    && what_if == WhatIf::VibrationRecovery =>
                                {
                                    let again = shake_from_rest(
                                        surface, part, patches, &out.pose, &params, &mut rng,
                                    )?;
                                    Ok(judge(&again, true))
                                }
                                first => Ok(first),
                            });
                        mine.push((k, p, r));
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                    }
                    mine
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("campaign worker panicked"))
            .collect()
    });
    // In job order, so that the means are summed alike however the threads interleaved.
    let mut outcomes: Vec<Trial> = outcomes.into_iter().flatten().collect();
    outcomes.sort_by_key(|(k, _, _)| *k);
    let mut parts = Vec::with_capacity(prepared.len());
    for (p, pr) in prepared.iter().enumerate() {
        let mine: Vec<Outcome> = outcomes
            .iter()
            .filter(|(_, q, _)| *q == p)
            .map(|(_, _, r)| r.clone())
            .collect::<Result<_, _>>()?;
        let n = mine.len().max(1) as f64;
        let successes = mine.iter().filter(|r| r.landed).count();
        let mean = |v: &[(f64, f64)]| {
            let k = v.len().max(1) as f64;
            let sum = v.iter().fold((0.0, 0.0), |(a, b), e| (a + e.0, b + e.1));
            (sum.0 / k * 1e3, (sum.1 / k).to_degrees())
        };
        let (pick_mm, pick_deg) = mean(&mine.iter().map(|r| r.pick).collect::<Vec<_>>());
        let regrasps: Vec<(f64, f64)> = mine.iter().filter_map(|r| r.regrasp).collect();
        let regrasp = (!regrasps.is_empty()).then(|| mean(&regrasps));
        parts.push(PartResult {
            part: pr.part.id.clone(),
            trials: mine.len(),
            successes,
            rate: successes as f64 / n,
            d_star_mm: pr.d_star_mm,
            mean_position_error_mm: mine.iter().map(|r| r.error.0).sum::<f64>() / n * 1e3,
            mean_angle_error_deg: mine.iter().map(|r| r.error.1.to_degrees()).sum::<f64>() / n,
            unsettled: mine.iter().filter(|r| !r.settled).count(),
            shaken: mine.iter().filter(|r| r.shaken).count(),
            recovered: mine.iter().filter(|r| r.shaken && r.landed).count(),
            pick_position_error_mm: pick_mm,
            pick_angle_error_deg: pick_deg,
            regrasp_position_error_mm: regrasp.map(|r| r.0),
            regrasp_angle_error_deg: regrasp.map(|r| r.1),
            infeasible: None,
            drops: (mine.iter().enumerate())
                .map(|(trial, r)| DropErrors {
                    trial,
                    landed: r.landed,
                    pick_mm: r.pick.0 * 1e3,
                    pick_deg: r.pick.1.to_degrees(),
                    regrasp_mm: r.regrasp.map(|e| e.0 * 1e3),
                    regrasp_deg: r.regrasp.map(|e| e.1.to_degrees()),
                })
                .collect(),
        });
    }
    // The infeasible ones in their places, with nothing dropped.
    for (i, plan) in infeasible {
        let why: Vec<&str> = plan.reasons.iter().map(|r| r.message.as_str()).collect();
        parts.insert(
            i,
            PartResult {
                part: plan.part.clone(),
                trials: 0,
                successes: 0,
                rate: 0.0,
                d_star_mm: plan.d_star_mm,
                mean_position_error_mm: 0.0,
                mean_angle_error_deg: 0.0,
                unsettled: 0,
                shaken: 0,
                recovered: 0,
                pick_position_error_mm: 0.0,
                pick_angle_error_deg: 0.0,
                regrasp_position_error_mm: None,
                regrasp_angle_error_deg: None,
                infeasible: Some(why.join("; ")),
                drops: Vec::new(),
            },
        );
    }
    Ok(Campaign {
        parts,
        trials,
        seed,
        what_if: what_if.label().to_string(),
    })
}

/// The table printed on stdout.
pub fn table(c: &Campaign) -> String {
    let w = c.parts.iter().map(|p| p.part.len()).fold(6, usize::max);
    let mut s = format!(
        "{:<w$} {:>7} {:>10} {:>6} {:>8} {:>12} {:>12} {:>10} {:>16} {:>19}\n",
        "part",
        "trials",
        "successes",
        "rate",
        "D*_mm",
        "pos_err_mm",
        "ang_err_deg",
        "unsettled",
        "pick_mm/deg",
        "regrasp_mm/deg"
    );
    for p in &c.parts {
        if let Some(why) = &p.infeasible {
            s += &format!("{:<w$} infeasible: {why}\n", p.part);
            continue;
        }
        let regrasp = match (p.regrasp_position_error_mm, p.regrasp_angle_error_deg) {
            (Some(mm), Some(deg)) => format!("{mm:.2}/{deg:.2}"),
            _ => "-".into(),
        };
        s += &format!(
            "{:<w$} {:>7} {:>10} {:>5.0}% {:>8.1} {:>12.2} {:>12.2} {:>10} {:>16} {:>19}\n",
            p.part,
            p.trials,
            p.successes,
            p.rate * 100.0,
            p.d_star_mm,
            p.mean_position_error_mm,
            p.mean_angle_error_deg,
            p.unsettled,
            format!(
                "{:.2}/{:.2}",
                p.pick_position_error_mm, p.pick_angle_error_deg
            ),
            regrasp
        );
    }
    s += "pick: the in-hand error carried to the drop; regrasp: what the jig left of it, for the \
          landed trials (means; the twin's truth against the cell's belief)\n";
    if c.what_if == WhatIf::VibrationRecovery.label() {
        let (shaken, recovered) =
            (c.parts.iter()).fold((0, 0), |(s, r), p| (s + p.shaken, r + p.recovered));
        s += &format!(
            "vibration recovery: {shaken} trials came to rest outside the limits and were \
             shaken; {recovered} of them then landed\n"
        );
    }
    s
}

/// A part's label under its bar: a catalog letter as it is, a mesh's id up to its first '_'.
fn label(id: &str) -> &str {
    match id.split_once('_') {
        Some((head, _)) if id.len() > 6 => head,
        _ => id,
    }
}

/// A bar plot of the success rates (SVG), like the paper's placement-performance figure.
pub fn svg(c: &Campaign) -> String {
    // At least as wide as the title.
    let w = (60.0 * c.parts.len() as f64 + 80.0).max(520.0);
    let (h, left, bottom, top) = (320.0, 50.0, 40.0, 30.0);
    let plot_h = h - bottom - top;
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <text x=\"{}\" y=\"18\" text-anchor=\"middle\">placement success in the twin ({} trials per part, seed {}, what-if {})</text>\n",
        w / 2.0,
        c.trials,
        c.seed,
        c.what_if
    );
    for k in 0..=5 {
        let y = top + plot_h * (1.0 - k as f64 / 5.0);
        s += &format!(
            "<line x1=\"{left}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}%</text>\n",
            w - 20.0,
            left - 6.0,
            y + 4.0,
            k * 20
        );
    }
    for (i, p) in c.parts.iter().enumerate() {
        let x = left + 10.0 + 60.0 * i as f64;
        let bh = plot_h * p.rate;
        s += &format!(
            "<rect x=\"{x}\" y=\"{}\" width=\"40\" height=\"{bh}\" fill=\"#4a7ab5\"/>\
             <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">({})</text>\
             <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
            top + plot_h - bh,
            x + 20.0,
            h - bottom + 16.0,
            label(&p.part),
            x + 20.0,
            top + plot_h - bh - 4.0,
            match p.infeasible {
                Some(_) => "infeasible".to_string(),
                None => format!("{:.0}%", p.rate * 100.0),
            }
        );
    }
    s + "</svg>\n"
}

/// Landed and dropped over all parts of a campaign.
pub fn totals(c: &Campaign) -> (usize, usize) {
    c.parts
        .iter()
        .fold((0, 0), |(ok, n), p| (ok + p.successes, n + p.trials))
}

/// The table of a sweep: per part and value, the rate and D*; then all parts.
pub fn sweep_table(field: &str, values: &[String], campaigns: &[Campaign]) -> String {
    level_table(
        &format!("{field}: success rate (D*, mm) per value"),
        values,
        campaigns,
        &|r| format!("{:.0}% ({:.1})", r.rate * 100.0, r.d_star_mm),
        &|c| {
            let (ok, n) = totals(c);
            format!("{ok}/{n} ({:.0}%)", 100.0 * ok as f64 / n.max(1) as f64)
        },
    )
}

/// The in-hand errors of a sweep: per part and level, after the pick and after the regrasp
/// (the landed trials), mm; then all parts.
pub fn sweep_regrasp_table(field: &str, values: &[String], campaigns: &[Campaign]) -> String {
    let cell = |pick: f64, regrasp: Option<f64>| {
        regrasp.map_or(format!("{pick:.2} -> -"), |r| {
            format!("{pick:.2} -> {r:.2}")
        })
    };
    level_table(
        &format!("{field}: in-hand error after the pick -> after the regrasp, mm (landed trials)"),
        values,
        campaigns,
        &|r| cell(r.pick_position_error_mm, r.regrasp_position_error_mm),
        &|c| {
            let (pick, regrasp) = pooled_errors(c);
            cell(pick, regrasp)
        },
    )
}

/// A table of a sweep: `title`, a column per level, a row per part (`cell`, or "infeasible"),
/// and the row of all parts (`all`).
fn level_table(
    title: &str,
    values: &[String],
    campaigns: &[Campaign],
    cell: &dyn Fn(&PartResult) -> String,
    all: &dyn Fn(&Campaign) -> String,
) -> String {
    let parts = campaigns.first().map_or(&[][..], |c| &c.parts[..]);
    let w = parts.iter().map(|p| p.part.len()).fold(6, usize::max);
    let mut s = format!("{title}\n{:<w$}", "part");
    for v in values {
        s += &format!(" {v:>16}");
    }
    s += "\n";
    for (i, p) in parts.iter().enumerate() {
        s += &format!("{:<w$}", p.part);
        for c in campaigns {
            let r = &c.parts[i];
            let text = match r.infeasible {
                Some(_) => "infeasible".to_string(),
                None => cell(r),
            };
            s += &format!(" {text:>16}");
        }
        s += "\n";
    }
    s += &format!("{:<w$}", "all");
    for c in campaigns {
        s += &format!(" {:>16}", all(c));
    }
    s + "\n"
}

/// Over all parts of a campaign: the mean in-hand error after the pick (all trials) and after
/// the regrasp (landed trials), mm.
fn pooled_errors(c: &Campaign) -> (f64, Option<f64>) {
    let live = || c.parts.iter().filter(|p| p.infeasible.is_none());
    let trials: usize = live().map(|p| p.trials).sum();
    let pick = live()
        .map(|p| p.pick_position_error_mm * p.trials as f64)
        .sum::<f64>();
    let (landed, regrasp) = live().fold((0, 0.0), |(n, e), p| {
        (
            n + p.successes,
            e + p.regrasp_position_error_mm.unwrap_or(0.0) * p.successes as f64,
        )
    });
    (
        pick / trials.max(1) as f64,
        (landed > 0).then(|| regrasp / landed as f64),
    )
}

/// A line plot of a sweep (SVG): the success rate against the values, a line per part and the
/// rate over all parts in black.
pub fn sweep_svg(field: &str, values: &[String], campaigns: &[Campaign]) -> String {
    line_plot(
        &format!("placement success against {field}"),
        (1.0, 0.2, "%", 100.0),
        values,
        campaigns,
        &|p| Some(p.rate),
        &|c| {
            let (ok, n) = totals(c);
            Some(ok as f64 / n.max(1) as f64)
        },
    )
}

/// A line plot of a sweep's in-hand error after the regrasp (SVG, mm, the landed trials): a
/// line per part, all parts in black, and the error after the pick over all parts dashed.
pub fn sweep_regrasp_svg(field: &str, values: &[String], campaigns: &[Campaign]) -> String {
    let worst = (campaigns.iter())
        .flat_map(|c| {
            let pick = pooled_errors(c).0;
            (c.parts.iter())
                .filter_map(|p| p.regrasp_position_error_mm)
                .chain([pick])
        })
        .fold(0.0, f64::max);
    // Five grid steps of 1, 2 or 5 × 10^k mm covering the worst.
    let raw = (worst / 5.0).max(1e-3);
    let p10 = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p10)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p10);
    let mut svg = line_plot(
        &format!("in-hand error after the regrasp (mm) against {field}"),
        (5.0 * step, step, " mm", 1.0),
        values,
        campaigns,
        &|p| p.regrasp_position_error_mm,
        &|c| pooled_errors(c).1,
    );
    // The pick's error over all parts, for scale: what the jig was given.
    let picks: Vec<Option<f64>> = campaigns.iter().map(|c| Some(pooled_errors(c).0)).collect();
    let dashed = plot_geometry(values.len(), 5.0 * step)
        .polyline(&picks, "#000", 1.5, "pick")
        .replace("<polyline", "<polyline stroke-dasharray=\"6,4\"");
    svg.truncate(svg.len() - "</svg>\n".len());
    svg + &dashed + "</svg>\n"
}

/// Where a line plot puts its points.
struct Geometry {
    left: f64,
    top: f64,
    plot_w: f64,
    plot_h: f64,
    levels: usize,
    y_max: f64,
}

fn plot_geometry(levels: usize, y_max: f64) -> Geometry {
    let (w, h, left, right, bottom, top) = (640.0, 360.0, 50.0, 90.0, 40.0, 30.0);
    Geometry {
        left,
        top,
        plot_w: w - left - right,
        plot_h: h - bottom - top,
        levels,
        y_max,
    }
}

impl Geometry {
    fn x(&self, k: usize) -> f64 {
        self.left + self.plot_w * (k as f64 + 0.5) / self.levels.max(1) as f64
    }

    fn y(&self, v: f64) -> f64 {
        self.top + self.plot_h * (1.0 - v / self.y_max)
    }

    /// A labelled line through the levels' values (a level without one is skipped).
    fn polyline(&self, values: &[Option<f64>], colour: &str, width: f64, label: &str) -> String {
        let points: Vec<(f64, f64)> = (values.iter().enumerate())
            .filter_map(|(k, v)| v.map(|v| (self.x(k), self.y(v))))
            .collect();
        let Some(&(lx, ly)) = points.last() else {
            return String::new();
        };
        let path: Vec<String> = points
            .iter()
            .map(|(a, b)| format!("{a:.1},{b:.1}"))
            .collect();
        format!(
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{width}\"/>\
             <text x=\"{}\" y=\"{}\" fill=\"{colour}\">{label}</text>\n",
            path.join(" "),
            lx + 6.0,
            ly + 4.0
        )
    }
}

/// A line plot against a sweep's levels: one line per part of `per_part` (none where it is
/// infeasible or has no value), `all` in black; the y axis from 0 to `y_max` in steps of
/// `step`, labelled `value × scale` and `unit`.
fn line_plot(
    title: &str,
    (y_max, step, unit, scale): (f64, f64, &str, f64),
    values: &[String],
    campaigns: &[Campaign],
    per_part: &dyn Fn(&PartResult) -> Option<f64>,
    all: &dyn Fn(&Campaign) -> Option<f64>,
) -> String {
    const COLOURS: [&str; 10] = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
        "#bcbd22", "#17becf",
    ];
    let g = plot_geometry(values.len(), y_max);
    let (w, h, bottom) = (640.0, 360.0, 40.0);
    let (trials, seed) = campaigns.first().map_or((0, 0), |c| (c.trials, c.seed));
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <text x=\"{}\" y=\"18\" text-anchor=\"middle\">{title} ({trials} trials per part, seed {seed})</text>\n",
        w / 2.0
    );
    let ticks = (y_max / step).round() as usize;
    for k in 0..=ticks {
        let v = step * k as f64;
        let yy = g.y(v);
        s += &format!(
            "<line x1=\"{}\" y1=\"{yy}\" x2=\"{}\" y2=\"{yy}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}{unit}</text>\n",
            g.left,
            g.left + g.plot_w,
            g.left - 6.0,
            yy + 4.0,
            (v * scale * 1e3).round() / 1e3
        );
    }
    for (k, v) in values.iter().enumerate() {
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{v}</text>\n",
            g.x(k),
            h - bottom + 16.0
        );
    }
    let parts = campaigns.first().map_or(0, |c| c.parts.len());
    for i in 0..parts {
        // A value where the part is infeasible has no point: nothing was dropped.
        let points: Vec<Option<f64>> = (campaigns.iter())
            .map(|c| {
                Some(&c.parts[i])
                    .filter(|p| p.infeasible.is_none())
                    .and_then(per_part)
            })
            .collect();
        s += &g.polyline(
            &points,
            COLOURS[i % COLOURS.len()],
            1.5,
            &format!("({})", label(&campaigns[0].parts[i].part)),
        );
    }
    let all: Vec<Option<f64>> = campaigns.iter().map(all).collect();
    s += &g.polyline(&all, "#000", 3.0, "all");
    s + "</svg>\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::config::PartCatalog;

    #[test]
    fn same_seed_same_campaign() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let cell = CellConfig::load(&root.join("config/cell.toml")).unwrap();
        let catalog = PartCatalog::load_dir(&root.join("config/parts")).unwrap();
        // The plan as the planner makes it (a dev-dependency: the twin itself reads plan files).
        let planner = softjig_planner::plan::Planner::new(&cell);
        let part = Part::build(catalog.get("g").unwrap(), 2.0 * planner.jig.ring_radius).unwrap();
        let plan = planner.plan(&part, cell.planner.lambda).unwrap();
        let plans = [PlanSummary {
            part: plan.part.clone(),
            d_star_mm: plan.d_star_mm,
            spp: plan.spp,
            ddp: plan.ddp,
            feasible: true,
            reasons: Vec::new(),
            regrasp: None,
        }];
        let parts = [catalog.get("g").unwrap().clone()];
        let run_once = |threads| {
            run(
                &cell,
                &parts,
                &plans,
                3,
                11,
                WhatIf::None,
                threads,
                &|_, _| {},
            )
            .unwrap()
        };
        let (a, b) = (run_once(2), run_once(1));
        assert_eq!(a, b, "same seed, same result on 1 or 2 threads");
        assert_eq!(a.parts[0].trials, 3);
        let other = run(&cell, &parts, &plans, 3, 12, WhatIf::None, 2, &|_, _| {}).unwrap();
        assert_ne!(
            a.parts[0].mean_position_error_mm,
            other.parts[0].mean_position_error_mm
        );
        assert!(svg(&a).contains("<rect") && table(&a).contains("g "));
        // A plan the planner called infeasible is reported in its place, and nothing dropped.
        let mut no = plans[0].clone();
        no.feasible = false;
        no.reasons = vec![softjig_shared::plan_file::ReasonSummary {
            code: "no_landing_seat".into(),
            message: "no seat lands 2 of 3 drops".into(),
        }];
        no.part = "g2".into();
        let both = [no, plans[0].clone()];
        let mut first = catalog.get("g").unwrap().clone();
        first.id = "g2".into();
        assert!(run(&cell, &parts, &both, 3, 11, WhatIf::None, 2, &|_, _| {}).is_err());
        let c = run(
            &cell,
            &[first, parts[0].clone()],
            &both,
            3,
            11,
            WhatIf::None,
            2,
            &|_, _| {},
        )
        .unwrap();
        assert_eq!(c.parts[0].trials, 0);
        assert_eq!(
            c.parts[0].infeasible.as_deref(),
            Some("no seat lands 2 of 3 drops")
        );
        assert_eq!(
            c.parts[1], a.parts[0],
            "the feasible part's trials are unchanged"
        );
        assert!(table(&c).contains("g2     infeasible: no seat lands"));
        assert!(svg(&c).contains(">infeasible<"));
        // A sweep's table and plot: a column and a point per value, the infeasible part's
        // cells said and left out of its line.
        let values = ["0.3".to_string(), "0.7".to_string()];
        let mut two = c.clone();
        two.parts.remove(0);
        let t = sweep_table("planner.lambda", &values, &[a.clone(), two]);
        assert_eq!(t.lines().count(), 4, "{t}");
        assert!(t.contains("0.3") && t.contains("all "), "{t}");
        let plot = sweep_svg("planner.lambda", &values, &[c.clone(), c.clone()]);
        assert_eq!(
            plot.matches("<polyline").count(),
            2,
            "g and all: g2 was infeasible at every value"
        );
        assert!(plot.contains(">0.7<"));
        // The in-hand errors: the pick's of every trial, the regrasp's of those that landed.
        let g = &a.parts[0];
        assert!(
            g.pick_position_error_mm > 0.0 && g.pick_angle_error_deg > 0.0,
            "{g:?}"
        );
        assert_eq!(
            g.regrasp_position_error_mm.is_some(),
            g.successes > 0,
            "{g:?}"
        );
        let rt = sweep_regrasp_table("twin.release_sigma_mm", &values, &[a.clone(), c.clone()]);
        assert_eq!(rt.lines().count(), 4, "{rt}");
        assert!(rt.contains(" -> "), "{rt}");
        let rp = sweep_regrasp_svg("twin.release_sigma_mm", &values, &[a.clone(), a.clone()]);
        assert_eq!(
            rp.matches("<polyline").count(),
            3,
            "g, all and the pick: {rp}"
        );
        assert!(rp.contains("stroke-dasharray"));
        // A feeder and fingers without error: the part is held where the cell believes at the
        // pick, and a regrasp without slip holds it exactly where it came to rest.
        let mut exact = cell.clone();
        exact.twin.release_sigma_mm = 0.0;
        exact.twin.release_sigma_deg = 0.0;
        exact.twin.grip_slip_mm = 0.0;
        exact.twin.grip_slip_deg = 0.0;
        let e = run(&exact, &parts, &plans, 1, 11, WhatIf::None, 1, &|_, _| {}).unwrap();
        let g = &e.parts[0];
        assert_eq!(
            (g.pick_position_error_mm, g.pick_angle_error_deg),
            (0.0, 0.0)
        );
        if g.successes == 1 {
            assert_eq!(g.regrasp_position_error_mm, Some(g.mean_position_error_mm));
        }
    }
}
