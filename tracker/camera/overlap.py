"""Robots that touch or overlap in the image: one body fitted at each head marker of a merged blob.

Each robot carries one white disc on its axis, `marker_offset_cm` ahead of its centre, so a blob
with k discs holds k robots. For each disc the body's direction is searched: the body outline
(its known size) is placed with the disc where the markings put it, at every direction, and
scored by how much of its inside is dark in this blob minus how much of a ring just outside it
is (the ring makes the score peak sharply at the right direction; a neighbour touching it
lowers every direction alike). Coarse 5 degree steps, then 0.5 and 0.05 degrees around the best;
the middle of the best plateau wins. A body scored below `MIN_INSIDE` is not reported.
"""

from __future__ import annotations

import math

import numpy as np

MIN_INSIDE = 0.85
"""At least this fraction of a fitted body's inside must be dark (the rest: under its neighbour's disc)."""
RING_CM = 2.5
"""The outside ring lies this far beyond the body's outline."""
_STEPS_DEG = ((5.0, 36), (0.5, 12), (0.05, 12))
"""(step, half-width in steps) of the coarse search and its two refinements."""


def _samples(length_cm: float, width_cm: float) -> tuple[np.ndarray, np.ndarray]:
    """Points inside the body outline and on a ring outside it, in the body frame (x along the axis), cm."""
    u, v = np.meshgrid(np.linspace(-0.47, 0.47, 13) * length_cm, np.linspace(-0.35, 0.35, 3) * width_cm)
    inside = np.stack([u.ravel(), v.ravel()], axis=-1)
    inside = inside[(2 * inside[:, 0] / length_cm) ** 2 + (2 * inside[:, 1] / width_cm) ** 2 <= 0.9]
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([(length_cm / 2 + RING_CM) * np.cos(t), (width_cm / 2 + RING_CM) * np.sin(t)], axis=-1)
    return inside, ring


class MarkerFit:
    """Fits bodies at markers inside one blob's mask (pixels of the blob, 255) of a calibrated camera."""

    def __init__(self, pixel_to_pool: np.ndarray, length_cm: float, width_cm: float, offset_cm: float) -> None:
        self.to_image = np.linalg.inv(pixel_to_pool)
        self.offset_cm = offset_cm
        self.inside, self.ring = _samples(length_cm, width_cm)

    def _project(self, points_cm: np.ndarray) -> np.ndarray:
        q = points_cm @ self.to_image[:, :2].T + self.to_image[:, 2]
        return q[..., :2] / q[..., 2:3]

    def _dark(self, blob: np.ndarray, origin: tuple[int, int], points_cm: np.ndarray) -> np.ndarray:
        """Whether each point (..., 2) cm falls on the blob (outside its box: not)."""
        px = np.rint(self._project(points_cm) - origin).astype(np.int64)
        h, w = blob.shape
        ok = (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h)
        out = np.zeros(px.shape[:-1], dtype=bool)
        out[ok] = blob[px[..., 1][ok], px[..., 0][ok]] > 0
        return out

    def score(self, blob: np.ndarray, origin: tuple[int, int], marker_cm: np.ndarray, heading_rad: np.ndarray):
        """(inside dark fraction, score) of a body with its disc at `marker_cm`, for each heading (K,)."""
        c, s = np.cos(heading_rad)[:, None], np.sin(heading_rad)[:, None]
        centre = marker_cm[None] - self.offset_cm * np.stack([c[:, 0], s[:, 0]], axis=-1)

        def place(points: np.ndarray) -> np.ndarray:
            x = points[None, :, 0] * c - points[None, :, 1] * s + centre[:, None, 0]
            y = points[None, :, 0] * s + points[None, :, 1] * c + centre[:, None, 1]
            return np.stack([x, y], axis=-1)

        inside = self._dark(blob, origin, place(self.inside)).mean(axis=-1)
        return inside, inside - self._dark(blob, origin, place(self.ring)).mean(axis=-1)

    def fit(self, blob: np.ndarray, origin: tuple[int, int], marker_cm: np.ndarray) -> tuple[float, float] | None:
        """(heading rad, inside fraction) of the body whose disc is at `marker_cm`, or None if no body fits."""
        best, inside_best = 0.0, 0.0
        for step_deg, half in _STEPS_DEG:
            headings = best + np.radians(step_deg) * np.arange(-half, half + 1)
            inside, score = self.score(blob, origin, marker_cm, headings)
            top = np.flatnonzero(score >= score.max() - 1e-9)
            mid = top[0] if step_deg == _STEPS_DEG[0][0] else top[len(top) // 2]  # coarse: the first peak
            best, inside_best = float(headings[mid]), float(inside[mid])  # finer: the middle of the plateau
        if inside_best < MIN_INSIDE:
            return None
        return math.atan2(math.sin(best), math.cos(best)), inside_best

    def centre(self, marker_cm: np.ndarray, heading_rad: float) -> np.ndarray:
        """The body's centre (cm) given its disc and heading."""
        return marker_cm - self.offset_cm * np.array([math.cos(heading_rad), math.sin(heading_rad)])
