"""A run in two stages: the recipe, then a taught fine-tuning of its networks (TrainSettings.teach_episodes).

The first stage is a plain run in OUT/ (its train.csv, checkpoint.pt, evaluated/; its selected policy kept
as OUT/first_stage.npz). The second starts from the first's checkpoint (last networks and Adam moments, this
run's learning rate) and trains `teach_episodes` more in OUT/teach/ with the classical controller as
demonstrator (agents.learn.value_based: teacher_weight, teacher_gate_cm), exploration restarting at
`teach_epsilon`, seed `seed + TEACH_SEED_OFFSET`, a fresh replay buffer and its own greedy evaluations, whose
best is the run's OUT/policy.npz. OUT/train.csv and OUT/curve.png then show both stages (a `stage` column;
the second's episodes and wall time continue the first's). A resumed run continues whichever stage it is in.
This is how the shipped default's taught member was made, by hand, on 2026-12-22 (agents/policies/README.md).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

TEACH_SEED_OFFSET = 100_000
"""The taught stage's seed is the run's plus this: its pools and exploration differ from the first stage's."""


def teach_settings(settings, first_dir: Path):
    """The taught stage's settings: `teach_episodes` episodes from the first stage's checkpoint, one stage."""
    _, budget = settings.stage_budgets_s()
    return replace(settings, episodes=settings.teach_episodes, teach_episodes=0, time_budget_s=budget,
                   seed=settings.seed + TEACH_SEED_OFFSET, init_from=str(first_dir / "checkpoint.pt"),
                   action_repeat=settings.taught_action_repeat, teach_action_repeat=None,
                   bunched_start_fraction=settings.taught_bunched_start_fraction,
                   teach_bunched_start_fraction=None)  # fmt: skip


def teach_overrides(settings, config_overrides: dict | None) -> dict:
    """The taught stage's hyperparameters: the run's, with the teacher on and exploration restarted."""
    return {**(config_overrides or {}), "teacher_weight": settings.teach_weight,
            "teacher_gate_cm": settings.teach_gate_cm, "teacher_close_cm": settings.teach_close_cm,
            "teacher_close_teaches": settings.teach_close_teaches, "teacher_in_formation": settings.teach_in_formation,
            "teacher_margin_rule": settings.teach_margin_rule,
            "epsilon_start": settings.teach_epsilon}  # fmt: skip


def train_run(settings, out_dir, resume: bool = False, progress: bool = True, config_overrides: dict | None = None,
              bar_position: int | None = None):  # fmt: skip
    """One run (not an ensemble), in one stage or two; its TrainResult (episodes: both stages' together)."""
    from agents.learn.train import Trainer, TrainResult, _write_csv

    out = Path(out_dir)
    if not settings.teach_episodes:
        return Trainer(settings, out, resume, progress, config_overrides, bar_position).run()
    teach_dir = out / "teach"
    in_second = resume and (teach_dir / "checkpoint.pt").exists()
    first_budget, _ = settings.stage_budgets_s()
    first_settings = replace(settings, teach_episodes=0, time_budget_s=first_budget)
    first = Trainer(first_settings, out, resume, progress, config_overrides, bar_position)
    if not in_second:
        first_result = first.run()
        shutil.copyfile(first_result.policy_path, out / "first_stage.npz")
    second = Trainer(teach_settings(settings, out), teach_dir, in_second, progress,
                     teach_overrides(settings, config_overrides), bar_position,
                     label=f"teach {settings.algo} seed {settings.seed}")  # fmt: skip
    result = second.run()
    shutil.copyfile(result.policy_path, out / "policy.npz")
    log = [{"stage": 1, **row} for row in first.log]
    offset_episodes, offset_s = first.episodes_done, (first.log[-1]["wall_s"] if first.log else 0.0)
    for row in second.log:
        shifted = {**row, "episode": row["episode"] + offset_episodes, "wall_s": round(row["wall_s"] + offset_s, 3)}
        log.append({"stage": 2, **shifted})
    _write_csv(out / "train.csv", log)
    from agents.learn.plots import plot_training

    title = f"{settings.algo}, {settings.n_fish} fish, seed {settings.seed}, then taught"
    exported = offset_episodes + result.exported_episodes
    plot_training(log, out / "curve.png", title, first.reference, exported if result.evaluations else None)
    return TrainResult(out, out / "policy.npz", first.episodes_done + result.episodes, offset_s + result.wall_s,
                       result.final_reward, exported,
                       sum("eval_score" in row for row in log))  # fmt: skip
