"""Evaluated episodes: a policy's actions in B pools at once, the true trajectories, and the error ROWs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.metrics import LOST_CM2, WINDOWS, error_row, near_pairs, step_errors, window_slice
from simhub.observation import FormationObserver


class Policy(Protocol):
    """Anything that maps (..., N, 11) observations to (..., N) action indices, and what it declares about itself."""

    name: str
    """What reports call it (e.g. 'classical', 'c2vdn-seed0')."""
    takes_fish_ids: bool
    """True if `act` takes `fish_ids=` (a learned policy picks its per-agent stream by fish id)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy action index (0..14) for each fish; a policy that `takes_fish_ids` also takes `fish_ids=`."""
        ...

    def reset(self) -> None:
        """Start afresh: a new episode or run (a stateless policy does nothing)."""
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

    def lost_fish(self, threshold_cm2: float = LOST_CM2) -> int:
        """How many fish left the circle: steady-window mean squared distance above the threshold."""
        s = window_slice("steady", len(self.actions))
        return int((self.tracking_sq_cm2[1:][s].mean(axis=0) > threshold_cm2).sum())

    def collisions(self, window: str = "steady") -> int:
        """Near-collision onsets (a pair of fish closer than a body width) in the window's steps 1..T."""
        return int(self.collision_onsets[1:][window_slice(window, len(self.actions))].sum())

    def rows(self) -> list[dict]:
        """One error ROW per window ('full', 'steady') over steps 1..T, the states the actions led to."""
        n_steps = len(self.actions)
        rows = []
        for window in WINDOWS:
            s = window_slice(window, n_steps)
            rows.append(
                error_row(
                    self.n_fish,
                    window,
                    self.tracking_sq_cm2[1:][s],
                    self.formation_sq_cm2[1:][s],
                    self.collisions(window),
                )
            )
        return rows


def run_episodes(
    policy: Policy,
    n_fish: int,
    steps: int,
    episodes: int = 1,
    seed: int = 0,
    radius_cm: float | None = None,
    slots: str | list[float] = "equal",
    model: ModelConfig | None = None,
    task: TaskConfig | None = None,
    progress: bool = False,
) -> list[EpisodeResult]:
    """Run `policy` in `episodes` pools at once (episode e seeded seed + e) from the paper's random start.

    R_C ~ U(60, 90) per episode unless `radius_cm` is given. Without `task`, the policy's own neighbour rule
    (a policy file's meta 'neighbours', else the paper's 'nearest') picks whom each fish observes.
    """
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ShoalError(f"steps must be an integer >= 1, got {steps!r}")
    formation = None if radius_cm is None else Formation.make(n_fish, radius_cm, slots)
    if task is None:
        task = TaskConfig(neighbours=getattr(policy, "meta", {}).get("neighbours", "nearest"))
    pool = Pool(n_fish, n_envs=episodes, seed=seed, model=model, task=task, formation=formation, slots=slots)
    obs = pool.reset()
    policy.reset()  # a stateful policy (an on-board filter) starts each evaluation afresh
    n_pairs = n_fish * (n_fish - 1) // 2
    poses = np.zeros((steps + 1, episodes, n_fish, 3))
    tracking = np.zeros((steps + 1, episodes, n_fish))
    formation_sq = np.zeros((steps + 1, episodes, n_fish))
    onsets = np.zeros((steps + 1, episodes), dtype=np.int64)
    actions = np.zeros((steps, episodes, n_fish), dtype=np.int64)

    def record(k: int, was_near: np.ndarray) -> np.ndarray:
        poses[k, ..., :2], poses[k, ..., 2] = pool.xy_cm, pool.heading_rad
        err = pool.errors()
        tracking[k], formation_sq[k] = err.tracking_sq_cm2, err.formation_sq_cm2
        near = near_pairs(err.distances_cm, pool.task.body_width_cm)
        onsets[k] = np.sum(near & ~was_near, axis=-1)
        return near

    near = record(0, np.zeros((episodes, n_pairs), dtype=bool))
    iterator = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="sim", unit="step", leave=False, disable=None)
    for k in iterator:
        a = np.asarray(policy.act(obs))
        actions[k] = a
        obs = pool.step(a).obs
        near = record(k + 1, near)
    return [
        EpisodeResult(
            pool.formation(e),
            poses[:, e],
            tracking[:, e],
            formation_sq[:, e],
            onsets[:, e],
            actions[:, e],
            seed + e,
        )
        for e in range(episodes)
    ]


def evaluate_poses(
    formation: Formation,
    xy_cm: np.ndarray,
    heading_rad: np.ndarray,
    actions: np.ndarray,
    seed: int = 0,
    task: TaskConfig | None = None,
) -> EpisodeResult:
    """An EpisodeResult from true poses (T+1, N, 2) and (T+1, N) under one formation, e.g. from a recording."""
    task = task or TaskConfig()
    o = FormationObserver.of_formation(formation, task)
    t = len(xy_cm)
    ring = None if o.ring is None else np.broadcast_to(o.ring, (t, *o.ring.shape[1:]))
    err = step_errors(
        xy_cm,
        np.broadcast_to(o.centre_cm, (t, 2)),
        np.broadcast_to(o.radius_cm, (t,)),
        np.broadcast_to(o.expected_cm, (t, *o.expected_cm.shape[1:])),
        ring,
    )
    near = near_pairs(err.distances_cm, task.body_width_cm)
    onsets = np.concatenate([[0], np.sum(near[1:] & ~near[:-1], axis=-1)])
    poses = np.concatenate([xy_cm, np.asarray(heading_rad)[..., None]], axis=-1)
    return EpisodeResult(formation, poses, err.tracking_sq_cm2, err.formation_sq_cm2, onsets, np.asarray(actions), seed)


def run_episode(policy: Policy, n_fish: int, steps: int, seed: int = 0, **options) -> EpisodeResult:
    """One episode of `run_episodes`."""
    return run_episodes(policy, n_fish, steps, episodes=1, seed=seed, **options)[0]
