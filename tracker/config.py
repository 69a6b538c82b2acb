"""The tracker's noise levels and limits (no filterpy here: the command line reads these defaults)."""

from __future__ import annotations

from dataclasses import dataclass

from simhub.actions import STEP_HZ
from simhub.errors import require_non_negative


@dataclass(frozen=True)
class TrackerConfig:
    """Noise levels and limits of the tracker; each is a `shoal tracker` option."""

    dt_s: float = 1.0 / STEP_HZ
    """Time between frames: the camera runs at the control rate."""
    position_noise_cm: float = 2.85
    """Per-axis standard deviation of a detected position (e_O: magnitude N(4, 0.5) in a uniform direction)."""
    heading_noise_rad: float = 0.1
    """Standard deviation of a detected heading."""
    speed_change_cm_s: float = 5.0
    """Standard deviation of the change of speed in one frame (the policy switches speed levels)."""
    turn_change_rad_s: float = 0.5
    """Standard deviation of the change of turn rate in one frame (the policy switches turns)."""
    drift_cm: float = 0.4
    """Per-axis standard deviation of unmodelled position change per frame (e_M)."""
    heading_drift_rad: float = 0.01
    """Unmodelled heading change per frame."""
    max_speed_cm_s: float = 60.0
    """Speeds are held in [0, this]: Table I's fastest action moves 1.67 cm a step (42 cm/s)."""
    max_turn_rad_s: float = 2.0
    """Turn rates are held in [-this, this]: Table I's sharpest turn is 0.048 rad a step (1.2 rad/s)."""
    observation_dither_cm: float = 4.0
    """Mean magnitude of the dither added to each filtered position before the observation is computed, cm, in a
    uniform direction (e_O's: N(4, 0.5) cm). The controllers were tuned and trained under e_O and choose among
    discrete turns; on exact positions they settle on biased orbits (docs/tracker.md, "Dither"). 0: none."""
    observation_dither_std_cm: float = 0.5
    """Standard deviation of that magnitude, cm."""
    coast_limit: int = 25
    """Frames without a detection after which a fish is reported lost (25 = 1 s)."""
    max_position_var_cm2: float = 1e4
    """Cap on a coasting track's position variance (a lost fish is somewhere in the pool)."""

    def __post_init__(self) -> None:
        require_non_negative("observation_dither_cm", self.observation_dither_cm)
        require_non_negative("observation_dither_std_cm", self.observation_dither_std_cm)
