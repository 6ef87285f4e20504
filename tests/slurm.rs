//! The Slurm path against a real cluster (`scripts/slurm-local.sh start` brings up one node on
//! this machine; CI starts it): a sweep as a job array collects to exactly the files of a
//! local sweep; a job cancelled mid-run is collected as missing, resubmitted, and then still
//! matches; a 2-seed training runs as array tasks and matches the seeds trained here. Without
//! a cluster the tests print a skip line; under CI=true a missing cluster is a failure.

mod common;
use common::{timeless, timeless_json};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn cluster() -> bool {
    let up = Command::new("sinfo").args(["-h", "-o", "%t"]).output().is_ok_and(|o| {
        o.status.success() && String::from_utf8_lossy(&o.stdout).lines().any(|l| !l.starts_with("down"))
    });
    if !up && std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("CI=true but no Slurm cluster: .ci/run starts one with scripts/slurm-local.sh start");
    }
    if !up {
        eprintln!("skip: no Slurm cluster here (scripts/slurm-local.sh start brings one up)");
    }
    up
}

fn chemoswim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_chemoswim")).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> Output {
    let out = chemoswim(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chemoswim-slurm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The sweep's arguments into `out`.
fn sweep_args<'a>(scenario: &'a str, prims: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut a = vec!["sweep", "--scenario", scenario, "--param", "env.field.sources.0.strength", "--values", "1,2,3"];
    a.extend(["--samples", "4", "--chunk", "2", "--threads", "1", "--primitives", prims, "--output", out]);
    a
}

fn same_sweep(a: &Path, b: &Path) {
    assert_eq!(std::fs::read(a.join("sweep.csv")).unwrap(), std::fs::read(b.join("sweep.csv")).unwrap());
    assert_eq!(timeless_json(&a.join("sweep.json")), timeless_json(&b.join("sweep.json")));
    for v in 1..=3 {
        let f = format!("env.field.sources.0.strength={v}/trajectories.csv");
        assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{f}");
    }
}

/// Waits until Slurm holds no task of `job`.
fn drain(job: &str) {
    let t0 = Instant::now();
    loop {
        let out = Command::new("squeue").args(["-h", "-r", "-j", job]).output().unwrap();
        if !out.status.success() || out.stdout.is_empty() {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "job {job} still queued after 5 min");
        std::thread::sleep(Duration::from_millis(500));
    }
}

