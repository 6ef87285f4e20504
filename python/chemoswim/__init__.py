"""chemoswim from Python: articulated microswimmers in Stokes flow (3D regularized
Stokeslets) as batched, never-reset gymnasium vector environments, with the solver's
kinematics and the trained policies.

    import chemoswim, numpy as np
    env = chemoswim.VecEnv("configs/scenarios/static-source-chain.toml", num_envs=8)
    obs, info = env.reset()
    obs, rewards, terminations, truncations, infos = env.step(np.zeros((8, 9), np.float32))
    policy = chemoswim.Policy.load("policies/chain-forward")

The simulator is Rust; steps release the interpreter lock.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np

from ._chemoswim import HighLevelEnvCore, LowLevelEnv, Policy, __version__, kinematics

__all__ = ["VecEnv", "HighLevelVecEnv", "Policy", "kinematics", "__version__"]


def _autoreset_metadata() -> dict:
    # Segments end in truncation but nothing is reset: the next observation continues the
    # same swimmer, as gymnasium's same-step autoreset (where the reset observation is
    # returned at once) with that observation being the continuation.
    mode = getattr(getattr(gym.vector, "AutoresetMode", None), "SAME_STEP", None)
    return {"autoreset_mode": mode} if mode is not None else {}


class _Base(gym.vector.VectorEnv):
    """What the two vector environments share: reset, step's five-tuple, snapshots."""

    _core: Any

    def _finish(self, obs, rewards, truncated: bool, info: dict):
        n = self.num_envs
        terminations = np.zeros(n, dtype=bool)
        truncations = np.full(n, truncated, dtype=bool)
        return obs, rewards, terminations, truncations, info

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Puts every swimmer back at the scenario's start (the jitter drawn from the seed
        given at construction; pass a new environment for another seed) and returns
        `(observations, {})`."""
        if seed is not None and seed != self._seed:
            raise ValueError(
                f"reset(seed={seed}): the seed is fixed at construction ({self._seed}); "
                "make a new environment for another one"
            )
        return self._core.reset(), {}

    def snapshot(self) -> str:
        """The whole state as JSON text (what `restore` needs to continue exactly)."""
        return self._core.snapshot()

    def restore(self, snapshot: str) -> None:
        """Continues from a `snapshot` of an environment of the same scenario and size."""
        self._core.restore(snapshot)


class VecEnv(_Base):
    """The swimmers of a scenario file (any of `configs/scenarios/`) as one batch.

    Actions: hinge rates in `[-1, 1]` (units of the maximum rate Omega_hat), shape
    `(num_envs, hinges)`. Observations: the scenario's sensors (angles, pressures,
    concentrations), float32. Rewards: the scenario's reward (the front-rear pressure
    difference for the skills), float32.

    Never reset: a swimmer swims on forever; the scenario's `segment` (if any) ends a
    segment every so many steps with `truncations` all True and `terminations` always
    False, and the next step continues where the last one ended (bootstrap from the
    returned observation). `reset()` puts every swimmer back at the scenario's start.
    A swimmer whose solve fails (it reached a wall, a non-number arose) is frozen: its
    index and reason are in `infos["failures"]`, `infos["frozen"]` marks it from then on,
    it observes zeros and earns 0; the others go on.

    `infos` holds per-swimmer arrays: `centroid` (B, 2), `centroid_velocity` (B, 2),
    `heading`, `rotation_rate`, `pressure_difference`, `distance_to_target` (NaN without a
    target), `null` (the step was refused: a bound or link crossing), `contact`, `frozen`.
    """

    def __init__(self, scenario: str, num_envs: int, backend: str = "cpu", threads: int = 1, seed: int = 0):
        self._core = LowLevelEnv(str(scenario), int(num_envs), backend, int(threads), int(seed))
        self._seed = int(seed)
        self.num_envs = self._core.num_envs
        self.single_observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self._core.observation_len,), dtype=np.float32
        )
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(self._core.action_len,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = _autoreset_metadata()
        self.backend = self._core.backend

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        return self._finish(*self._core.step(a))

    def observe(self) -> np.ndarray:
        """The observations now, without stepping."""
        return self._core.observe()


class HighLevelVecEnv(_Base):
    """The upper level of a chemotaxis scenario: per swimmer and step a choice 0 / 1 / 2 =
    turn its current primitive right / keep it / turn it left, each step running the
    primitives (the shipped ones, or the `primitives` policy folders) for the paper's
    interval of low-level steps. Never reset, as `VecEnv`; `infos` holds `centroid`,
    `distance_to_target`, `current` (each swimmer's primitive) and `failures`."""

    def __init__(
        self,
        scenario: str,
        num_envs: int,
        primitives: Optional[Sequence[str]] = None,
        backend: str = "cpu",
        threads: int = 1,
        seed: int = 0,
    ):
        prims = None if primitives is None else [str(p) for p in primitives]
        self._core = HighLevelEnvCore(str(scenario), int(num_envs), prims, backend, int(threads), int(seed))
        self._seed = int(seed)
        self.num_envs = self._core.num_envs
        self.single_observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self._core.observation_len,), dtype=np.float32
        )
        self.single_action_space = gym.spaces.Discrete(self._core.choices)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = _autoreset_metadata()

    def step(self, actions):
        a = [int(x) for x in np.asarray(actions).reshape(-1)]
        return self._finish(*self._core.step(a))

    def snapshot(self) -> str:
        raise NotImplementedError("the upper level's snapshot: use chemoswim train's checkpoints")

    def restore(self, snapshot: str) -> None:
        raise NotImplementedError("the upper level's restore: use chemoswim train's checkpoints")
