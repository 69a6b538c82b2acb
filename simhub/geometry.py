"""Planar geometry of the pool frame: angle wrapping, bearings, and the signed distance to a circle.

The pool frame is right-handed: x to the right along the 300 cm side, y up along the 200 cm
side, origin at a corner, headings in rad counter-clockwise from +x.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: np.ndarray | float, out: np.ndarray | None = None) -> np.ndarray:
    """Wrap angles to [-pi, pi] (floor, not fmod: several times faster on arrays), into `out` if given."""
    a = np.asarray(angle_rad)
    return np.subtract(a, TWO_PI * np.floor((a + np.pi) * (1.0 / TWO_PI)), out=out)


def signed_distance_to_circle(xy_cm: np.ndarray, centre_cm: np.ndarray, radius_cm: np.ndarray | float) -> np.ndarray:
    """Signed distance d_i from points (..., 2) to a circle: positive inside, negative outside."""
    rel = np.asarray(xy_cm) - np.asarray(centre_cm)
    return np.asarray(radius_cm) - np.hypot(rel[..., 0], rel[..., 1])


def bearing(from_xy: np.ndarray, to_xy: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """Angle of the ray from `from_xy` to `to_xy`, relative to `heading_rad`, wrapped."""
    d = np.asarray(to_xy) - np.asarray(from_xy)
    return wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - heading_rad)


def chord_length(radius_cm: np.ndarray | float, central_angle_rad: np.ndarray) -> np.ndarray:
    """Length of the chord that subtends `central_angle_rad` on a circle of `radius_cm`."""
    return 2.0 * np.asarray(radius_cm) * np.abs(np.sin(0.5 * np.asarray(central_angle_rad)))
