//! `chemoswim eval` and `chemoswim sweep`: chemotaxis scenarios under the learned upper level
//! or the coarse baseline, one evaluation or one per value of a parameter.

use crate::args::{BackendArg, Format, choose_backend, print_json};
use crate::slurm::{self, Missing, SlurmArgs};
use anyhow::{Context, Result, bail};
use chemoswim::env::Scenario;
use chemoswim::hierarchy::primitives::{Primitives, default_primitives_of, load_primitives};
use chemoswim::hierarchy::train::Policy;
use chemoswim::rl::artifact::file_crc32;
use chemoswim::sim::swimmer::Topology;
use chemoswim::tools::evaluate::{
    self, ChunkAction, Chunking, Chunks, Controller, EvalOptions, EvalReport, SweepChunks,
};
use chemoswim::tools::slurm::Task;
use std::path::PathBuf;

/// What `eval` and `sweep` share: the controller, the primitives, the samples and where they run.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// A trained upper-level policy (runs/<name>/policy of a `[high]` training run, or
    /// policies/*-chemotaxis); without it the coarse baseline runs.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Take the learned level's most probable adjustment instead of drawing it from the
    /// policy's distribution (seeded by --seed), the default: the argmax policy tends to
    /// orbit the source (README).
    #[arg(long)]
    deterministic: bool,
    /// The primitives' policy folders (chain: forward,left-forward; ring: one); default the
    /// shipped ones in policies/.
    #[arg(long, value_delimiter = ',')]
    primitives: Option<Vec<PathBuf>>,
    /// Samples (swimmers side by side; per value in a sweep).
    #[arg(long, default_value_t = 30)]
    samples: usize,
    /// Seed of the starts (with the scenario's jitter) and the draws (the same for every
    /// value of a sweep).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// CPU threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Where the swimmers run: cpu, gpu, or auto (the GPU when there is a hardware adapter).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Baseline: rerun the coarse step every this many high-level steps (the authors' code
    /// reruns it every 20; 1 = every step).
    #[arg(long, default_value_t = 20)]
    reselect_every: usize,
    /// With a confined skill among --primitives: the squeeze reflex fires also when a vertex
    /// comes within this distance of a wall or the plate (units of the scenario's length), not
    /// only on a stroke refused there (hard contact rarely refuses).
    #[arg(long)]
    squeeze_reach: Option<f64>,
    /// Run the samples this many at a time, each finished chunk written to the output folder
    /// at once (default: all at once). The result does not depend on it.
    #[arg(long)]
    chunk: Option<usize>,
    /// Go on from the chunks (and, in a sweep, the values) already in the output folder, after
    /// an interruption; the folder's plan.json must describe this same evaluation.
    #[arg(long)]
    resume: bool,
    /// One piece alone, `V:C` (value V's chunk C): what an array task of --slurm runs.
    #[arg(long, hide = true)]
    piece: Option<String>,
    /// Put the written chunks together, running nothing (`chemoswim collect`).
    #[arg(skip)]
    pub collect: bool,
}

impl EvalArgs {
    /// The controller and the options of an evaluation.
    fn resolve(&self) -> Result<(Controller, EvalOptions)> {
        if self.deterministic && self.policy.is_none() {
            bail!("--deterministic needs --policy (the baseline has no actions to choose)");
        }
        let controller = match &self.policy {
            Some(dir) => Controller::Learned {
                policy: Box::new(Policy::load(dir).context("--policy")?),
                dir: dir.clone(),
                sampled: !self.deterministic,
            },
            None => Controller::Baseline { reselect_every: self.reselect_every },
        };
        let gpu = choose_backend(self.backend)?;
        let opts = EvalOptions {
            samples: self.samples,
            seed: self.seed,
            threads: self.threads,
            gpu,
            progress: true,
            squeeze_reach: self.squeeze_reach,
        };
        Ok((controller, opts))
    }

    /// The primitives of `topology`: `--primitives` or the shipped ones.
    fn primitives(&self, topology: Topology) -> chemoswim::Result<Primitives> {
        load_primitives(topology, &self.primitive_dirs(topology))
    }

    fn primitive_dirs(&self, topology: Topology) -> Vec<PathBuf> {
        self.primitives.clone().unwrap_or_else(|| default_primitives_of(topology, false))
    }

    /// Without `--primitives`, the shipped ones of the scenario's body (an extensible ring's
    /// own skill), named as if given.
    fn for_body(mut self, sc: &Scenario) -> Self {
        if self.primitives.is_none() {
            self.primitives = Some(default_primitives_of(sc.swimmer.topology, sc.swimmer.extension.is_some()));
        }
        self
    }

