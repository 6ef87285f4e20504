//! The vectorized environment: reward sign, null reward, sensors, determinism, ring halves.

use chemoswim::batch::{BatchConfig, BatchState, CpuBackend};
use chemoswim::env::{EnvConfig, RingHalves, Sensor, VecEnv};
use chemoswim::sim::field::{ChemicalField, PointSource, PointSources, SourcePath};
use chemoswim::sim::swimmer::{Pose, Swimmer};
use std::f64::consts::PI;

fn env(sw: Swimmer, b: usize, cfg: EnvConfig, state: Option<BatchState>) -> VecEnv {
    let state = state.unwrap_or_else(|| BatchState::rest(&sw, b));
    let backend = CpuBackend::new(BatchConfig::new(sw), 1, &state).unwrap();
    VecEnv::new(Box::new(backend), sw, 0.2, cfg).unwrap()
}

/// Mean reward and mean centroid velocity along the initial rear-to-front axis under a wave
/// of held actions travelling in direction `dir` (+1 towards the front tip, -1 to the rear).
fn wave_run(dir: f64, backward_polarity: bool) -> (f64, f64) {
    let sw = Swimmer::chain(9).unwrap();
    let mut cfg = EnvConfig::default();
    cfg.reward.backward = backward_polarity;
    let mut state = BatchState::rest(&sw, 1);
    let (a, w, k) = (0.5, 1.6, 2.0 * PI / 9.0);
    for i in 0..9 {
        state.theta[i] = a * (-dir * k * i as f64).sin();
    }
    let mut e = env(sw, 1, cfg, Some(state));
    let (mut r, mut v) = (0.0, 0.0);
    let steps = 160; // ~4 periods
    for s in 0..steps {
        let t = 0.2 * s as f64 + 0.1;
        let act: Vec<f64> = (0..9).map(|i| a * w * (w * t - dir * k * i as f64).cos()).collect();
        let out = e.step(&act).unwrap();
        assert!(!out.info[0].null, "the wave stays inside the bound");
        r += f64::from(out.rewards[0]) / steps as f64;
        v += out.info[0].centroid_velocity[0] / steps as f64;
    }
    (r, v)
}

#[test]
fn pressure_reward_follows_the_swimming_direction() {
    let (r_fwd, v_fwd) = wave_run(-1.0, false);
    let (r_bwd, v_bwd) = wave_run(1.0, false);
    eprintln!("wave to the rear: r1 {r_fwd:+.4}, u {v_fwd:+.5}; wave to the front: r1 {r_bwd:+.4}, u {v_bwd:+.5}");
    // A wave running to the rear tip pushes the chain forward (towards its front tip).
    assert!(v_fwd > 1e-3 && v_bwd < -1e-3, "velocities {v_fwd} {v_bwd}");
    assert!(r_fwd > 0.0, "forward swimming earns a positive reward with forward polarity: {r_fwd}");
    assert!(r_bwd < 0.0, "backward swimming earns a negative reward: {r_bwd}");
    let (r_flip, _) = wave_run(-1.0, true);
    assert!((r_flip + r_fwd).abs() < 1e-6 * r_fwd.abs(), "backward polarity flips the reward: {r_flip} vs {r_fwd}");
}

#[test]
fn null_steps_earn_the_null_reward_and_do_not_move() {
    let sw = Swimmer::chain(5).unwrap();
    let mut e = env(sw, 2, EnvConfig::default(), None);
    // Full rate for 0.2 takes an angle to 0.2; five such steps pass the bound 2 pi / 6.
    let mut last = None;
    for _ in 0..6 {
        let out = e.step(&[1.0; 10]).unwrap();
        last = Some(out);
    }
    let out = last.unwrap();
    assert!(out.info.iter().all(|i| i.null), "{:?}", out.info);
    assert!(out.rewards.iter().all(|&r| r == -1.0));
    assert!(out.info.iter().all(|i| i.centroid_velocity == [0.0, 0.0]));
}

