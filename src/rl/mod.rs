//! Reinforcement learning: PPO on burn over batched never-reset environments.
//!
//! Read in this order: [`env`](mod@env) (what is trained on), [`gae`] (advantages of a continuing task),
//! [`normalize`] (running observation statistics), [`config`] (settings).

pub mod config;
pub mod env;
pub mod gae;
pub mod normalize;
pub mod policy;
pub mod ppo;
pub mod train;
