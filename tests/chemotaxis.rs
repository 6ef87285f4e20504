//! The high level: the coarse step's candidates, and the coarse step alone (no learning)
//! bringing chains up the gradient with the shipped primitives.

mod common;
use chemoswim::env::Scenario;
use chemoswim::hierarchy::chemotaxis::{HighLevelConfig, HighLevelEnv, candidates};
use chemoswim::hierarchy::primitives::ChainPrimitives;
use chemoswim::hierarchy::primitives::Primitives;
use chemoswim::hierarchy::train::Policy;
use chemoswim::rl::env::RlEnv;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn scenario(name: &str) -> Scenario {
    let text = std::fs::read_to_string(root().join(format!("configs/scenarios/{name}.toml"))).unwrap();
    Scenario::from_toml(&text).unwrap()
}

fn chain_primitives() -> Primitives {
    let p = |n: &str| Policy::load(&root().join("policies").join(n)).unwrap();
    Primitives::Chain(Box::new(ChainPrimitives::new(p("chain-forward"), p("chain-left-forward")).unwrap()))
}

#[test]
fn the_coarse_step_picks_the_group_facing_the_source() {
    let mut s = scenario("static-source-chain");
    s.batch = 2;
    // Swimmer 0 faces the source at (4, 0); swimmer 1 has its back to it.
    let mut state = s.initial_state().unwrap();
    state.pose[3..6].copy_from_slice(&[1.0, 0.0, std::f64::consts::PI]);
    let cfg = s.batch_config().unwrap();
    let backend = chemoswim::batch::CpuBackend::new(cfg, 1, &state).unwrap();
    let env = chemoswim::env::VecEnv::new(Box::new(backend), cfg.swimmer, 0.2, s.env.clone()).unwrap();
    let prims = chain_primitives();
    assert_eq!(candidates(&prims, &env, 0), vec![0, 1, 5], "forward group {{1, 2, 6}}");
    assert_eq!(candidates(&prims, &env, 1), vec![2, 3, 4], "backward group {{3, 4, 5}}");
}

#[test]
fn the_coarse_step_alone_climbs_the_gradient() {
    let mut s = scenario("static-source-chain");
    s.batch = 6;
    s.jitter.heading = std::f64::consts::PI; // any start direction
    let env = s.build_cpu(2).unwrap();
    let mut cfg = HighLevelConfig::paper(chemoswim::Topology::Chain);
    cfg.reselect_every = 1; // re-select every step: the baseline without learning
    let mut h = HighLevelEnv::new(env, chain_primitives(), cfg).unwrap();
    let start: Vec<f64> = h.positions().iter().map(|c| (c[0] - 4.0).hypot(c[1])).collect();
    let mut reward = 0.0;
    for _ in 0..60 {
        // Action 1: no adjustment.
        let t = h.step(&[1.0; 6]).unwrap();
        reward += t.rewards.iter().map(|&r| f64::from(r)).sum::<f64>();
    }
    let end: Vec<f64> = h.positions().iter().map(|c| (c[0] - 4.0).hypot(c[1])).collect();
    eprintln!("distance to the target: {start:?} -> {end:?}; summed reward {reward:.3}");
    let gain: f64 = start.iter().zip(&end).map(|(a, b)| a - b).sum::<f64>() / 6.0;
    // 60 steps x 5 low-level steps x 0.2 = 60 time units at ~0.02 L per unit: ~1 L at most.
    assert!(gain > 0.3, "mean approach {gain}");
    assert!(reward > 0.0);
}

