"""The learning curves of the burn PPO (`chemoswim train --config
configs/skills/chain-forward.toml`) and of Stable-Baselines3's PPO (train_sb3.py) on the same
scenario, against wall-clock seconds, in one figure:

    python examples/python/compare_with_burn.py runs/chain-forward runs/sb3-chain-forward out.png
"""

import csv
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main():
    burn_run, sb3_run, out = sys.argv[1:4]
    burn = [json.loads(line) for line in open(f"{burn_run}/metrics.jsonl") if line.strip()]
    sb3 = list(csv.DictReader(open(f"{sb3_run}/progress.csv")))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    # Both record the seconds since the run started.
    burn_t = [float(x["seconds"]) for x in burn]
    curves = [
        ("burn PPO (chemoswim train)", burn_t, [x["mean_reward"] for x in burn], [x["centroid_speed"] for x in burn]),
        (
            "Stable-Baselines3 PPO (Python)",
            [float(x["seconds"]) for x in sb3],
            [float(x["mean_reward"]) for x in sb3],
            [float(x["centroid_speed"]) for x in sb3],
        ),
    ]
    for label, xs, rewards, speeds in curves:
        ax[0].plot(xs, rewards, label=label)
        ax[1].plot(xs, speeds, label=label)
    ax[0].set(xlabel="wall-clock seconds (2 cores)", ylabel="mean reward per step")
    ax[1].set(xlabel="wall-clock seconds (2 cores)", ylabel="net centroid speed / (Omega_hat L)")
    ax[0].legend()
    fig.suptitle("N = 9 chain, forward skill: 300 iterations of 1024 steps each")
    fig.tight_layout()
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    main()
