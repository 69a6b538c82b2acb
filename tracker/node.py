"""The tracker process: camera frames in; filtered poses and each fish's observation out, by the simulator's own code.

Start-up: a track begins at a known pose. The hub (or an operator with `--start FILE`)
publishes `shoal.StartPoses` on `shoal/hub/start` for the fish entering the pool; until a
fish has a start pose it is not tracked. Which fish: all with start poses, or only those in
`--fish IDS`, or only those whose controller is alive (`--fish-from liveliness`). A fish
lost for longer than the coast limit gets no observations, so its controller's watchdog
stops it; the formation of the others re-spaces as if it had left.

With `score=True` (rehearsal in the simulated pool) the process also hears the hub's true
poses (`shoal/swarm/state`) and scores its own output against them (tracker.score).
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np

from simhub.config import TaskConfig
from simhub.formation import DEFAULT_RADIUS_CM, POOL_CENTRE_CM, fitted_formation
from simhub.observation import OBS_LAYOUT_VERSION, FormationObserver
from simhub.wire.keys import DEFAULT_NAMESPACE, Keys
from simhub.wire.messages import CameraFrame, FishObservation, FormationMessage, StartPoses, SwarmState, TrackedPoses
from simhub.wire.schema import MessageError
from simhub.wire.session import OBSERVATIONS_EXPRESS, RejectLog
from tracker.config import TrackerConfig
from tracker.score import TruthMatcher
from tracker.tracker import Tracker, tracked_poses_message

log = logging.getLogger("shoal.tracker")
DITHER_SEED = 0x5D17
"""Seeds the observation dither with the frame number."""


class TrackerNode:
    """A Tracker plus the formation in force: frames in, (TrackedPoses, observations) out; no network."""

    def __init__(
        self, config: TrackerConfig | None = None, task: TaskConfig | None = None, only: set[int] | None = None
    ):
        self.tracker = Tracker(config)
        self.task = task or TaskConfig()
        self.only = only
        self.formation = FormationMessage(0.0, list(POOL_CENTRE_CM), DEFAULT_RADIUS_CM, None, "equal")
        """The formation in force, as the hub last published it."""
        self.frame_s: list[float] = []
        self.known_start: dict[int, tuple[list[float], float]] = {}
        self._observer: FormationObserver | None = None
        self._observer_key: tuple | None = None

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

    def observer(self, n_fish: int) -> FormationObserver:
        """The observation inputs of the formation in force for `n_fish` seen fish (rebuilt when either changes)."""
        spec = self.formation
        slots = None if spec.slots_rad is None else tuple(spec.slots_rad)
        key = (n_fish, tuple(spec.centre_cm), spec.radius_cm, slots)
        if key != self._observer_key or self._observer is None:
            formation = fitted_formation(n_fish, spec.radius_cm, slots, tuple(spec.centre_cm), spec.name)
            self._observer = FormationObserver.of_formation(formation, self.task)
            self._observer_key = key
        return self._observer

    def dithered(self, xy_cm: np.ndarray, frame: int) -> np.ndarray:
        """Filtered positions (n, 2) plus the observation dither (TrackerConfig.observation_dither_cm), a pure function
        of the frame number, so a replay computes the same observations."""
        c = self.tracker.config
        if c.observation_dither_cm == 0.0:
            return xy_cm
        rng = np.random.default_rng([DITHER_SEED, int(frame) % 2**63])
        magnitude = rng.normal(c.observation_dither_cm, c.observation_dither_std_cm, len(xy_cm))
        direction = rng.uniform(0.0, 2.0 * np.pi, len(xy_cm))
        return xy_cm + magnitude[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=1)

    def on_frame(self, frame: CameraFrame) -> tuple[TrackedPoses, list[FishObservation]]:
        """Track one frame; the filtered poses of every track and the observations of the fish not lost."""
        t0 = time.perf_counter()
        self.tracker.step(frame.detections)
        poses = self.tracker.poses()
        now = time.time()
        tracked = tracked_poses_message(poses, frame.frame, now)
        seen = [p for p in poses if p.status != "lost"]
        observations: list[FishObservation] = []
        if len(seen) >= 2:
            xy = self.dithered(np.array([p.xy_cm for p in seen]), frame.frame)[None]
            heading = np.array([p.heading_rad for p in seen])[None]
            values, neighbours = self.observer(len(seen)).observe(xy, heading)
            ids = [p.fish for p in seen]
            observations = [
                FishObservation(
                    f, frame.frame, now, OBS_LAYOUT_VERSION, values[0, i].tolist(), [ids[j] for j in neighbours[0, i]]
                )
                for i, f in enumerate(ids)
            ]
        self.frame_s.append(time.perf_counter() - t0)
        return tracked, observations


class TrackerLoop:
    """The tracker on one Zenoh session: callbacks queue what arrives, `run` tracks until stopped."""

    def __init__(
        self,
        session,
        node: TrackerNode,
        namespace: str = DEFAULT_NAMESPACE,
        from_liveliness: bool = False,
        score: bool = False,
    ) -> None:
        import zenoh

        self.session, self.node = session, node
        self.keys = keys = Keys(namespace)
        self.rejects = RejectLog(log)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.alive: set[int] = set()
        self.matcher = TruthMatcher() if score else None
        self.frames = 0
        self.held: CameraFrame | None = None
        """The newest frame that came before any track had started (start poses and frames travel on
        different keys, so the first frame can overtake them): tracked as soon as a track starts."""
        self._put_kind = zenoh.SampleKind.PUT
        self._block = zenoh.CongestionControl.BLOCK
        self.poses_pub = session.declare_publisher(keys.tracked_poses, congestion_control=self._block)
        self.obs_pubs: dict[int, object] = {}
        self.subscribers = [
            session.declare_subscriber(keys.detections, self._queue("frame")),
            session.declare_subscriber(keys.start_poses, self._queue("start")),
            session.declare_subscriber(keys.formation, self._queue("formation")),
        ]
        if score:
            self.subscribers.append(session.declare_subscriber(keys.state, self._queue("state")))
        if from_liveliness:
            node.only = set()
            self.subscribers.append(
                session.liveliness().declare_subscriber(keys.alive("*"), self.on_alive, history=True)
            )

    def _queue(self, kind: str):
        return lambda sample: self.inbox.put((kind, sample.payload.to_bytes()))

    def on_alive(self, sample) -> None:
        """A controller's liveliness token appeared or went (queued, as every callback)."""
        fish = self.keys.fish_id(str(sample.key_expr))
        if fish is not None:
            self.inbox.put(("alive", (fish, sample.kind == self._put_kind)))

    def publisher_for(self, fish: int):
        """The observation publisher of `fish`, declared the first time it is needed."""
        pub = self.obs_pubs.get(fish)
        if pub is None:
            pub = self.obs_pubs[fish] = self.session.declare_publisher(
                self.keys.obs(fish), express=OBSERVATIONS_EXPRESS, congestion_control=self._block
            )
        return pub

    def handle(self, kind: str, payload) -> None:
        """One queued item: a liveliness change, start poses, a formation, a true state or a camera frame."""
        node = self.node
        if kind == "alive":
            fish, alive = payload
            (self.alive.add if alive else self.alive.discard)(fish)
            node.allow(set(self.alive))
            self._track_held()
        elif kind == "start":
            msg = StartPoses.decode(payload)
            node.start(msg)
            for f in msg.fish:  # declared now, so they are matched before the first frame
                self.publisher_for(f)
            self._track_held()
        elif kind == "formation":
            node.formation = FormationMessage.decode(payload)
        elif kind == "state":
            assert self.matcher is not None
            self.matcher.on_state(SwarmState.decode(payload))
        else:
            frame = CameraFrame.decode(payload)
            if not node.tracker.tracks:
                self.held = frame  # nothing to track yet: keep it for the first start pose
                return
            self._track(frame)

    def _track_held(self) -> None:
        if self.held is not None and self.node.tracker.tracks:
            held, self.held = self.held, None
            self._track(held)

    def _track(self, frame: CameraFrame) -> None:
        """Track one frame; publish the filtered poses and each tracked fish's observation."""
        tracked, observations = self.node.on_frame(frame)
        self.poses_pub.put(tracked.encode())
        for msg in observations:
            self.publisher_for(msg.fish).put(msg.encode())
        if self.matcher is not None:
            self.matcher.on_poses(tracked)
        self.frames += 1

    def _handle_checked(self, kind: str, payload) -> None:
        try:
            self.handle(kind, payload)
        except MessageError as e:
            key = {
                "frame": self.keys.detections,
                "start": self.keys.start_poses,
                "state": self.keys.state,
            }.get(kind, self.keys.formation)
            self.rejects.reject(key, e.reason, str(e))

    def run(self, stop: threading.Event) -> dict:
        """Track until `stop` is set; returns counts, the median time per frame and, when scoring, the score."""
        print("tracker ready", flush=True)
        try:
            while not stop.is_set():
                try:
                    kind, payload = self.inbox.get(timeout=0.2)
                except queue.Empty:
                    continue
                self._handle_checked(kind, payload)
            while self.matcher is not None:  # the hub's last states may still be queued: score them
                try:
                    kind, payload = self.inbox.get_nowait()
                except queue.Empty:
                    break
                if kind == "state":
                    self._handle_checked(kind, payload)
        finally:
            for s in self.subscribers:
                s.undeclare()
        times = np.asarray(self.node.frame_s) * 1e3
        out = {
            "frames": self.frames,
            "frame_ms_median": float(np.median(times)) if len(times) else None,
            "rejected": self.rejects.counts(),
            "dropped_detections": dict(self.node.tracker.dropped),
        }
        if self.matcher is not None:
            out["tracking"] = self.matcher.score.summary()
        return out


def run_tracker(
    session,
    node: TrackerNode,
    namespace: str = DEFAULT_NAMESPACE,
    from_liveliness: bool = False,
    start: StartPoses | None = None,
    stop: threading.Event | None = None,
    score: bool = False,
) -> dict:
    """Track until `stop` is set (see TrackerLoop.run)."""
    loop = TrackerLoop(session, node, namespace, from_liveliness, score)
    if start is not None:
        node.start(start)
    return loop.run(stop or threading.Event())
