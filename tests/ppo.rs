//! PPO: GAE against a plain reference, learning two toy tasks, save/load of a policy.

use chemoswim::rl::config::{NetConfig, PpoConfig};
use chemoswim::rl::env::{CopyTask, MatchTask, RlEnv};
use chemoswim::rl::gae::gae;
use chemoswim::rl::policy::sample;
use chemoswim::rl::ppo::{Learner, iteration_rng};
use rand::{RngExt, SeedableRng, rngs::StdRng};

/// GAE by its definition: A_t = sum_k (gamma lambda)^k delta_{t+k} up to the segment end,
/// delta_t = r_t + gamma V(s_{t+1}) - V(s_t), for one environment at a time.
fn reference(r: &[f32], v: &[f32], nv: &[f32], cut: &[bool], b: usize, g: f64, l: f64) -> Vec<f64> {
    let t_len = cut.len();
    let mut out = vec![0.0; r.len()];
    for e in 0..b {
        for t in 0..t_len {
            let mut sum = 0.0;
            let mut w = 1.0;
            for (k, &stop) in cut.iter().enumerate().skip(t) {
                let i = k * b + e;
                let delta = f64::from(r[i]) + g * f64::from(nv[i]) - f64::from(v[i]);
                sum += w * delta;
                w *= g * l;
                if stop {
                    break;
                }
            }
            out[t * b + e] = sum;
        }
    }
    out
}

#[test]
fn gae_matches_the_definition_on_random_data() {
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..20 {
        let (t_len, b) = (rng.random_range(1..40), rng.random_range(1..6));
        let n = t_len * b;
        let r: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
        let nv: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
        let cut: Vec<bool> = (0..t_len).map(|_| rng.random_range(0.0..1.0) < 0.2).collect();
        let (g, l) = (rng.random_range(0.8..1.0f32), rng.random_range(0.0..1.0f32));
        let got = gae(&r, &v, &nv, &cut, b, g, l);
        let want = reference(&r, &v, &nv, &cut, b, f64::from(g), f64::from(l));
        for (k, (a, w)) in got.advantages.iter().zip(&want).enumerate() {
            assert!((f64::from(*a) - w).abs() < 1e-4 * w.abs().max(1.0), "{k}: {a} vs {w}");
            assert!((got.returns[k] - a - v[k]).abs() < 1e-5);
        }
    }
}

#[test]
fn a_truncated_segment_bootstraps_instead_of_zeroing() {
    // One step, reward 1, V(s) = 0, V(s') = 10: the target keeps gamma * 10.
    let a = gae(&[1.0], &[0.0], &[10.0], &[true], 1, 0.5, 0.9);
    assert!((a.returns[0] - 6.0).abs() < 1e-6);
}

fn train(env: &mut dyn RlEnv, ppo: PpoConfig, iterations: usize, seed: u64) -> (Learner, Vec<f64>) {
    let net = NetConfig { hidden: vec![64, 64] };
    let mut learner = Learner::new(env.observation_len(), env.action_space(), &ppo, &net, seed);
    let mut curve = Vec::new();
    for it in 0..iterations {
        let roll = learner.collect(env, &mut iteration_rng(seed, it, 1)).unwrap();
        curve.push(roll.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / roll.rewards.len() as f64);
        learner.update(&roll, env.batch(), ppo.lr, &mut iteration_rng(seed, it, 2)).unwrap();
    }
    (learner, curve)
}

#[test]
fn ppo_learns_a_continuous_copy_task() {
    let mut env = CopyTask::new(16, 2, 5);
    let ppo = PpoConfig {
        lr: 3e-3,
        rollout_steps: 32,
        minibatch: 128,
        epochs: 8,
        kl_coeff: 0.0,
        gamma: 0.0,
        initial_log_std: -1.0,
        normalize_observations: false,
        ..PpoConfig::default()
    };
    let (_, curve) = train(&mut env, ppo, 60, 1);
    let (first, last) = (curve[0], curve[curve.len() - 5..].iter().sum::<f64>() / 5.0);
    eprintln!("copy task: mean reward {first:.3} -> {last:.3}");
    // A zero-mean policy earns about -(1/3 + e^-2) = -0.47 (measured -0.48); copying, with the
    // exploration noise shrinking, reaches -0.008 in 60 iterations (about 1 s).
    assert!(first < -0.3 && last > -0.12, "{first} -> {last}");
}

#[test]
fn ppo_learns_a_discrete_matching_task() {
    let mut env = MatchTask::new(16, 3, 6);
    let ppo = PpoConfig { lr: 3e-3, rollout_steps: 32, minibatch: 128, epochs: 8, gamma: 0.0, ..PpoConfig::default() };
    let (learner, curve) = train(&mut env, ppo, 40, 2);
    let last = curve[curve.len() - 5..].iter().sum::<f64>() / 5.0;
    eprintln!("matching task: mean reward {:.3} -> {last:.3}", curve[0]);
    assert!(curve[0] < 0.5 && last > 0.9, "{} -> {last}", curve[0]);
    // The greedy policy picks the context.
    let policy = learner.actor();
    let obs = env.observe();
    let (out, _) = policy.act_values(&learner.normalized(&obs), 16, &burn::tensor::Device::flex());
    let (a, _, _) = sample(&out, &[], env.action_space(), &mut StdRng::seed_from_u64(0), true);
    for (i, act) in a.iter().enumerate() {
        assert_eq!(obs[i * 3 + *act as usize], 1.0);
    }
}

