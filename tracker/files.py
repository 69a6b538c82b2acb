"""Tracker input from files: start poses (JSON), detections (JSON lines or CSV), and tracking a file offline."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from simhub.errors import ShoalError
from simhub.wire.messages import PROTOCOL_VERSION, CameraFrame, StartPoses, TrackedPoses
from simhub.wire.schema import MessageError
from tracker.node import TrackerNode

log = logging.getLogger("shoal.tracker")


def read_start_file(path: str | Path) -> StartPoses:
    """Start poses from a JSON file: {"fish": [...], "xy_cm": [[x, y], ...], "heading_rad": [...]} (step optional)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ShoalError(f"start file {str(path)!r} is not readable JSON: {e}") from None
    data = {"type": StartPoses.TYPE, "version": PROTOCOL_VERSION, "step": 0, "stamp": time.time(), **data}
    try:
        return StartPoses.from_dict(data)
    except MessageError as e:
        raise ShoalError(f"start file {str(path)!r}: {e}") from None


def read_detections(path: str | Path) -> list[CameraFrame]:
    """Frames from a JSON-lines file of shoal.CameraFrame (type/version optional) or a CSV file
    with header frame,stamp,x_cm,y_cm,heading_rad,confidence (one row per detection; empty heading = none).

    Malformed lines and detections with NaN are dropped and counted in the log.
    """
    path = Path(path)
    if not path.is_file():
        raise ShoalError(f"detections file {str(path)!r} does not exist")
    text = path.read_text()
    frames: list[CameraFrame] = []
    bad = 0
    if path.suffix.lower() == ".csv":
        import csv

        by_frame: dict[int, dict] = {}
        for row in csv.DictReader(text.splitlines()):
            try:
                k = int(row["frame"])
                heading = row.get("heading_rad", "")
                d = {
                    "x_cm": float(row["x_cm"]),
                    "y_cm": float(row["y_cm"]),
                    "heading_rad": float(heading) if heading not in ("", None) else None,
                    "confidence": float(row.get("confidence") or 1.0),
                }
                if not all(np.isfinite(v) for v in (d["x_cm"], d["y_cm"], d["heading_rad"] or 0.0)):
                    raise ValueError("not finite")
                by_frame.setdefault(k, {"frame": k, "stamp": float(row.get("stamp") or 0.0), "detections": []})
                by_frame[k]["detections"].append(d)
            except (KeyError, ValueError, TypeError):
                bad += 1
        frames = [CameraFrame(**v) for _, v in sorted(by_frame.items())]
    else:
        for line in text.splitlines():
            if not line.strip():
                continue
            try:
                data = json.loads(line, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
                data = {"type": CameraFrame.TYPE, "version": PROTOCOL_VERSION, **data}
                frames.append(CameraFrame.from_dict(data))
            except (ValueError, MessageError, TypeError):
                bad += 1
    if bad:
        log.warning("%s: dropped %d malformed lines or detections", path, bad)
    return frames


def track_file(node: TrackerNode, detections: str | Path, start: str | Path) -> Iterator[TrackedPoses]:
    """Track every frame of a detections file from the start poses of a start file; yields each frame's poses."""
    node.start(read_start_file(start))
    for frame in read_detections(detections):
        tracked, _ = node.on_frame(frame)
        yield tracked
