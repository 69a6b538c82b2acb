"""Finding robots in a camera frame: dark elongated bodies with a white head marker, to pool cm, heading and confidence.

The convention (`simhub.render.Markings`, docs/camera.md): each robot's top is dark (well
below the floor's brightness), an ellipse-like body 44.3 x 10 cm; a white disc on its axis
ahead of the centre marks the head. Per frame (grey levels):

1. the floor's brightness is estimated on a 1/16 image with a max filter wider than a body (the
   dark bodies vanish from it), so a lighting gradient or vignette moves the threshold with it;
2. a pixel is "body" when darker than `dark_ratio` of that floor; the convex hulls of the outer
   contours of the body pixels are the candidate robots (the body must be convex seen from
   above; the hull also closes the bay a marker cuts when it reaches the body's edge);
3. each hull is mapped to pool cm by the calibration and its moments taken there: area,
   centroid (the position), principal axis (the heading up to a half turn), length and width;
4. a blob of one body's size is a robot; the largest light patch inside its hull (the marker)
   picks the head's end (none: the heading is left out, and the confidence lowered). A blob of
   several bodies' size (robots touching or crossing), or one with two markers in it, holds one
   robot per marker: a body of known size is fitted at each (tracker.camera.overlap); a robot
   whose marker is under another is not reported, so the tracker coasts it rather than take a guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from simhub.errors import ShoalError
from simhub.render import Markings
from tracker.camera.calibration import Calibration
from tracker.camera.overlap import MarkerFit

BACKGROUND_SCALE = 16
"""The floor's brightness is estimated on an image this many times smaller each way."""


@dataclass(frozen=True)
class DetectorConfig:
    """How robots are told from the floor; each is a `shoal camera` option or read from `Markings`."""

    markings: Markings = field(default_factory=Markings)
    """What is stuck on each robot (sizes in cm)."""
    dark_ratio: float = 0.65
    """A pixel belongs to a body when darker than this fraction of the floor's local brightness."""
    area_range: tuple[float, float] = (0.6, 1.5)
    """A blob is one robot when its area is within this range of the body's area."""
    length_range: tuple[float, float] = (0.75, 1.3)
    """... and its length (from its moments) within this range of the body's length."""
    max_merged: int = 4
    """Blobs of up to this many bodies' area are split; larger ones are ignored (a shadow, a person)."""
    min_marker_fraction: float = 0.3
    """A hole is a head marker when its area is at least this fraction of the marker disc's."""
    centre_offset_cm: float = 0.0
    """The robot's reference point lies this far ahead of the dark body's centroid (0: the body's centre)."""

    def __post_init__(self) -> None:
        if not 0.05 <= self.dark_ratio <= 0.95:
            raise ShoalError(f"dark_ratio must be a fraction in [0.05, 0.95], got {self.dark_ratio!r}")
        for name in ("area_range", "length_range"):
            low, high = getattr(self, name)
            if not 0 < low < 1 < high:
                raise ShoalError(f"{name} must be (low, high) with 0 < low < 1 < high, got {(low, high)!r}")
        if int(self.max_merged) != self.max_merged or self.max_merged < 1:
            raise ShoalError(f"max_merged must be an integer >= 1, got {self.max_merged!r}")


@dataclass(frozen=True)
class Blob:
    """One robot found in a frame, in pool coordinates."""

    x_cm: float
    y_cm: float
    heading_rad: float | None
    confidence: float
    length_cm: float
    width_cm: float

    def detection(self) -> dict:
        """As a `shoal.CameraFrame` detection."""
        return {"x_cm": self.x_cm, "y_cm": self.y_cm, "heading_rad": self.heading_rad, "confidence": self.confidence}


