"""How much of the formation error is the paper's noise: controllers with each noise term on or off.

    python benchmarks/noise_floor.py [--episodes 5] [POLICY ...]   (default: classical and default)

4 fish on R_C = 80, 1500 steps, the evaluation protocol of docs/learning.md; steady window.
Prints a markdown table for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from tqdm import tqdm

from agents import load_policy
from agents.evaluate import evaluate
from simhub import ModelConfig

NOISE = {
    "none": {
        "obs_noise_mean_cm": 0.0,
        "obs_noise_std_cm": 0.0,
        "motion_noise_mean_cm": 0.0,
        "motion_noise_std_cm": 0.0,
        "motion_heading_noise_std_rad": 0.0,
    },
    "e_M only": {"obs_noise_mean_cm": 0.0, "obs_noise_std_cm": 0.0},
    "e_O only": {"motion_noise_mean_cm": 0.0, "motion_noise_std_cm": 0.0, "motion_heading_noise_std_rad": 0.0},
    "both (the paper)": {},
    "both, e_M along the heading": {"motion_noise_direction": "along_heading"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("policies", nargs="*", default=["classical", "default"])
    args = parser.parse_args()
    print(f"4 fish, R_C = 80 cm, 1500 steps, {args.episodes} episodes, steady window; mean +- std over episodes\n")
    print("| policy | noise | err_t (cm^2) | err_f (cm^2) | err_t_rms (cm) | err_f_rms (cm) |")
    print("|---|---|---:|---:|---:|---:|")
    for name in args.policies:
        for label, changes in tqdm(NOISE.items(), desc=name, leave=False):
            model = replace(ModelConfig(), **changes)
            row = evaluate(load_policy(name), name, [4], 80.0, args.episodes, 0, 1500, model=model)[1]
            print(
                f"| {name} | {label} | {row['err_t']:.2f} +- {row['err_t_std']:.2f} | {row['err_f']:.2f} +- "
                f"{row['err_f_std']:.2f} | {row['err_t_rms']:.2f} | {row['err_f_rms']:.2f} |"
            )


if __name__ == "__main__":
    main()