#[test]
fn a_sweep_as_a_job_array_equals_the_local_sweep_even_after_a_cancel_and_a_resubmission() {
    if !cluster() {
        return;
    }
    let dir = scratch("sweep");
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, common::small_source_scenario("slurm-source", 16.0)).unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let prims = format!("{root}/policies/chain-forward,{root}/policies/chain-left-forward");
    let s = scenario.to_str().unwrap();
    let (local, array, cancelled) = (dir.join("local"), dir.join("array"), dir.join("cancelled"));
    ok(&sweep_args(s, &prims, local.to_str().unwrap()));
    // The dry run prints the script and submits nothing.
    let mut dry = sweep_args(s, &prims, array.to_str().unwrap());
    dry.extend(["--slurm", "--dry-run", "--time", "0:10:00", "--max-array-size", "4"]);
    let text = String::from_utf8(ok(&dry).stdout).unwrap();
    assert!(text.contains("#SBATCH --time=0:10:00") && text.contains("slurm-task"), "{text}");
    assert!(text.contains("--array=0-3 ") && text.contains("--array=0-1 "), "6 tasks split at 4: {text}");
    // Submitted, waited for and collected: the local sweep's files.
    let mut run = sweep_args(s, &prims, array.to_str().unwrap());
    run.extend(["--slurm", "--wait"]);
    ok(&run);
    same_sweep(&local, &array);
    // One at a time, cancelled once the first task is done (the running one killed, the rest
    // never started): collected as missing, resubmitted, collected again.
    let mut run = sweep_args(s, &prims, cancelled.to_str().unwrap());
    run.extend(["--slurm", "--concurrent", "1"]);
    let job = String::from_utf8(ok(&run).stdout).unwrap().trim().to_string();
    let job_dir = cancelled.join("slurm");
    let t0 = Instant::now();
    while !job_dir.join("status/task-000000.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "task 0 never ended");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(Command::new("scancel").arg(&job).status().unwrap().success());
    drain(&job);
    let out = chemoswim(&["collect", job_dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(!out.status.success() && err.contains("have no result yet") && err.contains("--resubmit"), "{err}");
    assert!(!cancelled.join("sweep.csv").exists(), "nothing merged while tasks are missing");
    let out = ok(&["collect", job_dir.to_str().unwrap(), "--resubmit"]);
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    ok(&["collect", job_dir.to_str().unwrap(), "--wait"]);
    same_sweep(&local, &cancelled);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn seeds_trained_as_array_tasks_equal_the_seeds_trained_here() {
    if !cluster() {
        return;
    }
    let dir = scratch("seeds");
    let cfg = dir.join("seeds.toml");
    std::fs::write(&cfg, common::small_training("seeds", 4, 1)).unwrap();
    let (here, array) = (dir.join("here"), dir.join("array"));
    let c = cfg.to_str().unwrap();
    ok(&["train", "--config", c, "--seeds", "1-2", "--runs", here.to_str().unwrap()]);
    ok(&["train", "--config", c, "--seeds", "1-2", "--runs", array.to_str().unwrap(), "--slurm", "--wait"]);
    use chemoswim::hierarchy::train::read_metrics;
    let mut curves = Vec::new();
    for s in [1, 2] {
        let name = format!("seeds-seed-{s}");
        let (a, b) = (read_metrics(&here.join(&name)).unwrap(), read_metrics(&array.join(&name)).unwrap());
        assert_eq!(a.len(), 4);
        assert_eq!(timeless(&a), timeless(&b), "seed {s}");
        curves.push(a.iter().map(|m| m.mean_reward).collect::<Vec<_>>());
    }
    assert_ne!(curves[0], curves[1], "two seeds learn differently");
    for f in ["seeds-seeds-reward.png", "seeds-seeds-pressure.svg"] {
        assert!(std::fs::metadata(array.join(f)).is_ok_and(|m| m.len() > 100), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_training_task_cancelled_mid_run_is_resubmitted_and_continues_from_its_checkpoint() {
    if !cluster() {
        return;
    }
    let dir = scratch("seeds-cancel");
    let cfg = dir.join("seeds.toml");
    std::fs::write(&cfg, common::small_training("seeds", 300, 1)).unwrap();
    let (here, array) = (dir.join("here"), dir.join("array"));
    let c = cfg.to_str().unwrap();
    ok(&["train", "--config", c, "--seeds", "1-2", "--runs", here.to_str().unwrap()]);
    let out = ok(&[
        "train",
        "--config",
        c,
        "--seeds",
        "1-2",
        "--runs",
        array.to_str().unwrap(),
        "--slurm",
        "--concurrent",
        "1",
    ]);
    let job = String::from_utf8(out.stdout).unwrap().trim().to_string();
    // Cancelled once seed 1 has checkpoints, before it ends: it is killed mid-run, seed 2 never
    // starts.
    let first = array.join("seeds-seed-1");
    let t0 = Instant::now();
    while chemoswim::hierarchy::train::read_metrics(&first).map_or(0, |m| m.len()) < 20 {
        assert!(t0.elapsed() < Duration::from_secs(120), "seed 1 never got going");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(Command::new("scancel").arg(&job).status().unwrap().success());
    drain(&job);
    let done = chemoswim::hierarchy::train::read_metrics(&first).map_or(0, |m| m.len());
    assert!(done < 300, "seed 1 ended before the cancel ({done} iterations): make it longer");
    let job_dir = array.join("seeds-seeds/slurm");
    let out = chemoswim(&["collect", job_dir.to_str().unwrap()]);
    assert!(!out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    ok(&["collect", job_dir.to_str().unwrap(), "--resubmit"]);
    ok(&["collect", job_dir.to_str().unwrap(), "--wait"]);
    use chemoswim::hierarchy::train::read_metrics;
    for s in [1, 2] {
        let name = format!("seeds-seed-{s}");
        let (a, b) = (read_metrics(&here.join(&name)).unwrap(), read_metrics(&array.join(&name)).unwrap());
        assert_eq!(a.len(), 300);
        assert_eq!(timeless(&a), timeless(&b), "seed {s}: the resubmitted run continues as an uninterrupted one");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
