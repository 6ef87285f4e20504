//! `chemoswim bench`: RL steps per second of a batch, on the CPU or the GPU.

use crate::args::{BackendArg, Format, SwimmerArg, choose_backend};
use anyhow::Result;
use chemoswim::batch::SolveChoice;
use chemoswim::env::{EnvBackend, Scenario};
use chemoswim::gpu::{GpuSolve, Orthogonalization};
use chemoswim::sim::stokes::krylov::GmresConfig;
use chemoswim::sim::stokes::{DiscretizationConfig, LaneKind};
use chemoswim::sim::swimmer::{Swimmer, Topology};
use chemoswim::tools::bench::{self, BenchBackend, BenchConfig};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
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
    /// Sweep B over 1, 16, 256, 4096, 16384 (GPU) or B over 1, 8, 16, 64 and threads over
    /// 1, 2 (CPU).
    #[arg(long)]
    sweep: bool,
    /// CPU backend: time the iterative (GMRES) solve instead of the direct one.
    #[arg(long)]
    iterative: bool,
    /// CPU backend: the solves in SIMD lanes (auto: the widest kind this CPU runs), all
    /// scalar (off), or both side by side.
    #[arg(long, value_enum, default_value = "auto")]
    lanes: LanesArg,
    /// GPU backend: recompute the no-slip rows in every product instead of storing them.
    #[arg(long)]
    matrix_free: bool,
    /// GPU backend: GMRES copies the stored system into workgroup memory once per cycle
    /// (an error where it does not fit the adapter's workgroup memory).
    #[arg(long)]
    local_matrix: bool,
    /// GPU backend: GMRES's workgroup sums by subgroup additions (an error where the device
    /// has no subgroups).
    #[arg(long)]
    subgroup_reductions: bool,
    /// GPU backend: GMRES's orthogonalization, modified Gram-Schmidt or classical twice.
    #[arg(long, value_enum, default_value = "mgs")]
    orthogonalization: OrthogonalizationArg,
    /// GPU backend, swimmers in one fluid (a `[shared_fluid]` scenario): block-Jacobi sweeps
    /// of the coupled system per RK stage.
    #[arg(long, default_value_t = GpuSolve::default().sweeps)]
    sweeps: usize,
    /// Time environment steps of this scenario (sensors, rewards, info on top of the
    /// simulator) instead of the bare simulator; its swimmer replaces --swimmer/--hinges.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output format (json: one object per line).
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// `--orthogonalization`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum OrthogonalizationArg {
    Mgs,
    Cgs2,
}

/// The CPU backend's lane solves.
#[derive(Clone, Copy, clap::ValueEnum)]
enum LanesArg {
    /// The widest lane kernel this CPU runs (scalar when it has none).
    Auto,
    /// All solves scalar (the reference path).
    Off,
    /// Each configuration twice: scalar, then in lanes.
    Both,
    /// 4 lanes with AVX2 and FMA.
    Avx2,
    /// 8 lanes with AVX-512.
    Avx512,
    /// 4 lanes, baseline instruction set.
    Portable4,
    /// 8 lanes, baseline instruction set.
    Portable8,
}

impl LanesArg {
    /// The lane kernels to time, in order.
    fn kinds(self) -> Vec<Option<LaneKind>> {
        match self {
            Self::Auto => vec![LaneKind::detect()],
            Self::Off => vec![None],
            Self::Both => vec![None, LaneKind::detect()],
            Self::Avx2 => vec![Some(LaneKind::Avx2)],
            Self::Avx512 => vec![Some(LaneKind::Avx512)],
            Self::Portable4 => vec![Some(LaneKind::Portable(4))],
            Self::Portable8 => vec![Some(LaneKind::Portable(8))],
        }
    }
}

pub fn run(a: Args) -> Result<()> {
    let scenario = match &a.scenario {
        Some(path) => Some(Scenario::read(path)?.1),
        None => None,
    };
    let topology: Topology = a.swimmer.into();
    // `--swimmer` offers no star (Swimmer::new would refuse it by name).
    let n = a.hinges.unwrap_or(match topology {
        Topology::Chain | Topology::Star => 9,
        Topology::Ring => 20,
    });
    let cpu_solve = if a.iterative {
        SolveChoice::Gmres(GmresConfig { tolerance: 1e-10, ..GmresConfig::default() })
    } else {
        SolveChoice::Direct
    };
    let gpu = choose_backend(a.backend)?;
    let base = BenchConfig {
        swimmer: Swimmer::new(topology, n, 1.0)?,
        batch: a.batch,
        threads: a.threads,
        steps: a.steps,
        repeats: a.repeats,
        discretization: DiscretizationConfig::default(),
        backend: match &gpu {
            Some(ctx) => BenchBackend::Gpu(
                ctx.clone(),
                GpuSolve {
                    matrix_free: a.matrix_free,
                    local_matrix: a.local_matrix,
                    subgroup_reductions: a.subgroup_reductions,
                    sweeps: a.sweeps,
                    orthogonalization: match a.orthogonalization {
                        OrthogonalizationArg::Mgs => Orthogonalization::Mgs,
                        OrthogonalizationArg::Cgs2 => Orthogonalization::Cgs2,
                    },
                    ..GpuSolve::default()
                },
            ),
            None => BenchBackend::Cpu(cpu_solve, None),
        },
    };
    let shapes: Vec<BenchConfig> = match (a.sweep, &gpu) {
        (false, _) => vec![base],
        (true, Some(_)) => {
            [1, 16, 256, 4096, 16384].iter().map(|&b| BenchConfig { batch: b, ..base.clone() }).collect()
        }
        (true, None) => [1, 8, 16, 64]
            .iter()
            .flat_map(|&b| [1, 2].map(|t| BenchConfig { threads: t, batch: b, ..base.clone() }))
            .collect(),
    };
    // Each CPU configuration once per lane kernel asked for.
    let runs: Vec<BenchConfig> = shapes
        .into_iter()
        .flat_map(|cfg| match cfg.backend {
            BenchBackend::Cpu(solve, _) => a
                .lanes
                .kinds()
                .into_iter()
                .map(|k| BenchConfig { backend: BenchBackend::Cpu(solve, k), ..cfg.clone() })
                .collect(),
            BenchBackend::Gpu(..) => vec![cfg],
        })
        .collect();
    if matches!(a.format, Format::Text) {
        println!("{}", bench::table_header());
    }
    for cfg in runs {
        let measured = match &scenario {
            Some(sc) => {
                let backend = match &cfg.backend {
                    BenchBackend::Gpu(ctx, solve) => EnvBackend::Gpu(ctx.clone(), *solve),
                    BenchBackend::Cpu(..) => EnvBackend::Cpu { threads: cfg.threads },
                };
                bench::run_env(sc, &backend, cfg.batch, cfg.steps, cfg.repeats)
            }
            None => bench::run(&cfg),
        };
        let r = match measured {
            Ok(r) => r,
            // A sweep goes on past a batch that does not fit the device.
            Err(e) if a.sweep => {
                eprintln!("B = {}: not measured: {e}", cfg.batch);
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        match a.format {
            Format::Json => println!("{}", serde_json::to_string(&r)?),
            Format::Text => println!("{}", bench::format_row(&r)),
        }
    }
    Ok(())
}