#[test]
fn eval_reports_successes_disturbances_and_writes_its_files() {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{EvalOptions, run_baseline, write_outputs};
    // A strong disturbing source right in front of the start captures the chains first.
    let text = r#"
name = "trap"
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles", "concentration"]
[[env.field.sources]]
strength = 1.0
path = { kind = "static", x = 4.0, y = 0.0 }
[[env.field.sources]]
strength = 5.0
path = { kind = "static", x = 1.4, y = 0.0 }
[success]
radius = 0.3
time_limit = 120.0
"#;
    let s = Scenario::from_toml(text).unwrap();
    let prims = load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let (report, traj) = run_baseline(
        &s,
        prims,
        &EvalOptions { samples: 3, seed: 7, threads: 2, gpu: None, progress: false, squeeze_reach: None },
        1,
    )
    .unwrap();
    eprintln!("{report:?}");
    assert_eq!(report.outcomes.len(), 3);
    // Measured: samples 0 and 1 captured, sample 2 circling the disturbing source at 0.35.
    assert!(report.outcomes.iter().all(|o| !o.success), "{:?}", report.outcomes);
    assert!(report.outcomes.iter().filter(|o| o.captured_by_disturbance).count() >= 2, "{:?}", report.outcomes);
    assert_eq!(report.success_rate, 0.0);
    let dir = std::env::temp_dir().join(format!("chemoswim-eval-{}", std::process::id()));
    let files = write_outputs(&dir, &s, &report, &traj).unwrap();
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 100, "{}", f.display());
    }
    let csv = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    assert!(csv.starts_with("sample,t,x,y\n") && csv.lines().count() > 3);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_upper_level_trains_and_resumes_exactly() {
    use chemoswim::env::EnvBackend;
    use chemoswim::hierarchy::train::TrainConfig;
    use chemoswim::hierarchy::train::{Metrics, RunOptions, read_metrics, train};
    let text = common::small_high_training("high");
    let cfg = TrainConfig::from_toml(&text, Path::new(".")).unwrap();
    let run = |tag: &str, max: Option<usize>, resume: bool| {
        let runs = std::env::temp_dir().join(format!("chemoswim-high-{tag}-{}", std::process::id()));
        if !resume {
            let _ = std::fs::remove_dir_all(&runs);
        }
        let opts = RunOptions {
            runs_dir: runs.clone(),
            resume: resume.then(|| runs.join("high")),
            backend: EnvBackend::Cpu { threads: 1 },
            stop: Default::default(),
            progress: false,
            max_iterations: max,
            extend_to: None,
            set: Vec::new(),
        };
        train(&cfg, &opts).unwrap();
        runs
    };
    let a = run("straight", None, false);
    let b = run("split", Some(2), false);
    run("split", None, true);
    let strip = |m: Vec<Metrics>| -> Vec<Metrics> {
        m.into_iter()
            .map(|x| Metrics { steps_per_second: 0.0, seconds: 0.0, collect_seconds: 0.0, update_seconds: 0.0, ..x })
            .collect()
    };
    let (ma, mb) = (strip(read_metrics(&a.join("high")).unwrap()), strip(read_metrics(&b.join("high")).unwrap()));
    assert_eq!(ma.len(), 3);
    assert!(ma.iter().all(|m| m.stat("distance_to_target").is_some_and(|d| d > 1.0)));
    assert_eq!(ma, mb, "a resumed upper level repeats the uninterrupted one");
    // The trained upper level drives an evaluation; a skill policy is refused there.
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::Controller;
    let mut sc = cfg.scenario().unwrap().clone();
    sc.success.time_limit = 20.0;
    let prims =
        || load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let dir = a.join("high/policy");
    let opts = chemoswim::tools::evaluate::EvalOptions {
        samples: 2,
        seed: 3,
        threads: 1,
        gpu: None,
        progress: false,
        squeeze_reach: None,
    };
    let learned =
        |sampled| Controller::Learned { policy: Box::new(Policy::load(&dir).unwrap()), dir: dir.clone(), sampled };
    let (report, traj) = chemoswim::tools::evaluate::run(&sc, prims(), &opts, &learned(false)).unwrap();
    assert_eq!(report.controller, "high (deterministic)");
    assert_eq!(report.outcomes.len(), 2);
    assert!(traj.iter().all(|t| t.len() > 5));
    // Sampled adjustments: seeded, so a second evaluation repeats the first.
    let (r1, t1) = chemoswim::tools::evaluate::run(&sc, prims(), &opts, &learned(true)).unwrap();
    let (_, t2) = chemoswim::tools::evaluate::run(&sc, prims(), &opts, &learned(true)).unwrap();
    assert_eq!(r1.controller, "high (sampled)");
    assert_eq!(t1, t2);
    let skill = root().join("policies/chain-forward");
    let wrong = Controller::Learned { policy: Box::new(Policy::load(&skill).unwrap()), dir: skill, sampled: false };
    let err = chemoswim::tools::evaluate::run(&sc, prims(), &opts, &wrong).err().unwrap().to_string();
    assert!(err.contains("[high]"), "{err}");
    std::fs::remove_dir_all(a).unwrap();
    std::fs::remove_dir_all(b).unwrap();
}

