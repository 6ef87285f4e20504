//! The low level: the swimmers' environment as a PPO task (continuous hinge rates in
//! `[-1, 1]`, the pressure reward), reporting its named statistics and checkpointing its state.

use crate::env::{EnvSnapshot, SwimmerInfo, VecEnv};
use crate::error::{Error, Result, invalid};
use crate::rl::env::{ActionSpace, RlEnv, StateMap, Transition};

impl RlEnv for VecEnv {
    fn batch(&self) -> usize {
        self.len()
    }

    fn observation_len(&self) -> usize {
        VecEnv::observation_len(self)
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Continuous { dim: self.swimmer().shape_len() }
    }

    fn observe(&self) -> Vec<f32> {
        self.observations()
    }

    fn step(&mut self, actions: &[f32]) -> Result<Transition> {
        let a: Vec<f64> = actions.iter().map(|&x| f64::from(x).clamp(-1.0, 1.0)).collect();
        let out = VecEnv::step(self, &a)?;
        if let Some(f) = out.failures.first() {
            return Err(Error::SolveFailed(format!(
                "swimmer {} of the batch was flagged at step {} ({}; residual {:.2e}); {} of {} swimmers frozen",
                f.index,
                self.steps(),
                f.reason,
                f.residual,
                out.frozen_count,
                self.len()
            )));
        }
        let b = out.info.len().max(1) as f64;
        let mean = |f: &dyn Fn(&SwimmerInfo) -> f64| out.info.iter().map(f).sum::<f64>() / b;
        let stats = vec![
            ("pressure_difference", mean(&|i| i.pressure_difference)),
            ("rotation_rate", mean(&|i| i.rotation_rate)),
            ("null_fraction", mean(&|i| f64::from(u8::from(i.null)))),
        ];
        Ok(Transition { observations: out.observations, rewards: out.rewards, truncated: out.truncated, stats })
    }

    fn positions(&self) -> Vec<[f64; 2]> {
        (0..self.len()).map(|i| self.centroid(i)).collect()
    }

    fn step_duration(&self) -> f64 {
        self.rl_step()
    }

    fn snapshot(&self) -> Result<StateMap> {
        let env =
            serde_json::to_value(VecEnv::snapshot(self)).map_err(|e| invalid("checkpoint.env", "", e.to_string()))?;
        Ok(StateMap::from_iter([("env".to_string(), env)]))
    }

    fn restore(&mut self, state: &StateMap) -> Result<()> {
        if state.get("high").is_some_and(|h| !h.is_null()) {
            return Err(invalid("checkpoint.high", "", "the checkpoint and the config disagree on [high]"));
        }
        VecEnv::restore(self, &env_snapshot(state)?)
    }
}

/// The swimmers' part (`env`) of a checkpointed state.
pub(crate) fn env_snapshot(state: &StateMap) -> Result<EnvSnapshot> {
    let env =
        state.get("env").ok_or_else(|| invalid("checkpoint.env", "missing", "the checkpoint holds no environment"))?;
    serde_json::from_value(env.clone()).map_err(|e| invalid("checkpoint.env", "", e.to_string()))
}
