//! `--slurm` on `sweep`, `eval` and `train`: the command's pieces as a Slurm job array;
//! `chemoswim slurm-task` (what each array task runs) and `chemoswim collect` (the tasks'
//! results put together, the missing ones named and, with `--resubmit`, submitted again).

use anyhow::{Context, Result, bail};
use chemoswim::tools::slurm::{Job, SlurmOptions, Task, TaskStatus, read_status, write_status};
use std::path::{Path, PathBuf};

/// The Slurm options of a command that can run as a job array.
#[derive(clap::Args, Clone, Default)]
pub struct SlurmArgs {
    /// Run as a Slurm job array (one task per piece: a value's chunk of samples, a seed)
    /// instead of here: writes <output>/slurm/job.sh and submits it with sbatch.
    #[arg(long)]
    pub slurm: bool,
    /// With --slurm: the partition.
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// With --slurm: each task's time limit (sbatch --time, e.g. 2:00:00).
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    /// With --slurm: CPUs per task (sbatch --cpus-per-task).
    #[arg(long, requires = "slurm")]
    pub cpus_per_task: Option<usize>,
    /// With --slurm: GPUs per task (sbatch --gpus).
    #[arg(long, requires = "slurm")]
    pub gpus: Option<String>,
    /// With --slurm: tasks running at once (sbatch --array=...%N).
    #[arg(long, requires = "slurm")]
    pub concurrent: Option<usize>,
    /// With --slurm: the site's MaxArraySize (scontrol show config); larger jobs are split.
    #[arg(long, requires = "slurm", default_value_t = 1001)]
    pub max_array_size: usize,
    /// With --slurm: a further sbatch option, verbatim (repeatable: --sbatch-arg=--account=abc).
    #[arg(long, requires = "slurm", allow_hyphen_values = true)]
    pub sbatch_arg: Vec<String>,
    /// With --slurm: print the job script and the sbatch commands; submit nothing.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
    /// With --slurm: wait for the tasks, then collect their results.
    #[arg(long, requires = "slurm")]
    pub wait: bool,
}

impl SlurmArgs {
    fn options(&self) -> SlurmOptions {
        SlurmOptions {
            partition: self.partition.clone(),
            time: self.time.clone(),
            cpus_per_task: self.cpus_per_task,
            gpus: self.gpus.clone(),
            concurrent: self.concurrent,
            max_array_size: self.max_array_size,
            extra: self.sbatch_arg.clone(),
        }
    }
}

/// The flags of [`SlurmArgs`], with whether each takes a value: what a task's command leaves out.
const SLURM_FLAGS: [(&str, bool); 10] = [
    ("--slurm", false),
    ("--partition", true),
    ("--time", true),
    ("--cpus-per-task", true),
    ("--gpus", true),
    ("--concurrent", true),
    ("--max-array-size", true),
    ("--sbatch-arg", true),
    ("--dry-run", false),
    ("--wait", false),
];

/// This invocation's arguments (after the binary) without the Slurm options.
pub fn command_without_slurm() -> Vec<String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut out = Vec::with_capacity(args.len());
    let mut k = 0;
    while k < args.len() {
        let a = &args[k];
        let flag = SLURM_FLAGS.iter().find(|(f, _)| a == f || a.starts_with(&format!("{f}=")));
        match flag {
            Some((f, true)) if a == f => k += 2,
            Some(_) => k += 1,
            None => {
                out.push(a.clone());
                k += 1;
            }
        }
    }
    out
}

/// Writes the job of `tasks` into `dir` (`<output>/slurm`), then prints it (`--dry-run`) or
/// submits it, and with `--wait` waits for it; returns whether the tasks ran (and should be
/// collected now). `output` is the command's output folder, made explicit in the tasks'
/// command where it was a default.
pub fn submit(
    slurm: &SlurmArgs,
    name: &str,
    dir: &Path,
    mut command: Vec<String>,
    tasks: Vec<Task>,
    output: Option<&Path>,
) -> Result<bool> {
    if let Some(out) = output
        && !command.iter().any(|a| a == "--output" || a.starts_with("--output="))
    {
        // Every task writes where this command would have.
        command.extend(["--output".into(), out.display().to_string()]);
    }
    let cwd = std::env::current_dir().context("the current folder")?;
    let binary = std::env::current_exe().context("the chemoswim binary's path")?;
    let mut job = Job::new(name, cwd, binary, command, tasks, slurm.options())?;
    job.write(dir)?;
    let all: Vec<usize> = (0..job.tasks.len()).collect();
    if slurm.dry_run {
        print!("{}", job.script(dir));
        for (offset, spec) in job.submissions(&all) {
            println!(
                "sbatch --parsable --array={spec} --export=ALL,{}={offset} {}",
                chemoswim::tools::slurm::OFFSET_VAR,
                dir.join("job.sh").display()
            );
        }
        eprintln!(
            "wrote {} and job.json ({} tasks); nothing submitted (--dry-run)",
            dir.join("job.sh").display(),
            all.len()
        );
        return Ok(false);
    }
    let ids = job.submit(dir, &all)?;
    eprintln!(
        "submitted job {} ({} tasks): `chemoswim collect {}` puts their results together",
        ids.join(", "),
        all.len(),
        dir.display()
    );
    println!("{}", ids.join("\n"));
    if slurm.wait {
        job.wait(std::time::Duration::from_secs(2))?;
        return Ok(true);
    }
    Ok(false)
}