/// A source that starts beside the chains and moves away on a circle: captured at once, then
/// followed to the time limit with a tracking error; the trajectories run to the limit.
#[test]
fn a_moving_target_is_followed_after_capture() {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run};
    let text = r#"
name = "chase"
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles", "concentration"]
[[env.field.sources]]
strength = 1.0
path = { kind = "circle", center = [0.5, 1.5], radius = 1.0, omega = -0.002, phase = -1.5707963267948966 }
[success]
radius = 1.05
time_limit = 30.0
"#;
    let s = Scenario::from_toml(text).unwrap();
    let prims = load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let opts = EvalOptions { samples: 2, seed: 1, threads: 1, gpu: None, progress: false, squeeze_reach: None };
    let (report, traj) = run(&s, prims, &opts, &Controller::Baseline { reselect_every: 20 }).unwrap();
    assert_eq!(report.success_rate, 1.0, "{report:?}");
    let u = report.source_speed.unwrap();
    assert!((u - 0.002).abs() < 1e-6, "source speed {u}");
    for (o, t) in report.outcomes.iter().zip(&traj) {
        assert!(o.time_to_target.unwrap() < 2.0, "{o:?}");
        let e = o.tracking_error.unwrap();
        assert!(e > 0.0 && e < 1.5, "{o:?}");
        // Followed to the limit (30 / 1.0 per high-level step), not stopped at the capture.
        assert_eq!(t.len(), 31);
    }
    assert!(report.mean_tracking_error.is_some());
}

