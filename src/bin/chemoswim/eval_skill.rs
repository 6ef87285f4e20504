//! `chemoswim eval-skill`: a trained skill's speed, turning and stroke, with pictures.

use crate::args::{Format, MediumArgs, print_json};
use anyhow::{Context, Result};
use chemoswim::hierarchy::train::Policy;
use chemoswim::sim::stokes::Medium;
use chemoswim::tools::{plot, skill};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The policy folder (policies/<name> or runs/<name>/policy); with --alphas, repeat it to
    /// compare several skills.
    #[arg(long, required = true)]
    policy: Vec<PathBuf>,
    /// Steps measured after the warm-up (whole strokes within them).
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Warm-up steps before measuring.
    #[arg(long, default_value_t = 100)]
    warmup: usize,
    /// Write snapshots of one stroke with the flow (PNG and SVG) to this path stem (with
    /// --side-by-side: the pair at six times of the run, without the flow).
    #[arg(long)]
    picture: Option<PathBuf>,
    /// Write a GIF of two strokes to this file (with --side-by-side: of the pair, every other
    /// step of the run).
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Write the run step by step (time, pose, shape variables, actions, rewards, null flags)
    /// to <TRACE>.csv and the shape variables over the last two strokes to <TRACE>.png/.svg.
    #[arg(long, conflicts_with_all = ["alphas", "side_by_side"])]
    trace: Option<PathBuf>,
    /// Sample the actions from the policy (with this seed) instead of taking its mean.
    #[arg(long)]
    stochastic: Option<u64>,
    /// Swim in this scenario instead of the one the skill was trained in (its walls, channel,
    /// flow and start; e.g. a free-space skill between the walls of a confined one's). It must
    /// have the skill's swimmer and sensors.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Evaluate in this medium instead of the one the skill was trained in (a skill trained in
    /// water, swum in the gel).
    #[command(flatten)]
    medium: MediumArgs,
    /// Evaluate every policy in the Brinkman medium at each of these resistances (0: the
    /// Newtonian fluid) and print a table; with --figure, draw the speeds against alpha.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["medium", "alpha", "picture", "gif"])]
    alphas: Option<Vec<f64>>,
    /// With --alphas: write the speeds against alpha (PNG and SVG) to this path stem.
    #[arg(long, requires = "alphas")]
    figure: Option<PathBuf>,
    /// Swim two copies of the skill side by side in one fluid, this far apart (units of L):
    /// their speeds against one alone and the phase lag of their strokes at the start and end.
    #[arg(long, conflicts_with_all = ["alphas", "stochastic"])]
    side_by_side: Option<f64>,
    /// With --side-by-side: start the second copy this many steps into its stroke.
    #[arg(long, default_value_t = 0, requires = "side_by_side")]
    offset: usize,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

/// The policy with its scenario's medium replaced by `m`.
fn in_medium(mut p: Policy, m: Medium) -> Result<Policy> {
    let sc = p.meta.config.scenario.as_mut().ok_or_else(|| anyhow::anyhow!("the policy's config has no scenario"))?;
    sc.medium = m;
    sc.validate()?;
    Ok(p)
}

/// The policy with its training scenario replaced by the scenario file `path`.
fn in_scenario(mut p: Policy, path: &std::path::Path) -> Result<Policy> {
    let (_, new) = chemoswim::env::Scenario::read(path).context("--scenario")?;
    let old = p.meta.config.scenario()?;
    if new.swimmer != old.swimmer || new.env.sensors != old.env.sensors {
        anyhow::bail!(
            "--scenario {}: the skill {} was trained on another swimmer or other sensors than this scenario has",
            path.display(),
            p.meta.config.name
        );
    }
    p.meta.config.scenario = Some(new);
    Ok(p)
}

/// One row of `--alphas`.
#[derive(serde::Serialize)]
struct MediumRow {
    policy: String,
    alpha: f64,
    report: skill::SkillReport,
}

