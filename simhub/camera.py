"""The simulated overhead camera: noisy, unlabelled detections from true poses, and the error of those detections.

A detection of fish i is its true position plus the paper's observation error e_O (a
magnitude N(4, 0.5) cm in a uniform direction, as for the hub's observations), its heading
plus N(0, heading_noise_std_rad) (or none), and a confidence. Each frame, each fish is
missed with probability `miss_rate`; Poisson(false_positive_rate x N) clutter detections
appear uniformly in the pool; the order is shuffled. All draws come from the counter-based
noise keyed by (seed, episode, step, fish id, channel), so a frame is a pure function of
the run's seed and the true poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simhub import noise
from simhub.config import ModelConfig
from simhub.errors import ShoalError, require_non_negative
from simhub.geometry import TWO_PI, wrap_angle

_CAMERA_CHANNELS = (10, 11, 12, 13, 14, 15)
_CLUTTER_LANE = noise.EPISODE_LANE + 1
MAX_CLUTTER = 64
"""At most this many false detections in one frame."""


@dataclass(frozen=True)
class CameraConfig:
    """What the simulated camera gets wrong; every rate is a command-line option of `shoal hub`."""

    heading_noise_std_rad: float = 0.1
    """Zero-mean Gaussian error of a detected heading."""
    heading_missing_rate: float = 0.0
    """Fraction of detections that come without a heading."""
    miss_rate: float = 0.05
    """Probability that a fish is not detected in a frame."""
    false_positive_rate: float = 0.01
    """Expected false detections per frame, per fish in the pool."""
    shuffle: bool = True
    """Detections come in random order (a camera does not know who is who)."""

    def __post_init__(self) -> None:
        require_non_negative("heading_noise_std_rad", self.heading_noise_std_rad)
        for name in ("heading_missing_rate", "miss_rate", "false_positive_rate"):
            value = require_non_negative(name, getattr(self, name))
            if name != "false_positive_rate" and value > 1:
                raise ShoalError(f"{name} must be a probability in [0, 1], got {value!r}")


def camera_frame(
    seed: int,
    episode: int,
    step: int,
    fish_ids: np.ndarray,
    xy_cm: np.ndarray,
    heading_rad: np.ndarray,
    camera: CameraConfig,
    model: ModelConfig,
) -> tuple[list[dict], list[int | None]]:
    """The detections of one frame, and for each the fish it shows (None for clutter; not sent)."""
    ids = np.asarray(fish_ids, dtype=np.int64)
    key = noise.step_keys(np.array([seed]), np.array([episode]), np.array([step], dtype=np.uint64))
    u = noise.uniforms(key, noise.lane_keys(ids, _CAMERA_CHANNELS))[0] if len(ids) else np.zeros((0, 6))
    n_mag, n_heading = noise.box_muller(u[:, 0], u[:, 1])
    magnitude = model.obs_noise_mean_cm + model.obs_noise_std_cm * n_mag
    direction = TWO_PI * u[:, 2]
    det_xy = xy_cm + magnitude[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=-1)
    det_heading = wrap_angle(heading_rad + camera.heading_noise_std_rad * n_heading)
    seen = u[:, 3] >= camera.miss_rate
    no_heading = u[:, 4] < camera.heading_missing_rate
    confidence = 0.7 + 0.3 * u[:, 5]
    detections: list[dict] = []
    truth: list[int | None] = []
    for i in np.flatnonzero(seen):
        detections.append(
            {
                "x_cm": float(det_xy[i, 0]),
                "y_cm": float(det_xy[i, 1]),
                "heading_rad": None if no_heading[i] else float(det_heading[i]),
                "confidence": float(confidence[i]),
            }
        )
        truth.append(int(ids[i]))
    # Clutter: a Poisson count by inverse CDF, then uniform positions and low confidences.
    c = noise.uniforms(key, noise.lane_keys(np.array([_CLUTTER_LANE]), tuple(range(1 + 4 * MAX_CLUTTER))))[0, 0]
    rate = camera.false_positive_rate * max(len(ids), 1)
    count, p, cdf = 0, np.exp(-rate), np.exp(-rate)
    while c[0] > cdf and count < MAX_CLUTTER:
        count += 1
        p *= rate / count
        cdf += p
    for k in range(count):
        cu = c[1 + 4 * k : 5 + 4 * k]
        detections.append(
            {
                "x_cm": float(cu[0] * model.pool_width_cm),
                "y_cm": float(cu[1] * model.pool_height_cm),
                "heading_rad": float(TWO_PI * cu[2] - np.pi),
                "confidence": float(0.3 + 0.5 * cu[3]),
            }
        )
        truth.append(None)
    if camera.shuffle and len(detections) > 1:
        order = np.argsort(_order_keys(key, len(detections)))
        detections = [detections[j] for j in order]
        truth = [truth[j] for j in order]
    return detections, truth


def _order_keys(key: np.ndarray, n: int) -> np.ndarray:
    """n uniforms for shuffling a frame's detections."""
    return noise.uniforms(key, noise.lane_keys(np.array([_CLUTTER_LANE + 1]), tuple(range(n))))[0, 0]


class CameraError:
    """The simulated camera's own position error: each true detection against its fish's true position."""

    def __init__(self) -> None:
        self.squared_cm2: list[float] = []
        self.frames = 0

    def add(self, detections: list[dict], truth: list[int | None], true_xy: dict[int, np.ndarray]) -> None:
        """The error of every true detection of a frame (clutter, whose truth is None, is skipped)."""
        self.frames += 1
        for d, f in zip(detections, truth, strict=True):
            if f is not None:
                self.squared_cm2.append(float(np.sum((np.array([d["x_cm"], d["y_cm"]]) - true_xy[f]) ** 2)))

    def summary(self) -> dict:
        """{"frames", "detections", "raw_rmse_cm"}: the RMS position error of the detections, before any tracker."""
        rms = float(np.sqrt(np.mean(self.squared_cm2))) if self.squared_cm2 else None
        return {"frames": self.frames, "detections": len(self.squared_cm2), "raw_rmse_cm": rms}
