//! PPO in the order of a textbook implementation (CleanRL's): collect a rollout `[T, B]` with
//! the current policy, GAE with bootstrapping at every segment end, normalized advantages, then
//! epochs of minibatch updates of the clipped surrogate plus the value loss and an adaptive KL
//! penalty, Adam, per-network gradient-norm clipping; the KL early stop is optional.

use super::config::{NetConfig, PpoConfig};
use super::env::{ActionSpace, RlEnv};
use super::gae::{gae, normalize};
use super::normalize::RunningNorm;
use super::policy::{ActorCritic, OldPolicy, clip_actor_critic, sample};
use crate::error::{Error, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// One rollout of `T` steps of `B` environments, flattened `[T, B]` (t outer).
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Normalized observations `[T*B x obs]`.
    pub obs: Vec<f32>,
    /// Actions as sampled (before the environment clips them) `[T*B x width]`.
    pub actions: Vec<f32>,
    /// The collecting policy.
    pub old: Option<OldPolicy>,
    /// Values `[T*B]`.
    pub values: Vec<f32>,
    /// Values of the next states `[T*B]`.
    pub next_values: Vec<f32>,
    /// Rewards `[T*B]`.
    pub rewards: Vec<f32>,
    /// Segment boundary after step t, `[T]`.
    pub cut: Vec<bool>,
    /// Sums over the steps of the environment's named batch means.
    pub stats: Vec<(&'static str, f64)>,
    /// Mean net speed of the bodies over the rollout (when the environment has positions).
    pub net_speed: Option<f64>,
}

/// What one iteration measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct UpdateStats {
    /// Mean policy (clipped surrogate) loss over the minibatches.
    pub policy_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Approximate KL `E[(r - 1) - log r]` of the last epoch.
    pub approx_kl: f64,
    /// Fraction of samples whose ratio was clipped (last epoch).
    pub clip_fraction: f64,
    /// `1 - Var[R - V] / Var[R]` of the values before the update.
    pub explained_variance: f64,
    /// The KL penalty coefficient used.
    pub kl_coeff: f64,
    /// Epochs run (fewer than configured after a KL early stop).
    pub epochs: usize,
    /// Mean actor and critic gradient norms before clipping.
    pub grad_norm_actor: f64,
    /// See `grad_norm_actor`.
    pub grad_norm_critic: f64,
}

/// The learner: policy, optimizer, observation statistics, adaptive KL coefficient.
pub struct Learner {
    /// The networks (on the autodiff device).
    pub model: ActorCritic,
    optim: ModuleOptimizer,
    /// Observation statistics.
    pub norm: RunningNorm,
    /// Current KL coefficient.
    pub kl_coeff: f64,
    /// Settings.
    pub cfg: PpoConfig,
    /// The action space.
    pub space: ActionSpace,
    device: Device,
}

/// The device the networks train on: burn's CPU backend (flex), or with the `burn-gpu` feature
/// its wgpu backend on the default adapter; always with autodiff.
pub fn training_device() -> Device {
    #[cfg(feature = "burn-gpu")]
    {
        Device::wgpu(burn::tensor::DeviceKind::DefaultDevice).autodiff()
    }
    #[cfg(not(feature = "burn-gpu"))]
    {
        Device::flex().autodiff()
    }
}

fn adam() -> AdamConfig {
    AdamConfig::new().with_epsilon(1e-8)
}

impl Learner {
    /// A fresh learner for `obs` inputs and `space`.
    pub fn new(obs: usize, space: ActionSpace, ppo: &PpoConfig, net: &NetConfig, seed: u64) -> Self {
        let device = training_device();
        let model = ActorCritic::new(obs, space, &net.hidden, ppo.initial_log_std as f32, seed, &device);
        Self {
            model,
            optim: adam().init(),
            norm: RunningNorm::new(obs, ppo.observation_clip),
            kl_coeff: ppo.kl_coeff,
            cfg: ppo.clone(),
            space,
            device,
        }
    }

    /// Writes the networks and the optimizer state into `dir` (`model.bpk`, `optim.bpk`).
    pub fn save(&self, dir: &std::path::Path) -> Result<()> {
        let fail = |what: &str, e: String| Error::Training(format!("writing {what} in {}: {e}", dir.display()));
        self.model.clone().save_file(dir.join("model.bpk")).map_err(|e| fail("model.bpk", e.to_string()))?;
        self.optim.save(dir.join("optim.bpk")).map_err(|e| fail("optim.bpk", e.to_string()))
    }

    /// Reads what [`Learner::save`] wrote (the learner must have been built with the same settings).
    pub fn load(&mut self, dir: &std::path::Path, with_optimizer: bool) -> Result<()> {
        let fail = |what: &str, e: String| Error::Training(format!("{} cannot be read: {e}", dir.join(what).display()));
        let model =
            self.model.clone().try_load_file(dir.join("model.bpk")).map_err(|e| fail("model.bpk", e.to_string()))?;
        self.model = model;
        if with_optimizer {
            self.optim = adam().init().load(dir.join("optim.bpk")).map_err(|e| fail("optim.bpk", e.to_string()))?;
        }
        Ok(())
    }

