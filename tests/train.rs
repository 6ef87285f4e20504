//! Training runs on disk: exact resume, kill -9 at any moment, refused configs.

use chemoswim::env::EnvBackend;
use chemoswim::hierarchy::train::TrainConfig;
mod common;
use chemoswim::hierarchy::train::{Policy, RunOptions, read_metrics, train};
use common::timeless;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

const SMALL: &str = r#"
name = "small"
iterations = 4
seed = 3
threads = 1
checkpoint_every = 2
[scenario]
name = "small-chain"
batch = 2
[scenario.swimmer]
topology = "chain"
hinges = 5
[ppo]
rollout_steps = 6
minibatch = 6
epochs = 2
[net]
hidden = [16, 16]
"#;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chemoswim-train-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn opts(runs: &Path, resume: Option<PathBuf>, max: Option<usize>) -> RunOptions {
    RunOptions {
        runs_dir: runs.to_path_buf(),
        resume,
        backend: EnvBackend::Cpu { threads: 1 },
        stop: Arc::new(AtomicBool::new(false)),
        progress: false,
        max_iterations: max,
        extend_to: None,
        set: Vec::new(),
    }
}

#[test]
fn a_resumed_run_matches_the_uninterrupted_one() {
    let cfg = TrainConfig::from_toml(SMALL, Path::new(".")).unwrap();
    let a = tmp("straight");
    let whole = train(&cfg, &opts(&a, None, None)).unwrap();
    assert_eq!(whole.iterations, 4);
    let b = tmp("resumed");
    let part = train(&cfg, &opts(&b, None, Some(3))).unwrap();
    assert_eq!(part.iterations, 3);
    // A second start with the same name does not touch the first run; --resume continues it.
    let other = train(&cfg, &opts(&b, None, Some(1))).unwrap();
    assert!(other.dir.ends_with("small-2"), "{}", other.dir.display());
    let rest = train(&cfg, &opts(&b, Some(b.join("small")), None)).unwrap();
    assert_eq!(rest.iterations, 4);
    let (ma, mb) = (read_metrics(&a.join("small")).unwrap(), read_metrics(&b.join("small")).unwrap());
    assert_eq!(timeless(&ma), timeless(&mb), "same metrics, iteration by iteration");
    let (pa, pb) = (Policy::load(&a.join("small/policy")).unwrap(), Policy::load(&b.join("small/policy")).unwrap());
    let obs: Vec<f32> = (0..10).map(|k| 0.1 * k as f32 - 0.4).collect();
    assert_eq!(pa.act(&obs, 2), pb.act(&obs, 2), "the same final policy");
    std::fs::remove_dir_all(a).unwrap();
    std::fs::remove_dir_all(b).unwrap();
}

#[test]
fn a_finished_run_trains_on_to_a_new_total() {
    let cfg = TrainConfig::from_toml(SMALL, Path::new(".")).unwrap();
    let runs = tmp("extend");
    assert_eq!(train(&cfg, &opts(&runs, None, None)).unwrap().iterations, 4);
    let dir = runs.join("small");
    let more = RunOptions { extend_to: Some(6), ..opts(&runs, Some(dir.clone()), None) };
    let summary = train(&cfg, &more).unwrap();
    assert_eq!(summary.iterations, 6);
    assert_eq!(read_metrics(&dir).unwrap().len(), 6);
    // The frozen config keeps the new total for a later resume.
    assert_eq!(TrainConfig::from_file(&dir.join("config.toml")).unwrap().iterations, 6);
    let fewer = RunOptions { extend_to: Some(5), ..opts(&runs, Some(dir.clone()), None) };
    let err = train(&cfg, &fewer).unwrap_err().to_string();
    assert!(err.contains("has done 6"), "{err}");
    std::fs::remove_dir_all(runs).unwrap();
}

