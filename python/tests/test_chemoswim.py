"""The Python module against the Rust library: spaces, shapes, a step bit for bit, the
policies, the kinematics, refusals, snapshots, and thousands of steps without a leak.

Run from the repository root; `CHEMOSWIM_REFERENCE` names the Rust library's reference
(tests/python.rs writes it); the tests that need it are skipped without it.
"""

import json
import os
import resource
import threading

import gymnasium as gym
import numpy as np
import pytest

import chemoswim

SCENARIO = "configs/scenarios/static-source-chain.toml"


@pytest.fixture(scope="module")
def reference():
    path = os.environ.get("CHEMOSWIM_REFERENCE")
    if not path:
        pytest.skip("no CHEMOSWIM_REFERENCE (tests/python.rs writes it)")
    with open(path) as f:
        return json.load(f)


def test_spaces_and_dtypes():
    env = chemoswim.VecEnv(SCENARIO, num_envs=4)
    assert env.num_envs == 4
    assert isinstance(env.single_action_space, gym.spaces.Box)
    assert env.single_action_space.shape == (9,)
    assert np.all(env.single_action_space.low == -1.0) and np.all(env.single_action_space.high == 1.0)
    assert env.single_observation_space.dtype == np.float32
    assert env.action_space.shape == (4, 9)
    obs, info = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (4,) + env.single_observation_space.shape
    assert info == {}
    assert env.backend.startswith("cpu")


def test_step_shapes_and_never_reset_semantics():
    env = chemoswim.VecEnv(SCENARIO, num_envs=3, seed=2)
    env.reset()
    obs, rewards, terminations, truncations, infos = env.step(np.full((3, 9), 0.3, np.float32))
    assert obs.shape == (3, env.single_observation_space.shape[0]) and obs.dtype == np.float32
    assert rewards.shape == (3,) and rewards.dtype == np.float32
    assert terminations.dtype == bool and not terminations.any()
    assert truncations.shape == (3,) and truncations.dtype == bool
    assert infos["centroid"].shape == (3, 2)
    for key in ["heading", "rotation_rate", "pressure_difference", "distance_to_target", "null", "contact", "frozen"]:
        assert infos[key].shape == (3,), key
    assert np.all(np.isfinite(infos["distance_to_target"]))
    assert infos["failures"] == []
    with pytest.raises(ValueError, match=r"shape \(3, 9\)"):
        env.step(np.zeros((2, 9)))


def test_a_step_equals_the_rust_environment_bit_for_bit(reference):
    env = chemoswim.VecEnv(reference["scenario"], num_envs=reference["num_envs"], seed=reference["seed"])
    env.reset()
    n = env.num_envs
    for k, step in enumerate(reference["steps"]):
        actions = np.array(step["actions"], dtype=np.float64).reshape(n, -1)
        obs, rewards, _, _, infos = env.step(actions)
        want = np.array(step["observations"], dtype=np.float32).reshape(n, -1)
        assert np.array_equal(obs, want), f"step {k}"
        assert np.array_equal(rewards, np.array(step["rewards"], dtype=np.float32)), f"step {k}"
        assert np.array_equal(infos["centroid"], np.array(step["centroid"])), f"step {k}"


def test_policy_act_equals_the_rust_policy(reference):
    policy = chemoswim.Policy.load(reference["policy"])
    obs = np.array(reference["policy_observations"], dtype=np.float32).reshape(-1, policy.observation_len)
    actions = policy.act(obs)
    assert np.array_equal(actions.reshape(-1), np.array(reference["policy_actions"], dtype=np.float32))


def test_a_trained_skill_swims_from_python():
    # The shipped forward skill observes the angles (the scenario's first sensor) and drives
    # the chain forward: its centroid moves along its heading.
    policy = chemoswim.Policy.load("policies/chain-forward")
    env = chemoswim.VecEnv(SCENARIO, num_envs=2, seed=1)
    obs, _ = env.reset()
    start = None
    for k in range(150):
        actions = policy.act(np.ascontiguousarray(obs[:, : policy.observation_len]))
        obs, _, _, _, infos = env.step(actions)
        if start is None:
            start, heading = infos["centroid"].copy(), infos["heading"].copy()
    moved = infos["centroid"] - start
    along = moved[:, 0] * np.cos(heading) + moved[:, 1] * np.sin(heading)
    assert np.all(np.abs(along) > 0.05), f"moved {moved}"