class Detector:
    """Robots in frames of one calibrated camera: `detect(image)` -> [Blob]."""

    def __init__(self, calibration: Calibration, config: DetectorConfig | None = None) -> None:
        self.calibration = cal = calibration
        self.config = c = config or DetectorConfig()
        m = c.markings
        scale = cal.px_per_cm
        self.body_area_px = m.body_area_cm2 * scale**2
        self.marker_area_px = math.pi / 4 * m.marker_diameter_cm**2 * scale**2
        # the max filter must be wider than a body on the small image, so that no body survives it
        k = 2 * int(math.ceil(m.body_width_cm * scale / BACKGROUND_SCALE)) + 3
        self._kernel = np.ones((k, k), np.uint8)
        self._edge = np.ones((3, 3), np.uint8)
        self._markers = MarkerFit(cal.pixel_to_pool, m.body_length_cm, m.body_width_cm, m.marker_offset_cm)
        self.rejected: dict[str, int] = {}
        """Blobs seen and not taken for a robot, by reason."""

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def body_mask(self, grey: np.ndarray) -> np.ndarray:
        """(H, W) uint8, 255 where a pixel is darker than `dark_ratio` of the floor around it."""
        import cv2

        h, w = grey.shape
        small = cv2.resize(grey, (max(w // BACKGROUND_SCALE, 1), max(h // BACKGROUND_SCALE, 1)),
                           interpolation=cv2.INTER_AREA)  # fmt: skip
        floor = cv2.blur(cv2.dilate(small, self._kernel), (3, 3))
        level = cv2.resize(cv2.convertScaleAbs(floor, alpha=self.config.dark_ratio), (w, h),
                           interpolation=cv2.INTER_LINEAR)  # fmt: skip
        return cv2.compare(grey, level, cv2.CMP_LT)

    def detect(self, image: np.ndarray) -> list[Blob]:
        """The robots in one frame (BGR or grey, the calibration's size)."""
        import cv2

        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        h, w = grey.shape
        self.calibration.check_image(w, h, "the camera")
        mask = self.body_mask(grey)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        high = self.config.area_range[1]
        blobs: list[Blob] = []
        for contour in contours:
            area = cv2.contourArea(contour)  # of the dark pixels: a hull of touching bodies is much larger
            if area < 0.3 * self.config.area_range[0] * self.body_area_px:
                continue  # specks: not even counted
            if area > self.config.max_merged * high * self.body_area_px:
                self._reject("too-large")
                continue
            filled, origin = self._region(mask, contour)
            if area > high * self.body_area_px:  # robots touching or crossing: one body at each marker
                discs = self._discs(mask, filled, origin)
                if not discs:
                    self._reject("merged")
                blobs.extend(self._fit_at_markers(filled, origin, discs))
            else:
                blobs.extend(self._measure(mask, contour, filled, origin))
        return blobs

    def _region(self, mask: np.ndarray, outline: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
        """The filled outline in its bounding box (255 inside), and the box's top-left pixel."""
        import cv2

        x, y, w, h = cv2.boundingRect(outline)
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        x1, y1 = min(x + w + 2, mask.shape[1]), min(y + h + 2, mask.shape[0])
        filled = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.drawContours(filled, [outline], -1, 255, cv2.FILLED, offset=(-x0, -y0))
        return filled, (x0, y0)

    def _discs(self, mask: np.ndarray, region: np.ndarray, origin: tuple[int, int]) -> list[np.ndarray]:
        """Centroids (pixels) of the light patches of a marker's size inside `region`, largest first."""
        import cv2

        x0, y0 = origin
        h, w = region.shape
        inside = cv2.erode(region, self._edge)  # the outline's own ragged edge is not a marker
        light = cv2.bitwise_and(inside, cv2.bitwise_not(mask[y0 : y0 + h, x0 : x0 + w]))
        n, _, stats, centroids = cv2.connectedComponentsWithStats(light)
        low, high = self.config.min_marker_fraction * self.marker_area_px, 3 * self.marker_area_px
        found = [(stats[k, cv2.CC_STAT_AREA], k) for k in range(1, n) if low <= stats[k, cv2.CC_STAT_AREA] <= high]
        return [centroids[k] + (x0, y0) for _, k in sorted(found, reverse=True)]

    def _measure(self, mask: np.ndarray, contour: np.ndarray, filled: np.ndarray, origin) -> list[Blob]:
        """A blob of one body's area measured in pool cm from its convex hull (a marker that reaches the body's
        edge cuts a bay into the dark pixels, not a hole; the hull closes it); [] (counted) if it is not a body's
        shape. Two markers in it: two robots overlapping, fitted at their markers."""
        import cv2

        cal, c, m = self.calibration, self.config, self.config.markings
        hull = cv2.convexHull(contour)
        hull_region, hull_origin = self._region(mask, hull)
        discs = self._discs(mask, hull_region, hull_origin)
        if len(discs) >= 2:
            return self._fit_at_markers(filled, origin, discs)
        mo = cv2.moments(cal.to_pool(hull.reshape(-1, 2).astype(np.float64)).astype(np.float32))
        area = abs(mo["m00"])
        if area <= 0:
            self._reject("empty")
            return []
        cx, cy = mo["m10"] / mo["m00"], mo["m01"] / mo["m00"]
        mu20, mu02, mu11 = mo["mu20"] / mo["m00"], mo["mu02"] / mo["m00"], mo["mu11"] / mo["m00"]
        spread = math.sqrt(((mu20 - mu02) / 2) ** 2 + mu11**2)
        major, minor = (mu20 + mu02) / 2 + spread, max((mu20 + mu02) / 2 - spread, 0.0)
        length, width = 4 * math.sqrt(major), 4 * math.sqrt(minor)  # an ellipse's axes from its second moments
        area_ratio = area / m.body_area_cm2
        if not c.area_range[0] <= area_ratio <= c.area_range[1]:
            self._reject("area")
            return []
        if not c.length_range[0] <= length / m.body_length_cm <= c.length_range[1]:
            self._reject("length")
            return []
        axis = 0.5 * math.atan2(2 * mu11, mu20 - mu02)
        heading = None
        if discs:  # the axis points to the marker
            mx, my = cal.to_pool(discs[0])
            along = (mx - cx) * math.cos(axis) + (my - cy) * math.sin(axis)
            direction = axis if along >= 0 else axis + math.pi
            heading = math.atan2(math.sin(direction), math.cos(direction))
        confidence = math.exp(-abs(math.log(area_ratio))) * math.exp(-abs(math.log(length / m.body_length_cm)))
        if heading is None:
            confidence *= 0.6
        else:
            cx += c.centre_offset_cm * math.cos(heading)
            cy += c.centre_offset_cm * math.sin(heading)
        return [Blob(float(cx), float(cy), heading, float(min(max(confidence, 0.0), 1.0)), length, width)]

    def _fit_at_markers(self, blob: np.ndarray, origin: tuple[int, int], discs: list[np.ndarray]) -> list[Blob]:
        """One body at each marker of a blob (tracker.camera.overlap), or none where no body fits (counted);
        a robot whose marker is hidden under another is not reported (the tracker coasts it)."""
        m, offset = self.config.markings, self.config.centre_offset_cm
        out = []
        for disc in discs:
            marker = self.calibration.to_pool(disc)
            fit = self._markers.fit(blob, origin, marker)
            if fit is None:
                self._reject("overlap")
                continue
            heading, inside = fit
            x, y = self._markers.centre(marker, heading) + offset * np.array([math.cos(heading), math.sin(heading)])
            out.append(Blob(float(x), float(y), heading, 0.9 * inside, m.body_length_cm, m.body_width_cm))
        return out
