"""The Table II analogue: train all five algorithms over several seeds, evaluate them and the classical controller.

Each (algorithm, seed) is trained in its own process (two at a time on this 2-core machine)
into DIR/ALGO/seedS, then evaluated on 4 and 10 fish; a run that already has its policy and
evaluation is reused, so an interrupted reproduce continues where it stopped. Errors are the
steady window's (the second half of each episode, docs/benchmarks.md says why), reported as
mean +- std over seeds of each seed's mean over episodes.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents.evaluate import evaluate
from agents.learn.settings import ReproduceSettings
from agents.registry import load_policy

ALGORITHM_ORDER = ("c2vdn", "vdn", "maddpg", "dqn", "ddpg")
PAPER_TABLE_II = {
    "c2vdn": {4: (0.61, 0.58, 0.91, 0.80), 10: (1.71, 0.93, 5.63, 1.00)},
    "vdn": {4: (0.79, 0.25, 1.31, 0.46), 10: (2.57, 1.02, 5.68, 0.70)},
    "maddpg": {4: (0.72, 0.30, 0.88, 0.41), 10: (4.33, 5.59, 5.87, 2.31)},
    "dqn": {4: (1.94, 1.58, 2.06, 2.34), 10: (3.69, 2.49, 7.33, 3.07)},
    "ddpg": {4: (4.47, 3.72, 5.52, 4.27), 10: (7.65, 5.22, 16.94, 11.29)},
}
"""The paper's Table II: fish count -> (err_t, err_t std, err_f, err_f std), as printed (labelled cm)."""


def _train_and_evaluate(algo: str, seed: int, settings: ReproduceSettings, out: Path) -> dict:
    from agents.learn.settings import TrainSettings
    from agents.learn.train import train

    run_dir = out / algo / f"seed{seed}"
    eval_path = run_dir / "eval.json"
    if eval_path.exists():
        return json.loads(eval_path.read_text())
    started = time.perf_counter()
    if (run_dir / "policy.npz").exists():
        policy_path, wall = run_dir / "policy.npz", None
    else:
        result = train(
            TrainSettings(algo=algo, episodes=settings.episodes, seed=seed),
            run_dir,
            resume=(run_dir / "checkpoint.pt").exists(),
            progress=False,
        )
        policy_path, wall = result.policy_path, result.wall_s
    rows = evaluate(
        load_policy(policy_path),
        algo,
        [4, 10],
        settings.radius_cm,
        settings.eval_episodes,
        settings.eval_seed,
        settings.eval_steps,
    )
    record = {"algo": algo, "seed": seed, "train_wall_s": wall, "wall_s": time.perf_counter() - started, "rows": rows}
    eval_path.write_text(json.dumps(record, indent=1))
    return record


def _aggregate(records: list[dict], window: str = "steady") -> dict:
    table: dict = {}
    for algo in sorted({r["algo"] for r in records}):
        table[algo] = {}
        for n_fish in (4, 10):
            per_seed = [
                row
                for r in records
                if r["algo"] == algo
                for row in r["rows"]
                if row["fish"] == n_fish and row["window"] == window
            ]
            entry = {}
            for key in ("err_t", "err_f", "err_t_rms", "err_f_rms"):
                values = np.array([row[key] for row in per_seed])
                entry[key], entry[f"{key}_std"] = float(values.mean()), float(values.std())
            entry["runs"] = len(per_seed)
            table[algo][n_fish] = entry
    return table


def _markdown(table: dict, settings: ReproduceSettings, wall_s: float) -> str:
    lines = [
        f"Steady window; {settings.seeds} seeds x {settings.episodes} training episodes; evaluation "
        f"{settings.eval_episodes} episodes x {settings.eval_steps} steps on R_C = {settings.radius_cm:g} cm; "
        "mean +- std over seeds. err = the paper's formula (cm^2), rms = its root (cm). "
        f"Wall time {wall_s / 60:.1f} min.",
        "",
        "| policy | 4 fish err_t | 4 fish err_f | 4 rms t / f (cm) | 10 fish err_t | 10 fish err_f | 10 rms t / f (cm) "
        "| paper 4: err_t / err_f | paper 10: err_t / err_f |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for algo in [a for a in (*ALGORITHM_ORDER, "classical") if a in table]:
        cells = []
        for n in (4, 10):
            e = table[algo][n]
            cells += [
                f"{e['err_t']:.2f} +- {e['err_t_std']:.2f}",
                f"{e['err_f']:.2f} +- {e['err_f_std']:.2f}",
                f"{e['err_t_rms']:.2f} / {e['err_f_rms']:.2f}",
            ]
        paper = PAPER_TABLE_II.get(algo)
        for n in (4, 10):
            cells.append(f"{paper[n][0]} +- {paper[n][1]} / {paper[n][2]} +- {paper[n][3]}" if paper else "-")
        lines.append(f"| {algo} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reproduce(settings: ReproduceSettings, out_dir: str | Path, algorithms: tuple[str, ...] = ALGORITHM_ORDER) -> dict:
    """Train, evaluate, and write table2.md, table2.json and training_reward.png into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    jobs = [(algo, seed) for seed in range(settings.seeds) for algo in algorithms]
    records = []
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=settings.workers, mp_context=context) as pool:
        futures = {pool.submit(_train_and_evaluate, a, s, settings, out): (a, s) for a, s in jobs}
        for future in tqdm(as_completed(futures), total=len(futures), desc="reproduce", unit="run"):
            records.append(future.result())
    classical_rows = evaluate(
        load_policy("classical"),
        "classical",
        [4, 10],
        settings.radius_cm,
        settings.eval_episodes,
        settings.eval_seed,
        settings.eval_steps,
    )
    records.append({"algo": "classical", "seed": None, "rows": classical_rows})
    wall = time.perf_counter() - started
    table = _aggregate(records)
    (out / "table2.md").write_text(_markdown(table, settings, wall))
    summary = {
        "settings": asdict(settings),
        "wall_s": wall,
        "window": "steady",
        "table": {a: {str(n): e for n, e in v.items()} for a, v in table.items()},
        "paper": {
            a: {str(n): dict(zip(("err_t", "err_t_std", "err_f", "err_f_std"), v, strict=True)) for n, v in p.items()}
            for a, p in PAPER_TABLE_II.items()
        },
        "runs": records,
    }
    (out / "table2.json").write_text(json.dumps(summary, indent=1))

    from agents.learn.train import plot_curves

    curves = {}
    for algo in algorithms:
        per_seed = []
        for seed in range(settings.seeds):
            csv_path = out / algo / f"seed{seed}" / "train.csv"
            if csv_path.exists():
                data = np.genfromtxt(csv_path, delimiter=",", names=True)
                per_seed.append(np.atleast_1d(data["reward"]))
        if per_seed:
            length = min(len(r) for r in per_seed)
            curves[algo] = np.mean([r[:length] for r in per_seed], axis=0)
    plot_curves(curves, out / "training_reward.png", f"mean episode reward over {settings.seeds} seeds, 3 fish")
    return summary
