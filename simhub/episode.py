"""One evaluated episode in one pool: a policy's actions, the true trajectories, and the error ROWs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.metrics import WINDOWS, error_row, near_pairs, window_slice


class Policy(Protocol):
    """Anything that maps an (N, 11) observation array to N action indices."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy action index (0..14) for each fish."""
        ...


@dataclass
class EpisodeResult:
    """True poses (T+1, N, 3: x cm, y cm, heading rad), per-step squared errors (T+1, N), actions (T, N)."""

    formation: Formation
    poses: np.ndarray
    tracking_sq_cm2: np.ndarray
    formation_sq_cm2: np.ndarray
    collision_onsets: np.ndarray
    actions: np.ndarray
    seed: int

    @property
    def n_fish(self) -> int:
        """Number of fish."""
        return self.poses.shape[1]

    def rows(self) -> list[dict]:
        """One error ROW per window ('full', 'steady') over the steps after the start."""
        n_steps = len(self.actions)
        rows = []
        for window in WINDOWS:
            # Errors at steps 1..T: the state each action led to.
            s = window_slice(window, n_steps)
            rows.append(
                error_row(
                    self.n_fish,
                    window,
                    self.tracking_sq_cm2[1:][s],
                    self.formation_sq_cm2[1:][s],
                    int(self.collision_onsets[1:][s].sum()),
                )
            )
        return rows


def run_episode(
    policy: Policy,
    n_fish: int,
    steps: int,
    seed: int = 0,
    radius_cm: float | None = None,
    slots: str | list[float] = "equal",
    model: ModelConfig | None = None,
    task: TaskConfig | None = None,
    progress: bool = False,
) -> EpisodeResult:
    """Run `policy` for `steps` steps from the paper's random start; R_C ~ U(60, 90) unless given."""
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ShoalError(f"steps must be an integer >= 1, got {steps!r}")
    formation = None if radius_cm is None else Formation.make(n_fish, radius_cm, slots)
    pool = Pool(n_fish, n_envs=1, seed=seed, model=model, task=task, formation=formation, slots=slots)
    obs = pool.reset()
    body_width = pool.task.body_width_cm
    poses = np.zeros((steps + 1, n_fish, 3))
    tracking = np.zeros((steps + 1, n_fish))
    formation_sq = np.zeros((steps + 1, n_fish))
    onsets = np.zeros(steps + 1, dtype=np.int64)
    actions = np.zeros((steps, n_fish), dtype=np.int64)

    def record(k: int, was_near: np.ndarray) -> np.ndarray:
        poses[k, :, :2], poses[k, :, 2] = pool.xy_cm[0], pool.heading_rad[0]
        err = pool.errors()
        tracking[k], formation_sq[k] = err.tracking_sq_cm2[0], err.formation_sq_cm2[0]
        near = near_pairs(err.distances_cm, body_width)[0]
        onsets[k] = int(np.sum(near & ~was_near))
        return near

    near = record(0, np.zeros(n_fish * (n_fish - 1) // 2, dtype=bool))
    iterator = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="sim", unit="step", leave=False, disable=None)
    for k in iterator:
        a = np.asarray(policy.act(obs[0]))
        actions[k] = a
        obs = pool.step(a[None, :]).obs
        near = record(k + 1, near)
    return EpisodeResult(pool.formation(0), poses, tracking, formation_sq, onsets, actions, seed)
