"""The learned policies against the classical controller and the PPO reference, on the evaluation protocol.

    python benchmarks/bench_learning.py --policy agents/policies/default.npz --ppo runs/ppo/seed0/ppo.zip ...
        [--episodes 50] [--seed 50000] [--out docs/runtime/learning.json]

Every policy runs the same episodes: the six cases of `agents.evaluate.PROTOCOL_CASES` (4 and 10 fish
on R_C = 80, the paper's three triangles on R_C = 70, 30 fish on R_C = 90), 1500 steps each, seeds
from --seed on (report seeds: never used to choose a checkpoint or a setting). Prints a markdown table
(steady window: mean, median and worst episode of err_t and err_f, lost-fish episodes, near-collisions)
and writes the rows as JSON.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from agents import load_policy  # noqa: E402
from agents.evaluate import PROTOCOL_CASES, evaluate_protocol  # noqa: E402
from simhub import ModelConfig  # noqa: E402


def policies(args) -> dict:
    """label -> policy: classical, every --policy file, every --ppo model."""
    out = {"classical": load_policy("classical")}
    for path in args.policy or []:
        run = Path(path).parent  # a training's folder, e.g. runs/table2-recipe/c2vdn/seed0 -> c2vdn-seed0
        out[f"{run.parent.name}-{run.name}" if Path(path).name == "policy.npz" else Path(path).stem] = load_policy(path)
    for k, path in enumerate(args.ppo or []):
        from agents.learn.ppo import PPOPolicy

        out[f"ppo-{k}"] = PPOPolicy(path, f"ppo-{k}")
    return out


def table(results: dict) -> str:
    """Markdown: one row per case and policy."""
    lines = [
        "| case | policy | err_t mean / median / worst | err_f mean / median / worst | lost (err_t / any fish) "
        "| near-collisions |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for case, *_ in PROTOCOL_CASES:
        for label, rows in results.items():
            r = next(row for row in rows if row["case"] == case)
            lines.append(
                f"| {case} | {label} | {r['err_t']:.2f} / {r['err_t_median']:.2f} / {r['err_t_worst']:.1f} "
                f"| {r['err_f']:.2f} / {r['err_f_median']:.2f} / {r['err_f_worst']:.1f} "
                f"| {r['lost_episodes']} / {r['lost_fish_episodes']} | {r['collisions']} |"
            )
    return "\n".join(lines)


def over_seeds(results: dict) -> dict:
    """group -> case -> figures over its seeds: labels 'NAME-seedK' and 'ppo-K' are seeds of NAME and ppo."""
    groups: dict[str, list[str]] = {}
    for label in results:
        name, _, tail = label.rpartition("-")
        if name and (tail.startswith("seed") or tail.isdigit()):
            groups.setdefault(name, []).append(label)
    out = {}
    for name, labels in groups.items():
        out[name] = {}
        for case, *_ in PROTOCOL_CASES:
            rows = [next(r for r in results[label] if r["case"] == case) for label in labels]
            entry = {"seeds": len(rows)}
            for key in ("err_t", "err_f"):
                means = np.array([r[key] for r in rows])
                entry[key], entry[f"{key}_std"] = float(means.mean()), float(means.std())
                entry[f"{key}_worst_seed_mean"] = float(means.max())
                entry[f"{key}_worst"] = float(max(r[f"{key}_worst"] for r in rows))
            for key in ("lost_episodes", "lost_fish_episodes", "collisions", "episodes"):
                entry[key] = int(sum(r[key] for r in rows))
            out[name][case] = entry
    return out


def seeds_table(groups: dict, results: dict) -> str:
    """Markdown: per case, each group over its seeds against the classical controller on the same episodes."""
    lines = [
        "| case | policy | err_t mean +- std over seeds (worst seed, worst episode) | err_f mean +- std (worst seed, "
        "worst episode) | lost episodes (err_t / any fish) | near-collisions |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for case, *_ in PROTOCOL_CASES:
        c = next(r for r in results["classical"] if r["case"] == case)
        lines.append(f"| {case} | classical | {c['err_t']:.2f} ({c['err_t_worst']:.1f}) | {c['err_f']:.2f} "
                     f"({c['err_f_worst']:.1f}) | {c['lost_episodes']} / {c['lost_fish_episodes']} "
                     f"of {c['episodes']} | {c['collisions']} |")  # fmt: skip
        for name, cases in groups.items():
            e = cases[case]
            lines.append(
                f"| {case} | {name} ({e['seeds']} seeds) | {e['err_t']:.2f} +- {e['err_t_std']:.2f} "
                f"({e['err_t_worst_seed_mean']:.2f}, {e['err_t_worst']:.1f}) | {e['err_f']:.2f} +- "
                f"{e['err_f_std']:.2f} ({e['err_f_worst_seed_mean']:.2f}, {e['err_f_worst']:.1f}) "
                f"| {e['lost_episodes']} / {e['lost_fish_episodes']} of {e['episodes']} | {e['collisions']} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", action="append", help="a policy file (repeatable)")
    parser.add_argument("--ppo", action="append", help="a PPO model (agents.learn.ppo), repeatable")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=50_000)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--noise-direction", default="uniform", help="e_M's reading (uniform or along_heading)")
    parser.add_argument("--dynamics", default="table")
    parser.add_argument("--out", help="write the rows here (JSON)")
    args = parser.parse_args()
    model = ModelConfig(dynamics=args.dynamics, motion_noise_direction=args.noise_direction)
    results, started = {}, time.perf_counter()
    for label, policy in policies(args).items():
        results[label] = evaluate_protocol(policy, label, args.episodes, args.seed, args.steps, model=model,
                                           progress=True)  # fmt: skip
    print(f"{date.today()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{args.episodes} episodes per case from seed {args.seed}; e_M {args.noise_direction}; "
          f"{time.perf_counter() - started:.0f} s\n")  # fmt: skip
    print(table(results))
    groups = over_seeds(results)
    if groups:
        print("\nover seeds (the same episodes for every seed):\n")
        print(seeds_table(groups, results))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        record = {"date": str(date.today()), "args": vars(args), "results": results, "over_seeds": groups}
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
