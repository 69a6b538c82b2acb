"""The one observation code: poses and a formation to each fish's 11-value observation and reward.

The simulator (observed, noisy poses) and the tracker (filtered camera poses) both call
`observe`; nothing else computes an observation. Layout, in the paper's order:

    [alpha_i, beta_i, d_i, d_ij, d_ik, alpha_ij, alpha_ik, phi_ij, phi_ik, d_hat_ij, d_hat_ik]

alpha_i: heading relative to the circle's tangent at the projection P_i, pointing in the
travel direction; beta_i: bearing of the traction point q_i relative to the heading; d_i:
signed distance to the circle, > 0 inside (cm); j, k: the two neighbours; d_ij: distance
(cm); alpha_ij = heading_j - heading_i; phi_ij: bearing of j relative to i's heading;
d_hat_ij: expected distance (cm). Angles in rad, wrapped to [-pi, pi], CCW positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from simhub.geometry import bearing, chord_length, wrap_angle

if TYPE_CHECKING:
    from simhub.config import TaskConfig
    from simhub.formation import Formation

OBS_LAYOUT_VERSION = 1
"""Bumped whenever the meaning or order of the observation values changes."""
OBS_FIELDS = (
    "alpha_i",
    "beta_i",
    "d_i",
    "d_ij",
    "d_ik",
    "alpha_ij",
    "alpha_ik",
    "phi_ij",
    "phi_ik",
    "d_hat_ij",
    "d_hat_ik",
)
OBS_SIZE = len(OBS_FIELDS)

_MIN_RADIUS_CM = 1e-9


class Observation(NamedTuple):
    """Observations (B, N, 11) and the neighbour indices (B, N, 2) they were computed with."""

    values: np.ndarray
    neighbours: np.ndarray


def pairwise_distances(xy_cm: np.ndarray) -> np.ndarray:
    """(B, N, N) distances between the fish of each environment."""
    diff = xy_cm[..., :, None, :] - xy_cm[..., None, :, :]
    return np.hypot(diff[..., 0], diff[..., 1])


def nearest_neighbours(distances_cm: np.ndarray) -> np.ndarray:
    """(B, N, 2) indices of each fish's two closest fish, closest first (ties by lower index).

    With two fish the single other fish fills both places.
    """
    n = distances_cm.shape[-1]
    if n == 2:
        other = np.broadcast_to(np.array([[1, 1], [0, 0]]), distances_cm.shape[:-2] + (2, 2))
        return np.ascontiguousarray(other)
    d = distances_cm.copy()
    idx = np.arange(n)
    d[..., idx, idx] = np.inf
    if n == 3:
        # The two others of fish i are fixed; only their order depends on the distances.
        others = np.array([[1, 2], [0, 2], [0, 1]])
        d_first = np.take_along_axis(d, np.broadcast_to(others[:, :1], d.shape[:-1] + (1,)), axis=-1)[..., 0]
        d_second = np.take_along_axis(d, np.broadcast_to(others[:, 1:], d.shape[:-1] + (1,)), axis=-1)[..., 0]
        swap = d_second < d_first
        pairs = np.broadcast_to(others, d.shape[:-1] + (2,))
        return np.where(swap[..., None], pairs[..., ::-1], pairs)
    return np.argsort(d, axis=-1, kind="stable")[..., :2]


def observe(
    xy_cm: np.ndarray,
    heading_rad: np.ndarray,
    centre_cm: np.ndarray,
    radius_cm: np.ndarray,
    expected_cm: np.ndarray,
    perceptual_radius_cm: float,
    direction: int = 1,
    neighbours: np.ndarray | None = None,
) -> Observation:
    """Each fish's observation from (observed) poses and the formation.

    xy_cm (B, N, 2), heading_rad (B, N), centre_cm (B, 2), radius_cm (B,), expected_cm
    (B, N, N); direction +1 for counter-clockwise travel, -1 for clockwise. `neighbours`
    (B, N, 2) fixes the neighbours (ring order); by default they are the two nearest.

    The traction point q_i is where the perceptual circle of radius R_E around the fish
    meets the target circle, on the side ahead in the travel direction. When the circles do
    not meet (|d_i| > R_E, or R_E > R_C and the fish is near the centre) q_i is the
    projection P_i, the limit of the meeting point as |d_i| grows to R_E.
    """
    rel = xy_cm - centre_cm[:, None, :]
    rho = np.hypot(rel[..., 0], rel[..., 1])
    radius = radius_cm[:, None]
    gamma = np.where(rho > _MIN_RADIUS_CM, np.arctan2(rel[..., 1], rel[..., 0]), heading_rad)
    d_i = radius - rho
    alpha_i = wrap_angle(heading_rad - (gamma + direction * 0.5 * np.pi))

    rho_safe = np.maximum(rho, _MIN_RADIUS_CM)
    cos_delta = (rho_safe**2 + radius**2 - perceptual_radius_cm**2) / (2.0 * rho_safe * radius)
    in_reach = np.abs(cos_delta) <= 1.0
    delta = np.where(in_reach, np.arccos(np.clip(cos_delta, -1.0, 1.0)), 0.0)
    q_angle = gamma + direction * delta
    q_xy = centre_cm[:, None, :] + radius[..., None] * np.stack([np.cos(q_angle), np.sin(q_angle)], axis=-1)
    beta_i = bearing(xy_cm, q_xy, heading_rad)

    distances = pairwise_distances(xy_cm)
    nb = nearest_neighbours(distances) if neighbours is None else neighbours
    b = np.arange(xy_cm.shape[0])[:, None, None]
    nb_xy = xy_cm[b, nb]
    own_heading = heading_rad[..., None]
    values = np.empty(xy_cm.shape[:2] + (OBS_SIZE,))
    values[..., 0] = alpha_i
    values[..., 1] = beta_i
    values[..., 2] = d_i
    values[..., 3:5] = np.take_along_axis(distances, nb, axis=-1)
    values[..., 5:7] = wrap_angle(heading_rad[b, nb] - own_heading)
    values[..., 7:9] = bearing(xy_cm[..., None, :], nb_xy, own_heading)
    values[..., 9:11] = np.take_along_axis(expected_cm, nb, axis=-1)
    return Observation(values, nb)


@dataclass(frozen=True)
class FormationObserver:
    """What an observation depends on besides the poses, for B environments: the target circle, d_hat_ij,
    the neighbour rule, R_E and the travel direction. `Pool` and the tracker both observe through one."""

    centre_cm: np.ndarray
    """(B, 2) target circle centres."""
    radius_cm: np.ndarray
    """(B,) target radii R_C."""
    expected_cm: np.ndarray
    """(B, N, N) expected distances d_hat_ij: the chords between the slots."""
    ring: np.ndarray | None
    """(B, N, 2) slot neighbours ahead and behind ('ring' rule), or None for the two nearest (the paper)."""
    perceptual_radius_cm: float
    direction: int
    """+1 counter-clockwise travel, -1 clockwise."""

    @classmethod
    def of(
        cls, centre_cm: np.ndarray, radius_cm: np.ndarray, slot_angles_rad: np.ndarray, task: TaskConfig
    ) -> FormationObserver:
        """The observer of B formations: centres (B, 2), radii (B,), slot angles (B, N)."""
        from simhub.formation import ring_neighbours

        slots = np.asarray(slot_angles_rad, dtype=float)
        radius = np.asarray(radius_cm, dtype=float)
        expected = chord_length(radius[:, None, None], slots[:, :, None] - slots[:, None, :])
        ring = ring_neighbours(slots, task.direction_sign) if task.neighbours == "ring" else None
        return cls(
            np.asarray(centre_cm, dtype=float), radius, expected, ring, task.perceptual_radius_cm, task.direction_sign
        )

    @classmethod
    def of_formation(cls, formation: Formation, task: TaskConfig) -> FormationObserver:
        """The observer of one formation (B = 1)."""
        return cls.of(
            np.asarray([formation.centre_cm]),
            np.asarray([formation.radius_cm]),
            np.asarray([formation.slot_angles_rad]),
            task,
        )

    def observe(self, xy_cm: np.ndarray, heading_rad: np.ndarray) -> Observation:
        """Each fish's observation from poses (B, N, 2) cm and (B, N) rad."""
        return observe(
            xy_cm,
            heading_rad,
            self.centre_cm,
            self.radius_cm,
            self.expected_cm,
            self.perceptual_radius_cm,
            self.direction,
            self.ring,
        )


def reward(obs: np.ndarray, tracking_weight: float = 1.0) -> np.ndarray:
    """r_i = -w |d_i| - sum_{j in N_i} |d_ij - d_hat_ij| from (..., 11) observations (the paper: w = 1).

    Each gap enters the team reward sum_i r_i twice (in r_i and in r_j): at w = 1 a fish that
    leaves the circle to ease its two gaps gains up to 4 cm of reward per cm it gives up (docs/learning.md).
    """
    return (
        -tracking_weight * np.abs(obs[..., 2]) - np.abs(obs[..., 3] - obs[..., 9]) - np.abs(obs[..., 4] - obs[..., 10])
    )
