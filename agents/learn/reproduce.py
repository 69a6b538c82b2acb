"""The Table II analogue: the five algorithms over seeds, the classical controller, the PPO reference, evaluated alike.

Each (algorithm, seed) is trained in its own process (two at a time on this 2-core machine) into
DIR/ALGO/seedS, at the paper's budget (1500 episodes) or the recipe's (its time budget), then
evaluated on 4 and 10 fish on R_C = 80 on the report seeds; a run that already has its policy and
evaluation is reused, so an interrupted reproduce continues where it stopped (a run cut inside its
training resumes from its checkpoint). Errors are the steady window's (docs/learning.md says why),
reported as mean +- std over seeds of each seed's mean over episodes, with the worst single episode
and the episodes with a lost fish.
"""

from __future__ import annotations

import csv
import json
import time
from concurrent.futures import as_completed
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents.evaluate import evaluate
from agents.learn.processes import spawn_pool
from agents.learn.settings import ReproduceSettings, TrainSettings
from agents.registry import load_policy
from simhub.config import ModelConfig
from simhub.errors import ShoalError

ALGORITHM_ORDER = ("c2vdn", "vdn", "maddpg", "dqn", "ddpg")
PAPER_TABLE_II = {
    "c2vdn": {4: (0.61, 0.58, 0.91, 0.80), 10: (1.71, 0.93, 5.63, 1.00)},
    "vdn": {4: (0.79, 0.25, 1.31, 0.46), 10: (2.57, 1.02, 5.68, 0.70)},
    "maddpg": {4: (0.72, 0.30, 0.88, 0.41), 10: (4.33, 5.59, 5.87, 2.31)},
    "dqn": {4: (1.94, 1.58, 2.06, 2.34), 10: (3.69, 2.49, 7.33, 3.07)},
    "ddpg": {4: (4.47, 3.72, 5.52, 4.27), 10: (7.65, 5.22, 16.94, 11.29)},
}
"""The paper's Table II: fish count -> (err_t, err_t std, err_f, err_f std), as printed (labelled cm)."""
FISH_COUNTS = (4, 10)


def train_settings(algo: str, seed: int, settings: ReproduceSettings) -> TrainSettings:
    """The training run of one (algorithm, seed): the recipe, at the paper's budget or its own."""
    base = TrainSettings(algo=algo, seed=seed, ensemble=1, ensemble_teach_episodes=())  # one network each, as the paper
    if settings.episodes is not None:
        base = replace(base, episodes=settings.episodes, time_budget_s=0.0, select_every=0)
    elif settings.budget == "paper":
        base = replace(base, episodes=1500, time_budget_s=0.0)
    else:  # the recipe's episodes, without its wall-time cap: runs that share the machine stay a function of seed
        base = replace(base, time_budget_s=0.0)
    return replace(base, dynamics=settings.dynamics, motion_noise_direction=settings.motion_noise_direction)


def _model(settings: ReproduceSettings) -> ModelConfig:
    return ModelConfig(dynamics=settings.dynamics, motion_noise_direction=settings.motion_noise_direction)


def _evaluate(policy, name: str, settings: ReproduceSettings) -> list[dict]:
    return evaluate(policy, name, list(FISH_COUNTS), settings.radius_cm, settings.eval_episodes, settings.eval_seed,
                    settings.eval_steps, model=_model(settings))  # fmt: skip


def _train_and_evaluate(algo: str, seed: int, settings: ReproduceSettings, out: Path) -> dict:
    from agents.learn.train import train

    run_dir = out / algo / f"seed{seed}"
    eval_path = run_dir / "eval.json"
    if eval_path.exists():
        return json.loads(eval_path.read_text())
    started = time.perf_counter()
    if (run_dir / "policy.npz").exists():
        policy_path, wall = run_dir / "policy.npz", None
    else:
        training = train_settings(algo, seed, settings)
        result = train(training, run_dir, resume=(run_dir / "checkpoint.pt").exists(), progress=False)
        policy_path, wall = result.policy_path, result.wall_s
    rows = _evaluate(load_policy(policy_path), algo, settings)
    record = {"algo": algo, "seed": seed, "train_wall_s": wall, "wall_s": time.perf_counter() - started, "rows": rows}
    eval_path.write_text(json.dumps(record, indent=1))
    return record


def _train_and_evaluate_ppo(seed: int, settings: ReproduceSettings, out: Path) -> dict:
    from agents.learn.ppo import PPOPolicy, PPOSettings, train_ppo

    run_dir = out / "ppo" / f"seed{seed}"
    eval_path = run_dir / "eval.json"
    if eval_path.exists():
        return json.loads(eval_path.read_text())
    trained = train_ppo(PPOSettings(seed=seed, motion_noise_direction=settings.motion_noise_direction), run_dir)
    rows = _evaluate(PPOPolicy(trained["path"]), "ppo", settings)
    record = {"algo": "ppo", "seed": seed, "train_wall_s": trained["wall_s"], "rows": rows}
    eval_path.write_text(json.dumps(record, indent=1))
    return record


