"""The on-board filter lever for every algorithm: train with smoothed observations, compare with the raw ones.

    python benchmarks/filter_lever.py --reproduce runs/reproduce --out runs/filter [--smoothing 0.3] [--seed 0]

Trains each algorithm for 1500 episodes with `obs_smoothing`, evaluates it exactly as
`shoal reproduce` does, and prints a markdown table beside the same seed's raw-observation run
from the reproduce folder.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from agents.learn.reproduce import ALGORITHM_ORDER, ReproduceSettings


def run(algo: str, seed: int, smoothing: float, out: Path) -> dict:
    """Train one algorithm with the filter and evaluate it as reproduce does."""
    from agents import load_policy
    from agents.evaluate import evaluate
    from agents.learn.settings import TrainSettings
    from agents.learn.train import train

    s = ReproduceSettings()
    result = train(TrainSettings(algo=algo, seed=seed, obs_smoothing=smoothing, ensemble=1), out / algo, progress=False)
    rows = evaluate(
        load_policy(result.policy_path), algo, [4, 10], s.radius_cm, s.eval_episodes, s.eval_seed, s.eval_steps
    )
    return {"algo": algo, "rows": rows, "train_wall_s": result.wall_s}


def steady(rows: list[dict], n_fish: int) -> dict:
    """The steady-window row for `n_fish`."""
    return next(r for r in rows if r["fish"] == n_fish and r["window"] == "steady")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reproduce", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--smoothing", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        futures = [pool.submit(run, a, args.seed, args.smoothing, args.out) for a in ALGORITHM_ORDER]
        results = [f.result() for f in futures]
    (args.out / "filter_lever.json").write_text(json.dumps(results, indent=1))
    print(f"seed {args.seed}, 1500 episodes, steady window, err_t / err_f in cm^2 (mean over 10 episodes)\n")
    print("| algorithm | raw 4 fish | smoothed 4 fish | raw 10 fish | smoothed 10 fish |")
    print("|---|---:|---:|---:|---:|")
    for result in results:
        raw = json.loads((args.reproduce / result["algo"] / f"seed{args.seed}" / "eval.json").read_text())["rows"]
        cells = []
        for n in (4, 10):
            for rows in (raw, result["rows"]):
                r = steady(rows, n)
                cells.append(f"{r['err_t']:.1f} / {r['err_f']:.1f}")
        print(f"| {result['algo']} | " + " | ".join([cells[0], cells[1], cells[2], cells[3]]) + " |")


if __name__ == "__main__":
    main()