#[test]
fn sweep_sets_a_scenario_key_and_writes_its_table_and_figure() {
    use chemoswim::hierarchy::primitives::load_primitives;
    use chemoswim::tools::evaluate::{Controller, EvalOptions, scenario_with, sweep};
    let text = std::fs::read_to_string(root().join("configs/scenarios/vortex-chain.toml")).unwrap();
    let s = scenario_with(&text, "flow.speed", 0.07).unwrap();
    assert!(matches!(s.flow, Some(chemoswim::sim::stokes::flow::FlowConfig::Vortices { speed, .. }) if speed == 0.07));
    let s = scenario_with(&text, "env.field.sources.0.strength", 2.0).unwrap();
    assert_eq!(s.env.field.unwrap().sources[0].strength, 2.0);
    for (key, why) in [
        ("flow.sped", "no `sped`"),
        ("env.field.sources.3.strength", "index 3"),
        ("env.field.sources.x", "must be an index"),
        ("name", "not a number"),
        ("flow.cell", "flow.cell"),
    ] {
        let value = if key == "flow.cell" { -1.0 } else { 1.0 };
        let err = scenario_with(&text, key, value).err().unwrap().to_string();
        assert!(err.contains(why) && err.contains("`param`"), "{key}: {err}");
    }
    // Two speeds, two samples each, a short time limit: the table, the JSON and the figure.
    let text = text.replace("[flow]", "[success]\nradius = 0.25\ntime_limit = 4.0\n[flow]");
    let dir = std::env::temp_dir().join(format!("chemoswim-sweep-{}", std::process::id()));
    let prims = |t| load_primitives(t, &chemoswim::hierarchy::primitives::default_primitives(t));
    let opts = EvalOptions { samples: 2, seed: 1, threads: 1, gpu: None, progress: false, squeeze_reach: None };
    let base = Controller::Baseline { reselect_every: 20 };
    let rows =
        sweep(&text, "flow.speed", &[0.0, 0.1], Some(0.02), &prims, &opts, &base, &dir, &Default::default()).unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1].ratio, Some(5.0));
    // The fast flow carries the chains farther in the same time than no flow.
    let moved =
        |r: &chemoswim::tools::evaluate::SweepRow| r.report.outcomes.iter().map(|o| o.final_distance).sum::<f64>();
    assert!((moved(&rows[0]) - moved(&rows[1])).abs() > 1e-3);
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv.lines().nth(2).unwrap().starts_with("0.1,5,"), "{csv}");
    for f in ["sweep.png", "sweep.svg", "sweep.json", "flow.speed=0.1/trajectories.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 100, "{f}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// The mean distance to the static source after `time` of the shipped upper level
/// `policies/<policy>` (sampled adjustments) and of the coarse baseline, 6 swimmers each.
fn learned_and_baseline_distance(scenario_name: &str, policy: &str, time: f64) -> (f64, f64) {
    learned_and_baseline_distance_in(scenario(scenario_name), policy, time)
}

/// [`learned_and_baseline_distance`] for a scenario already read (and edited).
fn learned_and_baseline_distance_in(mut s: Scenario, policy: &str, time: f64) -> (f64, f64) {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run};
    s.success.time_limit = time;
    let topology = s.swimmer.topology;
    let prims = || load_primitives(topology, &default_primitives(topology)).unwrap();
    let opts = EvalOptions { samples: 6, seed: 1, threads: 2, gpu: None, progress: false, squeeze_reach: None };
    let dir = root().join("policies").join(policy);
    let learned = Controller::Learned { policy: Box::new(Policy::load(&dir).unwrap()), dir, sampled: true };
    let mean = |c: &Controller| {
        let (r, _) = run(&s, prims(), &opts, c).unwrap();
        r.outcomes.iter().map(|o| o.final_distance).sum::<f64>() / r.outcomes.len() as f64
    };
    (mean(&learned), mean(&Controller::Baseline { reselect_every: 20 }))
}

/// The shipped upper level (policies/chain-chemotaxis) climbs the static source's gradient
/// faster than the coarse step alone: mean distance after 150 time units, 6 chains.
#[test]
fn the_shipped_chain_upper_level_beats_the_coarse_baseline_early() {
    let (l, b) = learned_and_baseline_distance("static-source-chain", "chain-chemotaxis", 150.0);
    eprintln!("mean distance after 150: learned {l:.3}, baseline {b:.3} (start 4)");
    assert!(l < 2.5 && l < b - 0.3, "learned {l}, baseline {b}");
}

/// The shipped vortex level (policies/ring-chemotaxis-vortex) brings rings through the cells
/// at U_v = 2 U to the source on the cells' corner, where the coarse step alone is still far:
/// mean distance after 700 time units, 6 rings.
#[test]
fn the_shipped_ring_vortex_level_beats_the_coarse_baseline_in_the_cells() {
    let mut s = scenario("vortex-ring");
    s.flow = Some(chemoswim::sim::stokes::flow::FlowConfig::Vortices { speed: 0.0222, cell: 1.0 });
    let (l, b) = learned_and_baseline_distance_in(s, "ring-chemotaxis-vortex", 700.0);
    eprintln!("mean distance after 700 at 2 U: learned {l:.3}, baseline {b:.3} (start 5.66)");
    assert!(l < 2.0 && l < b - 1.0, "learned {l}, baseline {b}");
}

/// In faster cells (U_v = 4 U, where the level that saw only the pattern at its body was caught
/// in the vortex cores on the way and never arrived) the shipped vortex level, which sees the
/// last interval's trend too, still brings the rings near the corner sooner than the coarse
/// step alone: mean distance after 700 time units, 6 rings.
#[test]
fn the_shipped_ring_vortex_level_beats_the_coarse_baseline_in_fast_cells() {
    let mut s = scenario("vortex-ring");
    s.flow = Some(chemoswim::sim::stokes::flow::FlowConfig::Vortices { speed: 0.0444, cell: 1.0 });
    let (l, b) = learned_and_baseline_distance_in(s, "ring-chemotaxis-vortex", 700.0);
    eprintln!("mean distance after 700 at 4 U: learned {l:.3}, baseline {b:.3} (start 5.66)");
    assert!(l < b - 1.0, "learned {l}, baseline {b}");
}