#[test]
fn concentration_sensor_reads_the_field_at_the_hinges() {
    let sw = Swimmer::chain(9).unwrap();
    let field =
        PointSources { sources: vec![PointSource { strength: 1.0, path: SourcePath::Static { x: 4.0, y: 0.0 } }] };
    let cfg = EnvConfig {
        sensors: vec![Sensor::Angles, Sensor::Concentration],
        field: Some(field.clone()),
        ..Default::default()
    };
    let e = env(sw, 1, cfg, None);
    assert_eq!(e.observation_len(), 18);
    let obs = e.observations();
    let verts = sw.vertices(Pose::default(), &[0.0; 9]);
    for j in 0..9 {
        let c = field.concentration(verts[j + 1], 0.0);
        assert!((f64::from(obs[9 + j]) - c).abs() < 1e-6 * c, "hinge {j}");
    }
}

#[test]
fn environment_is_deterministic_on_the_cpu() {
    let sw = Swimmer::ring(12).unwrap();
    let cfg = EnvConfig { sensors: vec![Sensor::Angles, Sensor::Pressure], ..Default::default() };
    let run = || {
        let mut e = env(sw, 3, cfg.clone(), None);
        let mut all = Vec::new();
        for s in 0..5 {
            let act: Vec<f64> = (0..36).map(|k| ((k * 7 + s * 3) as f64).sin()).collect();
            let out = e.step(&act).unwrap();
            all.extend(out.observations);
            all.extend(out.rewards);
        }
        all
    };
    assert_eq!(run(), run());
}

#[test]
fn ring_halves_follow_the_paper_and_the_code() {
    let sw = Swimmer::ring(20).unwrap();
    let p: Vec<f64> = (0..20).map(|j| j as f64).collect();
    let mut cfg = EnvConfig::default();
    cfg.reward.polarity = 3;
    let e = env(sw, 1, cfg.clone(), None);
    // Paper: front = vertices 3..=12 (mean 7.5), rear = 13..=19, 0..=2 (mean 10.6).
    let rear: f64 = [13, 14, 15, 16, 17, 18, 19, 0, 1, 2].iter().map(|&v| v as f64).sum::<f64>() / 10.0;
    assert!((e.pressure_difference(&p) - (7.5 - rear)).abs() < 1e-12);
    cfg.reward.halves = RingHalves::Code;
    let e = env(sw, 1, cfg, None);
    // Code: front 4..=12 (mean 8), rear 14..=19, 0..=2 (9 vertices), side vertices 3 and 13 left out.
    let rear: f64 = [14, 15, 16, 17, 18, 19, 0, 1, 2].iter().map(|&v| v as f64).sum::<f64>() / 9.0;
    assert!((e.pressure_difference(&p) - (8.0 - rear)).abs() < 1e-12);
}

#[test]
fn segments_are_marked_never_reset() {
    let sw = Swimmer::chain(3).unwrap();
    let cfg = EnvConfig { segment: Some(2), ..Default::default() };
    let mut e = env(sw, 1, cfg, None);
    let marks: Vec<bool> = (0..4).map(|_| e.step(&[0.1, -0.1, 0.1]).unwrap().truncated).collect();
    assert_eq!(marks, vec![false, true, false, true]);
}

#[test]
fn mirrored_actions_give_the_mirrored_trajectory() {
    // Reflection y -> -y maps angles and actions to their negatives, poses to (x, -y, -heading);
    // the pressure, a true scalar, and so the reward stay the same.
    let sw = Swimmer::chain(9).unwrap();
    let mut state = BatchState::rest(&sw, 2);
    for i in 0..9 {
        let t = 0.3 * (0.8 * i as f64).sin();
        state.theta[i] = t;
        state.theta[9 + i] = -t;
    }
    state.pose = vec![0.5, 0.7, 0.3, 0.5, -0.7, -0.3];
    let cfg = EnvConfig { sensors: vec![Sensor::Angles, Sensor::Pressure], ..Default::default() };
    let mut e = env(sw, 2, cfg, Some(state));
    let mut last = None;
    for s in 0..20 {
        let a: Vec<f64> = (0..9).map(|i| ((3 * i + 5 * s) as f64).sin()).collect();
        let both: Vec<f64> = a.iter().copied().chain(a.iter().map(|x| -x)).collect();
        let out = e.step(&both).unwrap();
        assert_eq!(out.info[0].null, out.info[1].null);
        assert!((out.rewards[0] - out.rewards[1]).abs() <= 1e-5 * out.rewards[0].abs().max(1.0));
        last = Some(out);
    }
    let out = last.unwrap();
    let (p, q) = (&out.info[0], &out.info[1]);
    assert!(
        (p.centroid[0] - q.centroid[0]).abs() < 1e-12 && (p.centroid[1] + q.centroid[1]).abs() < 1e-12,
        "{p:?} {q:?}"
    );
    assert!((p.heading + q.heading).abs() < 1e-12);
    let (o0, o1) = (&out.observations[..11], &out.observations[11..]);
    for j in 0..9 {
        assert!((o0[j] + o1[j]).abs() < 1e-6, "angle {j}");
    }
    assert!(
        (o0[9] - o1[9]).abs() < 1e-5 * o0[9].abs().max(1e-3) && (o0[10] - o1[10]).abs() < 1e-5 * o0[10].abs().max(1e-3)
    );
}

