//! Generalized advantage estimation over a batched rollout `[T, B]` of a continuing task.
//!
//! There are no terminal states: the swimmers are never reset. A segment boundary (the end of
//! every rollout, and any truncation the environment marks) cuts the recursion and the value of
//! the next state is bootstrapped there, never zeroed (Pardo et al. 2018, "Time limits in RL").

/// Advantages and value targets (returns) of one rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Advantages {
    /// `A_t` for every `[t, b]`, row-major (t outer).
    pub advantages: Vec<f32>,
    /// `A_t + V(s_t)`, the critic's targets.
    pub returns: Vec<f32>,
}

/// GAE(gamma, lambda) for `rewards`, `values` (`V(s_t)`) and `next_values` (`V(s_{t+1})`, the
/// value of the state each step led to), all `[T, B]` row-major; `cut[t]` marks that the
/// recursion must not look past step `t` (a segment boundary after step `t`; the last step is
/// always one). Bootstrapping is in `next_values`, so a cut only stops the `lambda` chain.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    cut: &[bool],
    batch: usize,
    gamma: f32,
    lambda: f32,
) -> Advantages {
    let t_len = cut.len();
    assert_eq!(rewards.len(), t_len * batch, "rewards must be [T, B]");
    assert_eq!(values.len(), rewards.len(), "values must be [T, B]");
    assert_eq!(next_values.len(), rewards.len(), "next values must be [T, B]");
    let mut adv = vec![0.0f32; rewards.len()];
    let mut carry = vec![0.0f32; batch];
    for t in (0..t_len).rev() {
        let stop = cut[t] || t + 1 == t_len;
        for (b, c) in carry.iter_mut().enumerate() {
            let k = t * batch + b;
            let delta = rewards[k] + gamma * next_values[k] - values[k];
            let next = if stop { 0.0 } else { *c };
            *c = delta + gamma * lambda * next;
            adv[k] = *c;
        }
    }
    let returns = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    Advantages { advantages: adv, returns }
}

/// Scales `x` to zero mean and unit standard deviation (PPO's advantage normalization).
pub fn normalize(x: &mut [f32]) {
    if x.is_empty() {
        return;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
    let std = var.sqrt().max(1e-8);
    for v in x.iter_mut() {
        *v = ((f64::from(*v) - mean) / std) as f32;
    }
}
