//! Confined skills: strokes trained between walls at a constriction's gap, swum by a squeezed
//! swimmer (one whose stroke was refused at a wall) in place of its primitive.

use chemoswim::env::Scenario;
use chemoswim::hierarchy::chemotaxis::{HighLevelConfig, HighLevelEnv};
use chemoswim::hierarchy::primitives::{ChainPrimitive, ChainPrimitives, Primitives, RingPrimitives};
use chemoswim::hierarchy::train::Policy;
use chemoswim::rl::env::RlEnv;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn policy(name: &str) -> Policy {
    Policy::load(&root().join("policies").join(name)).unwrap()
}

fn scenario(name: &str) -> Scenario {
    Scenario::read(&root().join(format!("configs/scenarios/{name}.toml"))).unwrap().1
}

/// Two chains in the confined skill's 0.3 L channel, shortened to |x| <= 3 so that its grid
/// solves quickly, with a source at (2.5, 0.15) for the upper level.
fn short_confined_channel() -> Scenario {
    let text = std::fs::read_to_string(root().join("configs/scenarios/skill-chain-forward-confined-0.3.toml")).unwrap();
    let text = text.replace("half_length = 1000.0", "half_length = 3.0");
    let text =
        format!("{text}\n[[env.field.sources]]\nstrength = 1.0\npath = {{ kind = \"static\", x = 2.5, y = 0.15 }}\n");
    let mut s = Scenario::from_toml(&text).unwrap();
    s.batch = 2;
    s
}

fn chain(confined: bool) -> Primitives {
    let c = ChainPrimitives::new(policy("chain-forward"), policy("chain-left-forward")).unwrap();
    let c = if confined { c.with_confined(policy("chain-forward-confined-0.3")).unwrap() } else { c };
    Primitives::Chain(Box::new(c))
}

/// The squeezed strokes are the confined skill under the primitives' own symmetries: the
/// chain's forward group swims it as it is, the backward group its fore-aft flip (checked
/// against a set whose forward skill is the confined one); ring primitive k swims it turned
/// by k (checked with the ring's own skill as the confined one).
#[test]
fn the_squeezed_strokes_follow_the_body_symmetries() {
    let squeezed = chain(true);
    let as_forward = Primitives::Chain(Box::new(
        ChainPrimitives::new(policy("chain-forward-confined-0.3"), policy("chain-left-forward")).unwrap(),
    ));
    let theta: Vec<f32> = (0..9).map(|i| 0.3 * ((i as f32) * 0.9).sin()).collect();
    for which in ChainPrimitive::ALL {
        let i = which as usize - 1;
        let want = if which.is_forward() { ChainPrimitive::Forward } else { ChainPrimitive::Backward };
        let got = squeezed.act_confined(i, &theta, None).unwrap();
        assert_eq!(got, as_forward.act(want as usize - 1, &theta, None).unwrap(), "{which:?}");
    }
    // Without a confined skill the squeezed stroke is the primitive's own.
    let plain = chain(false);
    assert!(!plain.has_confined() && squeezed.has_confined());
    assert_eq!(plain.act_confined(2, &theta, None).unwrap(), plain.act(2, &theta, None).unwrap());
    let ring = RingPrimitives::new(policy("ring-forward")).unwrap().with_confined(policy("ring-forward")).unwrap();
    let theta: Vec<f32> = (0..20).map(|i| 0.2 * ((i as f32) * 0.7).cos()).collect();
    for k in 0..20 {
        assert_eq!(ring.act_confined(k, &theta, None).unwrap(), ring.act(k, &theta), "ring primitive {k}");
    }
    // A confined ring skill along another polarity than 0 would be turned wrongly: refused.
    let mut turned = policy("ring-forward");
    turned.meta.config.scenario.as_mut().unwrap().env.reward.polarity = 3;
    let err = RingPrimitives::new(policy("ring-forward")).unwrap().with_confined(turned).err().unwrap().to_string();
    assert!(err.contains("polarity 0"), "{err}");
    // A confined skill of another body is refused by name.
    let err = ChainPrimitives::new(policy("chain-forward"), policy("chain-left-forward"))
        .unwrap()
        .with_confined(policy("ring-forward"))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("angles"), "{err}");
}

/// The confined skill swims between walls 0.3 L apart where the free-space skill cannot make
/// one stroke (every one would touch a wall), and still swims in free space.
#[test]
fn the_confined_chain_skill_swims_between_walls_where_the_free_one_is_refused() {
    use chemoswim::tools::skill::evaluate;
    let confined = policy("chain-forward-confined-0.3");
    let (between, _) = evaluate(&confined, 100, 200, None).unwrap();
    assert!(between.null_fraction == 0.0 && between.speed > 0.01, "{between:?}");
    let mut free = confined;
    free.meta.config.scenario = Some(scenario("skill-chain-forward"));
    let (open, _) = evaluate(&free, 100, 200, None).unwrap();
    assert!(open.null_fraction == 0.0 && open.speed > 0.005, "{open:?}");
    let mut forward = policy("chain-forward");
    forward.meta.config.scenario = Some(scenario("skill-chain-forward-confined-0.3"));
    let (refused, _) = evaluate(&forward, 100, 200, None).unwrap();
    assert!(refused.null_fraction > 0.95, "{refused:?}");
}

