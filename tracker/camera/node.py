"""The camera process: frames from a video file, a device or the swarm's image key in; `shoal.CameraFrame` out.

A video file is a camera that can be replayed: its frames go out at the file's frame rate
(or as fast as they are read, `fast`), numbered from `first_frame`. Images over Zenoh
(`NAMESPACE/camera/image`, a `foxglove.CompressedImage` each, as `shoal hub --output video`
publishes them) carry their frame index in the sample's attachment ({"frame": k}, the hub's
step, so a lockstep hub gets the actions it waits for); without one the node counts itself.
A malformed image is dropped, counted and logged; the callbacks only queue.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Iterator

import numpy as np

from simhub.errors import ShoalError
from simhub.render import image_key
from simhub.wire.keys import DEFAULT_NAMESPACE, Keys
from simhub.wire.messages import CameraFrame
from simhub.wire.schema import MAX_FISH
from simhub.wire.session import RejectLog
from tracker.camera.detect import Detector

log = logging.getLogger("shoal.camera")

INBOX_FRAMES = 4
"""Images waiting to be detected; when the camera falls further behind, the oldest are dropped and counted."""


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if pos >= len(data) or shift > 63:
            raise ValueError("truncated varint")
        byte = data[pos]
        value |= (byte & 0x7F) << shift
        pos, shift = pos + 1, shift + 7
        if not byte & 0x80:
            return value, pos


def read_compressed_image(payload: bytes) -> tuple[bytes, str]:
    """(data, format) of a `foxglove.CompressedImage` (protobuf); ValueError if it is not one.

    The message is four fields (timestamp 1, data 2, format 3, frame_id 4): read with this
    minimal protobuf reader so that the camera needs no protobuf package.
    """
    pos, n = 0, len(payload)
    data, fmt = None, ""
    while pos < n:
        key, pos = _varint(payload, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            _, pos = _varint(payload, pos)
        elif wire in (1, 5):
            pos += 8 if wire == 1 else 4
        elif wire == 2:
            length, pos = _varint(payload, pos)
            if pos + length > n:
                raise ValueError("truncated field")
            if number == 2:
                data = payload[pos : pos + length]
            elif number == 3:
                fmt = payload[pos : pos + length].decode("utf-8", "replace")
            pos += length
        else:
            raise ValueError(f"protobuf wire type {wire}")
        if pos > n:
            raise ValueError("truncated field")
    if not data:
        raise ValueError("no image data")
    return data, fmt


def decode_image(payload: bytes) -> np.ndarray:
    """The BGR image of a CompressedImage payload; ValueError if it is not one OpenCV can decode."""
    import cv2

    data, fmt = read_compressed_image(payload)
    if fmt.lower() not in ("jpeg", "jpg", "png", "webp", ""):
        raise ValueError(f"image format {fmt!r}")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{len(data)} bytes that OpenCV cannot decode as {fmt or 'an image'}")
    return image


def open_video(source: str | int):
    """A cv2.VideoCapture of a video file (str) or a camera device (int); a one-line ShoalError if it will not open."""
    import os
    from pathlib import Path

    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own complaint would be a second line
    import cv2

    if isinstance(source, str) and not Path(source).is_file():
        raise ShoalError(f"video file {source!r} does not exist")
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        what = f"video file {source!r}" if isinstance(source, str) else f"camera device {source}"
        raise ShoalError(f"cannot open {what}: OpenCV has no decoder for it or it is not a camera")
    return capture


def video_frames(capture, what: str) -> Iterator[np.ndarray]:
    """Every frame of an opened capture; a one-line ShoalError if it gives none at all."""
    first = True
    while True:
        ok, image = capture.read()
        if not ok:
            if first:
                raise ShoalError(f"{what} opened but gave no frame (an empty or damaged file?)")
            return
        first = False
        yield image


class CameraNode:
    """Frames in, `shoal.CameraFrame` out; no network."""

    def __init__(self, detector: Detector) -> None:
        self.detector = detector
        self.detect_s: list[float] = []
        """Every frame's detection time in s."""
        self.detections = 0

    def on_image(self, frame: int, image: np.ndarray, stamp_s: float | None = None) -> CameraFrame:
        """The detections of one frame (at most MAX_FISH, the most confident)."""
        t0 = time.perf_counter()
        blobs = sorted(self.detector.detect(image), key=lambda b: -b.confidence)[:MAX_FISH]
        self.detect_s.append(time.perf_counter() - t0)
        self.detections += len(blobs)
        return CameraFrame(int(frame), time.time() if stamp_s is None else stamp_s, [b.detection() for b in blobs])

    def summary(self) -> dict:
        """Frames, detections, median detection time (ms), blobs not taken for robots by reason."""
        ms = np.asarray(self.detect_s) * 1e3
        return {
            "frames": len(self.detect_s),
            "detections": self.detections,
            "detect_ms_median": float(np.median(ms)) if len(ms) else None,
            "blobs_rejected": dict(self.detector.rejected),
        }


