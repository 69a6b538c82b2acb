"""An ensemble training: `ensemble` members of one recipe trained side by side, merged into one policy file.

Member k trains with seed `seed * ensemble + k` into OUT/member{k}/ (its own train.csv, curve.png,
checkpoint.pt, evaluated/ and selected policy.npz, as a single run writes them, in two stages when
`ensemble_teach_episodes` gives it a taught one: agents.learn.stages) under its share of
the time budget, one member a core; OUT/policy.npz is the members' selected networks merged by
`agents.policy_file.save_ensemble` (every fish averages all members' streams: the mean of their
Q values), greedily evaluated on the selection seeds once more. With `merge_first_stages`, a taught
member's first-stage policy (OUT/member{k}/first_stage.npz) joins the merge when the lost-fish screen
finds no lost fish in its episodes and the near-collision screen no more near-collisions than the classical
controller's (`screened_merge`). OUT/train.csv holds every member's
rows with a `member` column, OUT/curve.png draws them against wall time, OUT/ensemble.json says
which checkpoint of which member went in and what the merged policy scored.
"""

from __future__ import annotations

import csv
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

from agents.evaluate import PROTOCOL_CASES
from agents.learn.greedy_eval import evaluate_policy
from agents.learn.processes import spawn_pool
from agents.learn.settings import TrainSettings
from agents.policy_file import load_policy_file, save_ensemble
from simhub.errors import ShoalError

MERGE_RESERVE = 0.05
"""The share of the time budget kept for merging and evaluating the ensemble: members train for the rest."""
SCREEN_SEED_OFFSET = 1000
"""The lost-fish screen's episodes start at select_seed + this (31000+ by default: apart from the evaluations')."""
_, SCREEN_FISH, SCREEN_RADIUS_CM, _ = PROTOCOL_CASES[0]
"""The screen's case: the evaluation protocol's first, 4 fish on R_C = 80, where a swapped pair or a lost fish of a
3-fish-trained policy shows first (docs/learning.md)."""
SCREEN_STEPS = 1500
"""The screen's episode length: the protocol's (agents.evaluate.evaluate_protocol)."""
CROWD_SCREEN_SEED_OFFSET = 2000
"""The near-collision screen's episodes start at select_seed + this (32000+ by default)."""
_, CROWD_FISH, CROWD_RADIUS_CM, _ = PROTOCOL_CASES[-1]
"""The near-collision screen's case: the protocol's last, 30 fish on R_C = 90 (18.8 cm apart), a crowded ring."""


def _screen_results(policy, n_fish: int, radius_cm: float, episodes: int, seed_offset: int, settings: TrainSettings):
    """A screen's episodes of SCREEN_STEPS: a policy (a file, or any Policy) on `episodes` pools from select_seed +
    seed_offset."""
    from simhub.episode import run_episodes

    policy = load_policy_file(policy) if isinstance(policy, str | Path) else policy
    return run_episodes(policy, n_fish, SCREEN_STEPS, episodes=episodes, seed=settings.select_seed + seed_offset,
                        radius_cm=radius_cm, model=settings.model())  # fmt: skip


def lost_screen(policy_path: Path, settings: TrainSettings) -> int:
    """Episodes with a lost fish (simhub.metrics.LOST_CM2) of the policy in the screen's `screen_episodes` (none: 0)."""
    if not settings.screen_episodes:
        return 0
    results = _screen_results(policy_path, SCREEN_FISH, SCREEN_RADIUS_CM, settings.screen_episodes,
                              SCREEN_SEED_OFFSET, settings)  # fmt: skip
    return sum(r.lost_fish() > 0 for r in results)


def crowd_screen(policy, settings: TrainSettings) -> int:
    """Steady near-collision onsets of a policy (a file, or any Policy) in the near-collision screen's
    `crowd_screen_episodes` (none: 0)."""
    if not settings.crowd_screen_episodes:
        return 0
    results = _screen_results(policy, CROWD_FISH, CROWD_RADIUS_CM, settings.crowd_screen_episodes,
                              CROWD_SCREEN_SEED_OFFSET, settings)  # fmt: skip
    return sum(r.collisions("steady") for r in results)


def screened_merge(
    taught: list[Path],
    first_stages: list[Path],
    lost: dict[Path, int],
    near_collisions: dict[Path, int] | None = None,
    classical_near_collisions: int = 0,
) -> list[Path]:
    """The policies to merge: every candidate (taught and first-stage) with no lost fish in the screen, in that
    order, a first stage only if it has no more near-collisions in the near-collision screen than the classical
    controller (`near_collisions`: those screened; None: no such screen); the taught ones alone when the screens
    pass none of them."""
    crowded = near_collisions or {}
    passed = [p for p in taught if lost[p] == 0]
    passed += [p for p in first_stages if lost[p] == 0 and crowded.get(p, 0) <= classical_near_collisions]
    return passed or list(taught)


