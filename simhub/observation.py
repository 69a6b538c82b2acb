"""The one observation code: poses and a formation to each fish's 11-value observation and reward.

The simulator (observed, noisy poses) and the tracker (filtered camera poses) both observe
through a `FormationObserver` (`observe`, or `observe_planes` on poses held as planes, which
every observation goes through); nothing else computes an observation. Layout, in the paper's order:

    [alpha_i, beta_i, d_i, d_ij, d_ik, alpha_ij, alpha_ik, phi_ij, phi_ik, d_hat_ij, d_hat_ik]

alpha_i: heading relative to the circle's tangent at the projection P_i, pointing in the
travel direction; beta_i: bearing of the traction point q_i relative to the heading; d_i:
signed distance to the circle, > 0 inside (cm); j, k: the two neighbours; d_ij: distance
(cm); alpha_ij = heading_j - heading_i; phi_ij: bearing of j relative to i's heading;
d_hat_ij: expected distance (cm). Angles in rad, wrapped to [-pi, pi], CCW positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from simhub.geometry import TWO_PI, chord_length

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
    d = np.asarray(distances_cm)
    n = d.shape[-1]
    pairs = _neighbour_planes(d.reshape(-1, n, n))
    return np.ascontiguousarray(np.moveaxis(pairs, 0, -1)).reshape(d.shape[:-1] + (2,))


_OTHERS_OF_3 = np.array([[1, 2], [0, 2], [0, 1]]).T[:, None, :]
"""(2, 1, 3): the two others of each fish of three, lower index first."""
_PAIR_CELLS_OF_3 = (np.arange(3) * 3 + _OTHERS_OF_3[:, 0, :]).copy()
"""(2, 3): where fish i's distances to its two others sit in its flattened 3 x 3 distance matrix."""


def _neighbour_planes(distances_cm: np.ndarray, grids: _Grids | None = None) -> np.ndarray:
    """(2, B, N) `nearest_neighbours` from (B, N, N) distances: the closest of each fish, then the second."""
    n_envs, n, _ = distances_cm.shape
    if n == 2:
        return (grids or _index_grids(n_envs, 2)).two_fish
    if n == 3:
        # The two others of fish i are fixed; only their order depends on the distances.
        grids = grids or _index_grids(n_envs, 3)
        d = distances_cm.reshape(n_envs, 9).take(_PAIR_CELLS_OF_3, axis=1)
        swap = (d[:, 1] < d[:, 0]).take(grids.own_cells)  # (2, B, 3): the same for both places
        return grids.others_of_3 + grids.swapped_minus_others_of_3 * swap
    d = distances_cm.copy()
    d.reshape(n_envs, n * n)[:, :: n + 1] = np.inf
    return d.argsort(axis=-1, kind="stable")[..., :2].transpose(2, 0, 1).copy()


class _Grids(NamedTuple):
    """Index arrays of B environments of N fish, all (2, B, N) (or (2, B, 2), (2, B, 3)): operands of one shape
    are what a numpy call costs least on at small B, so nothing below is broadcast."""

    pair_cells: np.ndarray
    """Where row [b, i] of a (B, N, N) array starts in its flattened form."""
    fish_cells: np.ndarray
    """Where environment b starts in a flattened (B, N) array."""
    own_cells: np.ndarray
    """Where fish [b, i] sits in a flattened (B, N) array."""
    two_fish: np.ndarray
    """The neighbours of two fish (each the other, twice)."""
    others_of_3: np.ndarray
    """The two others of each fish of three, lower index first."""
    swapped_minus_others_of_3: np.ndarray


