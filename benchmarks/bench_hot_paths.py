"""The hot paths of issue 15: one agent's decode, act and encode per observation, and the hub's B = 1 step.

    python benchmarks/bench_hot_paths.py [--calls 3000] [--steps 2000] [--repeats 5] [--sweep-mb 256]
    python benchmarks/bench_hot_paths.py --against DIR [DIR ...] [--rounds 3]   (before/after, alternated)

Medians of many repetitions, in microseconds. The agent's part replays observations of a real
B = 1 run (the shipped default policy, fish 0 of 3) through `FishObservation.decode`,
`FishController.on_observation` (its act) and `FishAction.encode`; the hub's part times
`Pool.step` at B = 1 for N = 3 and 10, Table I dynamics and the CPG lags, as `SwarmSim` calls it.
`--against DIR ...` runs the same measurements on the code trees at DIR (e.g. `git archive` of an
older commit unpacked there) and on this one, in alternating subprocesses, and prints them side by side.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from agents import load_policy  # noqa: E402
from agents.controller import FishController  # noqa: E402
from simhub import ModelConfig, Pool  # noqa: E402
from simhub.observation import OBS_LAYOUT_VERSION  # noqa: E402
from simhub.wire.messages import FishObservation  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEP_CASES = [(3, "table"), (3, "cpg"), (10, "table"), (10, "cpg")]


def agent_split_us(policy_name: str, calls: int, sweep_mb: int = 0) -> dict[str, float]:
    """Median us of decode, act (the controller's whole on_observation) and encode, per observation; with
    `sweep_mb`, each observation after a sweep through that many MB (cold caches, as for one agent of 100 on two
    cores, where a sweep of 256 MB reproduces the per-part costs measured inside such a run), timed in the
    thread's CPU time."""
    policy = load_policy(policy_name)
    pool = Pool(3, seed=0)
    pool.reset()
    payloads = []
    for step in range(calls):
        payloads.append(FishObservation(0, step, 0.0, OBS_LAYOUT_VERSION, pool.obs[0, 0].tolist(), [1, 2]).encode())
        pool.step(policy.act(pool.obs[0], fish_ids=[0, 1, 2])[None, :])
    controller = FishController(0, policy)
    times = np.empty((calls, 3))
    clock = time.thread_time if sweep_mb else time.perf_counter  # cold: CPU time, not the waits between
    sweep = np.ones(sweep_mb * 2**20 // 8) if sweep_mb else None
    for k, payload in enumerate(payloads):
        if sweep is not None:
            sweep += 1.0
        t0 = clock()
        msg = FishObservation.decode(payload)
        t1 = clock()
        action = controller.on_observation(msg)
        t2 = clock()
        action.encode()
        times[k] = t1 - t0, t2 - t1, clock() - t2
    decode, act, encode = np.median(times, axis=0) * 1e6
    return {"decode": float(decode), "act": float(act), "encode": float(encode)}


def policy_act_us(policy_name: str, calls: int) -> float:
    """Median us of `policy.act` alone on one fish's (1, 11) observation, as the controller calls it."""
    policy = load_policy(policy_name)
    obs = Pool(3, seed=0).reset()[0, :1].copy()
    times = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        policy.act(obs, fish_ids=[0])
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def pool_step_us(n_fish: int, dynamics: str, steps: int, repeats: int) -> float:
    """Median us of one `Pool.step` at B = 1 (the median over `repeats` runs of each run's median)."""
    pool = Pool(n_fish, n_envs=1, seed=0, model=ModelConfig(dynamics=dynamics))
    actions = np.random.default_rng(0).integers(0, 15, (steps, 1, n_fish))
    medians = []
    for _ in range(repeats):
        pool.reset()
        times = np.empty(steps)
        for k in range(steps):
            t0 = time.perf_counter()
            pool.step(actions[k])
            times[k] = time.perf_counter() - t0
        medians.append(np.median(times))
    return float(np.median(medians) * 1e6)


def measure(args: argparse.Namespace) -> dict:
    """Every figure of one run."""
    figures = agent_split_us(args.policy, args.calls)
    figures["decode + act + encode"] = sum(figures.values())
    if args.sweep_mb:
        cold = agent_split_us(args.policy, min(args.calls, 300), args.sweep_mb)
        figures.update({f"{key}, cold": value for key, value in cold.items()})
        figures["decode + act + encode, cold"] = sum(cold.values())
    figures["policy.act"] = policy_act_us(args.policy, args.calls)
    for n_fish, dynamics in STEP_CASES:
        figures[f"step N={n_fish} {dynamics}"] = pool_step_us(n_fish, dynamics, args.steps, args.repeats)
    return figures


def against(args: argparse.Namespace) -> None:
    """Run `measure` on the trees of args.against and on this one, alternately, and print the medians of each."""
    child = [sys.executable, __file__, "--json", "--calls", str(args.calls), "--steps", str(args.steps),
             "--repeats", str(args.repeats), "--policy", args.policy, "--sweep-mb", str(args.sweep_mb)]  # fmt: skip
    trees = [*args.against, str(ROOT)]
    runs: dict[str, list[dict]] = {tree: [] for tree in trees}
    for _ in range(args.rounds):
        for tree in trees:
            env = {**os.environ, "PYTHONPATH": tree}
            out = subprocess.run(child, env=env, cwd=tree, capture_output=True, text=True, check=True).stdout
            runs[tree].append(json.loads(out))
    print(f"median of {args.rounds} alternated runs of each tree; the last column is {ROOT}\n")
    print("| us | " + " | ".join(trees) + " | speed-up, first to last |")
    print("|---|" + "---:|" * (len(trees) + 1))
    for key in runs[str(ROOT)][0]:
        medians = [float(np.median([r[key] for r in runs[tree]])) for tree in trees]
        print(f"| {key} | " + " | ".join(f"{m:.1f}" for m in medians) + f" | {medians[0] / medians[-1]:.1f}x |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--policy", default="default")
    parser.add_argument("--sweep-mb", type=int, default=256, help="cold figures: MB swept between calls (0: none)")
    parser.add_argument("--against", nargs="+", help="code trees to measure too, alternating with this one")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print the figures of one run as JSON")
    args = parser.parse_args()
    if args.against:
        print(f"{date.today()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}")
        against(args)
        return
    figures = measure(args)
    if args.json:
        print(json.dumps(figures))
        return
    print(f"{date.today()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}\n")
    print(f"agent ({args.policy}, fish 0 of 3) and Pool.step at B = 1, median us")
    print("| us | median |")
    print("|---|---:|")
    for key, value in figures.items():
        print(f"| {key} | {value:.1f} |")


if __name__ == "__main__":
    main()
