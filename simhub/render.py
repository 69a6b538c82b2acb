"""The synthetic overhead camera: the pool drawn from true poses as a camera would see it, and the robots' markings.

A robot seen from above is drawn by the convention a lab sticks on its robots (`Markings`,
docs/camera.md): a dark elliptical body 44.3 x 10 cm with a white disc ahead of its centre.
The image is a perspective view of the pool (`VideoSettings`: resolution, margin, keystone)
with a static lighting gradient and vignette, lens blur, sensor noise and, now and then, an
opaque light occluder (a floating board, a hand, glare) that hides what is under it. Every draw
is counter-based noise keyed by (seed, step): a frame is a pure function of the seed and the poses.

OpenCV is imported when a camera is made, so the model and `shoal agent` do not pay for it.
"""

from __future__ import annotations

import json
import math
import re
import weakref
from dataclasses import dataclass, field

import numpy as np

from simhub import noise
from simhub.config import BODY_LENGTH_CM, ModelConfig
from simhub.errors import ShoalError, require_non_negative, require_positive

IMAGE_KEY = "camera/image"
"""Under the swarm's namespace: the camera's JPEG images as `foxglove.CompressedImage` (protobuf)."""
IMAGE_FRAME_ID = "camera"
_OCCLUSION_LANE = noise.EPISODE_LANE + 7
_OFFSET_LANE = noise.EPISODE_LANE + 8
_ELLIPSE_POINTS = 48
_DARK_BGR = (45.0, 40.0, 38.0)
_MARKER_BGR = (250.0, 250.0, 250.0)
_FLOOR_BGR = (205.0, 195.0, 172.0)
_DECK_BGR = (168.0, 172.0, 172.0)
_OCCLUDER_BGR = (232.0, 236.0, 236.0)
_NOISE_BANK = 4
_NOISE_PAD = 32


def image_key(namespace: str) -> str:
    """The key expression of the camera's images in a swarm's namespace."""
    return f"{namespace}/{IMAGE_KEY}"


def resolution_arg(text: str) -> tuple[int, int]:
    """'1280x720' as (width, height) in pixels; a one-line ShoalError otherwise."""
    found = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not found or not (32 <= int(found.group(1)) <= 8192 and 32 <= int(found.group(2)) <= 8192):
        raise ShoalError(f"resolution must be WIDTHxHEIGHT in pixels (32..8192), e.g. 1280x720, got {text!r}")
    return int(found.group(1)), int(found.group(2))


@dataclass(frozen=True)
class Markings:
    """What a lab sticks on each robot, seen from above (the detector reads the same numbers)."""

    body_length_cm: float = BODY_LENGTH_CM
    """The dark body's length nose to tail (docs/model.md)."""
    body_width_cm: float = 10.0
    """The dark body's width."""
    marker_diameter_cm: float = 5.0
    """A white disc on the body's back, on its axis: it tells the head from the tail."""
    marker_offset_cm: float = 12.0
    """How far ahead of the body's centre the disc's centre is."""

    def __post_init__(self) -> None:
        for name in ("body_length_cm", "body_width_cm", "marker_diameter_cm", "marker_offset_cm"):
            require_positive(name, getattr(self, name))
        if self.marker_diameter_cm >= self.body_width_cm:
            raise ShoalError(f"marker_diameter_cm must be below body_width_cm ({self.body_width_cm}), "
                             f"got {self.marker_diameter_cm}")  # fmt: skip
        if self.marker_offset_cm + self.marker_diameter_cm / 2 >= self.body_length_cm / 2:
            raise ShoalError(f"the marker must lie on the body: marker_offset_cm + radius must be below half the "
                             f"body length ({self.body_length_cm / 2:g} cm), got {self.marker_offset_cm}")  # fmt: skip

    @property
    def body_area_cm2(self) -> float:
        """The elliptical body's area."""
        return math.pi / 4 * self.body_length_cm * self.body_width_cm


