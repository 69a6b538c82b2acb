"""Time of one greedy action from a numpy policy file, per fish, against the classical controller in the same run.

    python benchmarks/bench_policy.py [POLICY ...]   (default: the shipped default policy)

One call of `act` on an (N, 11) observation, as a fish process makes each step (N = 1: one
fish's own observation; N = 3 and 10 for a whole group in one call). Medians of 2000 calls.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402

import numpy as np  # noqa: E402

from agents import load_policy  # noqa: E402
from simhub import Pool  # noqa: E402


def per_call_us(policy, obs: np.ndarray, calls: int = 2000) -> float:
    """Median microseconds of one `act` call over `calls` calls."""
    times = np.empty(calls)
    for k in range(calls):
        start = time.perf_counter()
        policy.act(obs)
        times[k] = time.perf_counter() - start
    return float(np.median(times) * 1e6)


def main() -> None:
    names = sys.argv[1:] or ["default"]
    print(f"{date.today()}, {os.cpu_count()} cores, numpy {np.__version__}; median of 2000 calls\n")
    print("| policy | fish per call | us per call | us per fish |")
    print("|---|---:|---:|---:|")
    for name in [*names, "classical"]:
        policy = load_policy(name)
        for n_fish in (3, 10):
            obs = Pool(n_fish, seed=0).reset()[0]
            for n in (1, n_fish) if n_fish == 3 else (n_fish,):
                us = per_call_us(policy, obs[:n] if n == 1 else obs)
                print(f"| {name} | {n} | {us:.1f} | {us / n:.1f} |")


if __name__ == "__main__":
    main()