#[test]
fn every_shipped_scenario_parses_builds_and_steps() {
    use chemoswim::env::Scenario;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut s = Scenario::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(format!("{}.toml", s.name), path.file_name().unwrap().to_str().unwrap());
        // Keep the test short: two swimmers, or one group of those that share a fluid.
        s.batch = s.shared_fluid.map_or(2, |f| f.group.unwrap_or(2));
        let mut e = s.build_cpu(1).unwrap();
        let n = e.swimmer().shape_len();
        let out = e.step(&vec![0.0; s.batch * n]).unwrap();
        if s.name.starts_with("skill-") {
            assert!(s.env.field.is_none() && out.info.iter().all(|i| i.distance_to_target.is_none()));
        } else {
            assert!(out.info.iter().all(|i| i.distance_to_target.is_some_and(|d| d > 1.0)), "{}", s.name);
        }
        assert!(out.observations.iter().all(|o| o.is_finite()));
        count += 1;
    }
    assert_eq!(
        count, 47,
        "the paper's skills (Fig. 2), scenarios of Figs. 3-6 (and the ring's constrictions under compliant hinges and under hard contact), the ring-in-the-mouth diagnostic, the gel's four skills and static source, the groups of four and eight with their comparisons, the skill in pairs, the chain's and the ring's skills between walls, the star's skill and static source, and the extensible ring's skills (free, between walls and in the corrugated channel), static source and constrictions (under hard contact too, and started flat)"
    );
}

fn shipped(name: &str) -> chemoswim::env::Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/scenarios/{name}.toml"));
    chemoswim::env::Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn start_jitter_is_seeded_per_swimmer() {
    let mut s = shipped("static-source-chain");
    // Vertex 0 is placed: the jitter of the pose itself is what is measured.
    s.start_at = chemoswim::env::StartAnchor::Vertex;
    s.jitter.position = 0.5;
    s.jitter.heading = 1.0;
    s.batch = 4;
    let a: Vec<_> = (0..4).map(|i| s.start_pose(i).unwrap()).collect();
    // The same seed gives the same starts, whatever the batch size.
    s.batch = 2;
    assert_eq!(s.initial_state().unwrap().pose, a[..2].iter().flat_map(|p| [p.x, p.y, p.heading]).collect::<Vec<_>>());
    for p in &a {
        let r = (p.x * p.x + p.y * p.y).sqrt();
        assert!(r <= 0.5 && p.heading.abs() <= 1.0, "{p:?}");
    }
    assert!(a[0] != a[1], "swimmers draw their own starts");
    s.seed = 7;
    assert!(s.start_pose(0).unwrap() != a[0], "another seed, another start");
}

