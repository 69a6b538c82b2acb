"""The exploring controller: the classical law, with random actions held for a while, to record motion data.

Fitting F_s needs every one of the 15 actions, held long enough to see its transient die
out, while the fish stay near their circle (away from the walls, where the motion is not the
robot's own). At each step a fish that is not already exploring starts, with probability
`explore_rate`, a uniformly random action held for 1..`max_hold_steps` steps; otherwise it
follows the classical controller. Each fish draws from its own generator keyed by (seed, fish id),
so a recorded run replays action for action (`shoal replay verify`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from agents.classical import ClassicalController
from simhub.actions import N_ACTIONS
from simhub.errors import ShoalError


@dataclass
class ExploringController:
    """Classical control with held random actions; stateful per fish, `reset` starts afresh."""

    explore_rate: float = 0.05
    """Probability per step that a fish starts a random action."""
    max_hold_steps: int = 10
    """A random action is held for 1..max_hold_steps steps (uniform)."""
    seed: int = 0
    """Seed of the exploration; fish f draws from generator (seed, f)."""
    classical: ClassicalController = field(default_factory=ClassicalController)
    takes_fish_ids: ClassVar[bool] = True
    """`act` takes the fish ids, so each fish process explores on its own generator."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.explore_rate <= 1.0:
            raise ShoalError(f"explore_rate must be within [0, 1], got {self.explore_rate!r}")
        if int(self.max_hold_steps) != self.max_hold_steps or self.max_hold_steps < 1:
            raise ShoalError(f"max_hold_steps must be an integer >= 1, got {self.max_hold_steps!r}")
        self.reset()

    @property
    def name(self) -> str:
        """The policy name every command accepts."""
        return "explore"

    def reset(self) -> None:
        """Forget every fish's generator and held action."""
        self._rng: dict[int, np.random.Generator] = {}
        self._held: dict[int, tuple[int, int]] = {}

    def act(self, obs: np.ndarray, fish_ids=None) -> np.ndarray:
        """Action indices (..., N) for observations (..., N, 11); fish k of the N is fish_ids[k] (default k)."""
        obs = np.asarray(obs, dtype=float)
        actions = self.classical.act(obs)
        n = obs.shape[-2]
        ids = range(n) if fish_ids is None else [int(i) for i in fish_ids]
        flat = actions.reshape(-1, n)
        for b in range(flat.shape[0]):
            for k, fish in enumerate(ids):
                key = (b, fish)
                rng = self._rng.get(key)
                if rng is None:
                    rng = self._rng[key] = np.random.default_rng([self.seed, fish, b])
                action, left = self._held.get(key, (0, 0))
                if left == 0 and rng.random() < self.explore_rate:
                    action, left = int(rng.integers(N_ACTIONS)), int(rng.integers(1, self.max_hold_steps + 1))
                if left > 0:
                    flat[b, k] = action
                    self._held[key] = (action, left - 1)
        return flat.reshape(actions.shape)
