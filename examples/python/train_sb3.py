"""Stable-Baselines3's PPO on chemoswim's never-reset vector environment: the N = 9 chain's
forward skill (configs/scenarios/skill-chain-forward.toml, 16 swimmers side by side), with the
settings of configs/skills/chain-forward.toml where SB3 has them. Not run in CI (it needs
torch): `pip install ./python stable-baselines3 matplotlib`, then from the repository root

    python examples/python/train_sb3.py [--steps 307200] [--out runs/sb3-chain-forward]

It writes progress.csv (per iteration: environment steps, wall-clock seconds, mean reward,
net centroid speed over the rollout, as the burn PPO's metrics) and learning-curve.png into
--out.
"""

import argparse
import csv
import os
import time

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv as SB3VecEnv
from stable_baselines3.common.vec_env import VecNormalize

import chemoswim


class ChemoswimVecEnv(SB3VecEnv):
    """SB3's vector-environment interface over chemoswim.VecEnv. chemoswim never resets: a
    segment's end (if the scenario has segments) is passed on as a time-limit truncation, so
    SB3 bootstraps from the continuing observation instead of treating it as terminal."""

    def __init__(self, env: chemoswim.VecEnv):
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions = None
        self.velocities = []

    def reset(self):
        obs, _ = self.env.reset()
        return obs

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        obs, rewards, _, truncations, infos = self.env.step(self._actions)
        self.velocities.append(infos["centroid_velocity"])
        dones = truncations.copy()
        out = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            out[i] = {"TimeLimit.truncated": True, "terminal_observation": obs[i]}
        return obs, rewards, dones, out

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name, None)] * self.num_envs

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs

    def seed(self, seed=None):
        return [None] * self.num_envs


class Progress(BaseCallback):
    """One row per PPO iteration (rollout + update)."""

    def __init__(self, env: ChemoswimVecEnv, path: str):
        super().__init__()
        self.cvec, self.path, self.t0, self.rows, self.rewards = env, path, time.time(), [], []

    def _on_step(self) -> bool:
        self.rewards.append(float(np.mean(self.locals["rewards"])))
        return True

    def _on_rollout_end(self) -> None:
        n = len(self.rewards)
        # As the burn PPO reports it: each body's net displacement over the rollout divided by
        # its duration (the norm of its mean velocity), averaged over the bodies.
        mean_velocity = np.mean(np.stack(self.cvec.velocities[-n:]), axis=0)
        self.cvec.velocities = []
        self.rows.append(
            {
                "iteration": len(self.rows) + 1,
                "env_steps": self.num_timesteps,
                "seconds": round(time.time() - self.t0, 2),
                "mean_reward": float(np.mean(self.rewards)),
                "centroid_speed": float(np.mean(np.hypot(mean_velocity[:, 0], mean_velocity[:, 1]))),
            }
        )
        self.rewards = []
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            w.writeheader()
            w.writerows(self.rows)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300 * 1024)
    p.add_argument("--out", default="runs/sb3-chain-forward")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    env = ChemoswimVecEnv(
        chemoswim.VecEnv("configs/scenarios/skill-chain-forward.toml", num_envs=16, threads=a.threads, seed=a.seed)
    )
    venv = VecNormalize(env, norm_obs=True, norm_reward=False, gamma=0.9999)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=64,  # x 16 swimmers = 1024 steps per iteration, as the burn PPO's config
        batch_size=128,
        n_epochs=10,
        learning_rate=3e-4,
        gamma=0.9999,
        gae_lambda=0.95,
        clip_range=0.1,
        ent_coef=0.0,
        vf_coef=1.0,
        target_kl=0.02,
        policy_kwargs={"net_arch": [256, 256]},
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    progress = Progress(env, os.path.join(a.out, "progress.csv"))
    t0 = time.time()
    model.learn(total_timesteps=a.steps, callback=progress)
    print(f"{a.steps} steps in {time.time() - t0:.0f} s; last iteration: {progress.rows[-1]}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = progress.rows
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax[0].plot([r["iteration"] for r in rows], [r["mean_reward"] for r in rows])
        ax[0].set_ylabel("mean reward")
        ax[1].plot([r["iteration"] for r in rows], [r["centroid_speed"] for r in rows])
        ax[1].set_ylabel("centroid speed / (Omega L)")
        ax[1].set_xlabel("iteration (1024 steps)")
        fig.suptitle("Stable-Baselines3 PPO on chemoswim.VecEnv: chain forward skill")
        fig.savefig(os.path.join(a.out, "learning-curve.png"), dpi=100)
    except ImportError:
        print("matplotlib is not installed: no figure")


if __name__ == "__main__":
    main()