#[test]
fn mixed_scenarios_keep_their_own_fields_and_refuse_a_different_swimmer() {
    use chemoswim::env::{EnvBackend, Scenario};
    let mut near = shipped("static-source-chain");
    let mut far = shipped("disturbance-chain-0.6");
    near.batch = 1;
    far.batch = 2;
    let (mut e, owner) = Scenario::build_mixed(&[near.clone(), far.clone()], &EnvBackend::Cpu { threads: 1 }).unwrap();
    assert_eq!(owner, vec![0, 1, 1]);
    e.step(&[0.0; 27]).unwrap();
    let (c0, c1, c2) = (e.hinge_concentrations(0), e.hinge_concentrations(1), e.hinge_concentrations(2));
    assert_eq!(c1, c2);
    // The disturbing source adds to the concentration.
    assert!(c0.iter().zip(&c1).all(|(a, b)| b > a), "{c0:?} {c1:?}");
    let pts = e.hinge_points(0);
    let want: f64 = pts.iter().map(|p| 1.0 / (4.0 * PI * ((p[0] - 4.0).powi(2) + p[1].powi(2)).sqrt())).sum();
    assert!((c0.iter().sum::<f64>() - want).abs() < 1e-12);
    let ring = shipped("static-source-ring");
    let err = Scenario::build_mixed(&[near, ring], &EnvBackend::Cpu { threads: 1 }).err().unwrap().to_string();
    assert!(err.contains("swimmer") && err.contains("static-source-ring"), "{err}");
}

#[test]
fn concentration_gradients_match_finite_differences_at_the_hinges() {
    let mut s = shipped("disturbance-ring-0.8");
    s.batch = 1;
    let e = s.build_cpu(1).unwrap();
    let field = s.env.field.clone().unwrap();
    for (p, g) in e.hinge_points(0).iter().zip(e.hinge_gradients(0)) {
        let h = 1e-6;
        let fd = |d: [f64; 2]| {
            (field.concentration([p[0] + d[0], p[1] + d[1]], 0.0)
                - field.concentration([p[0] - d[0], p[1] - d[1]], 0.0))
                / (2.0 * h)
        };
        assert!((fd([h, 0.0]) - g[0]).abs() < 1e-6 && (fd([0.0, h]) - g[1]).abs() < 1e-6, "{g:?}");
    }
}

#[test]
fn scenario_errors_name_the_key() {
    use chemoswim::env::Scenario;
    let base = "name = \"x\"\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n";
    let e = Scenario::from_toml(&format!("{base}colour = 3\n")).unwrap_err();
    assert!(e.contains("colour"), "{e}");
    let e = Scenario::from_toml(&format!("batch = 0\n{base}")).unwrap_err();
    assert!(e.contains("batch"), "{e}");
    let e = Scenario::from_toml(&format!("{base}[env]\nsensors = [\"smell\"]\n")).unwrap_err();
    assert!(e.contains("smell"), "{e}");
    let e = Scenario::from_toml(&format!("{base}[env]\n[[env.field.sources]]\nstrength = 1.0\npath = {{ kind = \"circle\", center = [0.0, 0.0], radius = 0.0, omega = 1.0 }}\n")).unwrap_err();
    assert!(e.contains("source.radius"), "{e}");
}

#[test]
fn a_restored_snapshot_continues_exactly() {
    let mut s = shipped("moving-source-chain");
    s.batch = 3;
    s.jitter.heading = 1.0;
    let mut e = s.build_cpu(2).unwrap();
    let act = |k: usize| -> Vec<f64> { (0..27).map(|j| 0.4 * ((k * 7 + j) as f64).sin()).collect() };
    for k in 0..5 {
        e.step(&act(k)).unwrap();
    }
    let snap = e.snapshot();
    let json = serde_json::to_string(&snap).unwrap();
    let a: Vec<_> = (5..9).map(|k| e.step(&act(k)).unwrap()).collect();
    let mut fresh = s.build_cpu(1).unwrap();
    fresh.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    let b: Vec<_> = (5..9).map(|k| fresh.step(&act(k)).unwrap()).collect();
    assert_eq!(a, b, "a snapshot through JSON resumes bit for bit");
    let mut other = s.clone();
    other.batch = 2;
    let err = other.build_cpu(1).unwrap().restore(&snap).unwrap_err().to_string();
    assert!(err.contains("checkpoint.env"), "{err}");
}

