"""A small on-board filter: exponential smoothing of a fish's own observation stream (numpy, no torch).

Each step the filtered observation moves a fraction `smoothing` of the way to the new one
(angles along the shorter arc). It cuts the ~4 cm observation noise at the cost of a lag of
about (1 - smoothing) / smoothing steps. Neighbour fields restart from the raw values when a
neighbour changes, seen as a jump in its distance larger than `jump_cm` (the observation
carries no ids, and a filter that used them in simulation would act differently on a robot
that lacks them); expected distances d_hat pass through unfiltered. The same code filters in training and on
the robot, so a policy trained on filtered observations sees them filtered when deployed.
"""

from __future__ import annotations

import numpy as np

from simhub.errors import ShoalError
from simhub.geometry import wrap_angle

_ANGLES = np.array([0, 1, 5, 6, 7, 8])
_DISTANCES = np.array([2, 3, 4])
_NEIGHBOUR_J = np.array([3, 5, 7])  # d_ij, alpha_ij, phi_ij
_NEIGHBOUR_K = np.array([4, 6, 8])


class ObservationFilter:
    """Exponential smoothing of (..., N, 11) observations; state is kept per fish between calls."""

    def __init__(self, smoothing: float, jump_cm: float = 15.0) -> None:
        if not 0.0 < smoothing <= 1.0:
            raise ShoalError(f"smoothing must be in (0, 1], got {smoothing!r}")
        self.smoothing = float(smoothing)
        self.jump_cm = float(jump_cm)
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history (a new episode, a restarted fish)."""
        self.state = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The filtered observation for this step."""
        obs = np.asarray(obs, dtype=np.float64)
        if self.state is None or self.state.shape != obs.shape:
            self.state = obs.copy()
            return self.state.copy()
        a, prev = self.smoothing, self.state
        new = obs.copy()
        new[..., _DISTANCES] = prev[..., _DISTANCES] + a * (obs[..., _DISTANCES] - prev[..., _DISTANCES])
        new[..., _ANGLES] = wrap_angle(prev[..., _ANGLES] + a * wrap_angle(obs[..., _ANGLES] - prev[..., _ANGLES]))
        changed = np.abs(obs[..., 3:5] - prev[..., 3:5]) > self.jump_cm
        for slot, fields in ((0, _NEIGHBOUR_J), (1, _NEIGHBOUR_K)):
            restart = changed[..., slot, None]
            new[..., fields] = np.where(restart, obs[..., fields], new[..., fields])
        self.state = new
        return new.copy()
