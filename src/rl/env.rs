//! What PPO trains on: a batch of never-reset environments behind one small trait, and two toy
//! tasks that tests learn in seconds.

use crate::error::{Result, invalid};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// The action space of every environment in the batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ActionSpace {
    /// `dim` values in `[-1, 1]` (a Gaussian policy; samples are clipped by the environment).
    Continuous {
        /// Components.
        dim: usize,
    },
    /// One of `choices` (a categorical policy); actions are passed as their index.
    Discrete {
        /// Number of choices.
        choices: usize,
    },
}

impl ActionSpace {
    /// Values per action in a flat batch: `dim` or 1.
    pub fn width(&self) -> usize {
        match self {
            ActionSpace::Continuous { dim } => *dim,
            ActionSpace::Discrete { .. } => 1,
        }
    }
}

/// One step of the whole batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Observations after the step, `[B x obs]`.
    pub observations: Vec<f32>,
    /// Rewards `[B]`.
    pub rewards: Vec<f32>,
    /// A segment boundary after this step (bootstrap, do not look past it).
    pub truncated: bool,
    /// Batch means of named quantities to log (e.g. the pressure difference).
    pub stats: Vec<(&'static str, f64)>,
}

/// A batch of continuing environments.
pub trait RlEnv {
    /// Environments side by side.
    fn batch(&self) -> usize;
    /// Length of one observation.
    fn observation_len(&self) -> usize;
    /// The actions.
    fn action_space(&self) -> ActionSpace;
    /// The current observations `[B x obs]`.
    fn observe(&self) -> Vec<f32>;
    /// Steps every environment; `actions` is `[B x width]`. A flagged environment (a solve
    /// that failed) is an error naming it: a learner must not train on it.
    fn step(&mut self, actions: &[f32]) -> Result<Transition>;
    /// Where each environment's body is (for the net speed over a rollout); empty if none.
    fn positions(&self) -> Vec<[f64; 2]> {
        Vec::new()
    }
    /// Duration of one step (time units of the positions).
    fn step_duration(&self) -> f64 {
        1.0
    }
    /// The environment's state for a checkpoint, as named entries of the checkpoint's
    /// `state.json` (none for a task without state worth keeping).
    fn snapshot(&self) -> Result<StateMap> {
        Ok(StateMap::new())
    }
    /// Restores what [`RlEnv::snapshot`] gave, refusing a state of another environment.
    fn restore(&mut self, state: &StateMap) -> Result<()> {
        match state.keys().next() {
            None => Ok(()),
            Some(key) => Err(invalid(&format!("checkpoint.{key}"), "present", "this environment keeps no state")),
        }
    }
}

/// An environment's checkpointed state: named JSON entries.
pub type StateMap = serde_json::Map<String, serde_json::Value>;

/// Toy continuous task: observe a random point `x in [-1, 1]^dim`, earn `-|a - x|^2 / dim`; a
/// learned policy copies its input (mean reward -> 0 from about -0.67).
pub struct CopyTask {
    dim: usize,
    obs: Vec<f32>,
    rng: StdRng,
}

impl CopyTask {
    /// `batch` copies of the task in `dim` dimensions.
    pub fn new(batch: usize, dim: usize, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let obs = (0..batch * dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Self { dim, obs, rng }
    }
}

impl RlEnv for CopyTask {
    fn batch(&self) -> usize {
        self.obs.len() / self.dim
    }
    fn observation_len(&self) -> usize {
        self.dim
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::Continuous { dim: self.dim }
    }
    fn observe(&self) -> Vec<f32> {
        self.obs.clone()
    }
    fn step(&mut self, actions: &[f32]) -> Result<Transition> {
        let d = self.dim;
        let rewards = self
            .obs
            .chunks(d)
            .zip(actions.chunks(d))
            .map(|(x, a)| -x.iter().zip(a).map(|(x, a)| (a.clamp(-1.0, 1.0) - x).powi(2)).sum::<f32>() / d as f32)
            .collect();
        self.obs.iter_mut().for_each(|v| *v = self.rng.random_range(-1.0f32..1.0));
        Ok(Transition { observations: self.obs.clone(), rewards, truncated: false, stats: vec![] })
    }
}

/// Toy discrete task: observe a one-hot context `k` of `choices`, earn 1 for action `k` and 0
/// otherwise (mean reward -> 1 from `1 / choices`).
pub struct MatchTask {
    choices: usize,
    context: Vec<usize>,
    rng: StdRng,
}

impl MatchTask {
    /// `batch` copies with `choices` contexts.
    pub fn new(batch: usize, choices: usize, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let context = (0..batch).map(|_| rng.random_range(0..choices)).collect();
        Self { choices, context, rng }
    }
}

impl RlEnv for MatchTask {
    fn batch(&self) -> usize {
        self.context.len()
    }
    fn observation_len(&self) -> usize {
        self.choices
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::Discrete { choices: self.choices }
    }
    fn observe(&self) -> Vec<f32> {
        let mut o = vec![0.0; self.context.len() * self.choices];
        for (i, &k) in self.context.iter().enumerate() {
            o[i * self.choices + k] = 1.0;
        }
        o
    }
    fn step(&mut self, actions: &[f32]) -> Result<Transition> {
        let rewards = self.context.iter().zip(actions).map(|(&k, &a)| f32::from(u8::from(a as usize == k))).collect();
        let c = self.choices;
        self.context.iter_mut().for_each(|k| *k = self.rng.random_range(0..c));
        Ok(Transition { observations: self.observe(), rewards, truncated: false, stats: vec![] })
    }
}
