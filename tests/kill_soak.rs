//! kill -9 anywhere: a small training run is killed with SIGKILL at 20 random moments (during
//! start-up, a rollout, an update, a checkpoint's write or the `latest` pointer's replacement,
//! wherever the draw falls) and resumed each time; at the end its metrics and its policy equal
//! those of the same run uninterrupted, bit for bit, and no iteration is missing or twice.

mod common;
use chemoswim::hierarchy::train::read_metrics;
use common::{timeless, timeless_json};
use rand::{RngExt, SeedableRng, rngs::StdRng};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The soak's training: 2,000 iterations of milliseconds each.
fn config(iterations: usize) -> String {
    common::small_training("soak", iterations, 11)
}

fn train(args: &[&std::ffi::OsStr]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_chemoswim"))
        .arg("train")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// The final policy's actions on fixed observations (networks equal bit for bit act alike; the
/// files themselves differ, as burn names every parameter with a fresh random id).
fn policy_actions(run: &Path) -> Vec<f32> {
    let p = chemoswim::hierarchy::train::Policy::load(&run.join("policy")).unwrap();
    let obs: Vec<f32> = (0..4 * p.meta.observation_len).map(|k| (0.37 * k as f32).sin()).collect();
    p.act(&obs, 4)
}

#[test]
fn a_run_killed_twenty_times_ends_as_the_uninterrupted_one() {
    let dir = std::env::temp_dir().join(format!("chemoswim-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("soak.toml");
    std::fs::write(&cfg, config(2000)).unwrap();
    let (straight, killed) = (dir.join("straight"), dir.join("killed"));
    let status =
        train(&["--config".as_ref(), cfg.as_os_str(), "--runs".as_ref(), straight.as_os_str()]).wait().unwrap();
    assert!(status.success());
    let reference = read_metrics(&straight.join("soak")).unwrap();
    assert_eq!(reference.len(), 2000);
    let run = killed.join("soak");
    let mut rng = StdRng::seed_from_u64(2026);
    let (mut kills, mut starts) = (0, 0);
    while kills < 20 {
        let started_fresh = !run.join("checkpoints/latest").exists();
        let mut child = if started_fresh {
            // Nothing to resume yet (killed before its first checkpoint): start it again.
            let _ = std::fs::remove_dir_all(&killed);
            train(&["--config".as_ref(), cfg.as_os_str(), "--runs".as_ref(), killed.as_os_str()])
        } else {
            train(&["--resume".as_ref(), run.as_os_str()])
        };
        starts += 1;
        std::thread::sleep(Duration::from_millis(rng.random_range(30..500)));
        if child.try_wait().unwrap().is_some() {
            break; // it finished before this kill
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        // What the killed run left: iterations 1..=k, each once, in order.
        if let Ok(m) = read_metrics(&run) {
            let its: Vec<usize> = m.iter().map(|x| x.iteration).collect();
            assert_eq!(its, (1..=its.len()).collect::<Vec<_>>(), "after kill {kills}: iterations {its:?}");
        }
    }
    eprintln!("{kills} kills over {starts} starts");
    assert!(kills >= 15, "only {kills} kills before the run ended: make it longer");
    let done = train(&["--resume".as_ref(), run.as_os_str()]).wait().unwrap();
    assert!(done.success());
    let resumed = read_metrics(&run).unwrap();
    assert_eq!(timeless(&resumed), timeless(&reference), "the same metrics, iteration by iteration");
    assert_eq!(policy_actions(&run), policy_actions(&straight.join("soak")), "the same final networks");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_that_hits_a_file_size_limit_fails_with_a_message_and_resumes_intact() {
    // A full disk, as a file-size limit (`ulimit -f`, 64 KiB): the growing metrics file hits it
    // first. The run must stop with a message naming the file, keep its checkpoints, and resume
    // (without the limit) to the uninterrupted run's end.
    let dir = std::env::temp_dir().join(format!("chemoswim-fsize-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("soak.toml");
    std::fs::write(&cfg, config(400)).unwrap();
    let (straight, limited) = (dir.join("straight"), dir.join("limited"));
    let ok = train(&["--config".as_ref(), cfg.as_os_str(), "--runs".as_ref(), straight.as_os_str()]).wait().unwrap();
    assert!(ok.success());
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "ulimit -f 64 && exec '{}' train --config '{}' --runs '{}'",
            env!("CARGO_BIN_EXE_chemoswim"),
            cfg.display(),
            limited.display()
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the run should have hit the limit");
    assert_eq!(out.status.code(), Some(1), "an error exit, not a signal: {err}");
    assert!(!err.contains("panicked") && err.contains("error"), "{err}");
    assert!(err.contains("metrics.jsonl") || err.contains(".bpk") || err.contains(".json"), "names the file: {err}");
    let run = limited.join("soak");
    let done = train(&["--resume".as_ref(), run.as_os_str()]).wait().unwrap();
    assert!(done.success(), "the run resumes after the limit");
    assert_eq!(
        timeless(&read_metrics(&run).unwrap()),
        timeless(&read_metrics(&straight.join("soak")).unwrap()),
        "the same metrics, iteration by iteration"
    );
    assert_eq!(policy_actions(&run), policy_actions(&straight.join("soak")));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `chemoswim <args> --resume`, quiet, with the shipped primitives.
fn evaluation(args: &[&str], out: &Path) -> std::process::Child {
    let prims = ["chain-forward", "chain-left-forward"].map(|p| format!("{}/policies/{p}", env!("CARGO_MANIFEST_DIR")));
    Command::new(env!("CARGO_BIN_EXE_chemoswim"))
        .args(args)
        .args(["--samples", "8", "--chunk", "1", "--threads", "1", "--resume", "--primitives", &prims.join(",")])
        .arg("--output")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Kills `evaluation(args)` with SIGKILL at random moments until `kills` kills or its end, then
/// lets it finish; returns the kills made.
fn kill_and_resume(args: &[&str], out: &Path, kills: usize, seed: u64) -> usize {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut made = 0;
    while made < kills {
        let mut child = evaluation(args, out);
        std::thread::sleep(Duration::from_millis(rng.random_range(50..500)));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap();
        child.wait().unwrap();
        made += 1;
    }
    assert!(evaluation(args, out).wait().unwrap().success(), "the last resume finishes");
    made
}

#[test]
fn a_sweep_killed_twenty_times_ends_as_the_uninterrupted_one() {
    let dir = std::env::temp_dir().join(format!("chemoswim-sweep-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, common::small_source_scenario("soak-source", 60.0)).unwrap();
    let scenario = scenario.to_str().unwrap();
    let args = ["sweep", "--scenario", scenario, "--param", "env.field.sources.0.strength", "--values", "1,2,3,4"];
    let (straight, killed) = (dir.join("straight"), dir.join("killed"));
    assert!(evaluation(&args, &straight).wait().unwrap().success());
    let kills = kill_and_resume(&args, &killed, 20, 2027);
    eprintln!("sweep: {kills} kills");
    assert!(kills >= 15, "only {kills} kills before the sweep ended: make it longer");
    assert_eq!(std::fs::read(killed.join("sweep.csv")).unwrap(), std::fs::read(straight.join("sweep.csv")).unwrap());
    assert_eq!(timeless_json(&killed.join("sweep.json")), timeless_json(&straight.join("sweep.json")));
    for v in 1..=4 {
        let value = format!("env.field.sources.0.strength={v}");
        let file = |root: &Path, f: &str| std::fs::read(root.join(&value).join(f)).unwrap();
        assert_eq!(file(&killed, "trajectories.csv"), file(&straight, "trajectories.csv"), "{value}");
    }
    // An evaluation of many samples the same way (fewer kills: it is one value's work).
    let args = ["eval", "--scenario", scenario];
    let (straight, killed) = (dir.join("eval-straight"), dir.join("eval-killed"));
    assert!(evaluation(&args, &straight).wait().unwrap().success());
    let kills = kill_and_resume(&args, &killed, 6, 2028);
    eprintln!("eval: {kills} kills");
    assert!(kills >= 3, "only {kills} kills before the evaluation ended");
    assert_eq!(timeless_json(&killed.join("report.json")), timeless_json(&straight.join("report.json")));
    assert_eq!(
        std::fs::read(killed.join("trajectories.csv")).unwrap(),
        std::fs::read(straight.join("trajectories.csv")).unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Sets every folder under `root` (itself included) to `dirs` and every file to `files`.
#[cfg(unix)]
fn set_modes(root: &Path, dirs: u32, files: u32) {
    use std::os::unix::fs::PermissionsExt;
    let mode = |p: &Path, m: u32| std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).unwrap();
    for e in std::fs::read_dir(root).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { set_modes(&p, dirs, files) } else { mode(&p, files) }
    }
    mode(root, dirs);
}

/// Every file under `root` with its bytes.
fn contents(root: &Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(root).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(contents(&p)) } else { out.push((p.clone(), std::fs::read(&p).unwrap())) }
    }
    out.sort();
    out
}

/// `bin <args>` as a user for whom 0o555 folders are read-only: the unprivileged `nobody`
/// when the tests run as root (CI does, and root writes anywhere), else this user. None (with
/// a skip line) where root may not change its user (a container without that capability).
#[cfg(unix)]
fn unprivileged(bin: &Path, args: &[&std::ffi::OsStr]) -> Option<std::process::Output> {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    std::fs::set_permissions(bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut c = Command::new(bin);
    // In the binary's folder: this one (the repository) may be closed to that user.
    c.args(args).current_dir(bin.parent().unwrap());
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    if root {
        c.uid(65534).gid(65534);
    }
    match c.output() {
        Ok(out) => Some(out),
        Err(e) if root => {
            eprintln!("skip: root cannot run the binary as nobody here ({e})");
            None
        }
        Err(e) => panic!("{}: {e}", bin.display()),
    }
}

#[cfg(unix)]
#[test]
fn a_read_only_folder_fails_with_a_message_and_keeps_what_was_written() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("chemoswim-readonly-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("bin")).unwrap();
    // Everything the unprivileged user runs or reads lives here (the build folder may not be
    // open to it).
    let bin = dir.join("bin/chemoswim");
    std::fs::copy(env!("CARGO_BIN_EXE_chemoswim"), &bin).unwrap();
    let cfg = dir.join("soak.toml");
    std::fs::write(&cfg, config(40)).unwrap();
    let (straight, partial) = (dir.join("straight"), dir.join("partial"));
    let ok = train(&["--config".as_ref(), cfg.as_os_str(), "--runs".as_ref(), straight.as_os_str()]).wait().unwrap();
    assert!(ok.success());
    let args = [
        "--config".as_ref(),
        cfg.as_os_str(),
        "--runs".as_ref(),
        partial.as_os_str(),
        "--stop-after".as_ref(),
        "10".as_ref(),
    ];
    assert!(train(&args).wait().unwrap().success());
    set_modes(&dir, 0o755, 0o644);
    let run = partial.join("soak");
    set_modes(&run, 0o555, 0o444);
    let before = contents(&run);
    let Some(out) = unprivileged(&bin, &["train".as_ref(), "--resume".as_ref(), run.as_os_str()]) else { return };
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("train into a read-only run: {err}");
    assert_eq!(out.status.code(), Some(1), "an error exit: {err}");
    assert!(err.contains("error") && !err.contains("panicked"), "{err}");
    assert!(err.contains("Permission denied") && err.contains(run.to_str().unwrap()), "names the path: {err}");
    assert!(contents(&run) == before, "the run's files are as they were");
    // Writable again, the run resumes to the uninterrupted run's end.
    set_modes(&run, 0o755, 0o644);
    assert!(train(&["--resume".as_ref(), run.as_os_str()]).wait().unwrap().success());
    assert_eq!(
        timeless(&read_metrics(&run).unwrap()),
        timeless(&read_metrics(&straight.join("soak")).unwrap()),
        "the same metrics, iteration by iteration"
    );
    // An evaluation into a read-only folder is refused before any sample runs.
    let prims = dir.join("prims");
    for p in ["chain-forward", "chain-left-forward"] {
        std::fs::create_dir_all(prims.join(p)).unwrap();
        for f in ["policy.json", "model.bpk"] {
            std::fs::copy(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("policies").join(p).join(f),
                prims.join(p).join(f),
            )
            .unwrap();
        }
    }
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, common::small_source_scenario("soak-source", 60.0)).unwrap();
    let output = dir.join("eval");
    std::fs::create_dir_all(&output).unwrap();
    std::fs::write(output.join("earlier.txt"), "kept").unwrap();
    set_modes(&dir, 0o755, 0o644);
    std::fs::set_permissions(&output, std::fs::Permissions::from_mode(0o555)).unwrap();
    let list = format!("{},{}", prims.join("chain-forward").display(), prims.join("chain-left-forward").display());
    let args = ["eval", "--scenario", scenario.to_str().unwrap(), "--samples", "2", "--primitives", &list, "--output"];
    let mut args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
    args.push(output.as_os_str());
    let Some(out) = unprivileged(&bin, &args) else { return };
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("eval into a read-only folder: {err}");
    assert_eq!(out.status.code(), Some(1), "an error exit: {err}");
    assert!(err.contains("Permission denied") && err.contains("plan.json"), "names the file: {err}");
    assert_eq!(std::fs::read_to_string(output.join("earlier.txt")).unwrap(), "kept");
    set_modes(&dir, 0o755, 0o644);
    std::fs::remove_dir_all(&dir).unwrap();
}
