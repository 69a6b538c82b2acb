"""Agent-steps per second of the batched core, on one core, against a loop of single pools.

    python benchmarks/bench_core.py [--repeats 7] [--steps 100]

Prints a markdown table for docs/benchmarks.md. One agent-step = one fish advanced by one
1/25 s step, including its noisy observation and reward. The baseline, measured in the same
run, steps B single-environment pools one after another in a Python loop.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from simhub import Pool  # noqa: E402


def batched_rate(n_envs: int, n_fish: int, steps: int, repeats: int) -> float:
    """Median agent-steps/s of one Pool with `n_envs` environments."""
    pool = Pool(n_fish, n_envs=n_envs, seed=0)
    pool.reset()
    actions = np.random.default_rng(0).integers(0, 15, (steps, n_envs, n_fish))
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(steps):
            pool.step(actions[k])
        rates.append(n_envs * n_fish * steps / (time.perf_counter() - start))
    return float(np.median(rates))


def looped_rate(n_envs: int, n_fish: int, steps: int, repeats: int) -> float:
    """Median agent-steps/s of `n_envs` single pools stepped in a Python loop (the baseline)."""
    pools = [Pool(n_fish, n_envs=1, seed=b) for b in range(n_envs)]
    for p in pools:
        p.reset()
    actions = np.random.default_rng(0).integers(0, 15, (steps, n_envs, 1, n_fish))
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(steps):
            for b, p in enumerate(pools):
                p.step(actions[k, b])
        rates.append(n_envs * n_fish * steps / (time.perf_counter() - start))
    return float(np.median(rates))


def cpu_name() -> str:
    """The processor's model name, from /proc/cpuinfo where there is one."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cases = [(b, n) for n in (3, 10) for b in (1, 64, 1024)]
    rows = []
    for n_envs, n_fish in tqdm(cases, desc="bench"):
        batched = batched_rate(n_envs, n_fish, args.steps, args.repeats)
        loop_steps = max(3, args.steps // n_envs)
        looped = looped_rate(n_envs, n_fish, loop_steps, 3) if n_envs > 1 else batched
        rows.append((n_envs, n_fish, batched, looped))
    print(
        f"{date.today()}, {cpu_name()}, {os.cpu_count()} cores (pinned to one), Python {platform.python_version()}, "
        f"numpy {np.__version__}; median of {args.repeats} x {args.steps} steps\n"
    )
    print("| B | N | batched agent-steps/s | loop of B single pools | speed-up |")
    print("|---:|---:|---:|---:|---:|")
    for n_envs, n_fish, batched, looped in rows:
        print(f"| {n_envs} | {n_fish} | {batched:,.0f} | {looped:,.0f} | {batched / looped:.1f}x |")


if __name__ == "__main__":
    main()
