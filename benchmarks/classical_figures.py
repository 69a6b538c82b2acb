"""Formation errors of the classical controller: the issue's 4-fish case and more, over seeds.

    python benchmarks/classical_figures.py [--seeds 10]

Prints a markdown table (median and worst over seeds) for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

from agents import ClassicalController
from simhub import ModelConfig, TaskConfig, run_episode

CASES = [
    ("4 fish, R_C = 80, 1500 steps (issue target)", 4, 1500, 80.0, {}),
    ("3 fish, R_C ~ U(60, 90), 300 steps (paper episode)", 3, 300, None, {}),
    ("3 fish, R_C = 70, right_30_60, 1500 steps", 3, 1500, 70.0, {"slots": "right_30_60"}),
    ("10 fish, R_C = 80, 1500 steps", 10, 1500, 80.0, {}),
    ("4 fish, R_C = 80, 1500 steps, cpg dynamics", 4, 1500, 80.0, {"model": ModelConfig(dynamics="cpg")}),
    ("4 fish, R_C = 80, 1500 steps, clockwise", 4, 1500, 80.0, {"task": TaskConfig(direction="cw")}),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    controller = ClassicalController()
    print(f"seeds 0..{args.seeds - 1}; median [worst] over seeds; rms in cm\n")
    print("| case | window | err_t_rms | err_f_rms | err_t (cm^2) | err_f (cm^2) | collisions (total) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, n_fish, steps, radius, options in tqdm(CASES, desc="cases"):
        rows = [
            run_episode(controller, n_fish, steps, seed=s, radius_cm=radius, **options).rows()
            for s in range(args.seeds)
        ]
        for w, window in enumerate(("full", "steady")):
            col = {
                k: np.array([r[w][k] for r in rows]) for k in ("err_t_rms", "err_f_rms", "err_t", "err_f", "collisions")
            }
            print(
                f"| {label} | {window} | {np.median(col['err_t_rms']):.2f} [{col['err_t_rms'].max():.2f}] "
                f"| {np.median(col['err_f_rms']):.2f} [{col['err_f_rms'].max():.2f}] "
                f"| {np.median(col['err_t']):.2f} | {np.median(col['err_f']):.2f} | {int(col['collisions'].sum())} |"
            )


if __name__ == "__main__":
    main()