    /// How the samples are split and kept; the plan records the primitives' folders and the
    /// checksums of their `policy.json` (which holds the networks' own).
    fn chunking(&self, topology: Topology) -> Result<Chunking> {
        if self.chunk == Some(0) {
            bail!("--chunk 0: give at least 1 sample per chunk");
        }
        let inputs = self
            .primitive_dirs(topology)
            .iter()
            .map(|d| {
                let crc = file_crc32(&d.join("policy.json")).context("--primitives")?;
                Ok(format!("{}: policy.json crc32 {crc:08x}", d.display()))
            })
            .collect::<Result<_>>()?;
        let action = if self.collect { ChunkAction::Collect } else { ChunkAction::Run };
        Ok(Chunking { chunk: self.chunk.unwrap_or(0), resume: self.resume, inputs, action })
    }

    /// `--piece V:C`.
    fn piece(&self) -> Result<Option<(usize, usize)>> {
        let Some(p) = &self.piece else { return Ok(None) };
        let parsed = p.split_once(':').and_then(|(v, c)| Some((v.parse().ok()?, c.parse().ok()?)));
        parsed.map(Some).with_context(|| format!("--piece {p}: expected V:C (a value's index and a chunk's)"))
    }
}

/// The tasks of a job over `values` values of `chunks` chunks each, in the order the pieces
/// are listed (value by value): task `v * chunks + c` runs value `v`'s chunk `c`.
fn piece_tasks(values: &[String], chunks: usize, samples: usize, chunk: usize) -> Vec<Task> {
    let mut tasks = Vec::new();
    for (v, value) in values.iter().enumerate() {
        for c in 0..chunks {
            let (first, last) = (c * chunk, ((c + 1) * chunk).min(samples));
            tasks.push(Task {
                args: vec!["--piece".into(), format!("{v}:{c}")],
                label: format!("{value}samples {first}..{last}"),
            });
        }
    }
    tasks
}

/// The task indices of missing pieces (value, chunk) in a job of `chunks` chunks per value.
fn missing_tasks(pieces: &[(usize, usize)], chunks: usize) -> Missing {
    Missing(pieces.iter().map(|&(v, c)| v * chunks + c).collect())
}

#[derive(clap::Args)]
pub struct EvalCmd {
    /// The scenario (configs/scenarios/*.toml).
    #[arg(long)]
    scenario: PathBuf,
    #[command(flatten)]
    pub eval: EvalArgs,
    #[command(flatten)]
    slurm: SlurmArgs,
    /// Output folder (default runs/eval-<scenario>).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

pub fn run(mut a: EvalCmd) -> Result<Option<Missing>> {
    let (_, sc) = Scenario::read(&a.scenario)?;
    a.eval = a.eval.for_body(&sc);
    let topology = sc.swimmer.topology;
    // Read the primitives once up front: a bad folder fails before any sample runs.
    a.eval.primitives(topology).context("--primitives")?;
    let (controller, opts) = a.eval.resolve()?;
    let mut chunking = a.eval.chunking(topology)?;
    let dir = a.output.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("eval-{}", sc.name)));
    let load = |topology: Topology| a.eval.primitives(topology);
    let chunks = evaluate::chunk_count(opts.samples, &chunking);
    if a.slurm.slurm {
        evaluate::prepare_chunks(&sc, &opts, &controller, &chunking, &dir)
            .with_context(|| format!("--output {}", dir.display()))?;
        let tasks = piece_tasks(&[String::new()], chunks, opts.samples, evaluate::chunk_size(opts.samples, &chunking));
        let name = format!("chemoswim-eval-{}", sc.name);
        if !slurm::submit(&a.slurm, &name, &dir.join("slurm"), slurm::command_without_slurm(), tasks, Some(&dir))? {
            return Ok(None);
        }
        chunking.action = ChunkAction::Collect;
    } else if let Some((v, c)) = a.eval.piece()? {
        if v != 0 {
            bail!("--piece {v}:{c}: an evaluation has one value (0)");
        }
        chunking.action = ChunkAction::Only(c);
    }
    let report = evaluate::run_chunks(&sc, &load, &opts, &controller, &chunking, Some(&dir))
        .with_context(|| format!("--output {}", dir.display()))?;
    let (report, traj) = match report {
        Chunks::Done(report, traj) => (report, traj),
        Chunks::Ran => return Ok(None),
        Chunks::Missing(m) => {
            return Ok(Some(missing_tasks(&m.into_iter().map(|c| (0, c)).collect::<Vec<_>>(), chunks)));
        }
    };
    for f in evaluate::write_outputs(&dir, &sc, &report, &traj).context("--output")? {
        eprintln!("wrote {}", f.display());
    }
    match a.format {
        Format::Json => print_json(&report)?,
        Format::Text => print_eval(&report),
    }
    Ok(None)
}