@lru_cache(maxsize=32)
def _index_grids(n_envs: int, n_fish: int) -> _Grids:
    """The `_Grids` of B environments of N fish, made once."""
    shape = (2, n_envs, n_fish)
    fish_cells = np.broadcast_to(np.arange(n_envs)[None, :, None] * n_fish, shape)
    own_cells = fish_cells + np.arange(n_fish)
    others = np.broadcast_to(_OTHERS_OF_3, (2, n_envs, 3))
    grids = _Grids(
        own_cells * n_fish,
        fish_cells.copy(),
        own_cells,
        np.ascontiguousarray(np.broadcast_to(np.array([1, 0]), (2, n_envs, 2))),
        others.copy(),
        others[::-1] - others,
    )
    for a in grids:
        a.setflags(write=False)
    return grids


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
    observer = FormationObserver(
        np.asarray(centre_cm, dtype=float), np.asarray(radius_cm, dtype=float), np.asarray(expected_cm),
        neighbours, perceptual_radius_cm, direction,
    )  # fmt: skip
    return observer.observe(xy_cm, heading_rad)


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

    def __post_init__(self) -> None:
        # Shaped once per formation, not once per step: at B = 1 a numpy call costs more than its arithmetic.
        # Every operand full size, (B, N) or (2, B, N): broadcasting costs a small call several times its arithmetic.
        n_envs, n_fish = self.expected_cm.shape[:2]
        radius = np.ascontiguousarray(np.broadcast_to(self.radius_cm[:, None], (n_envs, n_fish)))
        shaped = {
            "_centre_xy": np.ascontiguousarray(np.broadcast_to(self.centre_cm.T[:, :, None], (2, n_envs, n_fish))),
            "_radius": radius,
            "_radius_sq": radius**2,
            "_two_radius": 2.0 * radius,
            "_radius_xy": np.stack([radius, radius]),
            "_expected": np.ascontiguousarray(self.expected_cm),
            "_ring": None if self.ring is None else np.ascontiguousarray(np.moveaxis(self.ring, -1, 0)),
        }
        for name, value in shaped.items():
            object.__setattr__(self, name, value)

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
        """Each fish's observation from poses (B, N, 2) cm and (B, N) rad (`observe` says what it computes)."""
        poses = np.concatenate([np.moveaxis(np.asarray(xy_cm, dtype=float), -1, 0), np.asarray(heading_rad)[None]])
        planes, pairs = self.observe_planes(poses)
        return Observation(planes.transpose(1, 2, 0).copy(), pairs.transpose(1, 2, 0).copy())

    def observe_planes(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`observe` from poses as planes (3, B, N): x cm, y cm, heading rad. Returns the values as (11, B, N)
        planes and the neighbours as (2, B, N).

        Planes keep the operands of a numpy call contiguous and of one shape, which is what a call costs
        least on at B = 1; each value is the same arithmetic on the same operands, element by element, at any B.
        """
        poses = np.ascontiguousarray(poses, dtype=float)
        xy, heading = poses[:2], poses[2]
        n_envs, n_fish = heading.shape
        values = np.empty((OBS_SIZE, n_envs, n_fish))
        angles = np.empty((6, n_envs, n_fish))  # before wrapping: alpha_i, beta_i, alpha_ij, alpha_ik, phi_ij, phi_ik
        rel = xy - self._centre_xy
        rho = np.hypot(rel[0], rel[1])
        if rho.min() > _MIN_RADIUS_CM:  # no fish at the centre (nor NaN): no fallback to pick
            gamma, rho_safe = np.arctan2(rel[1], rel[0]), rho
        else:
            gamma = np.where(rho > _MIN_RADIUS_CM, np.arctan2(rel[1], rel[0]), heading)
            rho_safe = np.maximum(rho, _MIN_RADIUS_CM)
        np.subtract(self._radius, rho, out=values[2])
        np.subtract(heading, gamma + self.direction * 0.5 * np.pi, out=angles[0])

        # (2 rho) R and rho (2 R) are the same product: doubling is exact.
        cos_delta = (rho_safe**2 + self._radius_sq - self.perceptual_radius_cm**2) / (rho_safe * self._two_radius)
        delta = np.zeros((n_envs, n_fish))
        np.arccos(cos_delta, out=delta, where=np.abs(cos_delta) <= 1.0)  # 0 where the circles do not meet
        if self.direction == 1:
            q_angle = gamma + delta
        elif self.direction == -1:
            q_angle = gamma - delta
        else:
            q_angle = gamma + self.direction * delta
        to_q = np.empty((2, n_envs, n_fish))
        np.cos(q_angle, out=to_q[0])
        np.sin(q_angle, out=to_q[1])
        to_q *= self._radius_xy
        to_q += self._centre_xy  # q_i
        to_q -= xy
        np.subtract(np.arctan2(to_q[1], to_q[0]), heading, out=angles[1])

        to_other = poses[:, :, None, :] - poses[:, :, :, None]  # [:, b, i, j]: pose_j - pose_i, x, y and heading
        distances = np.hypot(to_other[0], to_other[1])
        grids = _index_grids(n_envs, n_fish)
        pairs = _neighbour_planes(distances, grids) if self._ring is None else self._ring
        cells = pairs + grids.pair_cells  # (2, B, N): [k, b, i] indexes neighbour k of fish i in (B, N, N)
        values[3:5] = distances.take(cells)
        values[9:11] = self._expected.take(cells)
        to_nb = to_other.reshape(3, -1).take(cells, axis=1)
        angles[2:4] = to_nb[2]
        np.subtract(np.arctan2(to_nb[1], to_nb[0]), heading.take(grids.own_cells), out=angles[4:6])

        turns = angles + np.pi  # wrap_angle's arithmetic, once for the six angles
        turns *= 1.0 / TWO_PI
        np.floor(turns, out=turns)
        turns *= TWO_PI
        np.subtract(angles[:2], turns[:2], out=values[:2])
        np.subtract(angles[2:], turns[2:], out=values[5:9])
        return values, pairs


def reward(obs: np.ndarray, tracking_weight: float = 1.0) -> np.ndarray:
    """r_i = -w |d_i| - sum_{j in N_i} |d_ij - d_hat_ij| from (..., 11) observations (the paper: w = 1).

    Each gap enters the team reward sum_i r_i twice (in r_i and in r_j): at w = 1 a fish that
    leaves the circle to ease its two gaps gains up to 4 cm of reward per cm it gives up (docs/learning.md).
    """
    return reward_of_planes(np.moveaxis(np.asarray(obs), -1, 0), tracking_weight)


def reward_of_planes(
    planes: np.ndarray,
    tracking_weight: float = 1.0,
    proximity_weight: float = 0.0,
    proximity_cm: float = 14.0,
    gap_huber_cm: float = 0.0,
    gap_dead_band_cm: float = 0.0,
) -> np.ndarray:
    """`reward` from observations as planes (11, ...), as `FormationObserver.observe_planes` gives them.

    proximity_weight > 0 adds the crowding term -c sum_j max(0, min(proximity_cm, d_hat_ij) - d_ij): a
    neighbour closer than both its target distance and proximity_cm costs more than one as far beyond it
    (simhub.TaskConfig; the paper's reward is c = 0). gap_huber_cm = delta > 0 charges each gap error g as
    g^2 / (2 delta) within delta and |g| - delta / 2 beyond (the paper: |g|); gap_dead_band_cm = b > 0 first
    charges max(0, |g| - b).
    """
    gaps = np.abs(planes[3:5] - planes[9:11])
    if gap_dead_band_cm:
        gaps = np.maximum(gaps - gap_dead_band_cm, 0.0)
    if gap_huber_cm:
        gaps = np.where(gaps <= gap_huber_cm, gaps * gaps / (2.0 * gap_huber_cm), gaps - gap_huber_cm / 2.0)
    r = -tracking_weight * np.abs(planes[2]) - gaps[0] - gaps[1]
    if proximity_weight:
        crowding = np.minimum(planes[9:11], proximity_cm) - planes[3:5]
        r -= proximity_weight * np.maximum(crowding, 0.0).sum(axis=0)
    return r
