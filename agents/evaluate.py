"""The paper's scalability experiment: K episodes per fish count, errors as mean and std over episodes.

Episodes start as in training (d_i ~ U(-20, 20), alpha_i ~ U(-0.2 pi, 0.2 pi), random angular
positions) on a fixed radius, the formation equally spaced: a square for 4 fish, a regular
decagon for 10. Each ROW is the foundation's ROW with "policy", "episodes" and a "_std" beside
each error; "collisions" is the total over the K episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simhub.config import ModelConfig, TaskConfig
from simhub.episode import Policy, run_episodes
from simhub.formation import DEFAULT_RADIUS_CM
from simhub.metrics import WINDOWS

ERROR_KEYS = ("err_t", "err_f", "err_t_rms", "err_f_rms")


@dataclass(frozen=True)
class EvalSettings:
    """The paper's scalability experiment; every field is an option of `shoal eval`."""

    fish_counts: tuple[int, ...] = (4, 10)
    """Fish counts evaluated (the paper: 4 and 10)."""
    radius_cm: float = DEFAULT_RADIUS_CM
    """Target radius R_C (the paper: 80 cm)."""
    episodes: int = 10
    """Episodes per fish count."""
    steps: int = 1500
    """Steps per episode (1500 = 60 s)."""
    seed: int = 0
    """Seed of the first episode; episode e is seeded seed + e."""


def evaluate(
    policy: Policy,
    policy_name: str,
    fish_counts: list[int],
    radius_cm: float = 80.0,
    episodes: int = 10,
    seed: int = 0,
    steps: int = 1500,
    model: ModelConfig | None = None,
    task: TaskConfig | None = None,
    progress: bool = False,
) -> list[dict]:
    """One ROW per fish count and window; episode e of every fish count is seeded seed + e."""
    rows = []
    for n_fish in fish_counts:
        results = run_episodes(
            policy,
            n_fish,
            steps,
            episodes=episodes,
            seed=seed,
            radius_cm=radius_cm,
            model=model,
            task=task,
            progress=progress,
        )
        per_episode = [r.rows() for r in results]
        for w, window in enumerate(WINDOWS):
            row: dict = {"policy": policy_name, "fish": n_fish, "window": window, "episodes": episodes}
            for key in ERROR_KEYS:
                values = np.array([ep[w][key] for ep in per_episode])
                row[key] = float(values.mean())
                row[f"{key}_std"] = float(values.std())
            row["collisions"] = int(sum(ep[w]["collisions"] for ep in per_episode))
            rows.append(row)
    return rows


def format_rows(rows: list[dict]) -> str:
    """A plain table of evaluation ROWs."""
    lines = [
        "err_t, err_f: the paper's formulas (cm^2); *_rms: their roots (cm); mean +- std over episodes",
        f"{'policy':<14}{'fish':>5}  {'window':<7}{'err_t':>20}{'err_f':>20}{'err_t_rms':>16}{'err_f_rms':>16}"
        f"{'collisions':>12}",
    ]
    for r in rows:
        cells = [f"{r[k]:.2f} +- {r[k + '_std']:.2f}" for k in ERROR_KEYS]
        lines.append(
            f"{r['policy']:<14}{r['fish']:>5}  {r['window']:<7}{cells[0]:>20}{cells[1]:>20}{cells[2]:>16}{cells[3]:>16}"
            f"{r['collisions']:>12d}"
        )
    return "\n".join(lines)