#[derive(clap::Args)]
pub struct TaskArgs {
    /// The job folder.
    #[arg(long)]
    job: PathBuf,
    /// The task's index in the job.
    #[arg(long)]
    index: usize,
}

/// `chemoswim slurm-task`: runs task `index` of the job, then records how it ended.
pub fn run_task(a: TaskArgs, dispatch: &dyn Fn(Vec<String>) -> Result<()>) -> Result<()> {
    let job = Job::read(&a.job)?;
    let task = job.tasks.get(a.index).with_context(|| format!("{}: no task {}", a.job.display(), a.index))?;
    eprintln!("task {} of {}: {}", a.index, job.tasks.len(), task.label);
    let t0 = std::time::Instant::now();
    let mut argv = vec!["chemoswim".to_string()];
    argv.extend(job.command.iter().cloned());
    argv.extend(task.args.iter().cloned());
    let result = dispatch(argv);
    let slurm = std::env::var("SLURM_ARRAY_JOB_ID")
        .ok()
        .map(|j| format!("{j}_{}", std::env::var("SLURM_ARRAY_TASK_ID").unwrap_or_default()));
    let status = TaskStatus {
        ok: result.is_ok(),
        error: result.as_ref().err().map(|e| format!("{e:#}")),
        seconds: t0.elapsed().as_secs_f64(),
        slurm,
    };
    write_status(&a.job, a.index, &status)?;
    result
}

#[derive(clap::Args)]
pub struct CollectArgs {
    /// The job folder (<output>/slurm of the --slurm command).
    job: PathBuf,
    /// Submit the missing and failed tasks again (those Slurm no longer holds).
    #[arg(long)]
    resubmit: bool,
    /// Wait until Slurm holds none of the job's tasks before collecting.
    #[arg(long)]
    wait: bool,
}

/// What a collection found missing: the tasks' indices, for a resubmission.
pub struct Missing(pub Vec<usize>);

/// After `--slurm --wait`: tasks still missing are an error that says how to see them.
pub fn none_missing(missing: Option<Missing>) -> Result<()> {
    match missing {
        None => Ok(()),
        Some(Missing(m)) => bail!(
            "{} tasks of the job have no result: `chemoswim collect <output>/slurm` names them and \
             `--resubmit` submits them again",
            m.len()
        ),
    }
}

/// `chemoswim collect`: re-reads the job's command and runs it in collect mode through
/// `collect`, which returns the indices of the tasks whose results are missing.
pub fn collect(a: CollectArgs, collect: &dyn Fn(Vec<String>) -> Result<Option<Missing>>) -> Result<()> {
    let mut job = Job::read(&a.job)?;
    if a.wait {
        job.wait(std::time::Duration::from_secs(2))?;
    }
    let job_dir = std::fs::canonicalize(&a.job).with_context(|| a.job.display().to_string())?;
    std::env::set_current_dir(&job.cwd).with_context(|| format!("the job's folder {}", job.cwd.display()))?;
    let mut argv = vec!["chemoswim".to_string()];
    argv.extend(job.command.iter().cloned());
    let Some(Missing(missing)) = collect(argv)? else {
        return Ok(());
    };
    let live = job.live()?;
    let mut lost = Vec::new();
    for &i in &missing {
        let label = job.tasks.get(i).map_or("?", |t| t.label.as_str());
        let state = if live.contains(&i) {
            "pending or running".to_string()
        } else {
            lost.push(i);
            match read_status(&job_dir, i) {
                Some(TaskStatus { ok: false, error, .. }) => format!("failed: {}", error.unwrap_or_default()),
                Some(_) => "ended, but its result is not there".into(),
                None => "not run or killed (no status)".into(),
            }
        };
        eprintln!("  task {i} ({label}): {state}");
    }
    if a.resubmit && !lost.is_empty() {
        let ids = job.submit(&job_dir, &lost)?;
        eprintln!("resubmitted {} tasks as job {}", lost.len(), ids.join(", "));
        return Ok(());
    }
    bail!(
        "{} of {} tasks have no result yet ({} still with Slurm){}",
        missing.len(),
        job.tasks.len(),
        missing.len() - lost.len(),
        if lost.is_empty() {
            String::new()
        } else {
            format!("; `chemoswim collect {} --resubmit` submits the others again", a.job.display())
        }
    )
}
