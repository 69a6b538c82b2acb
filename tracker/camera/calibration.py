"""The camera's calibration: the homography from image pixels to pool centimetres, fitted, checked, saved and loaded.

An overhead camera looking at a flat pool floor sees it through a perspective map (a 3 x 3
homography). Four points fix it: the pool's corners, clicked in an image, in the order
(0, 0), (W, 0), (W, H), (0, H) of the pool frame (x along the long side, y up in the pool,
usually down in the image). More known marks on the floor (`--point X,Y=U,V`) make it a
least-squares fit whose reprojection error measures the clicking; with four points the fit is
exact and the error is zero. Lens distortion is not modelled: a lab with a wide-angle lens
undistorts first (cv2.undistort) or adds marks to see how far off the straight-line model is.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simhub.errors import ShoalError

CALIBRATION_TYPE = "shoal.CameraCalibration"
CALIBRATION_VERSION = 1
MIN_TRIANGLE_PX2 = 100.0
"""Any three of the four corners must span a triangle at least this large (px^2): else they are in a line."""


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def check_quadrilateral(corners_px: np.ndarray, what: str) -> None:
    """A one-line ShoalError unless the four points form a convex quadrilateral in order, no three in a line."""
    c = np.asarray(corners_px, dtype=np.float64)
    shown = " ".join(f"{u:g},{v:g}" for u, v in c)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise ShoalError(f"{what}: expected four pixel corners U,V, got {shown or corners_px!r}")
    turns = [_cross(c[i], c[(i + 1) % 4], c[(i + 2) % 4]) for i in range(4)]
    for i in range(4):
        a, b, d = c[i], c[(i + 1) % 4], c[(i + 2) % 4]
        if abs(_cross(a, b, d)) / 2 < MIN_TRIANGLE_PX2:
            raise ShoalError(f"{what}: three of the four pool corners are (nearly) in a line: {shown}")
    if not (all(t > 0 for t in turns) or all(t < 0 for t in turns)):
        raise ShoalError(f"{what}: the corners do not go round the pool in order (0,0), (W,0), (W,H), (0,H): {shown}")


@dataclass(frozen=True)
class Calibration:
    """Pixels to pool cm for one camera at one image size."""

    image_size_px: tuple[int, int]
    """Width and height of the images this calibration is for."""
    pool_size_cm: tuple[float, float]
    """The pool's width (x) and height (y)."""
    pixel_to_pool: np.ndarray
    """(3, 3) homography: [x_cm, y_cm, 1] ~ H [u_px, v_px, 1]."""
    corners_px: np.ndarray
    """(4, 2) the pool's corners in the image, in pool order."""
    reprojection_rms_px: float = 0.0
    """RMS distance in pixels between the points it was fitted on and their reprojection (0 for four points)."""
    points: int = 4
    """How many point pairs the fit used."""

    def __post_init__(self) -> None:
        h = np.asarray(self.pixel_to_pool, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            raise ShoalError(f"a calibration homography must be 3 x 3 finite numbers, got {self.pixel_to_pool!r}")
        if abs(np.linalg.det(h)) < 1e-12 * max(float(np.abs(h).max()), 1e-300) ** 3:
            raise ShoalError("the calibration homography is degenerate (singular): fit it again from the pool corners")
        object.__setattr__(self, "pixel_to_pool", h)
        object.__setattr__(self, "corners_px", np.asarray(self.corners_px, dtype=np.float64))
        check_quadrilateral(self.corners_px, "calibration")
        w, hh = self.image_size_px
        if not (int(w) > 0 and int(hh) > 0):
            raise ShoalError(f"calibration image size must be positive pixels, got {self.image_size_px!r}")

    def to_pool(self, points_px: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) to pool cm (..., 2)."""
        p = np.asarray(points_px, dtype=np.float64)
        q = p @ self.pixel_to_pool[:, :2].T + self.pixel_to_pool[:, 2]
        return q[..., :2] / q[..., 2:3]

    def to_image(self, points_cm: np.ndarray) -> np.ndarray:
        """Pool cm (..., 2) to pixels (..., 2)."""
        inverse = np.linalg.inv(self.pixel_to_pool)
        p = np.asarray(points_cm, dtype=np.float64)
        q = p @ inverse[:, :2].T + inverse[:, 2]
        return q[..., :2] / q[..., 2:3]

    @property
    def px_per_cm(self) -> float:
        """Mean image scale over the pool (pixels per cm): the pool's image area over its area, square-rooted."""
        c = self.corners_px
        area = 0.5 * abs(sum(_cross(c[0], c[i], c[i + 1]) for i in (1, 2)))
        return math.sqrt(area / (self.pool_size_cm[0] * self.pool_size_cm[1]))

    def check_image(self, width: int, height: int, what: str) -> None:
        """A one-line ShoalError if frames of this size are not the size this calibration is for."""
        if (int(width), int(height)) != tuple(int(v) for v in self.image_size_px):
            w, h = self.image_size_px
            raise ShoalError(f"{what} gives {width}x{height} frames but the calibration is for {w}x{h}: calibrate "
                             "on an image of this camera at this resolution")  # fmt: skip

    def to_json(self) -> dict:
        """The calibration file's content."""
        return {
            "type": CALIBRATION_TYPE,
            "version": CALIBRATION_VERSION,
            "image_size_px": [int(v) for v in self.image_size_px],
            "pool_size_cm": [float(v) for v in self.pool_size_cm],
            "pixel_to_pool": self.pixel_to_pool.tolist(),
            "corners_px": self.corners_px.tolist(),
            "reprojection_rms_px": float(self.reprojection_rms_px),
            "points": int(self.points),
        }

    def save(self, path: str | Path) -> None:
        """Write the calibration file (JSON)."""
        Path(path).write_text(json.dumps(self.to_json(), indent=2) + "\n")


def fit_calibration(
    corners_px,
    pool_size_cm: tuple[float, float],
    image_size_px: tuple[int, int],
    marks: list[tuple[tuple[float, float], tuple[float, float]]] | None = None,
) -> Calibration:
    """The homography from the four pool corners (pixels, pool order) and optional ((x, y) cm, (u, v) px) marks."""
    import cv2

    corners = np.asarray(corners_px, dtype=np.float64)
    check_quadrilateral(corners, "--corners")
    w, h = pool_size_cm
    pool = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    px = np.vstack([corners] + [np.array([m[1]]) for m in marks or []])
    cm = np.vstack([pool] + [np.array([m[0]]) for m in marks or []])
    if not (np.all(np.isfinite(px)) and np.all(np.isfinite(cm))):
        raise ShoalError("calibration points must be finite numbers")
    homography, _ = cv2.findHomography(px.astype(np.float32), cm.astype(np.float32), 0)
    if homography is None:
        raise ShoalError(f"no homography fits these points (degenerate): corners {corners.tolist()}")
    cal = Calibration(tuple(image_size_px), (float(w), float(h)), homography, corners, 0.0, len(px))
    error = np.linalg.norm(cal.to_image(cm) - px, axis=-1)
    return Calibration(cal.image_size_px, cal.pool_size_cm, homography, corners, float(np.sqrt(np.mean(error**2))),
                       len(px))  # fmt: skip


def load_calibration(path: str | Path) -> Calibration:
    """A calibration file written by `shoal camera calibrate`; a one-line ShoalError if missing or unusable."""
    path = Path(path)
    if not path.is_file():
        raise ShoalError(f"calibration file {str(path)!r} does not exist (make one with `shoal camera calibrate`)")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ShoalError(f"calibration file {str(path)!r} is not readable JSON: {e}") from None
    if not isinstance(data, dict) or data.get("type") != CALIBRATION_TYPE:
        raise ShoalError(f"calibration file {str(path)!r} is not a {CALIBRATION_TYPE} (no such 'type')")
    if data.get("version") != CALIBRATION_VERSION:
        raise ShoalError(f"calibration file {str(path)!r} has version {data.get('version')!r}, "
                         f"this shoal reads {CALIBRATION_VERSION}")  # fmt: skip
    try:
        return Calibration(
            tuple(int(v) for v in data["image_size_px"]), tuple(float(v) for v in data["pool_size_cm"]),
            np.asarray(data["pixel_to_pool"], dtype=np.float64), np.asarray(data["corners_px"], dtype=np.float64),
            float(data.get("reprojection_rms_px", 0.0)), int(data.get("points", 4)),
        )  # fmt: skip
    except ShoalError as e:
        raise ShoalError(f"calibration file {str(path)!r}: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise ShoalError(f"calibration file {str(path)!r} lacks or garbles a field: {e}") from None