@dataclass(frozen=True)
class VideoSettings:
    """The synthetic camera: image size, the view of the pool, what degrades the image; `shoal hub` options."""

    resolution: tuple[int, int] = (1280, 720)
    """Image width and height in pixels."""
    margin_px: int = 40
    """Smallest gap between the pool's outline and the image border."""
    keystone: float = 0.04
    """The far (top) edge of the pool is this fraction narrower than the near one: a camera not quite overhead."""
    blur_px: float = 1.2
    """Lens blur: Gaussian standard deviation in pixels."""
    noise_level: float = 4.0
    """Sensor noise: Gaussian standard deviation in grey levels (of 255)."""
    lighting_gradient: float = 0.3
    """Brightness falls by this fraction from the left edge of the image to the right (0: even light)."""
    vignette: float = 0.15
    """Brightness falls by this fraction from the image centre to its corners."""
    occlusion_rate: float = 0.3
    """Probability that a window of `occlusion_window` frames has one occluder."""
    occlusion_window: int = 100
    """Frames per occlusion window (4 s at 25 Hz)."""
    occlusion_frames: int = 15
    """How many frames an occluder stays."""
    occluder_radius_cm: tuple[float, float] = (12.0, 30.0)
    """An occluder is a disc of radius U(low, high)."""
    markings: Markings = field(default_factory=Markings)
    jpeg_quality: int = 90
    """JPEG quality (0-100) of the images on the wire and in recordings."""
    video_file: str | None = None
    """Also write every frame to this video file (.mp4: MPEG-4 part 2, .avi: Motion JPEG)."""

    def __post_init__(self) -> None:
        w, h = self.resolution
        if not (32 <= int(w) <= 8192 and 32 <= int(h) <= 8192):
            raise ShoalError(f"resolution must be 32..8192 pixels each way, got {self.resolution!r}")
        if not 0 <= self.margin_px < min(w, h) // 4:
            raise ShoalError(f"margin_px must be in [0, {min(w, h) // 4}) for {w}x{h}, got {self.margin_px!r}")
        for name in ("keystone", "lighting_gradient", "vignette"):
            value = getattr(self, name)
            if not 0 <= value < 0.9:
                raise ShoalError(f"{name} must be a fraction in [0, 0.9), got {value!r}")
        for name in ("blur_px", "noise_level"):
            require_non_negative(name, getattr(self, name))
        if not 0 <= self.occlusion_rate <= 1:
            raise ShoalError(f"occlusion_rate must be a probability in [0, 1], got {self.occlusion_rate!r}")
        if not 1 <= self.occlusion_frames <= self.occlusion_window:
            raise ShoalError(f"occlusion_frames must be in [1, occlusion_window={self.occlusion_window}], "
                             f"got {self.occlusion_frames!r}")  # fmt: skip
        low, high = self.occluder_radius_cm
        if not 0 < low <= high:
            raise ShoalError(f"occluder_radius_cm must be (low, high) with 0 < low <= high, got {(low, high)!r}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ShoalError(f"jpeg_quality must be in [1, 100], got {self.jpeg_quality!r}")
        if self.video_file is not None and not self.video_file.lower().endswith((".mp4", ".avi")):
            raise ShoalError(f"video_file must end in .mp4 or .avi, got {self.video_file!r}")


def pool_corners_px(settings: VideoSettings, model: ModelConfig | None = None) -> np.ndarray:
    """(4, 2) pixels of the pool corners (0, 0), (W, 0), (W, H), (0, H) in cm: pool y up is image y down."""
    model = model or ModelConfig()
    w, h = settings.resolution
    pw, ph = model.pool_width_cm, model.pool_height_cm
    scale = min((w - 2 * settings.margin_px) / pw, (h - 2 * settings.margin_px) / ph)
    x0, y_top = (w - scale * pw) / 2, (h - scale * ph) / 2
    x1, y_bottom = x0 + scale * pw, y_top + scale * ph
    k = settings.keystone * scale * pw / 2
    return np.array([[x0, y_bottom], [x1, y_bottom], [x1 - k, y_top], [x0 + k, y_top]])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (..., 2) to the segments a-b (..., 2)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


@dataclass(frozen=True)
class Occluder:
    """An opaque disc over the pool in one frame."""

    centre_cm: tuple[float, float]
    radius_cm: float


class SyntheticCamera:
    """Renders frames of the pool from true poses; optionally writes them to a video file."""

    def __init__(self, settings: VideoSettings | None = None, seed: int = 0, model: ModelConfig | None = None) -> None:
        import cv2

        self.settings = s = settings or VideoSettings()
        self.seed, self.model = int(seed), model or ModelConfig()
        self.width, self.height = s.resolution
        pool = np.array([[0, 0], [self.model.pool_width_cm, 0], [self.model.pool_width_cm, self.model.pool_height_cm],
                         [0, self.model.pool_height_cm]], dtype=np.float32)  # fmt: skip
        self.corners_px = pool_corners_px(s, self.model)
        self.pool_to_image = cv2.getPerspectiveTransform(pool, self.corners_px.astype(np.float32))
        """The 3 x 3 homography from pool cm to image pixels."""
        yy, xx = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
        r2 = ((xx - self.width / 2) ** 2 + (yy - self.height / 2) ** 2) / (
            (self.width / 2) ** 2 + (self.height / 2) ** 2
        )
        self.gain = (1.0 + s.lighting_gradient / 2 - s.lighting_gradient * xx / self.width) * (1.0 - s.vignette * r2)
        """Brightness of each pixel (the lighting), (H, W)."""
        base = np.empty((self.height, self.width, 3), np.float32)
        base[:] = _DECK_BGR
        cv2.fillPoly(base, [np.round(self.corners_px * 16).astype(np.int32)], _FLOOR_BGR, cv2.LINE_AA, 4)
        base *= self.gain[..., None]
        if s.blur_px > 0:
            base = cv2.GaussianBlur(base, (0, 0), s.blur_px)
        self.background = np.clip(base, 0, 255).astype(np.uint8)
        rng = np.random.default_rng(self.seed)
        bank = rng.normal(0.0, s.noise_level, (_NOISE_BANK, self.height + _NOISE_PAD, self.width + _NOISE_PAD, 3))
        self._noise_up = np.clip(bank, 0, 255).astype(np.uint8)
        self._noise_down = np.clip(-bank, 0, 255).astype(np.uint8)
        t = np.linspace(0, 2 * np.pi, _ELLIPSE_POINTS, endpoint=False)
        m = s.markings
        self._body = np.stack([m.body_length_cm / 2 * np.cos(t), m.body_width_cm / 2 * np.sin(t)], axis=-1)
        self._marker = np.stack([m.marker_offset_cm + m.marker_diameter_cm / 2 * np.cos(t),
                                 m.marker_diameter_cm / 2 * np.sin(t)], axis=-1)  # fmt: skip
        self._writer = None
        self._finalizer = None
        self.frames = 0

    # --- geometry -------------------------------------------------------------------------
    def to_image(self, points_cm: np.ndarray) -> np.ndarray:
        """Pool cm (..., 2) to image pixels (..., 2) by the camera's homography."""
        p = np.asarray(points_cm, dtype=np.float64)
        q = p @ self.pool_to_image[:, :2].T + self.pool_to_image[:, 2]
        return q[..., :2] / q[..., 2:3]

    def _outline_cm(self, shape: np.ndarray, xy_cm: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
        """The outline `shape` (P, 2), body frame, placed at each pose: (N, P, 2) cm."""
        c, s = np.cos(heading_rad)[:, None], np.sin(heading_rad)[:, None]
        x = shape[None, :, 0] * c - shape[None, :, 1] * s + xy_cm[:, None, 0]
        y = shape[None, :, 0] * s + shape[None, :, 1] * c + xy_cm[:, None, 1]
        return np.stack([x, y], axis=-1)

    def occluder(self, step: int) -> Occluder | None:
        """The occluder over the pool at `step`, if any (one per window at most, at a uniform spot)."""
        s = self.settings
        if s.occlusion_rate <= 0:
            return None
        window, k = divmod(int(step), s.occlusion_window)
        key = noise.step_keys(np.array([self.seed]), np.array([0]), np.array([window], dtype=np.uint64))
        u = noise.uniforms(key, noise.lane_keys(np.array([_OCCLUSION_LANE]), (0, 1, 2, 3, 4)))[0, 0]
        start = int(u[1] * (s.occlusion_window - s.occlusion_frames + 1))
        if u[0] >= s.occlusion_rate or not start <= k < start + s.occlusion_frames:
            return None
        low, high = s.occluder_radius_cm
        centre = (float(u[2] * self.model.pool_width_cm), float(u[3] * self.model.pool_height_cm))
        return Occluder(centre, float(low + u[4] * (high - low)))

    def hidden(self, step: int, xy_cm: np.ndarray, heading_rad: np.ndarray, margin_cm: float = 2.0) -> np.ndarray:
        """(N,) booleans: which fish the camera cannot see whole at `step`: under the occluder, overlapping
        another fish's body (margin_cm kept between outlines), or partly outside the image."""
        import cv2

        xy_cm, heading_rad = np.asarray(xy_cm, dtype=np.float64), np.asarray(heading_rad, dtype=np.float64)
        m, n = self.settings.markings, len(xy_cm)
        half = m.body_length_cm / 2 * np.stack([np.cos(heading_rad), np.sin(heading_rad)], axis=-1)
        hidden = np.zeros(n, dtype=bool)
        occ = self.occluder(step)
        if occ is not None:
            d = _segment_distance(np.asarray(occ.centre_cm)[None], xy_cm - half, xy_cm + half)
            hidden |= d < occ.radius_cm + m.body_width_cm / 2 + margin_cm
        grown = Markings(m.body_length_cm + 2 * margin_cm, m.body_width_cm + 2 * margin_cm)
        t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        shape = np.stack([grown.body_length_cm / 2 * np.cos(t), grown.body_width_cm / 2 * np.sin(t)], axis=-1)
        outlines = self._outline_cm(shape, xy_cm, heading_rad).astype(np.float32)
        centres = np.linalg.norm(xy_cm[:, None] - xy_cm[None], axis=-1)
        for i in range(n):
            for j in range(i + 1, n):
                if centres[i, j] < grown.body_length_cm:
                    area, _ = cv2.intersectConvexConvex(outlines[i], outlines[j])
                    if area > 0:
                        hidden[i] = hidden[j] = True
        px = self.to_image(self._outline_cm(self._body, xy_cm, heading_rad))
        hidden |= ((px < 0) | (px > [self.width - 1, self.height - 1])).any(axis=(1, 2))
        return hidden

    # --- drawing --------------------------------------------------------------------------
    def render(self, step: int, xy_cm: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
        """The (H, W, 3) BGR image of the pool at `step` with fish at these true poses (cm, rad)."""
        import cv2

        s = self.settings
        xy_cm, heading_rad = np.asarray(xy_cm, dtype=np.float64), np.asarray(heading_rad, dtype=np.float64)
        image = self.background.copy()
        boxes = []
        if len(xy_cm):
            bodies = self.to_image(self._outline_cm(self._body, xy_cm, heading_rad))
            markers = self.to_image(self._outline_cm(self._marker, xy_cm, heading_rad))
            for body, marker in zip(bodies, markers, strict=True):
                gain = self._gain_at(body.mean(axis=0))
                cv2.fillPoly(image, [np.round(body * 16).astype(np.int32)], _scaled(_DARK_BGR, gain), cv2.LINE_AA, 4)
                cv2.fillPoly(
                    image, [np.round(marker * 16).astype(np.int32)], _scaled(_MARKER_BGR, gain), cv2.LINE_AA, 4
                )
                boxes.append(body)
        occ = self.occluder(step)
        if occ is not None:
            t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            disc = self.to_image(np.asarray(occ.centre_cm) + occ.radius_cm * np.stack([np.cos(t), np.sin(t)], -1))
            gain = self._gain_at(disc.mean(axis=0))
            cv2.fillPoly(image, [np.round(disc * 16).astype(np.int32)], _scaled(_OCCLUDER_BGR, gain), cv2.LINE_AA, 4)
            boxes.append(disc)
        if s.blur_px > 0:  # the background is blurred once; only what was drawn on it is blurred again
            pad = int(math.ceil(4 * s.blur_px)) + 2
            for outline in boxes:
                x0, y0 = np.maximum(np.floor(outline.min(axis=0)).astype(int) - pad, 0)
                x1, y1 = np.minimum(np.ceil(outline.max(axis=0)).astype(int) + pad, [self.width, self.height])
                if x1 > x0 and y1 > y0:
                    roi = image[y0:y1, x0:x1]
                    roi[:] = cv2.GaussianBlur(roi, (0, 0), s.blur_px, borderType=cv2.BORDER_REPLICATE)
        if s.noise_level > 0:
            key = noise.step_keys(np.array([self.seed]), np.array([0]), np.array([int(step)], dtype=np.uint64))
            u = noise.uniforms(key, noise.lane_keys(np.array([_OFFSET_LANE]), (0, 1, 2)))[0, 0]
            b, dy, dx = int(u[0] * _NOISE_BANK), int(u[1] * _NOISE_PAD), int(u[2] * _NOISE_PAD)
            cv2.add(image, self._noise_up[b, dy : dy + self.height, dx : dx + self.width], dst=image)
            cv2.subtract(image, self._noise_down[b, dy : dy + self.height, dx : dx + self.width], dst=image)
        return image

    def _gain_at(self, px: np.ndarray) -> float:
        x = int(np.clip(px[0], 0, self.width - 1))
        y = int(np.clip(px[1], 0, self.height - 1))
        return float(self.gain[y, x])

    # --- output ---------------------------------------------------------------------------
    def jpeg(self, image: np.ndarray) -> bytes:
        """The image as JPEG bytes at the settings' quality."""
        import cv2

        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(self.settings.jpeg_quality)])
        if not ok:
            raise ShoalError("OpenCV could not encode a camera image as JPEG")
        return data.tobytes()

    def frame(self, step: int, poses: dict[int, tuple[np.ndarray, float]], stamp_s: float) -> dict:
        """The image of `step` from {fish: (xy cm, heading rad)} as Zenoh put arguments: `payload`, a
        `foxglove.CompressedImage` (JPEG), and `attachment`, {"frame": step} as JSON; also written to the video file."""
        from foxglove.messages import CompressedImage, Timestamp

        xy = np.array([p[0] for p in poses.values()]).reshape(-1, 2)
        heading = np.array([p[1] for p in poses.values()], dtype=np.float64)
        image = self.render(step, xy, heading)
        self.write_video(image)
        sec = int(stamp_s)
        message = CompressedImage(
            timestamp=Timestamp(sec, min(int(round((stamp_s - sec) * 1e9)), 999_999_999)),
            frame_id=IMAGE_FRAME_ID, data=self.jpeg(image), format="jpeg",
        )  # fmt: skip
        return {"payload": message.encode(), "attachment": json.dumps({"frame": int(step)}).encode()}

    def write_video(self, image: np.ndarray) -> None:
        """Append a frame to the video file, if the settings name one (opened at the first frame)."""
        path = self.settings.video_file
        if path is None:
            return
        if self._writer is None:
            import cv2

            fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.lower().endswith(".mp4") else "MJPG"))
            self._writer = cv2.VideoWriter(path, fourcc, float(self.model.step_hz), (self.width, self.height))
            if not self._writer.isOpened():
                raise ShoalError(f"cannot write video file {path!r} (is its folder there and writable?)")
            # the file is finished at close(), or when the camera is collected or the process exits
            self._finalizer = weakref.finalize(self, self._writer.release)
        self._writer.write(image)
        self.frames += 1

    def close(self) -> None:
        """Finish the video file, if one is being written."""
        if self._finalizer is not None:
            self._finalizer()
        self._writer = None


def _scaled(bgr: tuple[float, float, float], gain: float) -> tuple[float, float, float]:
    return tuple(min(255.0, c * gain) for c in bgr)  # type: ignore[return-value]