    /// The policy without autodiff, for acting.
    pub fn actor(&self) -> ActorCritic {
        self.model.valid()
    }

    /// Normalized copy of raw observations.
    pub fn normalized(&self, raw: &[f32]) -> Vec<f32> {
        let mut o = raw.to_vec();
        if self.cfg.normalize_observations {
            self.norm.apply(&mut o);
        }
        o
    }

    /// Runs `T = cfg.rollout_steps` steps of `env` with sampled actions.
    pub fn collect(&mut self, env: &mut dyn RlEnv, rng: &mut StdRng) -> Result<Rollout> {
        let (t_len, b) = (self.cfg.rollout_steps, env.batch());
        let policy = self.actor();
        let plain = self.device.clone().without_autodiff();
        let log_std = if self.model.discrete { vec![] } else { policy.log_std_values() };
        let start = env.positions();
        let mut r = Rollout { cut: vec![false; t_len], ..Rollout::default() };
        let mut raw_all = Vec::with_capacity(t_len * b * env.observation_len());
        let mut raw = env.observe();
        let (mut logp, mut dist) = (Vec::new(), Vec::new());
        let mut last_values = Vec::new();
        for t in 0..t_len {
            let obs = self.normalized(&raw);
            let (out, values) = policy.act_values(&obs, b, &plain);
            let (actions, lp, d) = sample(&out, &log_std, self.space, rng, false);
            let tr = env.step(&actions)?;
            r.obs.extend_from_slice(&obs);
            r.actions.extend_from_slice(&actions);
            r.values.extend_from_slice(&values);
            r.rewards.extend_from_slice(&tr.rewards);
            logp.extend(lp);
            dist.extend(d);
            r.cut[t] = tr.truncated;
            for (name, v) in tr.stats {
                match r.stats.iter_mut().find(|(n, _)| *n == name) {
                    Some(e) => e.1 += v,
                    None => r.stats.push((name, v)),
                }
            }
            raw_all.extend_from_slice(&raw);
            raw = tr.observations;
            if t + 1 == t_len {
                let (_, v) = policy.act_values(&self.normalized(&raw), b, &plain);
                last_values = v;
            }
        }
        if r.rewards.iter().any(|x| !x.is_finite()) {
            return Err(Error::Training("a reward is not a finite number: the update is skipped".into()));
        }
        // V(s_{t+1}): the next step's value, and the final state's value for the last step.
        r.next_values = r.values[b..].iter().copied().chain(last_values).collect();
        r.old = Some(OldPolicy { log_prob: logp, dist, log_std });
        let end = env.positions();
        if !start.is_empty() && start.len() == end.len() {
            let dur = t_len as f64 * env.step_duration();
            let speed: f64 = start.iter().zip(&end).map(|(a, e)| (e[0] - a[0]).hypot(e[1] - a[1]) / dur).sum::<f64>()
                / start.len() as f64;
            r.net_speed = Some(speed);
        }
        r.stats.iter_mut().for_each(|e| e.1 /= t_len as f64);
        if self.cfg.normalize_observations {
            self.norm.update(&raw_all);
        }
        Ok(r)
    }

