//! The actor-critic networks on burn: a Gaussian policy with a state-independent log-std
//! (continuous actions) or a categorical one (discrete), and a separate value network; both
//! tanh MLPs. Initialization draws from our own seeded RNG, so it does not depend on burn's
//! global one (tests run in parallel threads).

use super::env::ActionSpace;
use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::tensor::activation::{log_softmax, sigmoid};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

const LOG_2PI: f32 = 1.837_877_1;

/// `tanh(x) = 2 sigmoid(2 x) - 1`: the same function to f32 round-off (absolute error below
/// 2e-7), at half the cost of the whole PPO update on the CPU backend, whose `tanh` is a
/// scalar library call per element (its `exp`, behind `sigmoid`, is about three times cheaper),
/// and with one cheap backward node.
pub fn tanh(x: Tensor<2>) -> Tensor<2> {
    sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}

/// A tanh MLP; the last layer is linear.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

fn uniform_linear(d_in: usize, d_out: usize, gain: f32, rng: &mut StdRng, device: &Device) -> Linear {
    // U(-k, k), k = gain / sqrt(d_in): burn's and PyTorch's default, scaled by `gain`.
    let k = gain / (d_in as f32).sqrt();
    let w: Vec<f32> = (0..d_in * d_out).map(|_| rng.random_range(-k..k)).collect();
    let b: Vec<f32> = (0..d_out).map(|_| rng.random_range(-k..k)).collect();
    Linear {
        weight: Param::from_tensor(Tensor::from_data(TensorData::new(w, [d_in, d_out]), device)),
        bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(b, [d_out]), device))),
    }
}

impl Mlp {
    /// Widths `sizes[0] -> ... -> sizes[last]`; the output layer's weights are scaled by
    /// `out_gain` (a small actor output starts the policy near zero mean, as in CleanRL).
    pub fn new(sizes: &[usize], out_gain: f32, rng: &mut StdRng, device: &Device) -> Self {
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| uniform_linear(w[0], w[1], if i == last { out_gain } else { 1.0 }, rng, device))
            .collect();
        Self { layers }
    }

    /// `[B, in] -> [B, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let n = self.layers.len();
        let mut h = x;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(h);
            if i + 1 < n {
                h = tanh(h);
            }
        }
        h
    }
}

/// Actor and critic.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// Mean (continuous) or logits (discrete).
    pub actor: Mlp,
    /// State value.
    pub critic: Mlp,
    /// Log standard deviation per action component (continuous; unused when discrete).
    pub log_std: Param<Tensor<1>>,
    /// Whether the actions are discrete.
    pub discrete: bool,
}

/// What the update needs from the policy that collected a sample.
#[derive(Debug, Clone, PartialEq)]
pub struct OldPolicy {
    /// Log-probability of the taken action, `[M]`.
    pub log_prob: Vec<f32>,
    /// Means `[M x dim]` (continuous) or log-probabilities of every choice `[M x choices]`.
    pub dist: Vec<f32>,
    /// Log-std `[dim]` (continuous; empty otherwise).
    pub log_std: Vec<f32>,
}

