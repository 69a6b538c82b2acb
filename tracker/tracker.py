"""Multi-fish tracking: one filterpy EKF per fish on a unicycle state, global-nearest-neighbour association, coasting.

State of a fish: [x cm, y cm, heading rad, speed cm/s, turn rate rad/s]. Motion over dt:
heading turns by w dt, the position moves v dt along the mean course heading + w dt / 2.
A detection measures [x, y, heading] (or [x, y] when it has no heading). Heading residuals
and the heading state are wrapped to [-pi, pi].

Each frame: predict every track; build a cost matrix of Mahalanobis distances between each
track's predicted measurement and each detection, divided by the chi-square gate for its
degrees of freedom (2 or 3); solve it with `scipy.optimize.linear_sum_assignment`; keep
pairs inside the gate. Live tracks are assigned first, then lost tracks get the leftovers
(re-acquisition: their covariance has grown while coasting, so their gate is wide). A track
with no detection coasts on its prediction; after `coast_limit` frames it is reported lost.

Identity is kept by continuity from known start poses (docs/tracker.md: start-up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.optimize import linear_sum_assignment

from simhub.config import ModelConfig
from simhub.errors import ShoalError
from simhub.geometry import wrap_angle
from simhub.wire.messages import TrackedPoses
from tracker.config import TrackerConfig

GATE_2 = 13.82
"""chi-square 99.9% point, 2 degrees of freedom (position only)."""
GATE_3 = 16.27
"""chi-square 99.9% point, 3 degrees of freedom (position and heading)."""
OUTSIDE_POOL_CM = 20.0
"""Detections further than this outside the pool are dropped (counted as 'outside-pool')."""


@dataclass(frozen=True)
class TrackedPose:
    """One fish's filtered pose in one frame."""

    fish: int
    xy_cm: np.ndarray
    """(2,) filtered position."""
    heading_rad: float
    speed_cm_s: float
    covariance_xy_cm2: np.ndarray
    """(2, 2) position covariance."""
    status: str
    """'tracking' (detected this frame), 'coasting' (predicted) or 'lost' (beyond the coast limit)."""


def tracked_poses_message(poses: list[TrackedPose], frame: int, stamp: float) -> TrackedPoses:
    """The TrackedPoses message of a frame's poses."""
    return TrackedPoses(
        frame, stamp, [p.fish for p in poses], [p.xy_cm.tolist() for p in poses], [p.heading_rad for p in poses],
        [p.speed_cm_s for p in poses],
        [[p.covariance_xy_cm2[0, 0], p.covariance_xy_cm2[0, 1], p.covariance_xy_cm2[1, 1]] for p in poses],
        [p.status for p in poses],
    )  # fmt: skip


class FishFilter(ExtendedKalmanFilter):
    """filterpy's EKF with the unicycle motion model and angle-safe heading."""

    def __init__(self, xy_cm, heading_rad: float, config: TrackerConfig) -> None:
        super().__init__(dim_x=5, dim_z=3)
        self.config = config
        self.x = np.array([xy_cm[0], xy_cm[1], heading_rad, 0.0, 0.0])
        self.P = np.diag([25.0, 25.0, 0.2**2, 40.0**2, 2.0**2])
        c, dt = config, config.dt_s
        self.Q = np.diag(
            [c.drift_cm**2, c.drift_cm**2, c.heading_drift_rad**2, c.speed_change_cm_s**2, c.turn_change_rad_s**2]
        )
        self.Q[2, 2] += (c.turn_change_rad_s * dt) ** 2
        self.R = np.diag([c.position_noise_cm**2, c.position_noise_cm**2, c.heading_noise_rad**2])

    def predict_x(self, u=0) -> None:
        """Unicycle motion over one frame; also sets F to its Jacobian at the prior state."""
        x, y, h, v, w = self.x
        dt = self.config.dt_s
        course = h + 0.5 * w * dt
        c, s = np.cos(course), np.sin(course)
        self.F = np.array(
            [
                [1.0, 0.0, -v * dt * s, dt * c, -0.5 * v * dt * dt * s],
                [0.0, 1.0, v * dt * c, dt * s, 0.5 * v * dt * dt * c],
                [0.0, 0.0, 1.0, 0.0, dt],
                [0.0, 0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 1.0],
            ]
        )
        self.x = np.array([x + v * dt * c, y + v * dt * s, float(wrap_angle(np.array(h + w * dt))), v, w])

    def cap(self) -> None:
        """Keep a coasting track's position variance within the pool's scale."""
        m = self.config.max_position_var_cm2
        for i in (0, 1):
            if self.P[i, i] > m:
                scale = np.sqrt(m / self.P[i, i])
                self.P[i, :] *= scale
                self.P[:, i] *= scale


_H3 = np.array([[1.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0], [0, 0, 1.0, 0, 0]])
_H2 = _H3[:2]


def _residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    r = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if len(r) > 2:
        r[2] = float(wrap_angle(np.array(r[2])))
    return r