    /// The PPO update on `rollout` with learning rate `lr`; minibatch order from `rng`.
    pub fn update(&mut self, rollout: &Rollout, batch: usize, lr: f64, rng: &mut StdRng) -> Result<UpdateStats> {
        let c = self.cfg.clone();
        let adv = gae(
            &rollout.rewards,
            &rollout.values,
            &rollout.next_values,
            &rollout.cut,
            batch,
            c.gamma as f32,
            c.gae_lambda as f32,
        );
        let mut advantages = adv.advantages.clone();
        normalize(&mut advantages);
        let returns = adv.returns;
        let old = rollout.old.as_ref().ok_or_else(|| Error::Training("rollout without its policy".into()))?;
        let n = rollout.rewards.len();
        let obs_dim = rollout.obs.len() / n;
        let w = self.space.width();
        let dist_w = old.dist.len() / n;
        let mut idx: Vec<usize> = (0..n).collect();
        let mut s = UpdateStats {
            kl_coeff: self.kl_coeff,
            explained_variance: explained_variance(&rollout.values, &returns),
            ..Default::default()
        };
        let mut minibatches = 0usize;
        for epoch in 0..c.epochs {
            idx.shuffle(rng);
            let (mut kl_sum, mut clip_sum, mut count) = (0.0, 0.0, 0usize);
            for chunk in idx.chunks(c.minibatch) {
                let m = chunk.len();
                let gather = |src: &[f32], width: usize| -> Vec<f32> {
                    chunk.iter().flat_map(|&i| src[i * width..(i + 1) * width].iter().copied()).collect()
                };
                let obs =
                    Tensor::<2>::from_data(TensorData::new(gather(&rollout.obs, obs_dim), [m, obs_dim]), &self.device);
                let actions = gather(&rollout.actions, w);
                let mb_old = OldPolicy {
                    log_prob: gather(&old.log_prob, 1),
                    dist: gather(&old.dist, dist_w),
                    log_std: old.log_std.clone(),
                };
                let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [m]), &self.device);
                let old_lp = t1(mb_old.log_prob.clone());
                let a = t1(gather(&advantages, 1));
                let ret = t1(gather(&returns, 1));
                let (logp, entropy, kl) = self.model.evaluate(obs.clone(), &actions, &mb_old);
                let log_ratio = logp.sub(old_lp);
                let ratio = log_ratio.clone().exp();
                let surrogate =
                    ratio.clone().mul(a.clone()).min_pair(ratio.clone().clamp(1.0 - c.clip, 1.0 + c.clip).mul(a));
                let policy_loss = surrogate.mean().neg();
                let value_loss = self.model.value(obs).sub(ret).powf_scalar(2.0).mean();
                let entropy_mean = entropy.mean();
                let mut loss = policy_loss.clone().add(value_loss.clone().mul_scalar(c.vf_coeff));
                if self.kl_coeff > 0.0 {
                    loss = loss.add(kl.clone().mul_scalar(self.kl_coeff));
                }
                if c.entropy_coeff > 0.0 {
                    loss = loss.sub(entropy_mean.clone().mul_scalar(c.entropy_coeff));
                }
                let (pl, vl): (f32, f32) = (policy_loss.clone().into_scalar(), value_loss.clone().into_scalar());
                if !pl.is_finite() || !vl.is_finite() {
                    let which = if pl.is_finite() { "value" } else { "policy" };
                    return Err(Error::Training(format!(
                        "the {which} loss is not a finite number (epoch {epoch}, minibatch {}): update stopped, the last checkpoint is kept",
                        minibatches
                    )));
                }
                // Diagnostics (CleanRL): approx KL = E[(r - 1) - log r], clip fraction.
                let lr_v = log_ratio.detach().into_data().try_into_vec::<f32>().unwrap_or_default();
                for x in lr_v {
                    let r = f64::from(x).exp();
                    kl_sum += (r - 1.0) - f64::from(x);
                    clip_sum += f64::from(u8::from((r - 1.0).abs() > c.clip));
                }
                count += m;
                s.policy_loss += f64::from(pl);
                s.value_loss += f64::from(vl);
                s.entropy += f64::from(entropy_mean.into_scalar::<f32>());
                let grads = loss.backward();
                let mut grads = GradientsParams::from_grads(grads, &self.model);
                let (ga, gc) = clip_actor_critic(&self.model, &mut grads, c.max_grad_norm as f32);
                s.grad_norm_actor += f64::from(ga);
                s.grad_norm_critic += f64::from(gc);
                self.model = self.optim.step(lr, self.model.clone(), grads);
                minibatches += 1;
            }
            s.approx_kl = kl_sum / count.max(1) as f64;
            s.clip_fraction = clip_sum / count.max(1) as f64;
            s.epochs = epoch + 1;
            if c.kl_stop > 0.0 && s.approx_kl > c.kl_stop {
                break;
            }
        }
        let mb = minibatches.max(1) as f64;
        s.policy_loss /= mb;
        s.value_loss /= mb;
        s.entropy /= mb;
        s.grad_norm_actor /= mb;
        s.grad_norm_critic /= mb;
        // RLlib's adaptive KL coefficient.
        if self.kl_coeff > 0.0 {
            if s.approx_kl > 2.0 * c.kl_target {
                self.kl_coeff *= 1.5;
            } else if s.approx_kl < 0.5 * c.kl_target {
                self.kl_coeff *= 0.5;
            }
        }
        Ok(s)
    }
}

/// `1 - Var[y - x] / Var[y]` (NaN when `y` is constant).
pub fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len().max(1) as f64;
    let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / n;
    let my = mean(&mut target.iter().map(|&v| f64::from(v)));
    let vy = mean(&mut target.iter().map(|&v| (f64::from(v) - my).powi(2)));
    let d: Vec<f64> = target.iter().zip(pred).map(|(&y, &x)| f64::from(y) - f64::from(x)).collect();
    let md = d.iter().sum::<f64>() / n;
    let vd = d.iter().map(|v| (v - md).powi(2)).sum::<f64>() / n;
    if vy == 0.0 { f64::NAN } else { 1.0 - vd / vy }
}

/// A seeded generator for one purpose of one iteration, so a resumed run draws what the
/// uninterrupted one would have.
pub fn iteration_rng(seed: u64, iteration: usize, purpose: u64) -> StdRng {
    StdRng::seed_from_u64(crate::util::seed::indexed_seed(
        seed ^ purpose.wrapping_mul(0xA24B_AED4_963E_E407),
        iteration,
    ))
}