#[test]
fn a_saved_learner_loads_to_identical_actions() {
    let mut env = CopyTask::new(8, 3, 9);
    let ppo = PpoConfig { rollout_steps: 8, minibatch: 32, epochs: 2, ..PpoConfig::default() };
    let (learner, _) = train(&mut env, ppo.clone(), 2, 4);
    let dir = std::env::temp_dir().join(format!("chemoswim-ppo-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    learner.save(&dir).unwrap();
    let net = NetConfig { hidden: vec![64, 64] };
    let mut other = Learner::new(3, env.action_space(), &ppo, &net, 99);
    other.norm = learner.norm.clone();
    let obs = learner.normalized(&env.observe());
    let dev = burn::tensor::Device::flex();
    assert_ne!(learner.actor().act_values(&obs, 8, &dev), other.actor().act_values(&obs, 8, &dev));
    other.load(&dir, true).unwrap();
    assert_eq!(learner.actor().act_values(&obs, 8, &dev), other.actor().act_values(&obs, 8, &dev));
    assert_eq!(learner.model.log_std_values(), other.model.log_std_values());
    let bad = dir.join("missing");
    let err = other.load(&bad, true).unwrap_err().to_string();
    assert!(err.contains("model.bpk"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An environment whose reward turns into NaN: the rollout is refused with a message.
struct Poisoned(CopyTask, usize);

impl RlEnv for Poisoned {
    fn batch(&self) -> usize {
        self.0.batch()
    }
    fn observation_len(&self) -> usize {
        self.0.observation_len()
    }
    fn action_space(&self) -> chemoswim::rl::env::ActionSpace {
        self.0.action_space()
    }
    fn observe(&self) -> Vec<f32> {
        self.0.observe()
    }
    fn step(&mut self, a: &[f32]) -> chemoswim::Result<chemoswim::rl::env::Transition> {
        let mut t = self.0.step(a)?;
        self.1 += 1;
        if self.1 == 5 {
            t.rewards[0] = f32::NAN;
        }
        Ok(t)
    }
}

#[test]
fn a_nan_reward_stops_the_update_with_a_message() {
    let mut env = Poisoned(CopyTask::new(4, 2, 1), 0);
    let ppo = PpoConfig { rollout_steps: 8, minibatch: 16, epochs: 1, ..PpoConfig::default() };
    let mut learner = Learner::new(2, env.action_space(), &ppo, &NetConfig { hidden: vec![8] }, 1);
    let err = learner.collect(&mut env, &mut iteration_rng(1, 0, 1)).unwrap_err().to_string();
    assert!(err.contains("not a finite number"), "{err}");
}

/// The training loop knows only `RlEnv`: a toy task trains in a run folder, writes no
/// swimmer statistics, checkpoints, and leaves a policy that carries the caller's own config.
#[test]
fn the_training_loop_runs_any_environment_in_its_folder() {
    use chemoswim::rl::artifact::Policy;
    use chemoswim::rl::train::{RunControl, TrainSettings, read_metrics, train};
    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct ToyConfig {
        task: String,
        dim: usize,
    }
    let dir = std::env::temp_dir().join(format!("chemoswim-ppo-loop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ppo = PpoConfig {
        lr: 3e-3,
        rollout_steps: 16,
        minibatch: 64,
        epochs: 4,
        kl_coeff: 0.0,
        gamma: 0.0,
        initial_log_std: -1.0,
        normalize_observations: false,
        ..PpoConfig::default()
    };
    let settings = TrainSettings {
        iterations: 30,
        seed: 5,
        checkpoint_every: 10,
        ppo,
        net: NetConfig { hidden: vec![32] },
        init_from: None,
    };
    let cfg = ToyConfig { task: "copy".into(), dim: 2 };
    let mut env = CopyTask::new(16, 2, 3);
    let summary = train(&dir, false, &mut env, &settings, &cfg, &RunControl::default()).unwrap();
    assert_eq!((summary.iterations, summary.env_steps), (30, 30 * 16 * 16));
    let m = read_metrics(&dir).unwrap();
    assert_eq!(m.len(), 30);
    assert!(m.iter().all(|x| x.stats.is_empty()), "a toy task reports no statistics: {:?}", m[0].stats);
    let (first, last) = (m[0].mean_reward, m[29].mean_reward);
    eprintln!("copy task through the training loop: mean reward {first:.3} -> {last:.3}");
    assert!(last > first + 0.1, "{first} -> {last}");
    assert!(dir.join("checkpoints/iter-0000030/state.json").is_file());
    let policy: Policy<ToyConfig> = Policy::load(&dir.join("policy")).unwrap();
    assert_eq!(policy.meta.config, cfg);
    // A stateless task refuses a checkpoint that holds an environment's state.
    let mut state = chemoswim::rl::env::StateMap::new();
    state.insert("env".into(), serde_json::json!({}));
    assert!(env.restore(&state).unwrap_err().to_string().contains("checkpoint.env"));
    std::fs::remove_dir_all(&dir).unwrap();
}