def member_settings(settings: TrainSettings, k: int) -> TrainSettings:
    """Member k's run: the same recipe, seed `seed * ensemble + k`, the budget less the merge's reserve, its own
    taught stage when `ensemble_teach_episodes` names one."""
    budget = settings.time_budget_s * (1.0 - MERGE_RESERVE)
    seed = settings.seed * settings.members + k
    teach = settings.teach_plan[k]
    return replace(settings, ensemble=1, ensemble_teachers=(), ensemble_teach_episodes=(), teach_episodes=teach,
                   seed=seed, time_budget_s=budget)  # fmt: skip


def member_overrides(settings: TrainSettings, config_overrides: dict | None, k: int) -> dict | None:
    """Member k's hyperparameters: the run's, with its own teacher_weight when `ensemble_teachers` names one."""
    if not settings.ensemble_teachers:
        return config_overrides
    return {**(config_overrides or {}), "teacher_weight": settings.ensemble_teachers[k]}


def _train_member(settings: TrainSettings, out: Path, resume: bool, progress: bool, overrides: dict | None, k: int):
    from agents.learn.stages import train_run

    return train_run(settings, out, resume, progress, overrides, bar_position=k)


def train_ensemble(
    settings: TrainSettings, out_dir: str | Path, resume: bool = False, progress: bool = True,
    config_overrides: dict | None = None,
):  # fmt: skip
    """Train the members side by side, merge them into OUT/policy.npz, evaluate it; a TrainResult for the ensemble."""
    from agents.learn.train import RESUME_KEYS, TrainResult, _write_csv

    out = Path(out_dir)
    members = [member_settings(settings, k) for k in range(settings.members)]
    dirs = [out / f"member{k}" for k in range(settings.members)]
    started = [d for d in dirs if (d / "checkpoint.pt").exists()]
    if started and not resume:
        raise ShoalError(f"{out} already holds a training run; pass --resume or choose another --out")
    recorded = out / "ensemble_settings.json"
    if resume and recorded.exists():
        before = json.loads(recorded.read_text())
        now = _recorded(settings)
        keys = ("ensemble", "ensemble_teach_episodes", *RESUME_KEYS)
        changed = [k for k in keys if k in before and before[k] != now[k]]
        if changed:
            raise ShoalError(f"cannot resume {out}: it was trained with other {', '.join(changed)} "
                             f"({', '.join(f'{k}={before[k]!r}' for k in changed)})")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    recorded.write_text(json.dumps(_recorded(settings), indent=2))
    start = time.perf_counter()
    with _core_pool(settings.members) as pool:
        futures = [
            pool.submit(
                _train_member,
                s,
                d,
                resume and (d / "checkpoint.pt").exists(),
                progress,
                member_overrides(settings, config_overrides, k),
                k,
            )  # fmt: skip
            for k, (s, d) in enumerate(zip(members, dirs, strict=True))
        ]
        results = [f.result() for f in futures]
    member_info = [
        {"member": k, "seed": s.seed, "exported_episodes": r.exported_episodes, "trained_episodes": r.episodes,
         "wall_s": round(r.wall_s, 1), "policy": str(r.policy_path.relative_to(out))}
        for k, (s, r) in enumerate(zip(members, results, strict=True))
    ]  # fmt: skip
    extra = {"name": f"{settings.algo}-seed{settings.seed}-ensemble{settings.members}", "training": _recorded(settings),
             "members": member_info, "episodes": sum(r.exported_episodes for r in results),
             "trained_episodes": sum(r.episodes for r in results), **settings.runtime_meta()}  # fmt: skip
    merged, screen = _merge_candidates(settings, out, results)
    extra["screen"] = screen
    policy_path = save_ensemble(out / "policy.npz", merged, extra=extra)
    evaluation = None
    if settings.select_every:
        s = settings
        evaluation = evaluate_policy(load_policy_file(policy_path), s.select_seed, s.model(), s.select_episodes,
                                     s.select_steps, s.select_collision_cm2, s.select_fish_episodes)  # fmt: skip
    wall = time.perf_counter() - start
    logs = [_read_log(d / "train.csv") for d in dirs]
    _write_csv(out / "train.csv", [{"member": k, **row} for k, log in enumerate(logs) for row in log])
    from agents.learn.plots import plot_ensemble_training

    reference = json.loads((dirs[0] / "settings.json").read_text()).get("classical")
    title = f"{settings.algo}, {settings.n_fish} fish, seed {settings.seed}, {settings.members} members"
    plot_ensemble_training(logs, out / "curve.png", title, reference, evaluation.row() if evaluation else None, wall)
    summary = {"members": member_info, "wall_s": round(wall, 1), "screen": screen,
               "ensemble_evaluation": evaluation.row() if evaluation else None,
               "member_evaluations": [_best_row(log) for log in logs]}  # fmt: skip
    (out / "ensemble.json").write_text(json.dumps(summary, indent=1))
    final_reward = sum(r.final_reward for r in results) / len(results)
    return TrainResult(out, policy_path, sum(r.episodes for r in results), wall, final_reward,
                       sum(r.exported_episodes for r in results), sum(r.evaluations for r in results),
                       member_info)  # fmt: skip