/// The shipped ring upper level (policies/ring-chemotaxis) climbs the static source's gradient
/// faster than the coarse step alone: mean distance after 200 time units, 6 rings.
#[test]
fn the_shipped_ring_upper_level_beats_the_coarse_baseline_early() {
    let (l, b) = learned_and_baseline_distance("static-source-ring", "ring-chemotaxis", 200.0);
    eprintln!("mean distance after 200: learned {l:.3}, baseline {b:.3} (start 4)");
    assert!(l < 2.5 && l < b - 0.3, "learned {l}, baseline {b}");
}

/// A sample whose solve fails (here: chains started through a wall) is recorded with the
/// reason and the others run on: the evaluation does not lose the batch.
#[test]
fn a_failed_sample_is_recorded_and_the_others_run_on() {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run};
    let text = r#"
name = "wall-start"
start = { x = 0.0, y = 0.1, heading = 0.0 }
jitter = { position = 0.3 }
[swimmer]
topology = "chain"
hinges = 9
[wall]
wall = { y = 0.0 }
steric = { alpha1 = 0.5 }
[env]
sensors = ["angles", "concentration"]
[[env.field.sources]]
strength = 1.0
path = { kind = "static", x = 4.0, y = 2.0 }
[success]
radius = 0.25
time_limit = 5.0
"#;
    let s = Scenario::from_toml(text).unwrap();
    let prims = load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let opts = EvalOptions { samples: 8, seed: 3, threads: 1, gpu: None, progress: false, squeeze_reach: None };
    let (report, traj) = run(&s, prims, &opts, &Controller::Baseline { reselect_every: 20 }).unwrap();
    let failed: Vec<_> = report.outcomes.iter().filter(|o| o.failure.is_some()).collect();
    eprintln!("{} of 8 failed: {:?}", failed.len(), failed.first().and_then(|o| o.failure.clone()));
    assert!(!failed.is_empty() && failed.len() < 8, "{:?}", report.outcomes);
    assert!(failed.iter().all(|o| o.failure.as_deref().unwrap().contains("wall")));
    // The others ran to the time limit (5 high-level steps after the start).
    for (o, t) in report.outcomes.iter().zip(&traj) {
        if o.failure.is_none() {
            assert_eq!(t.len(), 6, "sample {}", o.sample);
        }
    }
}

/// The ring's `aligned` observation is the scale-free concentration pattern in the current
/// primitive's frame: turning the primitive by 3 turns the observation by 3 entries, its
/// largest entry is 1 in magnitude, and the chain refuses it.
#[test]
fn the_aligned_observation_turns_with_the_primitive() {
    use chemoswim::hierarchy::chemotaxis::ObservationMode;
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    let ring = chemoswim::Topology::Ring;
    let mut s = scenario("static-source-ring");
    s.batch = 2;
    let mut cfg = HighLevelConfig::paper(ring);
    cfg.observation = ObservationMode::Aligned;
    let prims = load_primitives(ring, &default_primitives(ring)).unwrap();
    let mut h = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims, cfg.clone()).unwrap();
    h.step(&[1.0, 2.0]).unwrap();
    let o = h.observe();
    assert_eq!(o.len(), 40);
    for part in o.chunks(20) {
        let max = part.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!((max - 1.0).abs() < 1e-6, "{part:?}");
    }
    let mut high = h.high_state();
    let k = high.current[0];
    high.current[0] = (k + 3) % 20;
    let snap = h.inner().snapshot();
    h.restore_parts(&snap, &high).unwrap();
    let turned = h.observe();
    for j in 0..20 {
        assert_eq!(turned[j], o[(j + 3) % 20], "entry {j}");
    }
    assert_eq!(turned[20..], o[20..], "the other ring is unchanged");
    let chain = scenario("static-source-chain");
    let err = HighLevelEnv::new(chain.build_cpu(1).unwrap(), chain_primitives(), cfg).err().unwrap().to_string();
    assert!(err.contains("aligned"), "{err}");
}

