"""What a step costs through Python: `chemoswim.VecEnv.step` (the gymnasium wrapper, NumPy in
and out, the info dict) against the same steps in Rust alone, on the chain's forward-skill
scenario: two identical environments stepped in turn, five repeats of 200 paired steps,
medians:

    python examples/python/bench_step.py [--batch 16] [--threads 1]
"""

import argparse
import statistics
import time

import numpy as np

import chemoswim


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    scenario = "configs/scenarios/skill-chain-forward.toml"
    # Two identical environments (same scenario, seed and actions: the same states, the same
    # work), stepped in turn: one through Python, one in Rust alone. Paired steps cancel the
    # machine's drift, which is larger than the difference sought.
    through_python = chemoswim.VecEnv(scenario, num_envs=a.batch, threads=a.threads, seed=1)
    rust_alone = chemoswim.VecEnv(scenario, num_envs=a.batch, threads=a.threads, seed=1)
    rng = np.random.default_rng(0)
    # Small random strokes: mostly admissible, as a policy's early actions.
    n = through_python.single_action_space.shape[0]
    python, rust = [], []
    for _ in range(a.repeats):
        through_python.reset()
        rust_alone.reset()
        tp = tr = 0.0
        for _ in range(a.steps):
            actions = rng.uniform(-0.3, 0.3, size=(a.batch, n))
            t0 = time.perf_counter()
            through_python.step(actions)
            tp += time.perf_counter() - t0
            tr += rust_alone._core.time_rust_steps(actions, 1)
        python.append(tp / a.steps)
        rust.append(tr / a.steps)
    py_ms, rs_ms = statistics.median(python) * 1e3, statistics.median(rust) * 1e3
    print(f"B = {a.batch}, {a.threads} thread(s), {a.steps} paired steps x {a.repeats} repeats (medians)")
    print(f"  Rust VecEnv::step        {rs_ms:8.3f} ms per step")
    print(f"  Python VecEnv.step       {py_ms:8.3f} ms per step")
    print(f"  overhead                 {100 * (py_ms - rs_ms) / rs_ms:8.2f} %")


if __name__ == "__main__":
    main()