def _merge_candidates(settings: TrainSettings, out: Path, results: list) -> tuple[list[Path], dict]:
    """The members' policies to merge and what the lost-fish screen said of each candidate (relative paths)."""
    taught = [r.policy_path for r in results]
    firsts = [p for p in (r.policy_path.parent / "first_stage.npz" for r in results) if p.exists()]
    if not (settings.merge_first_stages and firsts):
        return taught, {}
    candidates = [*taught, *firsts]
    whole = _whole_merge_screen(settings, out, candidates) if settings.merge_screen == "whole" else None
    if whole is not None and whole["passed"]:
        return candidates, {"whole": whole, "merged": [str(p.relative_to(out)) for p in candidates]}
    lost = _screen_in_parallel(lost_screen, candidates, settings)
    screen = {"episodes": settings.screen_episodes, "seed": settings.select_seed + SCREEN_SEED_OFFSET,
              "case": f"{SCREEN_FISH} fish, R_C {SCREEN_RADIUS_CM:g}, {SCREEN_STEPS} steps",
              "lost": {str(p.relative_to(out)): n for p, n in lost.items()}}  # fmt: skip
    near_collisions, classical = None, 0
    crowd_candidates = [p for p in firsts if lost[p] == 0]
    if settings.crowd_screen_episodes and crowd_candidates:
        from agents.classical import ClassicalController

        known = whole["classical_near_collisions"] if whole is not None else None  # its screen ran the law already
        reference = ClassicalController()
        near_collisions = _screen_in_parallel(crowd_screen, [reference] * (known is None) + crowd_candidates, settings)
        classical = near_collisions.pop(reference) if known is None else known
        counts = {"classical": classical, **{str(p.relative_to(out)): n for p, n in near_collisions.items()}}
        screen["crowd"] = {"episodes": settings.crowd_screen_episodes,
                           "seed": settings.select_seed + CROWD_SCREEN_SEED_OFFSET,
                           "case": f"{CROWD_FISH} fish, R_C {CROWD_RADIUS_CM:g}, {SCREEN_STEPS} steps",
                           "near_collisions": counts}  # fmt: skip
    merged = screened_merge(taught, firsts, lost, near_collisions, classical)
    screen["merged"] = [str(p.relative_to(out)) for p in merged]
    if whole is not None:
        screen["whole"] = whole
    return merged, screen


def _whole_merge_screen(settings: TrainSettings, out: Path, candidates: list[Path]) -> dict:
    """Both screens on the merge of every candidate (OUT/whole_merge.npz): its lost-fish episodes, its near-collisions
    and the classical controller's, and whether it passed (none lost, no more near-collisions than the law)."""
    from agents.classical import ClassicalController

    path = save_ensemble(out / "whole_merge.npz", candidates)
    reference = ClassicalController()
    lost = lost_screen(path, settings)
    crowd = _screen_in_parallel(crowd_screen, [reference, path], settings) if settings.crowd_screen_episodes else {}
    near, classical = crowd.get(path, 0), crowd.get(reference, 0)
    return {"policy": str(path.relative_to(out)), "lost": lost, "near_collisions": near,
            "classical_near_collisions": classical, "passed": lost == 0 and near <= classical}  # fmt: skip


def _cores_for(jobs: int) -> int:
    """Processes to run `jobs` side by side: one a core, at most one a job."""
    return max(1, min(jobs, os.cpu_count() or 1))


def _core_pool(jobs: int) -> ProcessPoolExecutor:
    """A pool of fresh (spawned) processes for `jobs`, one a core, that end with this one."""
    return spawn_pool(_cores_for(jobs))


def _screen_in_parallel(screen, policies: list, settings: TrainSettings) -> dict:
    """{policy: screen(policy, settings)}, one policy a core at a time (the counts are those of one process)."""
    if _cores_for(len(policies)) == 1:
        return {p: screen(p, settings) for p in policies}
    with _core_pool(len(policies)) as pool:
        counts = list(pool.map(screen, policies, [settings] * len(policies)))
    return dict(zip(policies, counts, strict=True))


def _recorded(settings: TrainSettings) -> dict:
    """The settings as run: the recipe's defaults (None) resolved to the ensemble size and taught stages they gave."""
    return {**asdict(settings), "ensemble": settings.members, "ensemble_teach_episodes": list(settings.teach_plan)}


def _read_log(path: Path) -> list[dict]:
    """A member's train.csv: its rows, the cells as written (an evaluation's columns only where it ran)."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def _best_row(log: list[dict]) -> dict | None:
    """The member's exported evaluation: the best of its last stage's (a taught stage's policy is the member's)."""
    last = max((row.get("stage", "1") for row in log), default="1")
    evals = [row for row in log if "eval_score" in row and row.get("stage", "1") == last]
    return min(evals, key=lambda row: float(row["eval_score"])) if evals else None