/// `--alphas`: every policy at every resistance.
fn sweep(a: &Args, alphas: &[f64]) -> Result<()> {
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    for dir in &a.policy {
        let p = Policy::load(dir)?;
        let name = p.meta.config.name.clone();
        let mut points = Vec::new();
        for &alpha in alphas {
            let m = if alpha == 0.0 { Medium::Newtonian } else { Medium::Brinkman { alpha } };
            let q = in_medium(Policy::load(dir)?, m)?;
            let (report, _) = skill::evaluate(&q, a.warmup, a.steps, a.stochastic)
                .with_context(|| format!("{} at alpha = {alpha}", dir.display()))?;
            eprintln!(
                "{name} at alpha = {alpha}: speed {:.5}, rotation {:+.5}, null {:.3}",
                report.speed, report.rotation_rate, report.null_fraction
            );
            points.push((alpha, report.speed));
            rows.push(MediumRow { policy: dir.display().to_string(), alpha, report });
        }
        lines.push((name, points));
    }
    if let Some(stem) = &a.figure {
        let title = "Swimming speed against the medium's resistance (deterministic policies)";
        for f in plot::series(stem, title, "alpha (1 / L; 0: Newtonian)", "speed (Omega_hat L)", &lines)? {
            eprintln!("wrote {}", f.display());
        }
    }
    match a.format {
        Format::Json => print_json(&rows)?,
        Format::Text => {
            println!("{:<40} {:>7} {:>9} {:>10} {:>6}", "policy", "alpha", "speed", "rotation", "null");
            for r in &rows {
                println!(
                    "{:<40} {:>7} {:>9.5} {:>+10.5} {:>6.3}",
                    r.policy, r.alpha, r.report.speed, r.report.rotation_rate, r.report.null_fraction
                );
            }
        }
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    if let Some(alphas) = a.alphas.clone() {
        return sweep(&a, &alphas);
    }
    let [dir] = a.policy.as_slice() else {
        anyhow::bail!("give one --policy (several only with --alphas)");
    };
    let mut p = Policy::load(dir)?;
    if let Some(path) = &a.scenario {
        p = in_scenario(p, path)?;
    }
    if let Some(m) = a.medium.medium()? {
        p = in_medium(p, m)?;
    }
    if let Some(d) = a.side_by_side {
        let r = skill::side_by_side(&p, d, a.offset, a.warmup, a.steps)?;
        if let Some(path) = &a.gif {
            let frames = r.frames(3);
            let groups: Vec<&[plot::Frame]> = frames.iter().map(|f| f.as_slice()).collect();
            let title = format!("{}: two in one fluid, {d} L apart", p.meta.config.name);
            plot::gif_of_groups(path, &title, &groups, 90)?;
            eprintln!("wrote {}", path.display());
        }
        if let Some(stem) = &a.picture {
            let every = (r.vertices.len() / 5).max(1);
            let frames: Vec<plot::Frame> = r.frames(every).into_iter().flatten().collect();
            let title = format!("{}: two in one fluid, {d} L apart, six times of the run", p.meta.config.name);
            for f in plot::snapshots(stem, &title, &frames)? {
                eprintln!("wrote {}", f.display());
            }
        }
        match a.format {
            Format::Json => print_json(&r)?,
            Format::Text => println!(
                "{}: two side by side {} L apart in one fluid (second {} steps ahead): speeds {:.5} and {:.5} (alone {:.5}), rotation {:+.5} / {:+.5}, phase lag {:+.3} -> {:+.3} of the {}-step stroke, {:.3} L apart at the end, null {:.3} / {:.3}",
                p.meta.config.name,
                r.distance,
                r.offset_steps,
                r.speeds[0],
                r.speeds[1],
                r.alone_speed,
                r.rotation_rates[0],
                r.rotation_rates[1],
                r.phase_lag[0],
                r.phase_lag[1],
                r.period_steps,
                r.final_distance,
                r.null_fraction[0],
                r.null_fraction[1]
            ),
        }
        return Ok(());
    }
    let (report, rec) = skill::evaluate(&p, a.warmup, a.steps, a.stochastic)?;
    let name = p.meta.config.name.clone();
    if let Some(stem) = a.picture {
        let mut frames = skill::stroke_frames(&p, &rec, a.warmup, report.period_steps, 6)?;
        let last = frames.len() - 1;
        frames.iter_mut().take(last).for_each(|f| f.arrows.clear());
        let flow = if frames[last].arrows.is_empty() { "between walls" } else { "flow of the last snapshot" };
        let title = format!("{name}: one stroke ({} steps), {flow}", report.period_steps);
        for f in plot::snapshots(&stem, &title, &frames)? {
            eprintln!("wrote {}", f.display());
        }
    }
    if let Some(path) = a.gif {
        let frames = skill::stroke_frames(&p, &rec, a.warmup, 2 * report.period_steps, 2 * report.period_steps)?;
        plot::gif(&path, &name, &frames, 100)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(stem) = a.trace {
        let csv = stem.with_extension("csv");
        chemoswim::util::fs::write_atomic(&csv, rec.to_csv().as_bytes()).with_context(|| csv.display().to_string())?;
        eprintln!("wrote {}", csv.display());
        // The last two strokes, each shape variable against time.
        let from = rec.thetas.len().saturating_sub(2 * report.period_steps + 1);
        let lines: Vec<(String, Vec<(f64, f64)>)> = (0..rec.thetas[0].len())
            .map(|j| {
                let points = (from..rec.thetas.len()).map(|k| (k as f64 * rec.rl_step, rec.thetas[k][j])).collect();
                (format!("theta_{}", j + 1), points)
            })
            .collect();
        let title = format!("{name}: the shape over two strokes ({} steps each)", report.period_steps);
        for f in plot::series(&stem, &title, "time (1 / Omega_hat)", "shape variable", &lines)? {
            eprintln!("wrote {}", f.display());
        }
    }
    match a.format {
        Format::Json => print_json(&report)?,
        Format::Text => println!(
            "{name}: speed {:.5} Omega_hat L (direction {:+.3} rad), path speed {:.5}, rotation rate {:+.5}, mean reward {:+.4}, {} strokes of {} steps, null {:.3}",
            report.speed,
            report.direction,
            report.path_speed,
            report.rotation_rate,
            report.mean_reward,
            report.strokes,
            report.period_steps,
            report.null_fraction
        ),
    }
    Ok(())
}
