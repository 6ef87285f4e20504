//! The `chemoswim` command line: thin wrappers that parse arguments and call the library.

use anyhow::{Context, Result, bail};
use chemoswim::batch::SolveChoice;
use chemoswim::tools::bench::{self, BenchBackend, BenchConfig};
use chemoswim::sim::config::SimulateConfig;
use chemoswim::env::{EnvBackend, Scenario};
use chemoswim::tools::evaluate::EvalOptions;
use chemoswim::gpu::{GpuContext, GpuSolve};
use chemoswim::tools::plot::Panel;
use chemoswim::rl::config::TrainConfig;
use chemoswim::rl::train::{Metrics, Policy, RunOptions, read_metrics, train};
use chemoswim::tools::simulate;
use chemoswim::sim::stokes::krylov::GmresConfig;
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, Method, Solver};
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer, Topology};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(name = "chemoswim", version, about = "Articulated microswimmers in Stokes flow (3D regularized Stokeslets)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Text,
}

#[derive(Clone, Copy, ValueEnum)]
enum SwimmerArg {
    Chain,
    Ring,
}

impl From<SwimmerArg> for Topology {
    fn from(s: SwimmerArg) -> Self {
        match s {
            SwimmerArg::Chain => Topology::Chain,
            SwimmerArg::Ring => Topology::Ring,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum DiscArg {
    Nn,
    Plain,
}

#[derive(Clone, Copy, ValueEnum)]
enum BoundArg {
    Symmetric,
    Asymmetric,
}

#[derive(Subcommand)]
enum Command {
    /// Instantaneous rigid motion, pressures and residuals of one configuration.
    Kinematics {
        /// Swimmer topology.
        #[arg(long, value_enum)]
        swimmer: SwimmerArg,
        /// Number of hinges N (ring: number of vertices).
        #[arg(long)]
        hinges: usize,
        /// Shape angles, comma separated (default: straight chain / regular ring).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        theta: Option<Vec<f64>>,
        /// Hinge rates, comma separated (default: zero).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        rates: Option<Vec<f64>>,
        /// Direction of link 1 in the lab (radians).
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        heading: f64,
        /// Discretization method.
        #[arg(long, value_enum, default_value = "nn")]
        discretization: DiscArg,
        /// Force-point intervals per link.
        #[arg(long)]
        force_per_link: Option<usize>,
        /// Quadrature intervals per link (nn).
        #[arg(long)]
        quadrature_per_link: Option<usize>,
        /// Regularization eps in units of L.
        #[arg(long, default_value_t = 0.0025, allow_hyphen_values = true)]
        epsilon: f64,
        /// Joint bound the angles are checked against.
        #[arg(long, value_enum, default_value = "symmetric")]
        bound: BoundArg,
        /// alpha of the asymmetric bound.
        #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
        alpha: f64,
        /// Output format.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
    },
    /// Runs a prescribed gait and writes the trajectory (CSV) and a summary (JSON).
    Simulate {
        /// TOML config; without it a built-in travelling wave on the N = 9 chain.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder (overrides the config's `output`).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Backend: prescribed gaits (rates varying within an RL step) run on the CPU; `gpu`
        /// is refused, `auto` says it uses the CPU.
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendArg,
        /// Output format of the printed summary.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
    },
    /// Trains a skill with PPO (without --config: the N = 9 chain's forward skill).
    Train {
        /// Training config (TOML); see configs/skills/.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Continue this run folder from its last checkpoint (its frozen config is used).
        #[arg(long)]
        resume: Option<PathBuf>,
        /// Where run folders are created.
        #[arg(long, default_value = "runs")]
        runs: PathBuf,
        /// Override the config's iterations.
        #[arg(long)]
        iterations: Option<usize>,
        /// Override the run name.
        #[arg(long)]
        name: Option<PathBuf>,
        /// Backend of the swimmers: cpu (f64, default) or gpu (f32).
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendArg,
        /// Stop after this many iterations of this invocation (a checkpoint is written).
        #[arg(long)]
        stop_after: Option<usize>,
    },
    /// Draws a run's learning curves (pressure difference, rotation rate, centroid speed,
    /// reward against iteration) to RUN_DIR/learning-curves.png and .svg.
    Plot {
        /// The run folder (runs/<name>).
        run: PathBuf,
    },
    /// Evaluates a trained skill: deterministic policy from the straight start.
    EvalSkill {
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
    },
    /// Runs a chemotaxis scenario: all samples as one batch; prints the success rate, the
    /// mean time to target and the outcomes; writes trajectories.csv, report.json and a
    /// figure of the trajectories over the field. Without --policy: the coarse step alone.
    Eval {
        /// The scenario (configs/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        #[command(flatten)]
        eval: EvalArgs,
        /// Output folder (default runs/eval-<scenario>).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
    },
    /// Sweeps one scenario parameter (e.g. the vortex speed `flow.speed`, Fig. 5c, f): an
    /// evaluation per value (outputs in <output>/<param>=<value>/), then sweep.csv, sweep.json
    /// and a figure of the success rate against the value (against value / U for speeds).
    Sweep {
        /// The scenario (configs/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Dotted key into the scenario file: `flow.speed`, `env.field.sources.1.strength`,
        /// `env.field.sources.0.path.omega`.
        #[arg(long)]
        param: String,
        /// The values (comma separated).
        #[arg(long, value_delimiter = ',', required = true)]
        values: Vec<f64>,
        /// Swimming speed U for the x axis (value / U); default for keys ending in `speed`:
        /// the shipped primitive's measured speed (chain 0.0233, ring 0.0075).
        #[arg(long)]
        speed: Option<f64>,
        #[command(flatten)]
        eval: EvalArgs,
        /// Output folder (default runs/sweep-<scenario>-<param>).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
    },
    /// Times RL steps of a batch of swimmers on the CPU.
    Bench {
        /// Swimmer topology.
        #[arg(long, value_enum, default_value = "chain")]
        swimmer: SwimmerArg,
        /// Number of hinges (default 9 for the chain, 20 for the ring).
        #[arg(long)]
        hinges: Option<usize>,
        /// Swimmers in the batch.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// RL steps per repeat.
        #[arg(long, default_value_t = 50)]
        steps: usize,
        /// Timed repeats (median reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Backend: auto takes the GPU when an adapter exists.
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendArg,
        /// Sweep B over 1, 16, 256, 4096, 16384 (GPU) or threads over 1, 2 (CPU).
        #[arg(long)]
        sweep: bool,
        /// CPU backend: time the iterative (GMRES) solve instead of the direct one.
        #[arg(long)]
        iterative: bool,
        /// GPU backend: recompute the no-slip rows in every product instead of storing them.
        #[arg(long)]
        matrix_free: bool,
        /// Time environment steps of this scenario (sensors, rewards, info on top of the
        /// simulator) instead of the bare simulator; its swimmer replaces --swimmer/--hinges.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output format (json: one object per line).
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
}

/// What `eval` and `sweep` share: the controller, the primitives, the samples and where they run.
#[derive(clap::Args)]
struct EvalArgs {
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
    /// Where the swimmers run: cpu, gpu, or auto (the GPU when there is an adapter; chains
    /// only: the ring's `stop` bound rule and the `yield` and `constrain` contact rules are
    /// CPU only).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Baseline: rerun the coarse step every this many high-level steps (the authors' code
    /// reruns it every 20; 1 = every step).
    #[arg(long, default_value_t = 20)]
    reselect_every: usize,
}

impl EvalArgs {
    /// The controller and the options of an evaluation.
    fn resolve(&self) -> Result<(chemoswim::tools::evaluate::Controller, EvalOptions)> {
        if self.deterministic && self.policy.is_none() {
            bail!("--deterministic needs --policy (the baseline has no actions to choose)");
        }
        let controller = match &self.policy {
            Some(dir) => chemoswim::tools::evaluate::Controller::Learned {
                policy: Box::new(Policy::load(dir)?),
                dir: dir.clone(),
                sampled: !self.deterministic,
            },
            None => chemoswim::tools::evaluate::Controller::Baseline { reselect_every: self.reselect_every },
        };
        let gpu = choose_backend(self.backend)?;
        Ok((
            controller,
            EvalOptions { samples: self.samples, seed: self.seed, threads: self.threads, gpu, progress: true },
        ))
    }

    /// The primitives of `topology`: `--primitives` or the shipped ones.
    fn primitives(&self, topology: Topology) -> chemoswim::error::Result<chemoswim::hierarchy::chemotaxis::Primitives> {
        let dirs = self.primitives.clone().unwrap_or_else(|| chemoswim::tools::evaluate::default_primitives(topology));
        chemoswim::tools::evaluate::load_primitives(topology, &dirs)
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Auto,
    Cpu,
    Gpu,
}

/// Resolves `--backend`: `Some(device)` for the GPU, `None` for the CPU. `auto` says which
/// adapter it took; `gpu` without an adapter is an error.
fn choose_backend(arg: BackendArg) -> Result<Option<Arc<GpuContext>>> {
    match arg {
        BackendArg::Cpu => Ok(None),
        BackendArg::Gpu => match GpuContext::new()? {
            Some(ctx) => {
                eprintln!("backend: gpu ({})", ctx.adapter);
                Ok(Some(ctx))
            }
            None => bail!("--backend gpu: no GPU adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers)"),
        },
        BackendArg::Auto => match GpuContext::new()? {
            Some(ctx) => {
                eprintln!("backend: auto took gpu ({})", ctx.adapter);
                Ok(Some(ctx))
            }
            None => {
                eprintln!("backend: auto found no GPU adapter, using cpu");
                Ok(None)
            }
        },
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Kinematics {
            swimmer,
            hinges,
            theta,
            rates,
            heading,
            discretization,
            force_per_link,
            quadrature_per_link,
            epsilon,
            bound,
            alpha,
            format,
        } => {
            let sw = Swimmer::new(swimmer.into(), hinges, 1.0)?;
            let bound = match bound {
                BoundArg::Symmetric => BoundKind::Symmetric { theta_hat: None },
                BoundArg::Asymmetric => BoundKind::Asymmetric { alpha, theta_hat: None },
            };
            let bounds = sw.bounds(bound)?;
            let theta = theta.unwrap_or_else(|| sw.rest_shape());
            let rates = rates.unwrap_or_else(|| vec![0.0; hinges]);
            sw.validate_shape(&theta, &bounds).context("--theta")?;
            if !heading.is_finite() {
                bail!("--heading must be finite, got {heading}");
            }
            let method = match discretization {
                DiscArg::Nn => Method::Nn,
                DiscArg::Plain => Method::Plain,
            };
            let dc = DiscretizationConfig { method, force_per_link, quadrature_per_link, epsilon };
            let mut solver = Solver::new(sw, &dc, 1.0)?;
            let input = SolveInput {
                pose: Pose { x: 0.0, y: 0.0, heading },
                theta: &theta,
                rates: &rates,
                flow: None,
                time: 0.0,
            };
            solver.check_input(&input).context("--rates")?;
            let sol = solver.solve(&input)?;
            let p = &sol.pressure;
            let (rear, front) = match sw.topology() {
                Topology::Chain => (p[0], p[p.len() - 1]),
                Topology::Ring => (p[0], p[p.len() / 2]),
            };
            let d = solver.discretization();
            let out = json!({
                "swimmer": sw.topology().name(),
                "hinges": hinges,
                "discretization": {
                    "method": match method { Method::Nn => "nn", Method::Plain => "plain" },
                    "force_per_link": d.force_per_link,
                    "quadrature_per_link": d.quadrature_per_link,
                    "epsilon": epsilon,
                    "force_points": d.force.len(),
                    "quadrature_points": d.quad.len(),
                },
                "rear_tip_velocity": sol.motion.velocity,
                "rotation_rate": sol.motion.rotation_rate,
                "centroid_velocity": sol.centroid_velocity,
                "pressure": { "front_tip": front, "rear_tip": rear, "points": p },
                "force_residual": sol.force_residual,
                "torque_residual": sol.torque_residual,
            });
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&out)?),
                Format::Text => {
                    println!("swimmer            {} N = {}", sw.topology().name(), hinges);
                    println!("vertex-0 velocity  ({:+.6e}, {:+.6e})", sol.motion.velocity[0], sol.motion.velocity[1]);
                    println!("rotation rate      {:+.6e}", sol.motion.rotation_rate);
                    println!(
                        "centroid velocity  ({:+.6e}, {:+.6e})",
                        sol.centroid_velocity[0], sol.centroid_velocity[1]
                    );
                    println!("pressure front/rear {:+.6e} / {:+.6e}", front, rear);
                    println!("residuals force/torque {:.2e} / {:.2e}", sol.force_residual, sol.torque_residual);
                }
            }
        }
        Command::Simulate { config, output, backend, format } => {
            match backend {
                BackendArg::Cpu => {}
                BackendArg::Auto => eprintln!("backend: auto uses cpu (prescribed gaits are integrated on the CPU)"),
                BackendArg::Gpu => bail!(
                    "--backend gpu: `simulate` integrates prescribed gaits, whose rates vary within an RL step, on the CPU only; the GPU backend runs RL steps (see `bench --backend gpu`)"
                ),
            }
            let mut cfg = match &config {
                Some(path) => {
                    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
                    SimulateConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
                }
                None => SimulateConfig::builtin(),
            };
            if let Some(o) = output {
                cfg.output = Some(o.display().to_string());
            }
            let (samples, summary) = simulate::run(&cfg)?;
            let dir = PathBuf::from(cfg.output.clone().unwrap_or_else(|| "runs/simulate".into()));
            simulate::write_outputs(&dir, &samples, &summary)
                .with_context(|| format!("writing to {}", dir.display()))?;
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&summary)?),
                Format::Text => {
                    println!(
                        "{} N = {}: {} periods, mean speed {:.5} Omega_hat L, {:.5} L per period, rotation {:+.2e}",
                        summary.swimmer,
                        summary.hinges,
                        summary.periods.unwrap_or(0),
                        summary.mean_speed,
                        summary.displacement_per_period.unwrap_or(f64::NAN),
                        summary.mean_rotation_rate
                    );
                }
            }
            eprintln!(
                "wrote {}/trajectory.csv and summary.json ({} solves in {:.2} s)",
                dir.display(),
                summary.solves,
                summary.wall_seconds
            );
        }
        Command::Train { config, resume, runs, iterations, name, backend, stop_after } => {
            let mut cfg = match &config {
                Some(path) => TrainConfig::from_file(path).map_err(anyhow::Error::msg)?,
                None => TrainConfig::builtin(),
            };
            if let Some(n) = iterations {
                cfg.iterations = n;
            }
            if let Some(n) = name {
                cfg.name = n.display().to_string();
            }
            let backend = match choose_backend(backend)? {
                Some(ctx) => EnvBackend::Gpu(ctx, GpuSolve::default()),
                None => EnvBackend::Cpu { threads: cfg.threads },
            };
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || {
                if flag.swap(true, Ordering::SeqCst) {
                    eprintln!("second Ctrl-C: stopping at once (the last checkpoint stays)");
                    std::process::exit(130);
                }
                eprintln!("Ctrl-C: finishing this iteration and writing a checkpoint (Ctrl-C again to stop at once)");
            })
            .context("installing the Ctrl-C handler")?;
            let opts = RunOptions {
                runs_dir: runs,
                resume,
                backend,
                stop,
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
                max_iterations: stop_after,
            };
            let summary = train(&cfg, &opts)?;
            let last = summary.last.as_ref();
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({
                    "run": summary.dir,
                    "iterations": summary.iterations,
                    "env_steps": summary.env_steps,
                    "interrupted": summary.interrupted,
                    "mean_reward": last.map(|m| m.mean_reward),
                    "centroid_speed": last.map(|m| m.centroid_speed),
                    "rotation_rate": last.map(|m| m.rotation_rate),
                    "policy": (summary.iterations == cfg.iterations).then(|| summary.dir.join("policy")),
                }))?
            );
        }
        Command::Plot { run } => {
            let m = read_metrics(&run)?;
            if m.is_empty() {
                bail!("{}: metrics.jsonl holds no iterations yet", run.display());
            }
            let series = |f: &dyn Fn(&Metrics) -> f64| m.iter().map(|x| (x.iteration as f64, f(x))).collect::<Vec<_>>();
            // An upper-level run (chemotaxis) reports its distance to the target instead of
            // the skills' pressure difference and rotation.
            let high = m.iter().any(|x| x.distance_to_target > 0.0);
            let panels = if high {
                vec![
                    Panel {
                        label: "mean distance to target",
                        points: series(&|x| x.distance_to_target),
                        y_range: None,
                    },
                    Panel { label: "mean reward", points: series(&|x| x.mean_reward), y_range: None },
                    Panel { label: "policy entropy", points: series(&|x| x.update.entropy), y_range: None },
                ]
            } else {
                vec![
                    Panel { label: "p_front - p_rear", points: series(&|x| x.pressure_difference), y_range: None },
                    Panel { label: "rotation rate", points: series(&|x| x.rotation_rate), y_range: None },
                    Panel { label: "centroid speed / (Omega L)", points: series(&|x| x.centroid_speed), y_range: None },
                    Panel { label: "mean reward", points: series(&|x| x.mean_reward), y_range: None },
                ]
            };
            let name = run.file_name().map_or("run".into(), |n| n.to_string_lossy().to_string());
            let files = chemoswim::tools::plot::curves(&run.join("learning-curves"), &name, "iteration", &panels)?;
            for f in files {
                println!("{}", f.display());
            }
        }
        Command::EvalSkill { policy, steps, warmup, picture, gif, stochastic, format } => {
            let p = Policy::load(&policy)?;
            let (report, rec) = chemoswim::tools::skill::evaluate(&p, warmup, steps, stochastic)?;
            let name = p.meta.config.name.clone();
            if let Some(stem) = picture {
                let mut frames = chemoswim::tools::skill::stroke_frames(&p, &rec, warmup, report.period_steps, 6)?;
                let last = frames.len() - 1;
                frames.iter_mut().take(last).for_each(|f| f.arrows.clear());
                let title = format!("{name}: one stroke ({} steps), flow of the last snapshot", report.period_steps);
                for f in chemoswim::tools::plot::snapshots(&stem, &title, &frames)? {
                    eprintln!("wrote {}", f.display());
                }
            }
            if let Some(path) = gif {
                let frames = chemoswim::tools::skill::stroke_frames(
                    &p,
                    &rec,
                    warmup,
                    2 * report.period_steps,
                    2 * report.period_steps,
                )?;
                chemoswim::tools::plot::gif(&path, &name, &frames, 100)?;
                eprintln!("wrote {}", path.display());
            }
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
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
        }
        Command::Eval { scenario, eval, output, format } => {
            let (_, sc) = read_scenario(&scenario)?;
            let prims = eval.primitives(sc.swimmer.topology)?;
            let (controller, opts) = eval.resolve()?;
            let (report, traj) = chemoswim::tools::evaluate::run(&sc, prims, &opts, &controller)?;
            let dir = output.unwrap_or_else(|| PathBuf::from("runs").join(format!("eval-{}", sc.name)));
            let files = chemoswim::tools::evaluate::write_outputs(&dir, &sc, &report, &traj)?;
            for f in &files {
                eprintln!("wrote {}", f.display());
            }
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
                Format::Text => print_eval(&report),
            }
        }
        Command::Sweep { scenario, param, values, speed, eval, output, format } => {
            let (text, sc) = read_scenario(&scenario)?;
            let (controller, opts) = eval.resolve()?;
            // The x axis in units of the swimming speed when the swept value is a speed.
            let speed = speed.or_else(|| {
                param.ends_with("speed").then(|| chemoswim::tools::evaluate::reference_speed(sc.swimmer.topology))
            });
            let load = |topology: Topology| eval.primitives(topology);
            let dir = output.unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{}-{param}", sc.name)));
            let rows = chemoswim::tools::evaluate::sweep(&text, &param, &values, speed, &load, &opts, &controller, &dir)?;
            eprintln!("wrote {}/sweep.csv, sweep.json, sweep.png, sweep.svg", dir.display());
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&rows)?),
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
        }
        Command::Bench {
            swimmer,
            hinges,
            batch,
            threads,
            steps,
            repeats,
            backend,
            sweep,
            iterative,
            matrix_free,
            scenario,
            format,
        } => {
            let scenario = match scenario {
                Some(path) => {
                    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
                    Some(Scenario::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?)
                }
                None => None,
            };
            let topology: Topology = swimmer.into();
            let n = hinges.unwrap_or(match topology {
                Topology::Chain => 9,
                Topology::Ring => 20,
            });
            let sw = Swimmer::new(topology, n, 1.0)?;
            let cpu_solve = if iterative {
                SolveChoice::Gmres(GmresConfig { tolerance: 1e-10, ..GmresConfig::default() })
            } else {
                SolveChoice::Direct
            };
            let gpu = choose_backend(backend)?;
            let base = BenchConfig {
                swimmer: sw,
                batch,
                threads,
                steps,
                repeats,
                discretization: DiscretizationConfig::default(),
                backend: match &gpu {
                    Some(ctx) => BenchBackend::Gpu(ctx.clone(), GpuSolve { matrix_free, ..GpuSolve::default() }),
                    None => BenchBackend::Cpu(cpu_solve),
                },
            };
            let runs: Vec<BenchConfig> = if sweep {
                match &gpu {
                    Some(_) => {
                        [1, 16, 256, 4096, 16384].iter().map(|&b| BenchConfig { batch: b, ..base.clone() }).collect()
                    }
                    None => [1, 2]
                        .iter()
                        .map(|&t| BenchConfig { threads: t, batch: batch.max(16), ..base.clone() })
                        .collect(),
                }
            } else {
                vec![base]
            };
            if matches!(format, Format::Text) {
                println!("{}", bench::table_header());
            }
            for cfg in runs {
                let measured = match &scenario {
                    Some(sc) => {
                        let backend = match &cfg.backend {
                            BenchBackend::Gpu(ctx, solve) => EnvBackend::Gpu(ctx.clone(), *solve),
                            BenchBackend::Cpu(_) => EnvBackend::Cpu { threads: cfg.threads },
                        };
                        bench::run_env(sc, &backend, cfg.batch, cfg.steps, cfg.repeats)
                    }
                    None => bench::run(&cfg),
                };
                let r = match measured {
                    Ok(r) => r,
                    // A sweep goes on past a batch that does not fit the device.
                    Err(e) if sweep => {
                        eprintln!("B = {}: not measured: {e}", cfg.batch);
                        continue;
                    }
                    Err(e) => return Err(e.into()),
                };
                match format {
                    Format::Json => println!("{}", serde_json::to_string(&r)?),
                    Format::Text => println!("{}", bench::format_row(&r)),
                }
            }
        }
    }
    Ok(())
}

/// Reads a scenario file: its text (for sweeps) and the parsed scenario.
fn read_scenario(path: &std::path::Path) -> anyhow::Result<(String, Scenario)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let sc = Scenario::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok((text, sc))
}

/// Prints an evaluation as text: the summary line, then one line per sample.
fn print_eval(report: &chemoswim::tools::evaluate::EvalReport) {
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
        println!(
            "  sample {:>2}: {:<9} time {:>7}  closest {:.3}  final {:.3}",
            o.sample,
            if o.success {
                "target"
            } else if o.captured_by_disturbance {
                "disturbed"
            } else if o.failure.is_some() {
                "failed"
            } else {
                "timeout"
            },
            o.time_to_target.map_or("-".into(), |t| format!("{t:.1}")),
            o.min_distance,
            o.final_distance
        );
    }
    for o in report.outcomes.iter().filter(|o| o.failure.is_some()) {
        println!("  sample {} stopped: {}", o.sample, o.failure.as_deref().unwrap_or_default());
    }
    if let (Some(e), Some(u)) = (report.mean_tracking_error, report.source_speed) {
        println!("  moving target at {u:.2e} L Omega_hat: mean tracking error {e:.3} after capture");
    }
}