def finished_runs(out: Path, settings: ReproduceSettings, algorithms: tuple[str, ...]) -> list[dict]:
    """The evaluated runs in out of these algorithms' seeds and the PPO seeds, in table order."""
    records = []
    for algo, seeds in [*((a, settings.seeds) for a in algorithms), ("ppo", settings.ppo_seeds)]:
        for seed in range(seeds):
            path = out / algo / f"seed{seed}" / "eval.json"
            if path.exists():
                record = json.loads(path.read_text())
                if record.get("train_wall_s") is None:  # a policy trained elsewhere: its own log has the time
                    record["train_wall_s"] = _logged_wall_s(path.parent)
                records.append(record)
    return records


def _logged_wall_s(run_dir: Path) -> float | None:
    csv_path = run_dir / "train.csv"
    if not csv_path.exists():
        return None
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["wall_s"]) if rows else None


INVOCATIONS = "invocations.json"
"""Every training invocation of reproduce in a folder: date, wall time, runs finished by then."""


def _invocations(out: Path) -> list[dict]:
    path = out / INVOCATIONS
    return json.loads(path.read_text()) if path.exists() else []


def _start_invocation(out: Path) -> int:
    """Add this invocation to the ledger before it trains (its index): a run cut short keeps its time so far."""
    invocations = [*_invocations(out), {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "ended": None, "wall_s": 0.0,
                                        "runs_finished": None, "complete": False}]  # fmt: skip
    (out / INVOCATIONS).write_text(json.dumps(invocations, indent=1))
    return len(invocations) - 1


def _log_invocation(out: Path, index: int, wall_s: float, finished: int, complete: bool = False) -> list[dict]:
    """Update invocation `index` of the ledger: its wall time and the runs finished in the folder by now."""
    invocations = _invocations(out)
    invocations[index].update(ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_s=wall_s, runs_finished=finished,
                              complete=complete)  # fmt: skip
    (out / INVOCATIONS).write_text(json.dumps(invocations, indent=1))
    return invocations


def _wall_text(invocations: list[dict]) -> str:
    if not invocations:
        return "not logged"
    total = sum(i["wall_s"] for i in invocations)
    cut = sum(not i.get("complete", True) for i in invocations)  # ledgers before 2026-12-25 logged finished ones only
    text = f"{total / 60:.1f} min" + (f" over {len(invocations)} invocations" if len(invocations) > 1 else "")
    return text + (f" ({cut} cut short)" if cut else "")


def aggregate(records: list[dict], window: str = "steady") -> dict:
    """algo -> fish -> {err_t, err_t_std, ... over seeds, err_t_worst, err_f_worst, lost_episodes, runs}."""
    table: dict = {}
    for algo in dict.fromkeys(r["algo"] for r in records):
        table[algo] = {}
        for n_fish in FISH_COUNTS:
            rows = [row for r in records if r["algo"] == algo for row in r["rows"]
                    if row["fish"] == n_fish and row["window"] == window]  # fmt: skip
            entry: dict = {}
            for key in ("err_t", "err_f", "err_t_rms", "err_f_rms"):
                values = np.array([row[key] for row in rows])
                entry[key], entry[f"{key}_std"] = float(values.mean()), float(values.std())
            for key in ("err_t", "err_f"):
                entry[f"{key}_worst"] = float(max(row[f"{key}_worst"] for row in rows))
            entry["lost_episodes"] = int(sum(row["lost_episodes"] for row in rows))
            entry["lost_fish_episodes"] = int(sum(row["lost_fish_episodes"] for row in rows))
            entry["collisions"] = int(sum(row["collisions"] for row in rows))
            entry["runs"] = len(rows)
            table[algo][n_fish] = entry
    return table