/// `[high] relocate`: a ring that reaches its target gets a new one on the lattice at the
/// stated distance; the interval's reward is measured against the old target; a checkpoint
/// carries the moved targets.
#[test]
fn reached_targets_move_on_and_survive_a_checkpoint() {
    use chemoswim::hierarchy::chemotaxis::{HighReward, ObservationMode, Relocate};
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::sim::field::SourcePath;
    let ring = chemoswim::Topology::Ring;
    let mut s = scenario("static-source-ring");
    s.batch = 2;
    // The source starts inside both rings (centroids at the origin): reached at once.
    s.env.field.as_mut().unwrap().sources[0].path = SourcePath::Static { x: 0.1, y: 0.0 };
    let mut cfg = HighLevelConfig::paper(ring);
    cfg.observation = ObservationMode::Aligned;
    cfg.reward = HighReward::LogConcentration;
    cfg.relocate = Some(Relocate { radius: 0.25, distance: 3.0, lattice: Some(1.0) });
    let prims = || load_primitives(ring, &default_primitives(ring)).unwrap();
    let mut h = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg.clone()).unwrap();
    let old = |h: &HighLevelEnv, i: usize| -> f64 {
        let c: f64 = h
            .inner()
            .hinge_points(i)
            .iter()
            .map(|p| 1.0 / (4.0 * std::f64::consts::PI * (p[0] - 0.1).hypot(p[1])))
            .sum();
        c.ln()
    };
    let before: Vec<f64> = (0..2).map(|i| old(&h, i)).collect();
    let t = h.step(&[1.0, 1.0]).unwrap();
    let reached = t.stats.iter().find(|(n, _)| *n == "targets_reached").unwrap().1;
    assert_eq!(reached, 2.0);
    for (i, start) in before.iter().enumerate() {
        let want = cfg.reward_scale * (old(&h, i) - start);
        assert!((f64::from(t.rewards[i]) - want).abs() < 1e-3 * want.abs().max(1.0), "{} vs {want}", t.rewards[i]);
        let p = h.target(i).unwrap();
        let c = h.positions()[i];
        let d = (p[0] - c[0]).hypot(p[1] - c[1]);
        assert!(p[0] == p[0].round() && p[1] == p[1].round(), "on the lattice: {p:?}");
        assert!((d - 3.0).abs() <= std::f64::consts::FRAC_1_SQRT_2 + 1e-12, "distance {d}");
        // The ring now senses the new target.
        let sum: f64 = h.inner().hinge_concentrations(i).iter().sum();
        let want: f64 = h
            .inner()
            .hinge_points(i)
            .iter()
            .map(|q| 1.0 / (4.0 * std::f64::consts::PI * (q[0] - p[0]).hypot(q[1] - p[1])))
            .sum();
        assert!((sum - want).abs() < 1e-12 * want);
    }
    assert_ne!(h.target(0), h.target(1), "each ring draws its own direction");
    let snap = RlEnv::snapshot(&h).unwrap();
    let json = serde_json::to_string(&snap).unwrap();
    let mut fresh = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg.clone()).unwrap();
    fresh.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!((fresh.target(0), fresh.target(1)), (h.target(0), h.target(1)));
    assert_eq!(fresh.observe(), h.observe());
    let (a, b) = (h.step(&[0.0, 2.0]).unwrap(), fresh.step(&[0.0, 2.0]).unwrap());
    assert_eq!(a.rewards, b.rewards, "the restored run continues alike");
    // A rounded target that could land within reach is refused.
    cfg.relocate = Some(Relocate { radius: 0.25, distance: 0.9, lattice: Some(1.0) });
    let err = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg).err().unwrap().to_string();
    assert!(err.contains("high.relocate.distance"), "{err}");
}