/// `--set` on a resumed run: the reward's turn price switched on from iteration 5 (a key the
/// frozen config left out), recorded in the frozen config, in `changes.log` and in the
/// policy's config; a misspelled key, a path that is not there and a bad value are refused by
/// name and leave the run as it was.
#[test]
fn a_resumed_run_takes_new_settings() {
    let cfg = TrainConfig::from_toml(SMALL, Path::new(".")).unwrap();
    let runs = tmp("set");
    train(&cfg, &opts(&runs, None, None)).unwrap();
    let dir = runs.join("small");
    let frozen = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let with = |set: &[(&str, &str)], total: usize| RunOptions {
        extend_to: Some(total),
        set: set.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect(),
        ..opts(&runs, Some(dir.clone()), None)
    };
    // (A value out of range is refused where the environment is built from it, by its name.)
    for (set, why) in [
        (("scenario.env.reward.trun", "2.0"), "--set"),
        (("scenario.nope.turn", "2.0"), "no `nope`"),
        (("scenario.env.reward.turn", "-1"), "reward.turn"),
        (("name", "\"other\""), "keeps its name"),
    ] {
        let err = train(&cfg, &with(&[set], 6)).unwrap_err().to_string();
        assert!(err.contains(why) && err.contains(set.0.rsplit('.').next().unwrap()), "{set:?}: {err}");
    }
    assert_eq!(std::fs::read_to_string(dir.join("config.toml")).unwrap(), frozen, "a refused change leaves the run");
    assert!(!dir.join("changes.log").exists());
    let summary = train(&cfg, &with(&[("scenario.env.reward.turn", "2.0"), ("ppo.epochs", "3")], 6)).unwrap();
    assert_eq!(summary.iterations, 6);
    let changed = TrainConfig::from_file(&dir.join("config.toml")).unwrap();
    assert_eq!(changed.scenario().unwrap().env.reward.turn, Some(2.0));
    assert_eq!(changed.ppo.epochs, 3);
    let log = std::fs::read_to_string(dir.join("changes.log")).unwrap();
    assert_eq!(log, "from iteration 5: scenario.env.reward.turn = 2.0\nfrom iteration 5: ppo.epochs = 3\n");
    let policy = std::fs::read_to_string(dir.join("policy/policy.json")).unwrap();
    assert!(policy.contains("\"turn\": 2.0"), "the policy records the setting it ended with");
    std::fs::remove_dir_all(runs).unwrap();
}

/// Writes the small config with other `iterations` and `checkpoint_every` into `dir`.
fn write_small(dir: &Path, iterations: usize, checkpoint_every: usize) -> PathBuf {
    let path = dir.join("small.toml");
    let text = SMALL
        .replace("iterations = 4", &format!("iterations = {iterations}"))
        .replace("checkpoint_every = 2", &format!("checkpoint_every = {checkpoint_every}"));
    std::fs::write(&path, text).unwrap();
    path
}

/// Starts `chemoswim train` on `cfg_path` in the background and waits until `count`
/// iterations are in its metrics.
fn spawn_training(cfg_path: &Path, runs: &Path, count: usize) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_chemoswim"))
        .args(["train", "--config"])
        .arg(cfg_path)
        .arg("--runs")
        .arg(runs)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while read_metrics(&runs.join("small")).map_or(0, |m| m.len()) < count && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child
}