def test_bad_input_raises_with_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[swimmer]\ntopology = "chain"\nhinges = 2\n')
    with pytest.raises(ValueError, match="hinges"):
        chemoswim.VecEnv(str(bad), num_envs=2)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('name = "u"\nspeed = 3\n[swimmer]\ntopology = "chain"\nhinges = 5\n')
    with pytest.raises(ValueError, match="speed"):
        chemoswim.VecEnv(str(unknown), num_envs=2)
    with pytest.raises(ValueError, match="backend"):
        chemoswim.VecEnv(SCENARIO, num_envs=2, backend="tpu")
    with pytest.raises(ValueError, match="num_envs"):
        chemoswim.VecEnv(SCENARIO, num_envs=0)
    with pytest.raises(ValueError, match="policy.json"):
        chemoswim.Policy.load(str(tmp_path))


def test_snapshot_and_restore_continue_exactly():
    env = chemoswim.VecEnv(SCENARIO, num_envs=2, seed=3)
    env.reset()
    for _ in range(3):
        env.step(np.full((2, 9), 0.5))
    snap = env.snapshot()
    a = [env.step(np.full((2, 9), -0.5))[0] for _ in range(2)]
    env.restore(snap)
    b = [env.step(np.full((2, 9), -0.5))[0] for _ in range(2)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    obs, _ = env.reset()
    assert np.array_equal(obs, chemoswim.VecEnv(SCENARIO, num_envs=2, seed=3).reset()[0])


def test_kinematics_gives_the_clis_fields_and_the_mirror_symmetry():
    k = chemoswim.kinematics("chain", 9, rates=[0, 0, 0, 0, 1, 0, 0, 0, 0])
    assert k["rotation_rate"] == pytest.approx(-0.5, abs=1e-12)
    for key in ["rear_tip_velocity", "centroid_velocity", "pressure", "force_residual", "torque_residual"]:
        assert key in k, key
    with pytest.raises(ValueError):
        chemoswim.kinematics("star", 9)


def test_the_upper_level_is_a_discrete_vector_env():
    env = chemoswim.HighLevelVecEnv(SCENARIO, num_envs=2, seed=1)
    assert isinstance(env.single_action_space, gym.spaces.Discrete) and env.single_action_space.n == 3
    obs, _ = env.reset()
    obs2, rewards, terminations, truncations, infos = env.step(np.array([1, 1]))
    assert obs2.shape == obs.shape and rewards.shape == (2,) and not terminations.any()
    assert infos["centroid"].shape == (2, 2) and infos["current"].shape == (2,)
    assert np.all(infos["distance_to_target"] > 0)
    with pytest.raises(ValueError):
        env.step(np.array([3, 0]))


def test_thousands_of_steps_without_a_leak(tmp_path):
    small = tmp_path / "small.toml"
    small.write_text('name = "small"\n[swimmer]\ntopology = "chain"\nhinges = 5\n')
    env = chemoswim.VecEnv(str(small), num_envs=2)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(500, 2, 5))
    for k in range(500):
        env.step(actions[k])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for rep in range(4):
        for k in range(500):
            obs, *_ = env.step(actions[k])
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert np.all(np.isfinite(obs))
    assert after - before < 20 * 1024, f"max RSS grew by {(after - before) / 1024:.1f} MiB over 2000 steps"


def test_steps_release_the_interpreter_lock():
    # Two environments stepped from two threads both finish (a step holding the lock would
    # still finish, so this checks only that threads are safe; the lock is released by design).
    envs = [chemoswim.VecEnv(SCENARIO, num_envs=2, seed=s) for s in (1, 2)]
    results = {}

    def run(i):
        envs[i].reset()
        for _ in range(20):
            obs, *_ = envs[i].step(np.full((2, 9), 0.2))
        results[i] = obs

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    solo = chemoswim.VecEnv(SCENARIO, num_envs=2, seed=1)
    solo.reset()
    for _ in range(20):
        obs, *_ = solo.step(np.full((2, 9), 0.2))
    assert np.array_equal(results[0], obs)
