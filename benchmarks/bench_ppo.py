"""Train the PPO reference (Stable-Baselines3, one shared policy, through agents.learn.vec_env) and time it.

    python benchmarks/bench_ppo.py --seeds 0 1 2 --out runs/ppo [--noise-direction along_heading]

Each seed is trained into OUT/seedS/ppo.zip (a finished seed is not trained again); the wall time and
agent-steps per second go to OUT/ppo.json. Evaluate the models with benchmarks/bench_learning.py --ppo,
or as Table II's PPO row with `shoal reproduce --ppo-seeds 3`. Needs the sb3 extra.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

from tqdm import tqdm  # noqa: E402

from agents.learn.ppo import PPOSettings, train_ppo  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", default="runs/ppo")
    parser.add_argument("--noise-direction", default="uniform")
    parser.add_argument("--agent-steps", type=int, default=PPOSettings.agent_steps)
    args = parser.parse_args()
    runs = []
    for seed in tqdm(args.seeds, desc="ppo", unit="seed"):
        settings = PPOSettings(seed=seed, agent_steps=args.agent_steps, motion_noise_direction=args.noise_direction)
        done = train_ppo(settings, Path(args.out) / f"seed{seed}")
        if done["wall_s"]:
            done["agent_steps_per_s"] = settings.agent_steps / done["wall_s"]
        runs.append(done)
        print(json.dumps(done))
    Path(args.out, "ppo.json").write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