#[test]
fn a_killed_run_resumes_without_corrupted_files() {
    let dir = tmp("kill");
    let cfg_path = write_small(&dir, 400, 1);
    let bin = env!("CARGO_BIN_EXE_chemoswim");
    let runs = dir.join("runs");
    let metrics = runs.join("small/metrics.jsonl");
    // Kill it somewhere in the middle of writing checkpoints (SIGKILL: no handler runs).
    let mut child = spawn_training(&cfg_path, &runs, 5);
    child.kill().unwrap();
    child.wait().unwrap();
    let at_kill = read_metrics(&runs.join("small")).unwrap().len();
    assert!((5..400).contains(&at_kill), "killed mid-run: {at_kill} iterations were done");
    assert!(!runs.join("small/policy").exists());
    assert!(metrics.exists());
    let out = Command::new(bin).args(["train", "--resume"]).arg(runs.join("small")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = read_metrics(&runs.join("small")).unwrap();
    let its: Vec<usize> = m.iter().map(|x| x.iteration).collect();
    assert_eq!(its, (1..=400).collect::<Vec<_>>(), "every iteration once, in order");
    Policy::load(&runs.join("small/policy")).unwrap();
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_training_configs_are_refused_before_anything_runs() {
    let e = TrainConfig::from_toml(&SMALL.replace("[ppo]", "[ppo]\nlearning_rate = 1.0"), Path::new(".")).unwrap_err();
    assert!(e.contains("learning_rate"), "{e}");
    let e = TrainConfig::from_toml(&SMALL.replace("epochs = 2", "epochs = 0"), Path::new(".")).unwrap_err();
    assert!(e.contains("ppo.epochs"), "{e}");
    let e = TrainConfig::from_toml(&SMALL.replace("[ppo]", "[ppo]\nclip = -0.1"), Path::new(".")).unwrap_err();
    assert!(e.contains("ppo.clip"), "{e}");
    let e = TrainConfig::from_toml(&SMALL.replace("hinges = 5", "hinges = 2"), Path::new(".")).unwrap_err();
    assert!(e.contains('3'), "{e}");
    // The CLI refuses before creating the run folder.
    let dir = tmp("refuse");
    let path = dir.join("bad.toml");
    std::fs::write(&path, SMALL.replace("[net]", "[net]\ndepth = 3")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_chemoswim"))
        .args(["train", "--config"])
        .arg(&path)
        .arg("--runs")
        .arg(dir.join("runs"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("depth"));
    assert!(!dir.join("runs/small").exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_checkpoint_from_another_format_is_refused() {
    let cfg = TrainConfig::from_toml(SMALL, Path::new(".")).unwrap();
    let d = tmp("format");
    train(&cfg, &opts(&d, None, Some(2))).unwrap();
    let ck = d.join("small/checkpoints/iter-0000002/state.json");
    let text = std::fs::read_to_string(&ck).unwrap().replacen("\"format\":1", "\"format\":99", 1);
    std::fs::write(&ck, text).unwrap();
    let err = train(&cfg, &opts(&d, Some(d.join("small")), None)).unwrap_err().to_string();
    assert!(err.contains("another version") && err.contains("format"), "{err}");
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn the_shipped_skill_configs_parse() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/skills");
    for name in ["chain-forward", "chain-left-forward", "ring-forward", "ring-forward-null"] {
        let c = TrainConfig::from_file(&dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(c.name, name);
    }
    // The gel's skills: the water ones' settings, in the Brinkman medium.
    for (name, alpha) in [
        ("chain-forward-gel-1", 1.0),
        ("chain-forward-gel-3", 3.0),
        ("chain-forward-gel-10", 10.0),
        ("chain-left-forward-gel-3", 3.0),
    ] {
        let c = TrainConfig::from_file(&dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(c.name, name);
        assert_eq!(c.scenario().unwrap().medium, chemoswim::sim::stokes::Medium::Brinkman { alpha }, "{name}");
        let water = TrainConfig::from_file(&dir.join(format!("{}.toml", name.split("-gel-").next().unwrap()))).unwrap();
        assert_eq!(c.ppo, water.ppo, "{name}");
        assert_eq!(c.iterations, water.iterations, "{name}");
    }
    // The paper's bound rule, with the refused push penalized.
    let paper = TrainConfig::from_file(&dir.join("ring-forward-null.toml")).unwrap();
    let s = paper.scenario().unwrap();
    assert_eq!(s.null_rule.at_bound, chemoswim::sim::dynamics::AtBound::Null);
    assert!(s.env.reward.null_overshoot.is_some());
    for name in ["chain-static-paper", "chain-static-sensors", "ring-static-sensors"] {
        let chem = TrainConfig::from_file(&dir.join(format!("../chemotaxis/{name}.toml"))).unwrap();
        assert!(chem.high.is_some(), "{name}");
        assert!(chem.scenario().unwrap().name.starts_with("static-source-"), "{name}");
    }
    for name in ["ring-aligned", "ring-vortex", "ring-vortex-relocate"] {
        let aligned = TrainConfig::from_file(&dir.join(format!("../chemotaxis/{name}.toml"))).unwrap();
        let observation = aligned.high.as_ref().unwrap().observation;
        assert_eq!(observation, chemoswim::hierarchy::chemotaxis::ObservationMode::Aligned, "{name}");
        aligned.validate().unwrap();
    }
    let relocating = TrainConfig::from_file(&dir.join("../chemotaxis/ring-vortex-relocate.toml")).unwrap();
    let high = relocating.high.unwrap();
    assert!(high.relocate.is_some_and(|r| r.lattice == Some(1.0)), "targets at the cells' corners");
    assert_eq!(high.reward, chemoswim::hierarchy::chemotaxis::HighReward::LogConcentration);
    for name in ["chain-constriction", "ring-constriction"] {
        let channel = TrainConfig::from_file(&dir.join(format!("../chemotaxis/{name}.toml"))).unwrap();
        let s = channel.scenario().unwrap();
        assert!(channel.high.is_some() && s.channel.is_some() && s.obstacle().is_some(), "{name}");
    }
    // The GPU's: chain-forward's body, sensors, reward and PPO constants in a batch of 4,096.
    let gpu = TrainConfig::from_file(&dir.join("chain-forward-gpu.toml")).unwrap();
    let water = TrainConfig::from_file(&dir.join("chain-forward.toml")).unwrap();
    let (sg, sw) = (gpu.scenario().unwrap(), water.scenario().unwrap());
    assert_eq!((sg.batch, sg.swimmer, &sg.env), (4096, sw.swimmer, &sw.env));
    assert_eq!((gpu.ppo.gamma, gpu.ppo.clip, &gpu.net), (water.ppo.gamma, water.ppo.clip, &water.net));
    assert_eq!(TrainConfig::builtin().name, "chain-forward");
    TrainConfig::builtin().validate().unwrap();
}

/// The policies in the repository do what README says (the deterministic policy from the
/// straight start, 100 steps of warm-up, whole strokes within 200 steps).
#[test]
fn the_shipped_chain_policies_swim_and_turn() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies");
    let fwd = Policy::load(&root.join("chain-forward")).unwrap();
    let (r, _) = chemoswim::tools::skill::evaluate(&fwd, 100, 200, None).unwrap();
    assert!(r.speed >= 0.017 && r.null_fraction == 0.0, "chain-forward: {r:?}");
    let left = Policy::load(&root.join("chain-left-forward")).unwrap();
    let (r, _) = chemoswim::tools::skill::evaluate(&left, 100, 200, None).unwrap();
    assert!(r.rotation_rate > 0.05 && r.path_speed > 0.01, "chain-left-forward turns left: {r:?}");
}

#[test]
fn the_shipped_ring_policy_swims() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies");
    let ring = Policy::load(&root.join("ring-forward")).unwrap();
    // The deterministic policy: the `stop` rule's held gaps keep its mean action from
    // stalling against the minimum vertex distance or a crossing.
    let (r, _) = chemoswim::tools::skill::evaluate(&ring, 100, 400, None).unwrap();
    // The paper's ring: ~0.0013 Omega_hat d.
    assert!(r.speed >= 0.0013 && r.null_fraction <= 0.05, "ring-forward, deterministic: {r:?}");
    let (r, _) = chemoswim::tools::skill::evaluate(&ring, 100, 400, Some(2)).unwrap();
    assert!(r.speed >= 0.0013, "ring-forward, sampled: {r:?}");
}

#[test]
fn ctrl_c_writes_a_checkpoint_before_stopping() {
    let dir = tmp("sigint");
    // Checkpoints only every 1000 iterations: the one found after Ctrl-C is the handler's.
    let cfg_path = write_small(&dir, 5000, 1000);
    let runs = dir.join("runs");
    let mut child = spawn_training(&cfg_path, &runs, 3);
    // The shell's own `kill` (no procps needed on a bare machine).
    let ok = Command::new("sh").args(["-c", &format!("kill -INT {}", child.id())]).status().unwrap();
    assert!(ok.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "a Ctrl-C'd run exits cleanly: {status:?}");
    let latest = std::fs::read_to_string(runs.join("small/checkpoints/latest")).unwrap();
    let done = read_metrics(&runs.join("small")).unwrap().len();
    assert!(done < 5000 && latest.trim() == format!("iter-{done:07}"), "{latest} after {done} iterations");
    std::fs::remove_dir_all(dir).unwrap();
}

/// `[[alongside]]`: the swimmers of more scenarios train in the same batch, each with its own
/// flow; the frozen config reads back the same; a different swimmer is refused by name.
#[test]
fn alongside_scenarios_share_one_training_batch() {
    use chemoswim::hierarchy::train::TrainEnv;
    use chemoswim::sim::stokes::flow::FlowConfig;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/chemotaxis");
    let base = std::fs::read_to_string(dir.join("ring-vortex-relocate.toml")).unwrap();
    let faster = |hinges: usize| {
        format!(
            "{base}\n[[alongside]]\nname = \"faster-cells\"\nbatch = 2\nstart_at = \"centroid\"\n\
             [alongside.swimmer]\ntopology = \"ring\"\nhinges = {hinges}\nlength = 3.141592653589793\n\
             [alongside.null_rule]\nat_bound = \"stop\"\nmin_vertex_distance = 0.0095\n\
             [alongside.flow]\nkind = \"vortices\"\nspeed = 0.0444\ncell = 1.0\n\
             [alongside.env]\nsensors = [\"angles\", \"concentration\"]\n\
             [[alongside.env.field.sources]]\nstrength = 1.0\npath = {{ kind = \"static\", x = 4.0, y = 4.0 }}\n"
        )
    };
    let mut cfg = TrainConfig::from_toml(&faster(20), &dir).unwrap();
    cfg.scenario.as_mut().unwrap().batch = 1;
    let frozen = TrainConfig::from_toml(&toml::to_string(&cfg).unwrap(), &dir).unwrap();
    assert_eq!(frozen, cfg, "a resumed run reads the same config back");
    let TrainEnv::High(h) = TrainEnv::build(&cfg, &EnvBackend::Cpu { threads: 1 }).unwrap() else {
        panic!("an upper-level config")
    };
    let flows = &h.inner().state().flow;
    assert_eq!(flows.len(), 3);
    let speed = |f: &Option<FlowConfig>| match f {
        Some(FlowConfig::Vortices { speed, .. }) => *speed,
        other => panic!("{other:?}"),
    };
    assert_eq!((speed(&flows[0]), speed(&flows[1]), speed(&flows[2])), (0.0222, 0.0444, 0.0444));
    let other = TrainConfig::from_toml(&faster(12), &dir).unwrap();
    let err = TrainEnv::build(&other, &EnvBackend::Cpu { threads: 1 }).err().unwrap().to_string();
    assert!(err.contains("swimmer") && err.contains("faster-cells"), "{err}");
}

#[test]
fn a_corrupted_latest_checkpoint_falls_back_to_the_previous_one() {
    let cfg =
        TrainConfig::from_toml(&SMALL.replace("checkpoint_every = 2", "checkpoint_every = 1"), Path::new(".")).unwrap();
    let a = tmp("fallback-straight");
    train(&cfg, &opts(&a, None, None)).unwrap();
    for (tag, file) in [("model", "model.bpk"), ("state", "state.json")] {
        let b = tmp(&format!("fallback-{tag}"));
        train(&cfg, &opts(&b, None, Some(3))).unwrap();
        let run = b.join("small");
        // Corrupt the latest checkpoint (iteration 3): a flipped bit, or a state cut short.
        let path = run.join("checkpoints/iter-0000003").join(file);
        let mut bytes = std::fs::read(&path).unwrap();
        if file == "model.bpk" {
            let i = bytes.len() / 2;
            bytes[i] ^= 0x10;
        } else {
            bytes.truncate(bytes.len() / 2);
        }
        std::fs::write(&path, bytes).unwrap();
        let (dir, state) = chemoswim::rl::checkpoint::read_latest(&run).unwrap();
        assert!(dir.ends_with("iter-0000002") && state.iteration == 2, "{}: {}", tag, dir.display());
        // The resumed run redoes iteration 3 and ends as the uninterrupted one.
        let rest = train(&cfg, &opts(&b, Some(run.clone()), None)).unwrap();
        assert_eq!(rest.iterations, 4);
        let (ma, mb) = (read_metrics(&a.join("small")).unwrap(), read_metrics(&run).unwrap());
        assert_eq!(timeless(&ma), timeless(&mb), "{tag}: same metrics, iteration by iteration");
    }
    // No usable checkpoint at all: refused with a message.
    let c = tmp("fallback-none");
    train(&cfg, &opts(&c, None, Some(1))).unwrap();
    let run = c.join("small");
    std::fs::remove_dir_all(run.join("checkpoints")).unwrap();
    let e = train(&cfg, &opts(&c, Some(run), None)).unwrap_err().to_string();
    assert!(e.contains("no checkpoint to resume from"), "{e}");
}

/// `init_from`: a run starts from a trained policy's networks and observation statistics (at a
/// vanishing learning rate its policy after one iteration acts as the one it started from, a
/// fresh run's does not), the path is read relative to the config's folder, and a policy that
/// observes, acts or is shaped otherwise is refused by name.
#[test]
fn a_run_starts_from_a_trained_policy() {
    let runs = tmp("init");
    let cfg = TrainConfig::from_toml(SMALL, Path::new(".")).unwrap();
    train(&cfg, &opts(&runs, None, None)).unwrap();
    let from = runs.join("small/policy");
    // Written beside the runs, pointing back into them relatively.
    let cfg_dir = runs.join("cfg");
    std::fs::create_dir_all(&cfg_dir).unwrap();
    let tuned = |name: &str, init: Option<&str>, hidden: &str| {
        let mut text = SMALL
            .replace("name = \"small\"", &format!("name = \"{name}\""))
            .replace("iterations = 4", "iterations = 1")
            .replace("[ppo]", "[ppo]\nlr = 1e-12")
            .replace("hidden = [16, 16]", hidden);
        if let Some(init) = init {
            text = text.replace("threads = 1", &format!("threads = 1\ninit_from = \"{init}\""));
        }
        let path = cfg_dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        TrainConfig::from_file(&path)
    };
    let fine = tuned("fine", Some("../small/policy"), "hidden = [16, 16]").unwrap();
    assert_eq!(fine.init_from.as_deref(), Some(from.as_path()), "resolved from the config's folder");
    train(&fine, &opts(&runs, None, None)).unwrap();
    let fresh = tuned("fresh", None, "hidden = [16, 16]").unwrap();
    train(&fresh, &opts(&runs, None, None)).unwrap();
    // The networks, seen through the observation statistics each policy ended with (the new
    // run's go on from the old ones with its own rollout's observations).
    let obs: Vec<f32> = (0..10).map(|k| 0.1 * k as f32 - 0.4).collect();
    let load = |dir: &str| Policy::load(&runs.join(dir)).unwrap();
    let (a, b, c) = (load("small/policy"), load("fine/policy"), load("fresh/policy"));
    let norm = |p: &Policy| {
        let mut o = obs.clone();
        p.meta.norm.apply(&mut o);
        o
    };
    let (na, nb) = (norm(&a), norm(&b));
    let raw = |p: &Policy, o: &[f32]| p.model.act_values(o, 2, &Default::default()).0;
    let gap = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max);
    let (ya, yb, yc) = (raw(&a, &na), raw(&b, &na), raw(&c, &na));
    assert!(gap(&ya, &yb) < 1e-6, "started from the networks: {ya:?} against {yb:?}");
    assert!(gap(&ya, &yc) > 1e-3, "a fresh run's networks act otherwise: {ya:?} against {yc:?}");
    let steps = 2.0 * 6.0;
    assert!((b.meta.norm.count - a.meta.norm.count - steps).abs() < 1e-6, "the statistics go on from the old ones");
    assert!(gap(&na, &nb) < 0.5, "and stay near them: {na:?} against {nb:?}");
    // Shaped otherwise, or not there.
    let other = tuned("other", Some("../small/policy"), "hidden = [8]").unwrap();
    let err = train(&other, &opts(&runs, None, None)).unwrap_err().to_string();
    assert!(err.contains("init_from") && err.contains("hidden widths"), "{err}");
    let missing = tuned("missing", Some("../nowhere/policy"), "hidden = [16, 16]").unwrap();
    let err = train(&missing, &opts(&runs, None, None)).unwrap_err().to_string();
    assert!(err.contains("nowhere"), "{err}");
    std::fs::remove_dir_all(runs).unwrap();
}
