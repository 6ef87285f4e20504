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
    let width = env.swimmer().hinges() * env.len();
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
