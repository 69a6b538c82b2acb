"""The classical controller: pure pursuit of the traction point for heading, spacing error for speed.

No learning; the reference every learned policy is compared with. It reads only the 11
observation values, like every policy, so it runs wherever a learned policy runs.

Heading: pure pursuit of q_i asks for the path curvature kappa = 2 sin(beta_i) / R_E (on the
circle with alpha_i = 0 this is exactly 1 / R_C); the turn whose Table-I heading change per
step is closest to kappa * delta_p is chosen at the chosen speed level.
Speed: the spacing error e_i = sum_j w_ij (d_ij - d_hat_ij), with w_ij = clip(g cos phi_ij, -1, 1)
(+1 for a neighbour ahead, -1 behind): a gap ahead too large or a neighbour behind too close
means speed up; e_i > +band picks the high speed, e_i < -band the low one, else the middle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from simhub.actions import DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, TURNS, heading_change_rad
from simhub.errors import ShoalError, require_positive


@dataclass(frozen=True)
class ClassicalController:
    """Decentralised circle-formation law on the 11-value observation; `act` is a pure function."""

    perceptual_radius_cm: float = 40.0
    """R_E the observations were computed with (simhub.TaskConfig.perceptual_radius_cm)."""
    pursuit_gain: float = 1.0
    """Multiplies the pure-pursuit curvature."""
    spacing_band_cm: float = 3.0
    """Half-width of the spacing error band in which the middle speed is kept."""
    band_speed_level: int = 1
    """The speed level kept inside the band: 1, the middle (the law); 0 or 2 only to measure what the middle level
    buys (benchmarks/speed_in_formation.py --band-level)."""
    ahead_gain: float = 3.0
    """g in w_ij = clip(g cos phi_ij, -1, 1): how sharply 'ahead' and 'behind' are told apart."""
    left_turn_negative: bool = True
    """Table I's sign convention, as in simhub.ModelConfig."""
    takes_fish_ids: ClassVar[bool] = False
    """Every fish runs the same law: `act` needs no fish ids."""

    def __post_init__(self) -> None:
        require_positive("perceptual_radius_cm", self.perceptual_radius_cm)
        require_positive("pursuit_gain", self.pursuit_gain)
        require_positive("spacing_band_cm", self.spacing_band_cm)
        require_positive("ahead_gain", self.ahead_gain)
        if self.band_speed_level not in (0, 1, 2):
            raise ShoalError(f"band_speed_level must be 0, 1 or 2 (low, middle, high), got {self.band_speed_level!r}")

    @property
    def name(self) -> str:
        """The policy name every command accepts."""
        return "classical"

    def reset(self) -> None:
        """Nothing to forget: the law is a pure function of the observation."""

    def spacing_error_cm(self, obs: np.ndarray) -> np.ndarray:
        """e_i (...,) of observations (..., 11): sum_j w_ij (d_ij - d_hat_ij), w_ij = clip(g cos phi_ij, -1, 1), cm."""
        obs = np.asarray(obs, dtype=float)
        w_j = np.clip(self.ahead_gain * np.cos(obs[..., 7]), -1.0, 1.0)
        w_k = np.clip(self.ahead_gain * np.cos(obs[..., 8]), -1.0, 1.0)
        return w_j * (obs[..., 3] - obs[..., 9]) + w_k * (obs[..., 4] - obs[..., 10])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action indices (...,) for observations (..., 11)."""
        obs = np.asarray(obs, dtype=float)
        n_turns = len(TURNS)
        spacing_error = self.spacing_error_cm(obs)
        band = self.spacing_band_cm
        speed = np.where(spacing_error > band, 2, np.where(spacing_error < -band, 0, self.band_speed_level))

        curvature = self.pursuit_gain * 2.0 * np.sin(obs[..., 1]) / self.perceptual_radius_cm
        options = speed[..., None] * n_turns + np.arange(n_turns)
        dpsi_options = heading_change_rad(DELTA_ALPHA_TABLE_RAD, self.left_turn_negative)[options]
        wanted = curvature[..., None] * DELTA_P_CM[options]
        turn = np.argmin(np.abs(dpsi_options - wanted), axis=-1)
        return (speed * n_turns + turn).astype(np.int64)