/// The ring's confined skill (trained under compliant hinges) swims its mean action between
/// walls 0.5 apart. Before the `stop` rule kept a held vertex-to-link gap at the minimum vertex
/// distance, the same run let a vertex come to lie on a link at step 119, the next solve blew
/// up and every later step was null.
#[test]
fn the_confined_ring_skill_swims_its_mean_action_between_walls() {
    use chemoswim::tools::skill::evaluate;
    let (between, _) = evaluate(&policy("ring-forward-confined-0.5"), 0, 300, None).unwrap();
    assert!(between.null_fraction < 0.02 && between.speed > 0.005, "{between:?}");
}

/// Away from walls no stroke is refused at one, so a confined skill changes nothing: the same
/// chains at the static source move bit for bit alike with and without it.
#[test]
fn a_confined_skill_changes_nothing_away_from_walls() {
    let mut s = scenario("static-source-chain");
    s.batch = 3;
    let run = |prims: Primitives| {
        let env = s.build_cpu(1).unwrap();
        let mut h = HighLevelEnv::new(env, prims, HighLevelConfig::paper(s.swimmer.topology)).unwrap();
        let mut squeezed = 0.0;
        for _ in 0..30 {
            let t = h.step(&[1.0; 3]).unwrap();
            squeezed += t.stats.iter().find(|(n, _)| *n == "squeezed_fraction").map_or(0.0, |s| s.1);
        }
        (h.positions(), squeezed)
    };
    let (plain, _) = run(chain(false));
    let (with, squeezed) = run(chain(true));
    assert_eq!(plain, with);
    assert_eq!(squeezed, 0.0);
}

/// Between walls 0.3 L apart every stroke of the free-space primitives is refused at a wall and
/// the chains hold still; with the confined skill they squeeze at the first refusal and swim
/// along the channel towards the source. A run restored from a snapshot taken while they
/// squeeze goes on bit for bit.
#[test]
fn chains_squeeze_between_walls_and_a_snapshot_keeps_it() {
    let s = short_confined_channel();
    let mut cfg = HighLevelConfig::paper(s.swimmer.topology);
    cfg.reselect_every = 1_000;
    // Held for the whole run: after the first stroke refused at a wall, the chains swim the
    // confined skill alone (with the default hold a free stroke is tried again every 50 steps).
    cfg.squeeze_hold = 1_000;
    let build = |prims| HighLevelEnv::new(s.build_cpu(1).unwrap(), prims, cfg.clone()).unwrap();
    let mut h = build(chain(true));
    let start = h.positions();
    let (mut squeezed, mut snap) = (Vec::new(), None);
    for k in 0..40 {
        let t = h.step(&[1.0; 2]).unwrap();
        squeezed.push(t.stats.iter().find(|(n, _)| *n == "squeezed_fraction").unwrap().1);
        if k == 19 {
            snap = Some(RlEnv::snapshot(&h).unwrap());
        }
    }
    assert!(squeezed[0] > 0.0 && squeezed[1..].iter().all(|&f| f == 1.0), "the chains squeeze: {squeezed:?}");
    let end = h.positions();
    // Within 5 % as far as the confined skill alone from the same start in as many steps (the
    // first free strokes, until one is refused, excepted).
    let (alone, _) = chemoswim::tools::skill::record(&policy("chain-forward-confined-0.3"), 200, None).unwrap();
    let alone = alone.poses[200].x - alone.poses[0].x;
    for i in 0..2 {
        let dx = end[i][0] - start[i][0];
        assert!(
            (dx - alone).abs() < 0.05 * alone,
            "chain {i} swims up the channel {dx} (alone {alone}): {start:?} -> {end:?}"
        );
    }
    let mut again = build(chain(true));
    again.restore(&snap.unwrap()).unwrap();
    for _ in 20..40 {
        again.step(&[1.0; 2]).unwrap();
    }
    assert_eq!(again.positions(), end);
    // Without the confined skill every stroke is refused: the chains stay where they are.
    let mut stuck = build(chain(false));
    let mut nulls = 0.0;
    for _ in 0..10 {
        nulls += stuck.step(&[1.0; 2]).unwrap().stats.iter().find(|(n, _)| *n == "null_fraction").unwrap().1;
    }
    assert!(nulls / 10.0 > 0.95, "null fraction {}", nulls / 10.0);
    let moved = stuck.positions();
    assert!((0..2).all(|i| (moved[i][0] - start[i][0]).abs() < 0.05), "{start:?} -> {moved:?}");
}

