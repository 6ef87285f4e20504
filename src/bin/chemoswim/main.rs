//! The `chemoswim` command line: one file per subcommand, each parsing its arguments and
//! calling the library.

mod adapters;
mod args;
mod bench;
mod eval;
mod eval_skill;
mod kinematics;
mod plot;
mod simulate;
mod slurm;
mod train;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "chemoswim", version, about = "Articulated microswimmers in Stokes flow (3D regularized Stokeslets)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Instantaneous rigid motion, pressures and residuals of one configuration.
    Kinematics(kinematics::Args),
    /// Runs a prescribed gait and writes the trajectory (CSV) and a summary (JSON).
    Simulate(simulate::Args),
    /// Trains a skill with PPO (without --config: the N = 9 chain's forward skill).
    Train(train::Args),
    /// Draws a run's learning curves (pressure difference, rotation rate, centroid speed,
    /// reward against iteration) to RUN_DIR/learning-curves.png and .svg.
    Plot(plot::Args),
    /// Evaluates a trained skill: deterministic policy from the straight start.
    EvalSkill(eval_skill::Args),
    /// Runs a chemotaxis scenario: all samples as one batch; prints the success rate, the
    /// mean time to target and the outcomes; writes trajectories.csv, report.json and a
    /// figure of the trajectories over the field. Without --policy: the coarse step alone.
    Eval(eval::EvalCmd),
    /// Sweeps one scenario parameter (e.g. the vortex speed `flow.speed`, Fig. 5c, f): an
    /// evaluation per value (outputs in <output>/<param>=<value>/), then sweep.csv, sweep.json
    /// and a figure of the success rate against the value (against value / U for speeds).
    Sweep(eval::SweepCmd),
    /// Times RL steps of a batch of swimmers on the CPU or the GPU.
    Bench(bench::Args),
    /// Lists the GPU adapters, which one `--backend gpu` and `auto` take, their limits and
    /// the largest batches that fit them.
    Adapters(adapters::Args),
    /// Puts the results of a `--slurm` job's tasks together into the files the command
    /// writes when run here; names the tasks still missing (`--resubmit` submits them again).
    Collect(slurm::CollectArgs),
    /// Runs one task of a `--slurm` job (what its array tasks run).
    #[command(hide = true)]
    SlurmTask(slurm::TaskArgs),
}

/// Runs `command`; a collection's missing tasks are an error here (only `collect` asks).
fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Kinematics(a) => kinematics::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Train(a) => train::run(a),
        Command::Plot(a) => plot::run(a),
        Command::EvalSkill(a) => eval_skill::run(a),
        Command::Eval(a) => eval::run(a).and_then(slurm::none_missing),
        Command::Sweep(a) => eval::run_sweep(a).and_then(slurm::none_missing),
        Command::Bench(a) => bench::run(a),
        Command::Adapters(a) => adapters::run(a),
        Command::Collect(a) => slurm::collect(a, &|argv| match parse(argv)? {
            Command::Eval(mut e) => {
                e.eval.collect = true;
                eval::run(e)
            }
            Command::Sweep(mut s) => {
                s.eval.collect = true;
                eval::run_sweep(s)
            }
            Command::Train(t) => train::collect(t),
            _ => anyhow::bail!("this job's command cannot be collected"),
        }),
        Command::SlurmTask(a) => slurm::run_task(a, &|argv| dispatch(parse(argv)?)),
    }
}

/// A recorded command line, parsed as the binary parses its own.
fn parse(argv: Vec<String>) -> anyhow::Result<Command> {
    Ok(Cli::try_parse_from(argv)?.command)
}

fn main() {
    // A write past the file-size limit (`ulimit -f`, a quota) then fails with EFBIG and is
    // reported with the file's name like any other write error, instead of the signal killing
    // the process half-way through a file.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN before any thread starts.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    let result = dispatch(Cli::parse().command);
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