#[test]
fn the_stop_rule_holds_hinges_at_their_bound_instead_of_freezing_the_swimmer() {
    use chemoswim::sim::dynamics::AtBound;
    use rand::{RngExt, SeedableRng, rngs::StdRng};
    let mut s = shipped("skill-ring-forward");
    s.batch = 1;
    let sw = s.swimmer.build().unwrap();
    let b = sw.bounds(s.swimmer.bound).unwrap();
    let mut counts = Vec::new();
    for rule in [AtBound::Null, AtBound::Stop] {
        s.null_rule.at_bound = rule;
        let mut e = s.build_cpu(1).unwrap();
        let mut rng = StdRng::seed_from_u64(4);
        let mut nulls = 0;
        for _ in 0..300 {
            let a: Vec<f64> = (0..20).map(|_| rng.random_range(-0.6..0.6)).collect();
            let out = e.step(&a).unwrap();
            nulls += usize::from(out.info[0].null);
            let th = &e.state().theta;
            assert!(th.iter().all(|&t| b.contains(t)), "{rule:?}: an angle left its bound");
            assert!(sw.closure_residual(th).iter().all(|r| r.abs() < 1e-9), "{rule:?}: the ring opened");
            assert!(sw.crossing(th).is_none(), "{rule:?}: links crossed");
            assert!(sw.min_vertex_distance(th) >= 0.0095 * sw.length(), "{rule:?}: vertices met");
        }
        counts.push(nulls);
    }
    eprintln!("null steps of 300: null rule {}, stop rule {}", counts[0], counts[1]);
    assert!(counts[0] > 30 && counts[1] * 5 < counts[0], "{counts:?}");
}

/// A scenario's `[wall]` reaches the backend: the chain above the wall swims, a wall through
/// the chain fails its first step with a message, and a bad wall setting is refused.
#[test]
fn a_scenario_wall_reaches_the_solver() {
    use chemoswim::env::{EnvBackend, Scenario};
    let text = |wall_y: f64| {
        format!(
            r#"
name = "wall"
batch = 2
start = {{ x = 0.0, y = 0.3, heading = 0.0 }}
[swimmer]
topology = "chain"
hinges = 9
[wall]
wall = {{ y = {wall_y} }}
steric = {{}}
"#
        )
    };
    let s = Scenario::from_toml(&text(0.0)).unwrap();
    assert_eq!(s.wall.unwrap().wall.y, 0.0);
    let mut env = s.build(&EnvBackend::Cpu { threads: 1 }).unwrap();
    let out = env.step(&[0.5; 18]).unwrap();
    assert!(out.failures.is_empty(), "{:?}", out.failures);
    // The free chain moves differently from the one 0.3 above the wall.
    let free = Scenario { wall: None, ..s.clone() };
    let mut env_free = free.build(&EnvBackend::Cpu { threads: 1 }).unwrap();
    let out_free = env_free.step(&[0.5; 18]).unwrap();
    let d = (out.info[0].centroid[1] - out_free.info[0].centroid[1]).abs();
    assert!(d > 1e-6, "the wall changed nothing: {d}");
    let mut through = Scenario::from_toml(&text(0.5)).unwrap().build(&EnvBackend::Cpu { threads: 1 }).unwrap();
    let out = through.step(&[0.5; 18]).unwrap();
    assert_eq!(out.failures.len(), 2, "{:?}", out.failures);
    assert!(out.failures[0].reason.contains("wall"), "{}", out.failures[0].reason);
    let err = Scenario::from_toml(&text(0.0).replace("steric = {}", "steric = { alpha1 = -1.0 }")).err().unwrap();
    assert!(err.contains("alpha1"), "{err}");
}

/// `start_at = "centroid"` puts the rest shape's centroid at `start` (turned by the heading),
/// jitter and all; the default places vertex 0.
#[test]
fn a_centroid_start_places_the_centroid() {
    use chemoswim::env::StartAnchor;
    for name in ["static-source-chain", "static-source-ring"] {
        let mut s = shipped(name);
        s.start = chemoswim::sim::swimmer::Pose { x: 1.0, y: -2.0, heading: 0.7 };
        s.start_at = StartAnchor::Centroid;
        s.jitter.position = 0.0;
        s.batch = 2;
        let sw = s.swimmer.build().unwrap();
        let p = s.start_pose(1).unwrap();
        let c = sw.centroid(p, &sw.rest_shape());
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] + 2.0).abs() < 1e-12 && p.heading == 0.7, "{name}: {c:?} {p:?}");
        let text = toml::to_string(&s).unwrap();
        assert!(text.contains("start_at = \"centroid\""), "{text}");
        s.start_at = StartAnchor::Vertex;
        assert_eq!(s.start_pose(1).unwrap(), s.start, "{name}: the default places vertex 0");
    }
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/static-source-ring.toml"),
    )
    .unwrap();
    let err = chemoswim::env::Scenario::from_toml(&format!("start_at = \"middle\"\n{text}")).err().unwrap().to_string();
    assert!(err.contains("start_at") || err.contains("middle"), "{err}");
}