class Track:
    """One fish's filter and how long it has gone without a detection."""

    def __init__(self, fish: int, xy_cm, heading_rad: float, config: TrackerConfig) -> None:
        self.fish = fish
        self.filter = FishFilter(xy_cm, heading_rad, config)
        self.missed = 0
        self.updated = False
        self.config = config

    @property
    def status(self) -> str:
        """'tracking', 'coasting' or 'lost'."""
        if self.missed == 0:
            return "tracking"
        return "lost" if self.missed > self.config.coast_limit else "coasting"

    def costs(self, z3: np.ndarray, has_heading: np.ndarray) -> np.ndarray:
        """Mahalanobis distance to each detection (D, 3 rows: x, y, heading or 0) over its gate (<= 1 passes)."""
        f = self.filter
        out = np.empty(len(z3))
        for with_heading, gate in ((True, GATE_3), (False, GATE_2)):
            rows = has_heading if with_heading else ~has_heading
            if not rows.any():
                continue
            n = 3 if with_heading else 2
            h = _H3[:n]
            s = h @ f.P @ h.T + f.R[:n, :n]
            r = z3[rows, :n] - (h @ f.x)[None, :]
            if n == 3:
                r[:, 2] = wrap_angle(r[:, 2])
            out[rows] = np.einsum("di,ij,dj->d", r, np.linalg.inv(s), r) / gate
        return out

    def update(self, detection: dict) -> None:
        """Fold one detection into the filter."""
        f = self.filter
        with_heading = detection["heading_rad"] is not None
        n = 3 if with_heading else 2
        h = _H3[:n]
        z = np.array([detection["x_cm"], detection["y_cm"], detection["heading_rad"] or 0.0][:n])
        f.update(z, lambda _x: h, lambda x: h @ x, R=f.R[:n, :n], residual=_residual)
        f.x[2] = float(wrap_angle(np.array(f.x[2])))
        c = self.config  # a fish cannot swim backwards or faster than its fastest action: clamp the estimate
        f.x[3] = min(max(f.x[3], 0.0), c.max_speed_cm_s)
        f.x[4] = min(max(f.x[4], -c.max_turn_rad_s), c.max_turn_rad_s)
        self.missed = 0
        self.updated = True


class Tracker:
    """Tracks a set of fish from unlabelled detections, one frame at a time."""

    def __init__(self, config: TrackerConfig | None = None, pool_cm: tuple[float, float] | None = None) -> None:
        self.config = config or TrackerConfig()
        self.tracks: dict[int, Track] = {}
        model = ModelConfig()
        self.pool_cm = pool_cm or (model.pool_width_cm, model.pool_height_cm)
        """The pool's extent; detections well outside it are dropped."""
        self.dropped: dict[str, int] = {}

    def start(self, fish: int, xy_cm, heading_rad: float) -> None:
        """Begin tracking `fish` at a known pose (start-up, or a fish entering the pool)."""
        if not (np.all(np.isfinite(xy_cm)) and np.isfinite(heading_rad)):
            raise ShoalError(f"start pose of fish {fish} must be finite, got {list(xy_cm)}, {heading_rad}")
        self.tracks[int(fish)] = Track(int(fish), xy_cm, float(heading_rad), self.config)

    def forget(self, fish: int) -> None:
        """Stop tracking `fish` (its controller left)."""
        self.tracks.pop(int(fish), None)

    def _usable(self, d: dict) -> bool:
        margin = OUTSIDE_POOL_CM
        w, h = self.pool_cm
        ok = -margin <= d["x_cm"] <= w + margin and -margin <= d["y_cm"] <= h + margin
        if not ok:
            self.dropped["outside-pool"] = self.dropped.get("outside-pool", 0) + 1
        return ok

    def step(self, detections: list[dict]) -> dict[int, str]:
        """Predict, associate and update with one frame's detections; returns each fish's status."""
        for t in self.tracks.values():
            t.filter.predict()
            t.filter.cap()
            t.updated = False
        dets = [d for d in detections if self._usable(d)]
        free = list(range(len(dets)))
        live = [t for t in self.tracks.values() if t.status != "lost"]
        lost = [t for t in self.tracks.values() if t.status == "lost"]
        for group in (live, lost):
            if not group or not free:
                continue
            z3 = np.array([[dets[j]["x_cm"], dets[j]["y_cm"], dets[j]["heading_rad"] or 0.0] for j in free])
            has_heading = np.array([dets[j]["heading_rad"] is not None for j in free])
            cost = np.array([t.costs(z3, has_heading) for t in group])
            rows, cols = linear_sum_assignment(np.minimum(cost, 1e6))
            taken = set()
            for r, c in zip(rows, cols, strict=True):
                if cost[r, c] <= 1.0:
                    group[r].update(dets[free[c]])
                    taken.add(free[c])
            free = [j for j in free if j not in taken]
        for t in self.tracks.values():
            if not t.updated:
                t.missed += 1  # coasting on the prediction
        return {f: t.status for f, t in self.tracks.items()}

    def poses(self) -> list[TrackedPose]:
        """Every tracked fish's filtered pose, in fish id order."""
        return [
            TrackedPose(
                f,
                t.filter.x[:2].copy(),
                float(t.filter.x[2]),
                float(t.filter.x[3]),
                t.filter.P[:2, :2].copy(),
                t.status,
            )
            for f, t in sorted(self.tracks.items())
        ]
