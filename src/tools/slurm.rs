//! Slurm job arrays: a command's independent pieces (a sweep's values and sample chunks, a
//! training's seeds) as the tasks of `sbatch --array` jobs, each task one `chemoswim`
//! invocation that writes its result atomically into its own file; the job's folder records
//! what each task runs, what was submitted and how each task ended.

use crate::error::{Result, invalid, io_error};
use crate::util::fs::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What `sbatch` is asked for, passed through to the job script.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SlurmOptions {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` (e.g. `2:00:00`).
    pub time: Option<String>,
    /// `--cpus-per-task` (also the threads each task uses).
    pub cpus_per_task: Option<usize>,
    /// `--gpus` (per task).
    pub gpus: Option<String>,
    /// Tasks of one array running at once (`--array=...%P`).
    pub concurrent: Option<usize>,
    /// The site's `MaxArraySize`: array indices stay below it (larger jobs are split into
    /// several arrays, each told its offset).
    pub max_array_size: usize,
    /// Further `#SBATCH` lines, verbatim (e.g. `--account=abc`).
    pub extra: Vec<String>,
}

/// The format of `job.json`.
const JOB_FORMAT: u32 = 1;

/// A job of independent tasks, kept in its folder (`job.json`, `job.sh`, `status/`, `logs/`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Job {
    /// The format of `job.json` (1).
    pub format: u32,
    /// The job's name (`--job-name`).
    pub name: String,
    /// Where the command was given: every task runs there, so relative paths mean the same.
    pub cwd: PathBuf,
    /// The `chemoswim` binary the tasks run.
    pub binary: PathBuf,
    /// The command without its Slurm options (`sweep --scenario ...`): what a collection
    /// re-reads.
    pub command: Vec<String>,
    /// Per task, the arguments added to `command` (its piece), and a label for messages.
    pub tasks: Vec<Task>,
    /// What sbatch is asked for.
    pub options: SlurmOptions,
    /// Every submission, in order.
    #[serde(default)]
    pub submitted: Vec<Submission>,
}

/// One `sbatch` of a [`Job`]: an array of its tasks from `offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// Slurm's job id.
    pub id: String,
    /// The index of the job's task that array index 0 runs.
    pub offset: usize,
    /// The `--array` value.
    pub array: String,
}

/// One task of a [`Job`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Arguments added to the job's command.
    pub args: Vec<String>,
    /// What it computes, e.g. `flow.speed=0.1, samples 0..10`.
    pub label: String,
}

/// How a task ended, as it wrote it (`status/task-<i>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskStatus {
    /// Whether its command succeeded.
    pub ok: bool,
    /// The error, where it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Its Slurm job and array task, where it ran under Slurm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm: Option<String>,
}

/// The variable that tells an array task its offset in a job split into several arrays.
pub const OFFSET_VAR: &str = "CHEMOSWIM_TASK_OFFSET";

impl Job {
    /// The job folder's `job.json`.
    pub fn file(dir: &Path) -> PathBuf {
        dir.join("job.json")
    }

    /// Reads a job folder.
    pub fn read(dir: &Path) -> Result<Self> {
        let file = Self::file(dir);
        let text = std::fs::read_to_string(&file).map_err(|e| io_error(&file, &e))?;
        let job: Self = serde_json::from_str(&text).map_err(|e| invalid("job", file.display(), e.to_string()))?;
        if job.format != JOB_FORMAT {
            return Err(invalid(
                "job.format",
                job.format,
                format!("{} was written by another version of chemoswim (this one reads {JOB_FORMAT})", file.display()),
            ));
        }
        Ok(job)
    }

    /// A job of `tasks`, each running `binary command task.args` in `cwd`.
    pub fn new(
        name: &str,
        cwd: PathBuf,
        binary: PathBuf,
        command: Vec<String>,
        tasks: Vec<Task>,
        options: SlurmOptions,
    ) -> Result<Self> {
        if tasks.is_empty() {
            return Err(invalid("tasks", 0, "a job needs at least one task"));
        }
        if options.max_array_size < 2 {
            return Err(invalid("max-array-size", options.max_array_size, "must be at least 2"));
        }
        if options.concurrent == Some(0) {
            return Err(invalid("concurrent", 0, "must be at least 1"));
        }
        Ok(Self { format: JOB_FORMAT, name: name.into(), cwd, binary, command, tasks, options, submitted: Vec::new() })
    }