/// `reward.null_overshoot`: a step refused at the bounds pays in proportion to how far the
/// action would have carried the angles past them, so pushing less is worth more; an
/// admissible step and the flat rule are unchanged.
#[test]
fn the_overshoot_penalty_grows_with_the_refused_push() {
    let mut s = shipped("skill-chain-forward");
    s.batch = 1;
    s.null_rule.at_bound = chemoswim::sim::dynamics::AtBound::Null;
    s.env.reward.null_overshoot = Some(2.0);
    let bounds = s.batch_config().unwrap().bounds().unwrap();
    let mut e = s.build_cpu(1).unwrap();
    let mut snap = e.snapshot();
    snap.state.theta[0] = bounds.upper - 0.01;
    let at_bound = snap.clone();
    let dt = s.time.rl_step;
    let reward_of = |e: &mut chemoswim::env::VecEnv, a0: f64| {
        e.restore(&at_bound).unwrap();
        let mut a = vec![0.0; 9];
        a[0] = a0;
        let out = e.step(&a).unwrap();
        (f64::from(out.rewards[0]), out.info[0].null)
    };
    let (full, null_full) = reward_of(&mut e, 1.0);
    let (half, null_half) = reward_of(&mut e, 0.5);
    assert!(null_full && null_half);
    // The chain's rates are the action itself: the excess is a0 Omega_hat dt - 0.01.
    let want = |a0: f64| -1.0 - 2.0 * (a0 * s.omega_hat * dt - 0.01) / (bounds.upper - bounds.lower);
    assert!((full - want(1.0)).abs() < 1e-6 && (half - want(0.5)).abs() < 1e-6, "{full} {half}");
    assert!(half > full, "pushing less is worth more");
    let (inward, null_in) = reward_of(&mut e, -1.0);
    assert!(!null_in && inward > -1.0, "an admissible step is not penalized: {inward}");
    s.env.reward.null_overshoot = None;
    let mut flat = s.build_cpu(1).unwrap();
    assert_eq!(reward_of(&mut flat, 1.0), (-1.0, true), "the authors' flat null reward");
    s.env.reward.null_overshoot = Some(-1.0);
    let err = s.build_cpu(1).err().unwrap().to_string();
    assert!(err.contains("reward.null_overshoot"), "{err}");
}

/// `reward.bound_push`: under the `stop` rule a step held at a bound is taken (not null) and
/// pays in proportion to how far its action pushed past it, angles and strains alike; the
/// same step without the setting pays its pressure reward alone.
#[test]
fn a_held_push_past_the_bounds_pays_when_asked() {
    let mut s = shipped("skill-chain-forward");
    s.batch = 1;
    s.swimmer.extension = Some(chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 1.0 });
    s.null_rule.at_bound = chemoswim::sim::dynamics::AtBound::Stop;
    let reward_of = |s: &chemoswim::env::Scenario, a: &[f64]| {
        let mut e = s.build_cpu(1).unwrap();
        let mut snap = e.snapshot();
        // Link 1's strain 0.01 below its bound.
        snap.state.theta[9] = 0.29;
        e.restore(&snap).unwrap();
        let out = e.step(a).unwrap();
        (f64::from(out.rewards[0]), out.info[0].null, e.state().theta[9])
    };
    let mut push = vec![0.0; 19];
    push[9] = 1.0;
    let (plain, null, strain) = reward_of(&s, &push);
    assert!(!null && (strain - 0.29).abs() < 1e-12, "the stop rule holds the strain still for the step: {strain}");
    s.env.reward.bound_push = Some(3.0);
    let (paid, ..) = reward_of(&s, &push);
    // The excess: rate dt - 0.01 (a chain's rates are its action, the strain rate's bound
    // Omega_hat), over the strain bound's width 0.6.
    let want = 3.0 * (s.time.rl_step - 0.01) / 0.6;
    assert!((plain - paid - want).abs() < 1e-5, "{plain} - {paid} vs {want}");
    let (inside, ..) = reward_of(&s, &[0.0; 19]);
    s.env.reward.bound_push = None;
    assert_eq!(reward_of(&s, &[0.0; 19]).0, inside, "no push, no price");
    s.env.reward.bound_push = Some(f64::NAN);
    let err = s.build_cpu(1).err().unwrap().to_string();
    assert!(err.contains("bound_push"), "{err}");
}