def markdown(
    table: dict, settings: ReproduceSettings, order: list[str], records: list[dict], invocations: list[dict]
) -> str:
    """Table II as markdown, rows in `order`."""
    budget = "1500 training episodes (the paper's)" if settings.budget == "paper" else "the recipe's time budget"
    if settings.episodes is not None:
        budget = f"{settings.episodes} training episodes"
    walls = [r["train_wall_s"] for r in records if r.get("train_wall_s") is not None]
    training = (f"median {np.median(walls) / 60:.1f} min, {sum(walls) / 60:.0f} min over {len(walls)} runs"
                if walls else "not logged")  # fmt: skip
    lines = [
        f"Steady window; {settings.seeds} seeds x {budget}; evaluation {settings.eval_episodes} episodes x "
        f"{settings.eval_steps} steps per seed on R_C = {settings.radius_cm:g} cm from seed {settings.eval_seed}; "
        f"e_M {settings.motion_noise_direction}. Mean +- std over seeds of each seed's mean, the worst episode in "
        "brackets, lost: episodes with a fish off the circle (err_t > 25 / any fish > 25 cm^2). "
        f"err = the paper's formula (cm^2). Wall time {_wall_text(invocations)}; "
        f"training time per run: {training}. Runs per row in brackets after the name.",
        "",
        "| policy | 4 fish err_t | 4 fish err_f | 4: lost | 10 fish err_t | 10 fish err_f | 10: lost "
        "| paper 4: err_t / err_f | paper 10: err_t / err_f |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for algo in [a for a in order if a in table]:
        cells = []
        for n in FISH_COUNTS:
            e = table[algo][n]
            cells += [
                f"{e['err_t']:.2f} +- {e['err_t_std']:.2f} ({e['err_t_worst']:.1f})",
                f"{e['err_f']:.2f} +- {e['err_f_std']:.2f} ({e['err_f_worst']:.1f})",
                f"{e['lost_episodes']} / {e['lost_fish_episodes']}",
            ]
        paper = PAPER_TABLE_II.get(algo)
        for n in FISH_COUNTS:
            cells.append(f"{paper[n][0]} +- {paper[n][1]} / {paper[n][2]} +- {paper[n][3]}" if paper else "-")
        runs = table[algo][FISH_COUNTS[0]]["runs"]
        lines.append(f"| {algo} ({runs}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reproduce(
    settings: ReproduceSettings, out_dir: str | Path, algorithms: tuple[str, ...] = ALGORITHM_ORDER, train: bool = True
) -> dict:
    """Train, evaluate, and write table2.md, table2.json and training_reward.png into out_dir.

    With train=False only the runs already finished in out_dir are tabulated, into table2-so-far.md and
    table2-so-far.json (a look at a run still going; the finished run's table stays as it was)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if train:
        index = _start_invocation(out)
        with spawn_pool(settings.workers) as pool:
            futures = [pool.submit(_train_and_evaluate, a, s, settings, out) for s in range(settings.seeds)
                       for a in algorithms]  # fmt: skip
            futures += [pool.submit(_train_and_evaluate_ppo, s, settings, out) for s in range(settings.ppo_seeds)]
            for future in tqdm(as_completed(futures), total=len(futures), desc="reproduce", unit="run"):
                future.result()
                finished = len(finished_runs(out, settings, algorithms))
                _log_invocation(out, index, time.perf_counter() - started, finished)
    records = finished_runs(out, settings, algorithms)
    if not records:
        raise ShoalError(f"no finished run in {out}: expected ALGO/seedS/eval.json (run without --table-only first)")
    records.append({"algo": "classical", "seed": None, "rows": _evaluate(load_policy("classical"), "classical",
                                                                         settings)})  # fmt: skip
    wall = time.perf_counter() - started
    invocations = _log_invocation(out, index, wall, len(records) - 1, complete=True) if train else _invocations(out)
    table = aggregate(records)
    order = [*ALGORITHM_ORDER, "ppo", "classical"]
    stem = "table2" if train else "table2-so-far"
    (out / f"{stem}.md").write_text(markdown(table, settings, order, records, invocations))
    summary = {
        "settings": asdict(settings),
        "wall_s": wall,
        "invocations": invocations,
        "window": "steady",
        "table": {a: {str(n): e for n, e in v.items()} for a, v in table.items()},
        "paper": {
            a: {str(n): dict(zip(("err_t", "err_t_std", "err_f", "err_f_std"), v, strict=True)) for n, v in p.items()}
            for a, p in PAPER_TABLE_II.items()
        },
        "runs": records,
    }
    summary["markdown"] = out / f"{stem}.md"
    (out / f"{stem}.json").write_text(json.dumps(summary, indent=1, default=str))
    if train:
        _plot_rewards(out, algorithms, settings)
    return summary


def _plot_rewards(out: Path, algorithms: tuple[str, ...], settings: ReproduceSettings) -> None:
    from agents.learn.plots import plot_curves

    curves = {}
    for algo in algorithms:
        per_seed = []
        for seed in range(settings.seeds):
            csv_path = out / algo / f"seed{seed}" / "train.csv"
            if csv_path.exists():
                data = np.genfromtxt(csv_path, delimiter=",", names=True, usecols=(0, 1))
                per_seed.append(np.atleast_1d(data["reward"]))
        if per_seed:
            length = min(len(r) for r in per_seed)
            curves[algo] = np.mean([r[:length] for r in per_seed], axis=0)
    plot_curves(curves, out / "training_reward.png", f"mean episode reward over {settings.seeds} seeds, 3 fish")