impl ActorCritic {
    /// Networks for `obs` inputs and `space`, hidden widths `hidden`, seeded by `seed`.
    pub fn new(
        obs: usize,
        space: ActionSpace,
        hidden: &[usize],
        initial_log_std: f32,
        seed: u64,
        device: &Device,
    ) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let out = match space {
            ActionSpace::Continuous { dim } => dim,
            ActionSpace::Discrete { choices } => choices,
        };
        let sizes =
            |o: usize| -> Vec<usize> { std::iter::once(obs).chain(hidden.iter().copied()).chain([o]).collect() };
        let actor = Mlp::new(&sizes(out), 0.01, &mut rng, device);
        let critic = Mlp::new(&sizes(1), 1.0, &mut rng, device);
        let n_std = if matches!(space, ActionSpace::Continuous { .. }) { out } else { 1 };
        let log_std = Param::from_tensor(Tensor::full([n_std], initial_log_std, device));
        Self { actor, critic, log_std, discrete: matches!(space, ActionSpace::Discrete { .. }) }
    }

    /// State values `[B]`.
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        self.critic.forward(obs).squeeze_dim::<1>(1)
    }

    /// Log-probabilities `[B]` of `actions` (`[B, dim]` floats, or `[B]` indices as floats), the
    /// entropy `[B]` and the mean KL(old || new) over the batch.
    pub fn evaluate(&self, obs: Tensor<2>, actions: &[f32], old: &OldPolicy) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
        let device = obs.device();
        let out = self.actor.forward(obs);
        let [b, k] = out.dims();
        if self.discrete {
            let logp_all = log_softmax(out, 1);
            let idx: Vec<i64> = actions.iter().map(|&a| a as i64).collect();
            let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [b]), &device).reshape([b, 1]);
            let logp = logp_all.clone().gather(1, idx).squeeze_dim::<1>(1);
            let p = logp_all.clone().exp();
            let entropy = p.clone().mul(logp_all.clone()).sum_dim(1).squeeze_dim::<1>(1).neg();
            let old_lp = Tensor::<2>::from_data(TensorData::new(old.dist.clone(), [b, k]), &device);
            let kl = old_lp.clone().exp().mul(old_lp.sub(logp_all)).sum_dim(1).mean();
            (logp, entropy, kl)
        } else {
            let log_std: Tensor<2> = self.log_std.val().unsqueeze();
            let a = Tensor::<2>::from_data(TensorData::new(actions.to_vec(), [b, k]), &device);
            let var = log_std.clone().mul_scalar(2.0).exp();
            let logp = a
                .sub(out.clone())
                .powf_scalar(2.0)
                .div(var.clone())
                .mul_scalar(-0.5)
                .sub(log_std.clone())
                .sub_scalar(0.5 * LOG_2PI)
                .sum_dim(1)
                .squeeze_dim::<1>(1);
            let entropy =
                log_std.clone().add_scalar(0.5 * (1.0 + LOG_2PI)).sum_dim(1).squeeze_dim::<1>(1).repeat_dim(0, b);
            // KL(N(m0, s0) || N(m1, s1)) = log(s1/s0) + (s0^2 + (m0 - m1)^2) / (2 s1^2) - 1/2.
            let m0 = Tensor::<2>::from_data(TensorData::new(old.dist.clone(), [b, k]), &device);
            let ls0 = Tensor::<1>::from_data(TensorData::new(old.log_std.clone(), [k]), &device).unsqueeze::<2>();
            let var0 = ls0.clone().mul_scalar(2.0).exp();
            let kl = log_std
                .sub(ls0)
                .add(var0.add(m0.sub(out).powf_scalar(2.0)).div(var.mul_scalar(2.0)))
                .sub_scalar(0.5)
                .sum_dim(1)
                .mean();
            (logp, entropy, kl)
        }
    }

    /// Actor outputs `[B x out]` (means or logits) and values `[B]` for plain (no autodiff)
    /// inputs, as vectors.
    pub fn act_values(&self, obs: &[f32], batch: usize, device: &Device) -> (Vec<f32>, Vec<f32>) {
        let d = obs.len() / batch.max(1);
        let x = Tensor::<2>::from_data(TensorData::new(obs.to_vec(), [batch, d]), device);
        let out = self.actor.forward(x.clone()).into_data().try_into_vec::<f32>().unwrap_or_default();
        let v = self.value(x).into_data().try_into_vec::<f32>().unwrap_or_default();
        (out, v)
    }

    /// The log-std as a vector.
    pub fn log_std_values(&self) -> Vec<f32> {
        self.log_std.val().into_data().try_into_vec::<f32>().unwrap_or_default()
    }
}