/// `reward.turn = k`: a step taken pays k times its axis's turn rate `|d phi| / (Omega_hat
/// tau)`, the axis measured before and after the step as the progress reward takes it (chain,
/// ring, star, under the pressure and the progress rewards); no price when the body does not
/// turn (a mirror-symmetric stroke of a chain from the straight shape keeps its axis), and a
/// negative price is refused by name.
#[test]
fn a_turning_step_pays_when_asked() {
    use chemoswim::env::RewardMeasure;
    for (name, measure) in [
        ("skill-chain-forward", RewardMeasure::Pressure),
        ("skill-ring-forward", RewardMeasure::Progress),
        ("skill-star-forward", RewardMeasure::Progress),
    ] {
        let mut s = shipped(name);
        s.batch = 1;
        s.env.reward.measure = measure;
        let n = s.swimmer.build().unwrap().shape_len();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(5);
        let mut turned = 0;
        for _ in 0..10 {
            let a: Vec<f64> = (0..n).map(|_| rand::RngExt::random_range(&mut rng, -0.5..0.5)).collect();
            let step = |turn: Option<f64>| {
                let mut s = s.clone();
                s.env.reward.turn = turn;
                let mut e = s.build_cpu(1).unwrap();
                let before = e.axis(0);
                let out = e.step(&a).unwrap();
                let after = e.axis(0);
                let phi =
                    (before[0] * after[1] - before[1] * after[0]).atan2(before[0] * after[0] + before[1] * after[1]);
                (f64::from(out.rewards[0]), out.info[0].null, phi)
            };
            let (plain, null, phi) = step(None);
            let (paid, ..) = step(Some(2.0));
            if null {
                assert_eq!(plain, paid, "{name}: a null step pays no turn");
                continue;
            }
            let want = 2.0 * phi.abs() / (s.omega_hat * s.time.rl_step);
            assert!((plain - paid - want).abs() < 1e-4 * want.max(1.0), "{name}: {plain} - {paid} vs {want}");
            turned += usize::from(phi.abs() > 1e-6);
        }
        assert!(turned >= 5, "{name}: only {turned} steps turned the axis: the test would compare nothing");
    }
    // A stroke symmetric about the chain's perpendicular bisector (equal end angles) from the
    // straight shape: the axis keeps its direction.
    let mut s = shipped("skill-chain-forward");
    s.batch = 1;
    s.env.reward.turn = Some(2.0);
    let mut a = vec![0.0; 9];
    (a[0], a[8]) = (0.5, 0.5);
    let mut e = s.build_cpu(1).unwrap();
    let paid = e.step(&a).unwrap().rewards[0];
    s.env.reward.turn = None;
    let plain = s.build_cpu(1).unwrap().step(&a).unwrap().rewards[0];
    assert!((plain - paid).abs() < 1e-5, "a straight stroke: {plain} vs {paid}");
    s.env.reward.turn = Some(-1.0);
    let err = s.build_cpu(1).err().unwrap().to_string();
    assert!(err.contains("reward.turn"), "{err}");
}

