"""The tracker process: camera frames in; filtered poses and each fish's observation out, by the simulator's own code.

Start-up: a track begins at a known pose. The hub (or an operator with `--start FILE`)
publishes `shoal.StartPoses` on `shoal/hub/start` for the fish entering the pool; until a
fish has a start pose it is not tracked. Which fish: all with start poses, or only those in
`--fish IDS`, or only those whose controller is alive (`--fish-from liveliness`). A fish
lost for longer than the coast limit gets no observations, so its controller's watchdog
stops it; the formation of the others re-spaces as if it had left.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np

from simhub.config import TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError
from simhub.formation import POOL_CENTRE_CM, Formation, preset_slots
from simhub.protocol import (
    CameraFrame,
    FishObservation,
    FormationMessage,
    Keys,
    MessageError,
    StartPoses,
    TrackedPoses,
)
from simhub.transport import RejectLog
from tracker.tracker import Tracker, TrackerConfig

log = logging.getLogger("shoal.tracker")


def tracked_poses(poses: dict, frame: int, stamp: float) -> TrackedPoses:
    """A `Tracker.poses()` result as the TrackedPoses message of a frame."""
    v = poses.values()
    return TrackedPoses(
        frame, stamp, list(poses), [p[0].tolist() for p in v], [p[1] for p in v], [p[2] for p in v],
        [[p[3][0, 0], p[3][0, 1], p[3][1, 1]] for p in v], [p[4] for p in v],
    )  # fmt: skip


class TrackerNode:
    """A Tracker plus the formation in force: frames in, (TrackedPoses, observations) out; no network."""

    def __init__(
        self, config: TrackerConfig | None = None, task: TaskConfig | None = None, only: set[int] | None = None
    ):
        self.tracker = Tracker(config)
        self.task = task or TaskConfig()
        self.only = only
        self.formation = FormationMessage(0.0, list(POOL_CENTRE_CM), 80.0, None, "equal")
        self.frame_s: list[float] = []
        self.known_start: dict[int, tuple[list[float], float]] = {}
        self._pool: Pool | None = None
        self._pool_key: tuple | None = None

    def start(self, msg: StartPoses) -> None:
        """Seed tracks at known poses (fish not selected by `only` are ignored)."""
        for f, xy, h in zip(msg.fish, msg.xy_cm, msg.heading_rad, strict=True):
            self.known_start[f] = (xy, h)
            if self.only is None or f in self.only:
                self.tracker.start(f, xy, h)

    def allow(self, fish: set[int]) -> None:
        """Track only these fish (their controllers are alive); a newly allowed one starts at its known pose."""
        for f in fish - set(self.tracker.tracks):
            if f in self.known_start:
                self.tracker.start(f, *self.known_start[f])
        for f in set(self.tracker.tracks) - fish:
            self.tracker.forget(f)
        self.only = set(fish)

    def _observer(self, fish: list[int]) -> Pool:
        spec = self.formation
        key = (
            tuple(fish),
            tuple(spec.centre_cm),
            spec.radius_cm,
            None if spec.slots_rad is None else tuple(spec.slots_rad),
        )
        if key != self._pool_key:
            slots = spec.slots_rad if spec.slots_rad is not None and len(spec.slots_rad) == len(fish) else None
            angles = preset_slots("equal", len(fish)) if slots is None else np.asarray(slots)
            formation = Formation(spec.radius_cm, tuple(angles), tuple(spec.centre_cm))
            self._pool = Pool(len(fish), formation=formation, task=self.task, fish_ids=fish)
            self._pool_key = key
        assert self._pool is not None
        return self._pool

    def on_frame(self, frame: CameraFrame) -> tuple[TrackedPoses, list[FishObservation]]:
        """Track one frame; the filtered poses of every track and the observations of the fish not lost."""
        t0 = time.perf_counter()
        self.tracker.step(frame.detections)
        poses = self.tracker.poses()
        now = time.time()
        tracked = tracked_poses(poses, frame.frame, now)
        seen = [f for f, p in poses.items() if p[4] != "lost"]
        observations: list[FishObservation] = []
        if len(seen) >= 2:
            xy = np.array([poses[f][0] for f in seen])[None]
            heading = np.array([poses[f][1] for f in seen])[None]
            values, neighbours = self._observer(seen).observe_poses(xy, heading)
            observations = [
                FishObservation(f, frame.frame, now, 1, values[0, i].tolist(), [seen[j] for j in neighbours[0, i]])
                for i, f in enumerate(seen)
            ]
        self.frame_s.append(time.perf_counter() - t0)
        return tracked, observations


def run_tracker(
    session,
    node: TrackerNode,
    namespace: str = "shoal",
    from_liveliness: bool = False,
    start_file: str | None = None,
    stop: threading.Event | None = None,
) -> dict:
    """Track until `stop` is set; returns counts and the median time per frame."""
    import zenoh

    stop = stop or threading.Event()
    keys = Keys(namespace)
    rejects = RejectLog(log)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    alive: set[int] = set()
    block = zenoh.CongestionControl.BLOCK
    poses_pub = session.declare_publisher(keys.tracked_poses, congestion_control=block)
    obs_pubs: dict[int, object] = {}

    def publisher_for(fish: int):
        pub = obs_pubs.get(fish)
        if pub is None:
            pub = obs_pubs[fish] = session.declare_publisher(keys.obs(fish), express=True, congestion_control=block)
        return pub

    def on_alive(sample) -> None:
        fish = keys.fish_id(str(sample.key_expr))
        if fish is not None:
            inbox.put(("alive", fish, sample.kind == zenoh.SampleKind.PUT))

    subscribers = [
        session.declare_subscriber(keys.detections, lambda s: inbox.put(("frame", s.payload.to_bytes(), None))),
        session.declare_subscriber(keys.start_poses, lambda s: inbox.put(("start", s.payload.to_bytes(), None))),
        session.declare_subscriber(keys.formation, lambda s: inbox.put(("formation", s.payload.to_bytes(), None))),
    ]
    if from_liveliness:
        node.only = set()
        subscribers.append(session.liveliness().declare_subscriber(keys.alive("*"), on_alive, history=True))
    if start_file:
        node.start(read_start_file(start_file))
    print("tracker ready", flush=True)
    frames = 0
    try:
        while not stop.is_set():
            try:
                kind, payload, extra = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                if kind == "alive":
                    (alive.add if extra else alive.discard)(payload)
                    node.allow(set(alive))
                elif kind == "start":
                    msg = StartPoses.decode(payload)
                    node.start(msg)
                    for f in msg.fish:  # declared now, so they are matched before the first frame
                        publisher_for(f)
                elif kind == "formation":
                    node.formation = FormationMessage.decode(payload)
                else:
                    frame = CameraFrame.decode(payload)
                    tracked, observations = node.on_frame(frame)
                    poses_pub.put(tracked.encode())
                    for msg in observations:
                        publisher_for(msg.fish).put(msg.encode())
                    frames += 1
            except MessageError as e:
                key = {"frame": keys.detections, "start": keys.start_poses}.get(kind, keys.formation)
                rejects.reject(key, e.reason, str(e))
    finally:
        for s in subscribers:
            s.undeclare()
    times = np.asarray(node.frame_s) * 1e3
    return {
        "frames": frames,
        "frame_ms_median": float(np.median(times)) if len(times) else None,
        "rejected": rejects.counts(),
        "dropped_detections": dict(node.tracker.dropped),
    }


def read_start_file(path: str | Path) -> StartPoses:
    """Start poses from a JSON file: {"fish": [...], "xy_cm": [[x, y], ...], "heading_rad": [...]} (step optional)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ShoalError(f"start file {str(path)!r} is not readable JSON: {e}") from None
    data = {"type": StartPoses.TYPE, "version": 1, "step": 0, "stamp": time.time(), **data}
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
                data = {"type": CameraFrame.TYPE, "version": 1, **data}
                frames.append(CameraFrame.from_dict(data))
            except (ValueError, MessageError, TypeError):
                bad += 1
    if bad:
        log.warning("%s: dropped %d malformed lines or detections", path, bad)
    return frames
