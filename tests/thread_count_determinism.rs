//! The CPU backend's contract: the thread count changes who computes, never what is computed.
//! Trajectories, observations and rewards on 1 and 2 threads agree bit for bit.

use chemoswim::env::{Scenario, VecEnv};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::path::Path;

fn scenario(name: &str, batch: usize) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios").join(format!("{name}.toml"));
    let mut s = Scenario::read(&path).unwrap().1;
    s.batch = batch;
    s.jitter.position = s.jitter.position.max(0.05);
    s.jitter.heading = s.jitter.heading.max(0.3);
    s
}

/// Steps `env` under seeded random actions; returns every step's bits (poses, angles,
/// observations, rewards) and a float checksum.
fn trajectory(env: &mut VecEnv, steps: usize) -> (Vec<u64>, f64) {
    let mut rng = StdRng::seed_from_u64(7);
    let width = env.swimmer().shape_len() * env.len();
    let mut bits = Vec::new();
    let mut checksum = 0.0;
    for _ in 0..steps {
        let actions: Vec<f64> = (0..width).map(|_| rng.random_range(-1.0..1.0)).collect();
        let out = env.step(&actions).unwrap();
        let state = env.state();
        for v in state.pose.iter().chain(&state.theta) {
            bits.push(v.to_bits());
            checksum += v;
        }
        bits.extend(out.observations.iter().chain(&out.rewards).map(|v| u64::from(v.to_bits())));
    }
    (bits, checksum)
}

fn same_on_one_and_two_threads(name: &str, batch: usize, steps: usize) {
    let s = scenario(name, batch);
    let (one, c1) = trajectory(&mut s.build_cpu(1).unwrap(), steps);
    let (two, c2) = trajectory(&mut s.build_cpu(2).unwrap(), steps);
    eprintln!("{name}: B = {batch}, {steps} steps, checksum {c1:.17e} (1 thread) {c2:.17e} (2 threads)");
    assert_eq!(one.len(), two.len());
    let first = one.iter().zip(&two).position(|(a, b)| a != b);
    assert!(first.is_none(), "{name}: 1 and 2 threads differ first at value {first:?}");
}

#[test]
fn chain_skill_is_bitwise_the_same_on_one_and_two_threads() {
    same_on_one_and_two_threads("skill-chain-forward", 5, 25);
}

#[test]
fn ring_skill_with_its_stop_rule_is_bitwise_the_same_on_one_and_two_threads() {
    same_on_one_and_two_threads("skill-ring-forward", 5, 15);
}

#[test]
fn chain_in_the_channel_is_bitwise_the_same_on_one_and_two_threads() {
    same_on_one_and_two_threads("constriction-chain-0.3", 3, 10);
}

/// The channel's Laplace solve (parallel products and sums inside its conjugate gradients)
/// gives the same field on a pool of 1 and of 2 threads.
#[test]
fn the_channel_field_is_bitwise_the_same_on_one_and_two_threads() {
    use chemoswim::sim::channel::{ChannelField, ChannelSettings};
    use chemoswim::sim::field::{ChemicalField, PointSource, PointSources, SourcePath};
    let mut settings = ChannelSettings::default();
    settings.grid = settings.grid.scaled(2.0);
    let sources =
        PointSources { sources: vec![PointSource { strength: 1.0, path: SourcePath::Static { x: 4.0, y: 1.0 } }] };
    let solve = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let field = pool.install(|| ChannelField::solve(&settings, &sources)).unwrap();
        let mut bits = Vec::new();
        for i in 0..=60 {
            let p = [-6.0 + 0.2 * i as f64, 0.05 + 0.03 * i as f64 % 1.0];
            let (c, g) = (field.concentration(p, 0.0), field.gradient(p, 0.0));
            bits.extend([c.to_bits(), g[0].to_bits(), g[1].to_bits()]);
        }
        (bits, field.stats().iterations)
    };
    let (one, it1) = solve(1);
    let (two, it2) = solve(2);
    eprintln!("channel field: {it1} and {it2} iterations on 1 and 2 threads");
    assert_eq!(it1, it2);
    assert!(one == two, "the channel field differs between 1 and 2 threads");
}