    /// The batch script: the `#SBATCH` options, then the task `OFFSET + SLURM_ARRAY_TASK_ID`
    /// run by `chemoswim slurm-task`.
    pub fn script(&self, dir: &Path) -> String {
        let o = &self.options;
        let mut s =
            String::from("#!/bin/bash\n# Written by chemoswim: one array task per piece of the job (job.json).\n");
        let mut line = |opt: String| s.push_str(&format!("#SBATCH {opt}\n"));
        line(format!("--job-name={}", self.name));
        line(format!("--chdir={}", self.cwd.display()));
        line(format!("--output={}/logs/%A_%a.out", dir.display()));
        if let Some(p) = &o.partition {
            line(format!("--partition={p}"));
        }
        if let Some(t) = &o.time {
            line(format!("--time={t}"));
        }
        if let Some(c) = o.cpus_per_task {
            line(format!("--cpus-per-task={c}"));
        }
        if let Some(g) = &o.gpus {
            line(format!("--gpus={g}"));
        }
        for e in &o.extra {
            line(e.clone());
        }
        s.push_str(&format!(
            "set -eu\nexec {} slurm-task --job {} --index $(( ${{{OFFSET_VAR}:-0}} + SLURM_ARRAY_TASK_ID ))\n",
            shell_quote(&self.binary.display().to_string()),
            shell_quote(&dir.display().to_string()),
        ));
        s
    }

    /// Writes `job.json` and `job.sh` into `dir` (atomically each).
    pub fn write(&self, dir: &Path) -> Result<()> {
        for sub in ["logs", "status"] {
            std::fs::create_dir_all(dir.join(sub)).map_err(|e| io_error(dir.join(sub), &e))?;
        }
        let json = serde_json::to_vec_pretty(self).map_err(|e| invalid("job", dir.display(), e.to_string()))?;
        let file = Self::file(dir);
        write_atomic(&file, &json).map_err(|e| io_error(&file, &e))?;
        let script = dir.join("job.sh");
        write_atomic(&script, self.script(dir).as_bytes()).map_err(|e| io_error(&script, &e))
    }

    /// The sbatch invocations that submit `indices` of the tasks: arrays of indices below
    /// the site's maximum, each with its offset.
    pub fn submissions(&self, indices: &[usize]) -> Vec<(usize, String)> {
        let max = self.options.max_array_size;
        let mut by_offset: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for &i in indices {
            by_offset.entry(i / max * max).or_default().push(i % max);
        }
        by_offset
            .into_iter()
            .map(|(offset, ids)| {
                let mut spec = ranges(&ids);
                if let Some(p) = self.options.concurrent {
                    spec.push_str(&format!("%{p}"));
                }
                (offset, spec)
            })
            .collect()
    }

    /// Submits the tasks `indices` with `sbatch`; returns the job ids, also recorded in
    /// `job.json`.
    pub fn submit(&mut self, dir: &Path, indices: &[usize]) -> Result<Vec<String>> {
        let mut ids = Vec::new();
        for (offset, spec) in self.submissions(indices) {
            // A resubmitted task must not be taken for done by its earlier status.
            for i in
                indices.iter().filter(|&&i| i / self.options.max_array_size * self.options.max_array_size == offset)
            {
                let _ = std::fs::remove_file(status_file(dir, *i));
            }
            let out = Command::new("sbatch")
                .arg("--parsable")
                .arg(format!("--array={spec}"))
                .arg(format!("--export=ALL,{OFFSET_VAR}={offset}"))
                .arg(dir.join("job.sh"))
                .current_dir(&self.cwd)
                .output()
                .map_err(|e| invalid("slurm", "sbatch", format!("cannot be run ({e}): is Slurm installed here?")))?;
            if !out.status.success() {
                let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
                return Err(invalid("slurm", format!("sbatch --array={spec}"), format!("refused the job: {err}")));
            }
            let id = String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or_default().to_string();
            self.submitted.push(Submission { id: id.clone(), offset, array: spec });
            ids.push(id);
        }
        self.write(dir)?;
        Ok(ids)
    }

