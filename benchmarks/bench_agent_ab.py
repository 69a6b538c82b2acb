"""Agents of two codes side by side in one lockstep run: each agent's CPU over the same window, A against B.

    python benchmarks/bench_agent_ab.py --b-tree DIR            # this checkout's agents against DIR's (even / odd ids)
    python benchmarks/bench_agent_ab.py --b-env ZENOH_RUNTIME='(rx: (worker_threads: 1))'   # one setting apart
    python benchmarks/bench_agent_ab.py --b-tree DIR --runs 3 --fish 10 --window-s 20

On these noisy 2-core hosts two launches minutes apart differ by more than most changes to an agent
(docs/benchmarks.md, *The Zenoh runtime*). Here both kinds of agent answer the same observations of the
same steps, under the same load, at once: fish 0, 2, 4, ... run code A (this checkout, or `--a-tree`), fish
1, 3, 5, ... code B. A router and a hub (this checkout's) step the pool in lockstep; after a settling time
every agent's CPU (all its threads, /proc/PID/task/*/schedstat) is read at the start and end of a window,
in which every agent answers every step. The figure is B's median agent CPU over A's, per run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

from bench_floor import cpu_ns, free_endpoint

ROOT = Path(__file__).resolve().parents[1]


def one_run(fish: int, a_tree: Path, b_tree: Path, b_env: dict[str, str], settle_s: float, window_s: float) -> dict:
    """One lockstep run of `fish` agents, even ids from a_tree, odd from b_tree (with b_env): CPU s of each in the
    window."""
    endpoint = free_endpoint()

    def start(tree: Path, *args: str, extra: dict | None = None) -> subprocess.Popen:
        env = {**os.environ, "PYTHONPATH": str(tree), **(extra or {})}
        return subprocess.Popen([sys.executable, "-m", "shoal", *args], cwd=tree, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip

    router = start(ROOT, "router", "--listen", endpoint)
    procs = [router]
    try:
        time.sleep(1.5)
        agents = {
            i: start(b_tree if i % 2 else a_tree, "agent", "--id", str(i), "--connect", endpoint,
                     extra=b_env if i % 2 else None)
            for i in range(fish)
        }  # fmt: skip
        procs += agents.values()
        hub = start(ROOT, "hub", "--connect", endpoint, "--min-fish", str(fish), "--duration",
                    str(settle_s + window_s + 30.0))  # fmt: skip
        procs.append(hub)
        time.sleep(3.0 + settle_s)  # start-up, then steps before the window
        before = {i: cpu_ns(p.pid) for i, p in agents.items()}
        time.sleep(window_s)
        after = {i: cpu_ns(p.pid) for i, p in agents.items()}
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(20)
    cpu_s = {i: (after[i] - before[i]) / 1e9 for i in after}
    a = sorted(v for i, v in cpu_s.items() if i % 2 == 0)
    b = sorted(v for i, v in cpu_s.items() if i % 2 == 1)
    return {"a_cpu_s": a, "b_cpu_s": b, "b_over_a": statistics.median(b) / statistics.median(a)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--a-tree", default=str(ROOT), help="code tree of the even fish (default: this checkout)")
    parser.add_argument("--b-tree", default=str(ROOT), help="code tree of the odd fish (default: this checkout)")
    parser.add_argument("--b-env", nargs="*", default=[], metavar="KEY=VALUE", help="environment of the odd fish")
    parser.add_argument("--fish", type=int, default=10)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--settle-s", type=float, default=4.0)
    parser.add_argument("--window-s", type=float, default=20.0)
    parser.add_argument("--out", help="JSON of every run")
    args = parser.parse_args()
    if args.fish < 2:
        parser.error(f"--fish must be at least 2 (one agent of each code), got {args.fish}")
    b_env = {}
    for item in args.b_env:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--b-env takes KEY=VALUE, got {item!r}")
        b_env[key] = value
    runs = []
    for k in range(args.runs):
        run = one_run(args.fish, Path(args.a_tree), Path(args.b_tree), b_env, args.settle_s, args.window_s)
        runs.append(run)
        a_s, b_s = ", ".join(f"{v:.2f}" for v in run["a_cpu_s"]), ", ".join(f"{v:.2f}" for v in run["b_cpu_s"])
        print(f"run {k + 1}: B / A agent CPU {run['b_over_a']:.3f} (CPU s, A: {a_s}; B: {b_s})", flush=True)
    ratios = [r["b_over_a"] for r in runs]
    print(f"B / A: median {statistics.median(ratios):.3f}, runs {', '.join(f'{r:.3f}' for r in ratios)}")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "date": date.today().isoformat(), "command": " ".join(sys.argv), "fish": args.fish, "a_tree": args.a_tree,
            "b_tree": args.b_tree, "b_env": b_env, "window_s": args.window_s, "runs": runs,
            "b_over_a_median": statistics.median(ratios),
        }, indent=1) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