/// Each outcome reports the share of its low-level steps that were null: small for the shipped
/// chain primitives, near 1 when the joint bound is so tight (theta_hat = 0.01 under the
/// paper's `null` rule) that every stroke is refused; a stuck swimmer shows as stuck.
#[test]
fn an_outcome_says_how_many_of_its_steps_were_null() {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{EvalOptions, run_baseline};
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/static-source-chain.toml"),
    )
    .unwrap();
    let mut s = Scenario::from_toml(&text).unwrap();
    s.success.time_limit = 20.0;
    let prims =
        || load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let opts = EvalOptions { samples: 2, seed: 1, threads: 2, gpu: None, progress: false, squeeze_reach: None };
    let (free, _) = run_baseline(&s, prims(), &opts, 5).unwrap();
    let mut tight = s.clone();
    tight.swimmer.bound = chemoswim::sim::swimmer::BoundKind::Symmetric { theta_hat: Some(0.01) };
    tight.null_rule.at_bound = chemoswim::sim::dynamics::AtBound::Null;
    let (held, _) = run_baseline(&tight, prims(), &opts, 5).unwrap();
    for (report, lo, hi) in [(&free, 0.0, 0.2), (&held, 0.9, 1.0)] {
        for o in &report.outcomes {
            let f = o.null_fraction.expect("a sample that ran has a null fraction");
            assert!((lo..=hi).contains(&f), "{}: null fraction {f}", report.scenario);
        }
    }
}

/// `[high] trend`: one more observation per swimmer, 100 x the change of the log hinge-summed
/// concentration over the last interval (0 before the first; positive for a ring that climbed,
/// as the reward says), the other entries as without it, carried through a checkpoint.
#[test]
fn the_trend_is_the_last_intervals_change_of_log_concentration() {
    use chemoswim::hierarchy::chemotaxis::{HighReward, ObservationMode};
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    let ring = chemoswim::Topology::Ring;
    let mut s = scenario("static-source-ring");
    s.batch = 2;
    let mut cfg = HighLevelConfig::paper(ring);
    cfg.observation = ObservationMode::Aligned;
    cfg.reward = HighReward::LogConcentration;
    let prims = || load_primitives(ring, &default_primitives(ring)).unwrap();
    let mut plain = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg.clone()).unwrap();
    cfg.trend = true;
    let mut h = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg.clone()).unwrap();
    assert_eq!((RlEnv::observation_len(&h), RlEnv::observation_len(&plain)), (21, 20));
    let o0 = h.observe();
    assert_eq!((o0[20], o0[41]), (0.0, 0.0), "no trend before the first interval");
    let log_sum = |h: &HighLevelEnv, i: usize| h.inner().hinge_concentrations(i).iter().sum::<f64>().ln();
    let before: Vec<f64> = (0..2).map(|i| log_sum(&h, i)).collect();
    let (t, tp) = (h.step(&[1.0, 0.0]).unwrap(), plain.step(&[1.0, 0.0]).unwrap());
    assert_eq!(t.rewards, tp.rewards, "the trend changes what is seen, not what happens");
    for (i, start) in before.iter().enumerate() {
        let want = 100.0 * (log_sum(&h, i) - start);
        let seen = t.observations[21 * i + 20];
        assert!((f64::from(seen) - want).abs() < 1e-4 * want.abs().max(1.0), "ring {i}: {seen} against {want}");
        assert!((f64::from(t.rewards[i]) - want).abs() < 1e-3 * want.abs().max(1.0), "as the reward: {}", t.rewards[i]);
        assert_eq!(t.observations[21 * i..21 * i + 20], tp.observations[20 * i..20 * i + 20]);
    }
    assert!(t.observations[20] != 0.0 && t.observations[41] != 0.0);
    let snap = RlEnv::snapshot(&h).unwrap();
    let json = serde_json::to_string(&snap).unwrap();
    let mut fresh = HighLevelEnv::new(s.build_cpu(1).unwrap(), prims(), cfg).unwrap();
    fresh.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!(fresh.observe(), h.observe(), "the trend survives a checkpoint");
}