#[derive(clap::Args)]
pub struct SweepCmd {
    /// The scenario (configs/scenarios/*.toml).
    #[arg(long)]
    scenario: PathBuf,
    /// Dotted key into the scenario file: `flow.speed`, `env.field.sources.1.strength`,
    /// `env.field.sources.0.path.omega`.
    #[arg(long)]
    param: String,
    /// The values (comma separated; negative ones as well: `--values -1,0,1`).
    #[arg(long, value_delimiter = ',', required = true, allow_negative_numbers = true)]
    values: Vec<f64>,
    /// Swimming speed U for the x axis (value / U); default for keys ending in `speed`:
    /// the shipped primitive's measured speed (chain 0.0231, ring 0.0111).
    #[arg(long)]
    speed: Option<f64>,
    #[command(flatten)]
    pub eval: EvalArgs,
    #[command(flatten)]
    slurm: SlurmArgs,
    /// Output folder (default runs/sweep-<scenario>-<param>).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
}

pub fn run_sweep(mut a: SweepCmd) -> Result<Option<Missing>> {
    let (text, sc) = Scenario::read(&a.scenario)?;
    a.eval = a.eval.for_body(&sc);
    let (controller, opts) = a.eval.resolve()?;
    // The x axis in units of the swimming speed when the swept value is a speed.
    let speed = a
        .speed
        .or_else(|| a.param.ends_with("speed").then(|| evaluate::reference_speed(sc.swimmer.topology)).flatten());
    let load = |topology: Topology| a.eval.primitives(topology);
    let param = &a.param;
    let dir = a.output.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{}-{param}", sc.name)));
    let mut chunking = a.eval.chunking(sc.swimmer.topology)?;
    let chunks = evaluate::chunk_count(opts.samples, &chunking);
    let mut piece = a.eval.piece()?;
    if a.slurm.slurm {
        evaluate::sweep_pieces(&text, param, &a.values, &opts, &controller, &dir, &chunking)
            .with_context(|| format!("--param {param}"))?;
        let values: Vec<String> = a.values.iter().map(|v| format!("{param}={v}, ")).collect();
        let tasks = piece_tasks(&values, chunks, opts.samples, evaluate::chunk_size(opts.samples, &chunking));
        let name = format!("chemoswim-sweep-{}", sc.name);
        if !slurm::submit(&a.slurm, &name, &dir.join("slurm"), slurm::command_without_slurm(), tasks, Some(&dir))? {
            return Ok(None);
        }
        chunking.action = ChunkAction::Collect;
        piece = None;
    }
    let outcome =
        evaluate::sweep_chunks(&text, param, &a.values, speed, &load, &opts, &controller, &dir, &chunking, piece)
            .with_context(|| format!("--param {param}"))?;
    let rows = match outcome {
        SweepChunks::Done(rows) => rows,
        SweepChunks::Ran => return Ok(None),
        SweepChunks::Missing(m) => return Ok(Some(missing_tasks(&m, chunks))),
    };
    eprintln!("wrote {}/sweep.csv, sweep.json, sweep.png, sweep.svg", dir.display());
    match a.format {
        Format::Json => print_json(&rows)?,
        Format::Text => {
            println!("{:>10} {:>8} {:>8} {:>10} {:>10}", param, "ratio", "success", "time", "tracking");
            let opt = |v: Option<f64>, p: usize| v.map_or("-".into(), |x| format!("{x:.p$}"));
            for r in &rows {
                println!(
                    "{:>10} {:>8} {:>7.0}% {:>10} {:>10}",
                    r.value,
                    opt(r.ratio, 2),
                    100.0 * r.report.success_rate,
                    opt(r.report.mean_time_to_target, 1),
                    opt(r.report.mean_tracking_error, 3)
                );
            }
        }
    }
    Ok(None)
}

/// Prints an evaluation as text: the summary line, then one line per sample.
fn print_eval(report: &EvalReport) {
    println!(
        "{} ({}): success {}/{} = {:.0} %, mean time to target {}, {:.1} s",
        report.scenario,
        report.controller,
        report.outcomes.iter().filter(|o| o.success).count(),
        report.samples,
        100.0 * report.success_rate,
        report.mean_time_to_target.map_or("-".into(), |t| format!("{t:.1}")),
        report.wall_seconds
    );
    for o in &report.outcomes {
        let end = if o.success {
            "target"
        } else if o.captured_by_disturbance {
            "disturbed"
        } else if o.failure.is_some() {
            "failed"
        } else {
            "timeout"
        };
        println!(
            "  sample {:>2}: {:<9} time {:>7}  closest {:.3}  final {:.3}  null {}",
            o.sample,
            end,
            o.time_to_target.map_or("-".into(), |t| format!("{t:.1}")),
            o.min_distance,
            o.final_distance,
            o.null_fraction.map_or("-".into(), |f| format!("{f:.2}"))
        );
    }
    for o in report.outcomes.iter().filter(|o| o.failure.is_some()) {
        println!("  sample {} stopped: {}", o.sample, o.failure.as_deref().unwrap_or_default());
    }
    if let (Some(e), Some(u)) = (report.mean_tracking_error, report.source_speed) {
        println!("  moving target at {u:.2e} L Omega_hat: mean tracking error {e:.3} after capture");
    }
}
