//! `chemoswim eval-skill`: a trained skill's speed, turning and stroke, with pictures.

use crate::args::{Format, print_json};
use anyhow::Result;
use chemoswim::hierarchy::train::Policy;
use chemoswim::tools::{plot, skill};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The policy folder (policies/<name> or runs/<name>/policy).
    #[arg(long)]
    policy: PathBuf,
    /// Steps measured after the warm-up (whole strokes within them).
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Warm-up steps before measuring.
    #[arg(long, default_value_t = 100)]
    warmup: usize,
    /// Write snapshots of one stroke with the flow (PNG and SVG) to this path stem.
    #[arg(long)]
    picture: Option<PathBuf>,
    /// Write a GIF of two strokes to this file.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Sample the actions from the policy (with this seed) instead of taking its mean.
    #[arg(long)]
    stochastic: Option<u64>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

pub fn run(a: Args) -> Result<()> {
    let p = Policy::load(&a.policy)?;
    let (report, rec) = skill::evaluate(&p, a.warmup, a.steps, a.stochastic)?;
    let name = p.meta.config.name.clone();
    if let Some(stem) = a.picture {
        let mut frames = skill::stroke_frames(&p, &rec, a.warmup, report.period_steps, 6)?;
        let last = frames.len() - 1;
        frames.iter_mut().take(last).for_each(|f| f.arrows.clear());
        let title = format!("{name}: one stroke ({} steps), flow of the last snapshot", report.period_steps);
        for f in plot::snapshots(&stem, &title, &frames)? {
            eprintln!("wrote {}", f.display());
        }
    }
    if let Some(path) = a.gif {
        let frames = skill::stroke_frames(&p, &rec, a.warmup, 2 * report.period_steps, 2 * report.period_steps)?;
        plot::gif(&path, &name, &frames, 100)?;
        eprintln!("wrote {}", path.display());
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
