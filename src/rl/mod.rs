//! Reinforcement learning: PPO on burn over batched never-reset environments. Generic: it
//! knows [`env::RlEnv`] and nothing of swimmers or chemotaxis.
//!
//! Read in this order: [`env`](mod@env) (what is trained on), [`gae`] (advantages of a
//! continuing task), [`normalize`] (running observation statistics), [`policy`] (the networks),
//! [`ppo`] (the learner), [`train`] (a run in its folder), [`checkpoint`] and [`artifact`]
//! (what is written), [`config`] (settings).

pub mod artifact;
pub mod checkpoint;
pub mod config;
pub mod env;
pub mod gae;
pub mod normalize;
pub mod policy;
pub mod ppo;
pub mod train;