    /// The tasks of this job's submissions that Slurm still holds (pending or running).
    pub fn live(&self) -> Result<Vec<usize>> {
        if self.submitted.is_empty() {
            return Ok(Vec::new());
        }
        let out = Command::new("squeue")
            .args(["-h", "-r", "-o", "%i", "-j"])
            .arg(self.submitted.iter().map(|s| s.id.as_str()).collect::<Vec<_>>().join(","))
            .output()
            .map_err(|e| invalid("slurm", "squeue", format!("cannot be run ({e})")))?;
        // squeue refuses ids it no longer knows (all finished): nothing is live then.
        if !out.status.success() {
            return Ok(Vec::new());
        }
        let mut live = Vec::new();
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            // `<job>_<task>` per array task; the offset comes from the submission's index.
            let Some((job, task)) = line.trim().split_once('_') else { continue };
            let Ok(task) = task.parse::<usize>() else { continue };
            if let Some(sub) = self.submitted.iter().find(|s| s.id == job) {
                live.push(sub.offset + task);
            }
        }
        live.sort_unstable();
        live.dedup();
        Ok(live)
    }

    /// Waits until Slurm holds none of this job's tasks, polling every `every`.
    pub fn wait(&self, every: std::time::Duration) -> Result<()> {
        while !self.live()?.is_empty() {
            std::thread::sleep(every);
        }
        Ok(())
    }
}

/// Where task `i` of the job in `dir` writes how it ended.
pub fn status_file(dir: &Path, i: usize) -> PathBuf {
    dir.join("status").join(format!("task-{i:06}.json"))
}

/// How task `i` ended, if it wrote so.
pub fn read_status(dir: &Path, i: usize) -> Option<TaskStatus> {
    serde_json::from_slice(&std::fs::read(status_file(dir, i)).ok()?).ok()
}

/// Records how task `i` ended (atomically).
pub fn write_status(dir: &Path, i: usize, status: &TaskStatus) -> Result<()> {
    let file = status_file(dir, i);
    let json = serde_json::to_vec_pretty(status).map_err(|e| invalid("status", file.display(), e.to_string()))?;
    write_atomic(&file, &json).map_err(|e| io_error(&file, &e))
}

/// `0-3,5,7-9` for sorted or unsorted indices.
fn ranges(ids: &[usize]) -> String {
    let mut ids = ids.to_vec();
    ids.sort_unstable();
    ids.dedup();
    let mut parts = Vec::new();
    let mut k = 0;
    while k < ids.len() {
        let start = ids[k];
        while k + 1 < ids.len() && ids[k + 1] == ids[k] + 1 {
            k += 1;
        }
        parts.push(if ids[k] == start { start.to_string() } else { format!("{start}-{}", ids[k]) });
        k += 1;
    }
    parts.join(",")
}

/// `s` quoted for the shell.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(tasks: usize, max: usize) -> Job {
        let tasks = (0..tasks).map(|i| Task { args: vec![i.to_string()], label: format!("t{i}") }).collect();
        let options = SlurmOptions { max_array_size: max, concurrent: Some(4), ..Default::default() };
        Job::new("j", "/w".into(), "/bin/chemoswim".into(), vec!["sweep".into()], tasks, options).unwrap()
    }

    #[test]
    fn arrays_stay_below_the_sites_maximum_and_compress_ranges() {
        assert_eq!(ranges(&[5, 0, 1, 2, 7, 8, 9]), "0-2,5,7-9");
        let j = job(2500, 1000);
        let all: Vec<usize> = (0..2500).collect();
        assert_eq!(
            j.submissions(&all),
            vec![(0, "0-999%4".into()), (1000, "0-999%4".into()), (2000, "0-499%4".into())]
        );
        assert_eq!(
            j.submissions(&[3, 1004, 1005, 2499]),
            vec![(0, "3%4".into()), (1000, "4-5%4".into()), (2000, "499%4".into())]
        );
    }

    #[test]
    fn the_script_passes_the_options_through() {
        let mut j = job(3, 1000);
        j.options.partition = Some("gpu".into());
        j.options.time = Some("1:00:00".into());
        j.options.cpus_per_task = Some(8);
        j.options.gpus = Some("1".into());
        j.options.extra = vec!["--account=abc".into()];
        let s = j.script(Path::new("/w/runs/x/slurm"));
        for want in [
            "#SBATCH --partition=gpu",
            "#SBATCH --time=1:00:00",
            "#SBATCH --cpus-per-task=8",
            "#SBATCH --gpus=1",
            "#SBATCH --account=abc",
            "#SBATCH --chdir=/w",
            "exec '/bin/chemoswim' slurm-task --job '/w/runs/x/slurm' --index $(( ${CHEMOSWIM_TASK_OFFSET:-0} + SLURM_ARRAY_TASK_ID ))",
        ] {
            assert!(s.contains(want), "{want} in\n{s}");
        }
        assert!(Job::new("j", "/".into(), "/b".into(), vec![], vec![], SlurmOptions::default()).is_err());
    }
}
