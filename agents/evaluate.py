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
from simhub.metrics import LOST_CM2, WINDOWS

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
    slots: str | list[float] = "equal"
    """The formation: equal spacing, or a preset (the paper's triangles for 3 fish) or slot angles."""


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
    slots: str | list[float] = "equal",
) -> list[dict]:
    """One ROW per fish count and window; episode e of every fish count is seeded seed + e.

    Beside the mean and std over episodes, each error's median and worst episode (`_median`, `_worst`), and
    for the steady window the episodes with a lost fish: `lost_episodes` (episode err_t above
    simhub.metrics.LOST_CM2, the issue's definition) and `lost_fish_episodes` (any one fish's, stricter).
    """
    rows = []
    for n_fish in fish_counts:
        results = run_episodes(policy, n_fish, steps, episodes=episodes, seed=seed, radius_cm=radius_cm, slots=slots,
                               model=model, task=task, progress=progress)  # fmt: skip
        per_episode = [r.rows() for r in results]
        for w, window in enumerate(WINDOWS):
            row: dict = {"policy": policy_name, "fish": n_fish, "window": window, "episodes": episodes}
            if slots != "equal":
                row["slots"] = slots if isinstance(slots, str) else "custom"
            for key in ERROR_KEYS:
                values = np.array([ep[w][key] for ep in per_episode])
                row[key] = float(values.mean())
                row[f"{key}_std"] = float(values.std())
                row[f"{key}_median"] = float(np.median(values))
                row[f"{key}_worst"] = float(values.max())
            row["collisions"] = int(sum(ep[w]["collisions"] for ep in per_episode))
            if window == "steady":
                row["lost_episodes"] = int(sum(ep[w]["err_t"] > LOST_CM2 for ep in per_episode))
                row["lost_fish_episodes"] = int(sum(r.lost_fish() > 0 for r in results))
            rows.append(row)
    return rows


def format_rows(rows: list[dict]) -> str:
    """A plain table of evaluation ROWs."""
    lines = [
        "err_t, err_f: the paper's formulas (cm^2), mean +- std over episodes, and the worst episode; "
        "lost: episodes with a fish off the circle (err_t > 25 cm^2 / any fish > 25 cm^2)",
        f"{'policy':<14}{'case':<34}{'window':<7}{'err_t':>20}{'worst':>9}{'err_f':>20}{'worst':>9}"
        f"{'collisions':>12}{'lost':>9}",
    ]
    for r in rows:
        cells = [f"{r[k]:.2f} +- {r[k + '_std']:.2f}" for k in ("err_t", "err_f")]
        lost = f"{r['lost_episodes']}/{r['lost_fish_episodes']}" if "lost_episodes" in r else ""
        case = r.get("case") or f"{r['fish']} fish" + (f", {r['slots']}" if "slots" in r else "")
        lines.append(
            f"{r['policy']:<14}{case:<34}{r['window']:<7}{cells[0]:>20}{r['err_t_worst']:>9.2f}{cells[1]:>20}"
            f"{r['err_f_worst']:>9.2f}{r['collisions']:>12d}{lost:>9}"
        )
    return "\n".join(lines)


PROTOCOL_CASES = (
    ("4 fish, R_C 80", 4, 80.0, "equal"),
    ("10 fish, R_C 80", 10, 80.0, "equal"),
    ("3 fish, R_C 70, equilateral", 3, 70.0, "equilateral"),
    ("3 fish, R_C 70, isosceles right", 3, 70.0, "isosceles_right"),
    ("3 fish, R_C 70, right 30-60", 3, 70.0, "right_30_60"),
    ("30 fish, R_C 90", 30, 90.0, "equal"),
)
"""The cases a learned policy is judged on (docs/learning.md): the paper's scalability and triangle experiments,
and 30 fish on the largest circle (18.8 cm apart, trained on 3)."""


def evaluate_protocol(
    policy: Policy,
    policy_name: str,
    episodes: int = 50,
    seed: int = 50_000,
    steps: int = 1500,
    model: ModelConfig | None = None,
    progress: bool = False,
) -> list[dict]:
    """The steady-window ROW of every protocol case (with "case"), episodes seeded seed, seed + 1, ..."""
    rows = []
    for case, n_fish, radius_cm, slots in PROTOCOL_CASES:
        case_rows = evaluate(policy, policy_name, [n_fish], radius_cm, episodes, seed, steps, model=model,
                             progress=progress, slots=slots)  # fmt: skip
        rows.append({"case": case, **case_rows[1]})
    return rows