/// `reward.measure = "progress"`: a step pays lambda times the centroid's velocity along the
/// body's rear-to-front axis at its start (in Omega_hat L), for the chain and the ring; the
/// same stroke rewarded backward pays the opposite, a mirrored stroke the same.
#[test]
fn the_progress_reward_is_the_velocity_along_the_body_axis() {
    use chemoswim::env::RewardMeasure;
    for name in ["skill-chain-forward", "skill-ring-forward"] {
        let mut s = shipped(name);
        s.batch = 1;
        s.env.reward.measure = RewardMeasure::Progress;
        s.env.reward.lambda = 100.0;
        let n = s.swimmer.hinges;
        let mut e = s.build_cpu(1).unwrap();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(3);
        let mut checked = 0;
        for _ in 0..30 {
            let axis = e.axis(0);
            assert!((axis[0].hypot(axis[1]) - 1.0).abs() < 1e-12, "{name}: a unit axis");
            let a: Vec<f64> = (0..n).map(|_| rand::RngExt::random_range(&mut rng, -0.3..0.3)).collect();
            let out = e.step(&a).unwrap();
            let info = &out.info[0];
            if info.null {
                continue;
            }
            let v = info.centroid_velocity;
            let want = 100.0 * (v[0] * axis[0] + v[1] * axis[1]) / s.omega_hat;
            let got = f64::from(out.rewards[0]);
            assert!((got - want).abs() <= 1e-5 * want.abs().max(1e-3), "{name}: {got} vs {want}");
            checked += 1;
        }
        assert!(checked >= 10, "{name}: only {checked} admissible steps");
    }
    // The chain rewarded backward: the axis turns round, the reward changes sign.
    let mut s = shipped("skill-chain-forward");
    s.batch = 1;
    s.env.reward.measure = RewardMeasure::Progress;
    let forward = s.build_cpu(1).unwrap().axis(0);
    s.env.reward.backward = true;
    let backward = s.build_cpu(1).unwrap().axis(0);
    assert!((forward[0] + backward[0]).abs() < 1e-15 && (forward[1] + backward[1]).abs() < 1e-15);
    // The straight chain heading +x points +x.
    assert!((forward[0] - 1.0).abs() < 1e-12, "{forward:?}");
}

/// `start_shape`: every swimmer starts in it (the flattened ring of the confined ring skill
/// closes and fits its channel); a ring that does not close, an angle past its bound, a wrong
/// length and vertices closer than the minimum are refused naming the key.
#[test]
fn a_start_shape_is_used_and_checked() {
    let s = shipped("skill-ring-forward-confined-0.5");
    let shape = s.start_shape.clone().unwrap();
    let state = s.initial_state().unwrap();
    assert_eq!(&state.theta[20..40], shape.as_slice());
    let sw = s.swimmer.build().unwrap();
    let p = &state.pose[..3];
    let v = sw.vertices(chemoswim::sim::swimmer::Pose { x: p[0], y: p[1], heading: p[2] }, &shape);
    let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(lo, hi), q| (lo.min(q[1]), hi.max(q[1])));
    assert!(lo > 0.05 && hi < 0.45, "the stadium fits the 0.5 channel: y in [{lo}, {hi}]");
    assert!((v[0][1] - v[9][1]).abs() > 0.3 && (v[0][0] - v[9][0]).abs() < 1e-12, "vertex 9 mirrors vertex 0");
    let e = s.build_cpu(1).unwrap();
    let axis = e.axis(0);
    assert!((axis[0] - 1.0).abs() < 1e-12, "the polarity axis runs along the channel: {axis:?}");
    let refused = |shape: Vec<f64>| {
        let mut t = s.clone();
        t.start_shape = Some(shape);
        t.validate().err().map(|e| e.to_string()).unwrap_or_default()
    };
    let mut open = shape.clone();
    open[3] += 0.01;
    open[4] -= 0.01;
    assert!(refused(open).contains("start_shape"), "a ring that does not close");
    assert!(refused(shape[..19].to_vec()).contains("start_shape"), "a wrong length");
    let mut chain = shipped("skill-chain-forward");
    chain.start_shape = Some(vec![0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
    let err = chain.validate().err().unwrap().to_string();
    assert!(err.contains("start_shape"), "an angle past its bound: {err}");
    chain.start_shape = Some(vec![0.1; 9]);
    chain.batch = 2;
    let c = chain.initial_state().unwrap();
    assert_eq!(c.theta, vec![0.1; 18]);
}
