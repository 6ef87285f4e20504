//! `chemoswim plot`: a run's learning curves as PNG and SVG.

use anyhow::{Result, bail};
use chemoswim::hierarchy::train::{Metrics, TrainConfig, read_metrics};
use chemoswim::tools::plot::{Panel, curves};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The run folder (runs/<name>).
    run: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    let m = read_metrics(&a.run)?;
    if m.is_empty() {
        bail!("{}: metrics.jsonl holds no iterations yet", a.run.display());
    }
    let series = |f: &dyn Fn(&Metrics) -> f64| m.iter().map(|x| (x.iteration as f64, f(x))).collect::<Vec<_>>();
    let stat = |name: &'static str| move |x: &Metrics| x.stat(name).unwrap_or(0.0);
    // An upper-level run (its frozen config has `[high]`) reports its distance to the target
    // instead of the skills' pressure difference and rotation. Without a readable config,
    // the statistics tell (runs written before skills stopped reporting a zero distance).
    let high = match TrainConfig::from_file(&a.run.join("config.toml")) {
        Ok(cfg) => cfg.high.is_some(),
        Err(_) => m.iter().any(|x| x.stat("distance_to_target").is_some_and(|d| d > 0.0)),
    };
    let panels = if high {
        vec![
            Panel { label: "mean distance to target", points: series(&stat("distance_to_target")), y_range: None },
            Panel { label: "mean reward", points: series(&|x| x.mean_reward), y_range: None },
            Panel { label: "policy entropy", points: series(&|x| x.update.entropy), y_range: None },
        ]
    } else {
        vec![
            Panel { label: "p_front - p_rear", points: series(&stat("pressure_difference")), y_range: None },
            Panel { label: "rotation rate", points: series(&stat("rotation_rate")), y_range: None },
            Panel { label: "centroid speed / (Omega L)", points: series(&stat("centroid_speed")), y_range: None },
            Panel { label: "mean reward", points: series(&|x| x.mean_reward), y_range: None },
        ]
    };
    let name = a.run.file_name().map_or("run".into(), |n| n.to_string_lossy().to_string());
    for f in curves(&a.run.join("learning-curves"), &name, "iteration", &panels)? {
        println!("{}", f.display());
    }
    Ok(())
}