/// Samples actions from actor outputs; returns `(actions, log_probs, dist)` where `dist` is
/// what [`OldPolicy::dist`] keeps. `deterministic` takes the mean or the most likely choice.
pub fn sample(
    out: &[f32],
    log_std: &[f32],
    space: ActionSpace,
    rng: &mut StdRng,
    deterministic: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    match space {
        ActionSpace::Continuous { dim } => {
            let mut actions = Vec::with_capacity(out.len());
            let mut logp = Vec::with_capacity(out.len() / dim);
            for row in out.chunks(dim) {
                let mut lp = 0.0f32;
                for (j, &m) in row.iter().enumerate() {
                    let s = log_std[j].exp();
                    let z = if deterministic { 0.0 } else { standard_normal(rng) };
                    actions.push(m + s * z);
                    lp += -0.5 * z * z - log_std[j] - 0.5 * LOG_2PI;
                }
                logp.push(lp);
            }
            (actions, logp, out.to_vec())
        }
        ActionSpace::Discrete { choices } => {
            let mut actions = Vec::with_capacity(out.len() / choices);
            let mut logp = Vec::with_capacity(out.len() / choices);
            let mut dist = Vec::with_capacity(out.len());
            for row in out.chunks(choices) {
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = max + row.iter().map(|&l| (l - max).exp()).sum::<f32>().ln();
                let lp: Vec<f32> = row.iter().map(|&l| l - lse).collect();
                let pick = if deterministic {
                    lp.iter().enumerate().fold(0, |best, (j, &v)| if v > lp[best] { j } else { best })
                } else {
                    let u: f32 = rng.random();
                    let mut acc = 0.0;
                    let mut pick = choices - 1;
                    for (j, &v) in lp.iter().enumerate() {
                        acc += v.exp();
                        if u < acc {
                            pick = j;
                            break;
                        }
                    }
                    pick
                };
                actions.push(pick as f32);
                logp.push(lp[pick]);
                dist.extend(lp);
            }
            (actions, logp, dist)
        }
    }
}

/// A standard normal draw (Box-Muller; `rand` 0.10 has no normal distribution of its own).
pub fn standard_normal(rng: &mut StdRng) -> f32 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

struct SqSum<'a>(&'a GradientsParams, Vec<Tensor<1>>);

impl ModuleVisitor for SqSum<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.0.get::<D>(p.id) {
            self.1.push(g.square().sum());
        }
    }
}

struct Scale<'a>(&'a mut GradientsParams, f32);

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.0.remove::<D>(p.id) {
            self.0.register(p.id, g.mul_scalar(self.1));
        }
    }
}

fn norm_of(terms: Vec<Tensor<1>>) -> f32 {
    if terms.is_empty() { 0.0 } else { Tensor::cat(terms, 0).sum().sqrt().into_scalar() }
}

/// Clips the actor's gradients (its MLP and the log-std) and the critic's to a global L2 norm
/// of at most `max_norm` each, separately: the critic's targets can be large, and one joint
/// norm would let them shrink the actor's step. (burn's own clipping is per parameter tensor.)
/// Returns the two norms before clipping.
pub fn clip_actor_critic(model: &ActorCritic, grads: &mut GradientsParams, max_norm: f32) -> (f32, f32) {
    let mut sq = SqSum(grads, vec![]);
    model.actor.visit(&mut sq);
    sq.visit_float(&model.log_std);
    let actor = norm_of(sq.1);
    let mut sq = SqSum(grads, vec![]);
    model.critic.visit(&mut sq);
    let critic = norm_of(sq.1);
    if actor > max_norm {
        let mut sc = Scale(grads, max_norm / (actor + 1e-6));
        model.actor.visit(&mut sc);
        sc.visit_float(&model.log_std);
    }
    if critic > max_norm {
        model.critic.visit(&mut Scale(grads, max_norm / (critic + 1e-6)));
    }
    (actor, critic)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sigmoid_form_of_tanh_is_tanh_to_f32_round_off() {
        let xs: Vec<f32> = (-4000..=4000).map(|i| i as f32 * 2.5e-3).chain([-60.0, -1e-6, 1e-6, 60.0]).collect();
        let n = xs.len();
        let device = crate::rl::ppo::training_device();
        let t = Tensor::<2>::from_data(TensorData::new(xs.clone(), [1, n]), &device);
        let got = tanh(t).into_data().try_into_vec::<f32>().unwrap();
        let worst = xs.iter().zip(&got).map(|(x, y)| (f64::from(*x).tanh() - f64::from(*y)).abs()).fold(0.0, f64::max);
        assert!(worst < 2e-7, "largest difference from tanh: {worst:e}");
    }
}