/// The shipped chain level in the 0.3 L constriction (samples 3 and 4 of the README's 30,
/// seed 1): with the confined skill both squeeze through the gap and reach the source within
/// 500 time units (at 395 and 483 in the full evaluation); with the free-space primitives
/// alone neither gets through the gap (their centroids stay over 2.9 from the source, 3.2 away
/// at the gap).
#[test]
fn the_chain_level_squeezes_through_the_gap_with_the_confined_skill() {
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run_chunk};
    let mut s = scenario("constriction-chain-0.3");
    s.success.time_limit = 500.0;
    let dir = root().join("policies/chain-chemotaxis");
    let controller = Controller::Learned { policy: Box::new(Policy::load(&dir).unwrap()), dir, sampled: true };
    let opts = EvalOptions { samples: 30, seed: 1, threads: 2, gpu: None, progress: false, squeeze_reach: None };
    let outcomes = |prims| run_chunk(&s, prims, &opts, &controller, 3, 2).unwrap().outcomes;
    let squeezed = outcomes(chain(true));
    assert!(squeezed.iter().all(|o| o.success), "through the gap with the confined skill: {squeezed:?}");
    let free = outcomes(chain(false));
    assert!(free.iter().all(|o| o.min_distance > 2.9), "held in the mouth without it: {free:?}");
}

/// The ring's pair of verdicts (Fig. 6d, e) under hard contact: with the confined ring skill as
/// the squeeze reflex (fired within 0.05 of a wall) the shipped free-space level takes a ring
/// through the 0.5 L/pi gap to the source (README's sample 7, at t = 1124), while the same
/// sample in the 0.4 L/pi channel is still held in the mouth, more than 3 from the source, by
/// then. The two run side by side on one core each.
#[test]
fn the_ring_squeezes_through_the_wider_gap_under_hard_contact_and_not_the_narrower() {
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run_chunk};
    let dir = root().join("policies/ring-chemotaxis");
    let controller = Controller::Learned { policy: Box::new(Policy::load(&dir).unwrap()), dir, sampled: true };
    let opts = EvalOptions { samples: 30, seed: 1, threads: 1, gpu: None, progress: false, squeeze_reach: Some(0.05) };
    let outcome = |gap: &str| {
        let mut s = scenario(&format!("constriction-ring-{gap}-constrain"));
        s.success.time_limit = 1400.0;
        let prims = RingPrimitives::new(policy("ring-forward"))
            .unwrap()
            .with_confined(policy("ring-forward-confined-0.5"))
            .unwrap();
        run_chunk(&s, Primitives::Ring(Box::new(prims)), &opts, &controller, 7, 1).unwrap().outcomes.remove(0)
    };
    let (wide, narrow) = std::thread::scope(|scope| {
        let wide = scope.spawn(|| outcome("0.5"));
        let narrow = scope.spawn(|| outcome("0.4"));
        (wide.join().unwrap(), narrow.join().unwrap())
    });
    assert!(wide.success, "through the 0.5 gap: {wide:?}");
    assert!(!narrow.success && narrow.min_distance > 3.0, "held at the 0.4 gap: {narrow:?}");
}

/// `[high] squeeze_reach`: the reflex fires by proximity too. Chains in the 0.3 L channel
/// (every vertex within 0.15 of a wall) with a reach of 0.2 swim the confined skill from their
/// second low-level step on (the reflex looks at a step's end), before any stroke is refused;
/// with a reach of 1e-6 the reflex waits for a refusal as without one. `VecEnv::wall_clearance` is the smallest
/// distance of a swimmer's vertices from the floor and the plate.
#[test]
fn the_reflex_fires_near_a_wall_with_a_squeeze_reach() {
    let s = short_confined_channel();
    let env = s.build_cpu(1).unwrap();
    let clearance = env.wall_clearance(0);
    let n = s.swimmer.hinges;
    let state = env.state();
    let pose = chemoswim::sim::swimmer::Pose { x: state.pose[0], y: state.pose[1], heading: state.pose[2] };
    let v = s.swimmer.build().unwrap().vertices(pose, &state.theta[..n]);
    let (low, high) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[1]), b.max(p[1])));
    assert!((clearance - low.min(0.3 - high)).abs() < 1e-9, "clearance {clearance}, vertices {low}..{high}");
    let interval = HighLevelConfig::paper(s.swimmer.topology).interval as f64;
    let first_squeezed = |reach: Option<f64>| {
        let mut cfg = HighLevelConfig::paper(s.swimmer.topology);
        cfg.squeeze_reach = reach;
        let mut h = HighLevelEnv::new(s.build_cpu(1).unwrap(), chain(true), cfg).unwrap();
        h.step(&[1.0; 2]).unwrap().stats.iter().find(|(n, _)| *n == "squeezed_fraction").unwrap().1
    };
    let (near, far, none) = (first_squeezed(Some(0.2)), first_squeezed(Some(1e-6)), first_squeezed(None));
    eprintln!("clearance {clearance:.4}: squeezed fraction of the first interval {near} (reach 0.2), {far}, {none}");
    assert!((near - (1.0 - 1.0 / interval)).abs() < 1e-12, "{near} of an interval of {interval}");
    assert_eq!(far, none);
    assert!(none < near);
    let mut bad = HighLevelConfig::paper(s.swimmer.topology);
    bad.squeeze_reach = Some(-1.0);
    assert!(bad.validate().unwrap_err().to_string().contains("high.squeeze_reach"));
}