def track_video(node: CameraNode, source: str | int, first_frame: int = 0) -> Iterator[CameraFrame]:
    """Offline: the CameraFrame of every frame of a video file (or device), as fast as they are read."""
    capture = open_video(source)
    try:
        for k, image in enumerate(video_frames(capture, _what(source))):
            yield node.on_image(first_frame + k, image)
    finally:
        capture.release()


def _what(source: str | int) -> str:
    return f"video file {source!r}" if isinstance(source, str) else f"camera device {source}"


class CameraLoop:
    """The camera on one Zenoh session: detections published on `NAMESPACE/camera/detections`."""

    def __init__(self, session, node: CameraNode, namespace: str = DEFAULT_NAMESPACE) -> None:
        import zenoh

        self.session, self.node = session, node
        self.keys = Keys(namespace)
        self.image_key = image_key(namespace)
        self.rejects = RejectLog(log)
        self.inbox: queue.Queue = queue.Queue(maxsize=INBOX_FRAMES)
        self.behind = 0
        """Images dropped because detection fell behind."""
        self.published = 0
        self.pub = session.declare_publisher(
            self.keys.detections, express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.subscribers: list = []

    def publish(self, frame: CameraFrame) -> None:
        """Put one frame's detections on the wire."""
        self.pub.put(frame.encode())
        self.published += 1

    def on_image_sample(self, sample) -> None:
        """Zenoh callback: queue the image and its attachment (the oldest is dropped when the inbox is full)."""
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        item = (sample.payload.to_bytes(), attachment)
        while True:
            try:
                self.inbox.put_nowait(item)
                return
            except queue.Full:
                try:
                    self.inbox.get_nowait()
                    self.behind += 1
                except queue.Empty:
                    pass

    def run_images(self, stop: threading.Event) -> None:
        """Detect and publish every image that arrives on the image key until `stop`."""
        self.subscribers.append(self.session.declare_subscriber(self.image_key, self.on_image_sample))
        print("camera ready", flush=True)
        counter = 0
        while not stop.is_set():
            try:
                payload, attachment = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                image = decode_image(payload)
                frame = _attached_frame(attachment)
            except ValueError as e:
                self.rejects.reject(self.image_key, "image", str(e))
                continue
            frame = counter if frame is None else frame
            counter = frame + 1
            try:
                self.publish(self.node.on_image(frame, image))
            except ShoalError as e:  # e.g. an image of another size than the calibration's
                self.rejects.reject(self.image_key, "size", str(e))

    def run_video(
        self, capture, source: str | int, stop: threading.Event, fast: bool = False, first_frame: int = 0
    ) -> None:
        """Detect and publish every frame of an opened video file (at its frame rate unless `fast`) or device."""
        import cv2

        period = None
        if isinstance(source, str) and not fast:
            fps = capture.get(cv2.CAP_PROP_FPS)
            period = 1.0 / fps if fps and fps > 0 else 1.0 / 25
        print("camera ready", flush=True)
        try:
            due = time.monotonic()
            for k, image in enumerate(video_frames(capture, _what(source))):
                if stop.is_set():
                    break
                if period is not None:
                    if stop.wait(max(due - time.monotonic(), 0.0)):
                        break
                    due += period
                self.publish(self.node.on_image(first_frame + k, image))
        finally:
            capture.release()

    def close(self) -> None:
        """Undeclare what this loop declared."""
        for sub in self.subscribers:
            sub.undeclare()
        self.pub.undeclare()

    def summary(self) -> dict:
        """The node's counts, what was published, dropped for falling behind, and rejected by reason."""
        return {**self.node.summary(), "published": self.published, "behind": self.behind,
                "rejected": self.rejects.counts()}  # fmt: skip


def _attached_frame(attachment: bytes | None) -> int | None:
    """The frame index in an image's attachment ({"frame": k}), None if there is none; ValueError if malformed."""
    if attachment is None:
        return None
    try:
        frame = json.loads(attachment).get("frame")
    except (ValueError, AttributeError, UnicodeDecodeError):
        raise ValueError(f'attachment {attachment[:40]!r} is not {{"frame": k}}') from None
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise ValueError(f"attachment frame {frame!r} is not an integer >= 0")
    return frame
