"""The simulation hub: the simulated pool (one `Pool`, B = 1) served over Zenoh, in lockstep or at the wall clock.

`SwarmSim` is the hub without the network: membership, formation, observation and action
messages, stepping and the error ROWs; `run_hub` puts it on a Zenoh session.

Lockstep: publish step k's observations, wait for every live fish's step-k action (up to a
deadline, after which a missing fish gets the safe stop for that step), then step. With no
deadline missed, a run is a pure function of seed, policies and membership (every field of
every message but `stamp`). Realtime: step on the wall clock at `hz` with each fish's
latest action; an action older than `stale_steps` steps counts as missing.

Membership: a fish joins when its liveliness token appears and leaves when it disappears,
at the next step boundary; the formation re-spaces for the new count unless its slots fit.
The first fish start where `Pool.reset` puts them; a fish joining later is placed where an
unordered reset would put it (angle, offset and heading from the task's start ranges, drawn
from the counter-based noise keyed by the run's seed and the fish id). The task needs two
fish: with fewer the hub waits.
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from simhub import noise
from simhub.actions import STOP
from simhub.camera import CameraConfig, TrackingScore, camera_frame
from simhub.config import ModelConfig, TaskConfig
from simhub.core import _RESET_CHANNELS, Pool
from simhub.episode import EpisodeResult, evaluate_poses
from simhub.errors import ShoalError, require_choice, require_positive
from simhub.formation import POOL_CENTRE_CM, Formation, preset_slots
from simhub.geometry import TWO_PI, wrap_angle
from simhub.protocol import (
    MODES,
    CameraFrame,
    FishAction,
    FishObservation,
    FormationMessage,
    HubStatus,
    Keys,
    MessageError,
    StartPoses,
    SwarmState,
    TrackedPoses,
    check_action_cpg,
)
from simhub.transport import RejectLog

log = logging.getLogger("shoal.hub")

OUTPUTS = ("observations", "detections")


@dataclass(frozen=True)
class HubSettings:
    """How the hub runs; every field is a command-line option of `shoal hub`."""

    mode: str = "lockstep"
    """'lockstep' or 'realtime'."""
    hz: float = 25.0
    """Realtime step rate (the model's 1/25 s step stays the physics step)."""
    seed: int = 0
    """Seed of the start poses and of all noise."""
    steps: int | None = None
    """Stop after this many steps (None: run until stopped)."""
    duration_s: float | None = None
    """Stop after this much wall time (None: no limit)."""
    min_fish: int = 2
    """Do not start stepping before this many fish are live."""
    start_timeout_s: float | None = None
    """Give up if `min_fish` are not live after this long (None: wait for ever)."""
    deadline_s: float = 1.0
    """Lockstep: how long to wait for a step's actions before a missing fish gets the safe stop."""
    stale_steps: int = 5
    """Realtime: an action answering an observation older than this many steps counts as missing."""
    radius_cm: float = 80.0
    """Target radius R_C of the starting formation."""
    slots: str | list[float] = "equal"
    """Starting slots: a preset name or one angle per fish (rad)."""
    centre_cm: tuple[float, float] = POOL_CENTRE_CM
    """Target circle centre of the starting formation."""
    model: ModelConfig = field(default_factory=ModelConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    namespace: str = "shoal"
    on_leave: str = "remove"
    """When a controller's token goes: 'remove' the fish (the formation re-spaces) or 'stop' it in place
    (it gets the safe stop every step and resumes when a controller with its id comes back)."""
    output: str = "observations"
    """'observations': each fish's observation; 'detections': camera frames for a tracker (simhub.camera)."""
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self) -> None:
        require_choice("mode", self.mode, MODES)
        require_choice("output", self.output, OUTPUTS)
        require_choice("on_leave", self.on_leave, ("remove", "stop"))
        require_positive("hz", self.hz)
        require_positive("deadline_s", self.deadline_s)
        require_positive("radius_cm", self.radius_cm)
        if self.steps is not None and (int(self.steps) != self.steps or self.steps < 1):
            raise ShoalError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.duration_s is not None:
            require_positive("duration_s", self.duration_s)
        if int(self.min_fish) != self.min_fish or self.min_fish < 2:
            raise ShoalError(f"min_fish must be an integer >= 2 (the task needs two fish), got {self.min_fish!r}")
        if self.seed < 0:
            raise ShoalError(f"seed must be an integer >= 0, got {self.seed!r}")


def join_pose(seed: int, fish_id: int, centre_cm: np.ndarray, radius_cm: float, task: TaskConfig):
    """Where a fish joining a running pool starts: ((2,) xy cm, heading rad), a pure function of seed and id."""
    key = noise.step_keys(np.array([seed]), np.array([0]), np.array([noise.RESET_STEP], dtype=np.uint64))
    u = noise.uniforms(key, noise.lane_keys(np.array([fish_id]), _RESET_CHANNELS))[0, 0]
    theta = TWO_PI * u[0]
    lo, hi = task.start_offset_range_cm
    rho = radius_cm - (lo + (hi - lo) * u[1])
    lo, hi = task.start_heading_range_rad
    heading = wrap_angle(theta + task.direction_sign * 0.5 * np.pi + lo + (hi - lo) * u[2])
    return np.asarray(centre_cm) + rho * np.array([np.cos(theta), np.sin(theta)]), float(heading)


class SwarmSim:
    """The hub's pool and bookkeeping, without the network: messages in, messages out."""

    def __init__(self, settings: HubSettings) -> None:
        self.settings = settings
        self.members: list[int] = []
        self.pool: Pool | None = None
        self.step = 0
        self.formation_spec = FormationMessage(
            stamp=time.time(),
            centre_cm=list(settings.centre_cm),
            radius_cm=float(settings.radius_cm),
            slots_rad=None if settings.slots == "equal" else _preset_or_list(settings.slots),
            name=settings.slots if isinstance(settings.slots, str) else "custom",
        )
        self._segment: list[tuple] = []
        """Per state since the last membership or formation change: pose, errors, collision onsets, action."""
        self._parked: dict[int, tuple] = {}
        """Poses of fish kept while fewer than two are live (the pool cannot step one fish)."""

    # --- membership and formation ---------------------------------------------------------
    def set_members(self, fish: list[int]) -> bool:
        """Put a new membership in force at this step boundary; True if it changed."""
        fish = sorted(set(fish))
        if fish == self.members:
            return False
        old = {} if self.pool is None else {f: i for i, f in enumerate(self.members)}
        poses = None if self.pool is None else (self.pool.xy_cm[0].copy(), self.pool.heading_rad[0].copy())
        motion = None if self.pool is None else self.pool.motion_state[0].copy()
        self.members = fish
        self._segment = []
        if len(fish) < 2:
            if self.pool is not None:
                self._parked = {f: (poses[0][old[f]], poses[1][old[f]], motion[old[f]]) for f in fish if f in old}
            self.pool = None
            return True
        parked = self._parked
        formation = self.resolved_formation()
        pool = Pool(len(fish), 1, self.settings.seed, self.settings.model, self.settings.task, formation, fish_ids=fish)
        if self.step == 0:  # nothing has moved yet: every fish starts where reset puts it
            pool.reset()
        else:
            xy = np.zeros((1, len(fish), 2))
            heading = np.zeros((1, len(fish)))
            for i, f in enumerate(fish):
                if f in old:
                    xy[0, i], heading[0, i] = poses[0][old[f]], poses[1][old[f]]
                    pool.motion_state[0, i] = motion[old[f]]
                elif f in parked:
                    xy[0, i], heading[0, i], pool.motion_state[0, i] = parked[f]
                else:
                    xy[0, i], heading[0, i] = join_pose(
                        self.settings.seed, f, formation.centre_cm, formation.radius_cm, self.settings.task
                    )
            pool.step_count[:] = self.step
            pool.set_poses(xy, heading)
        self._parked = {}
        self.pool = pool
        self._new_segment()
        return True

    def set_formation(self, spec: FormationMessage) -> bool:
        """Put a new formation in force from this step on; True if it changed what the fish see."""
        same = (spec.centre_cm, spec.radius_cm, spec.slots_rad) == (
            self.formation_spec.centre_cm,
            self.formation_spec.radius_cm,
            self.formation_spec.slots_rad,
        )
        if same:
            return False
        self.formation_spec = spec
        if self.pool is not None:
            self.pool.set_formation(self.resolved_formation())
            self._new_segment()
        return True

    def resolved_formation(self) -> Formation:
        """The formation in force for the live fish: the spec's slots if they fit, else equal spacing."""
        spec, n = self.formation_spec, max(len(self.members), 2)
        slots = spec.slots_rad
        if slots is None or len(slots) != n:
            if slots is not None:
                log.warning("formation %r has %d slots for %d fish: equal spacing instead", spec.name, len(slots), n)
            return Formation(spec.radius_cm, tuple(preset_slots("equal", n)), tuple(spec.centre_cm), "equal")
        return Formation(spec.radius_cm, tuple(slots), tuple(spec.centre_cm), spec.name)

    # --- one step -------------------------------------------------------------------------
    def observations(self, stamp: float) -> list[FishObservation]:
        """Every live fish's observation of the current step."""
        assert self.pool is not None
        values = self.pool.obs[0].tolist()
        neighbours = self.pool.neighbours[0].tolist()
        ids = self.members
        return [
            FishObservation(f, self.step, stamp, 1, values[i], [ids[j] for j in neighbours[i]])
            for i, f in enumerate(ids)
        ]

    def camera(self, stamp: float) -> tuple[CameraFrame, list[int | None]]:
        """The simulated camera's frame of the current step, and which fish each detection shows."""
        assert self.pool is not None
        detections, truth = camera_frame(
            self.settings.seed, 0, self.step, np.asarray(self.members), self.pool.xy_cm[0], self.pool.heading_rad[0],
            self.settings.camera, self.settings.model,
        )  # fmt: skip
        return CameraFrame(self.step, stamp, detections), truth

    def start_poses(self, stamp: float, fish: list[int] | None = None) -> StartPoses:
        """The current true poses of `fish` (default: all), as known start poses for a tracker."""
        assert self.pool is not None
        index = [self.members.index(f) for f in (fish if fish is not None else self.members)]
        return StartPoses(
            self.step, stamp, [self.members[i] for i in index], self.pool.xy_cm[0, index].tolist(),
            self.pool.heading_rad[0, index].tolist(),
        )  # fmt: skip

    def state(self, stamp: float, actions: list[int] | None, late: list[int]) -> SwarmState:
        """The swarm state of the current step with the actions applied at it (None after the last step)."""
        assert self.pool is not None
        f = self.pool.formation(0)
        return SwarmState(
            step=self.step,
            stamp=stamp,
            seed=self.settings.seed,
            mode=self.settings.mode,
            fish=list(self.members),
            xy_cm=self.pool.xy_cm[0].tolist(),
            heading_rad=self.pool.heading_rad[0].tolist(),
            action=actions,
            late=late,
            formation={
                "centre_cm": list(f.centre_cm),
                "radius_cm": f.radius_cm,
                "slots_rad": list(f.slot_angles_rad),
                "name": f.name,
            },
        )

    def advance(self, actions: dict[int, int]) -> tuple[list[int], list[int]]:
        """Step the pool with each member's action (missing ones get the safe stop); returns (applied, late)."""
        assert self.pool is not None
        applied = [actions.get(f, STOP) for f in self.members]
        late = [f for f in self.members if f not in actions]
        self.pool.step(np.asarray([applied], dtype=np.int64))
        self.step += 1
        self._record(applied)
        return applied, late

    def _record(self, action: list[int] | None) -> None:
        """Append the current true pose to the segment (the first state of a segment has no action)."""
        assert self.pool is not None
        self._segment.append((self.pool.xy_cm[0].copy(), self.pool.heading_rad[0].copy(), action))

    def _new_segment(self) -> None:
        self._segment = []
        if self.pool is not None:
            self._record(None)

    def segment(self) -> EpisodeResult | None:
        """The run since the last membership or formation change, as an evaluated episode (errors computed here)."""
        if len(self._segment) < 2 or self.pool is None:
            return None
        return evaluate_poses(
            self.pool.formation(0),
            np.stack([s[0] for s in self._segment]),
            np.stack([s[1] for s in self._segment]),
            np.asarray([s[2] for s in self._segment[1:]]),
            self.settings.seed,
            self.settings.task,
        )

    def rows(self) -> list[dict]:
        """The foundation's error ROWs over the steps since the last membership or formation change."""
        episode = self.segment()
        return [] if episode is None else episode.rows()


def _preset_or_list(slots: str | list[float]) -> list[float] | None:
    if isinstance(slots, str):
        return None if slots == "equal" else preset_slots(slots, 3).tolist()
    return [float(s) for s in slots]


class _Inbox:
    """What the subscriber callbacks hand to the hub's loop: actions, membership and formation changes."""

    def __init__(self, sim: SwarmSim, keys: Keys, rejects: RejectLog) -> None:
        self.sim, self.keys, self.rejects = sim, keys, rejects
        self.lock = threading.Condition()
        self.alive: set[int] = set()
        self.members: set[int] = set()
        self.expected_step = -1
        self.actions: dict[int, int] = {}
        self.latest: dict[int, tuple[int, int]] = {}
        """Realtime: fish -> (step answered, action) of its newest action."""
        self.watchdog_actions = 0
        import zenoh

        self.put_kind = zenoh.SampleKind.PUT
        self.formations: queue.SimpleQueue[FormationMessage] = queue.SimpleQueue()
        self.changed = threading.Event()

    # callbacks: decode and file, never call zenoh
    def on_alive(self, sample) -> None:
        fish = self.keys.fish_id(str(sample.key_expr))
        if fish is None:
            self.rejects.reject(str(sample.key_expr), "key", "liveliness token outside fish/{id}/alive")
            return
        with self.lock:
            if sample.kind == self.put_kind:
                self.alive.add(fish)
            else:
                self.alive.discard(fish)
            self.lock.notify_all()
        self.changed.set()

    def on_action(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = FishAction.decode(sample.payload.to_bytes())
            if self.keys.fish_id(key) != msg.fish:
                raise MessageError("other-fish", f"fish {msg.fish} on another fish's key")
            check_action_cpg(msg)
        except MessageError as e:
            self.rejects.reject(key, e.reason, str(e))
            return
        with self.lock:
            if msg.source == "watchdog":  # the fish saw no observation for a while: it has stopped
                self.watchdog_actions += 1
                previous = self.latest.get(msg.fish)
                if previous is None or msg.step >= previous[0]:
                    self.latest[msg.fish] = (msg.step, msg.action)
                return
            if msg.fish not in self.members:
                reason = "not-member"
            elif self.expected_step >= 0:  # lockstep
                if msg.step != self.expected_step:
                    reason = "stale"
                elif msg.fish in self.actions:
                    reason = "duplicate"
                else:
                    self.actions[msg.fish] = msg.action
                    if self.members.issubset(self.actions.keys() | (self.members - self.alive)):
                        self.lock.notify_all()
                    return
            else:  # realtime
                previous = self.latest.get(msg.fish)
                if previous is not None and msg.step < previous[0]:
                    reason = "stale"
                else:
                    self.latest[msg.fish] = (msg.step, msg.action)
                    return
        self.rejects.reject(key, reason, f"action for step {msg.step} from fish {msg.fish}")

    def on_formation(self, sample) -> None:
        try:
            msg = FormationMessage.decode(sample.payload.to_bytes())
            Formation(msg.radius_cm, tuple(msg.slots_rad or (0.0, 1.0)), tuple(msg.centre_cm))
        except (MessageError, ShoalError) as e:
            self.rejects.reject(str(sample.key_expr), getattr(e, "reason", "formation"), str(e))
            return
        self.formations.put(msg)
        self.changed.set()


def run_hub(
    session, settings: HubSettings, stop: threading.Event | None = None, version: str = ""
) -> tuple[dict, EpisodeResult | None]:
    """Serve the simulated pool on `session` until the steps or duration are done or `stop` is set.

    Returns the run summary (steps, error ROWs, step time median/p99 in ms, late steps,
    rejections) and the run since the last membership or formation change as an episode.
    """
    import zenoh

    stop = stop or threading.Event()
    keys = Keys(settings.namespace)
    sim = SwarmSim(settings)
    rejects = RejectLog(log)
    inbox = _Inbox(sim, keys, rejects)
    lockstep = settings.mode == "lockstep"
    publishers: dict[int, object] = {}
    block = zenoh.CongestionControl.BLOCK  # DROP (zenoh's default) loses messages in bursts on a busy machine
    state_pub = session.declare_publisher(keys.state, congestion_control=block)
    status_pub = session.declare_publisher(keys.hub_status)
    formation_pub = session.declare_publisher(keys.formation, allowed_destination=zenoh.Locality.REMOTE)
    subscribers = [
        session.declare_subscriber(keys.action("*"), inbox.on_action),
        session.declare_subscriber(keys.formation, inbox.on_formation, allowed_origin=zenoh.Locality.REMOTE),
        session.liveliness().declare_subscriber(keys.alive("*"), inbox.on_alive, history=True),
    ]
    detections = settings.output == "detections"
    camera_pub = session.declare_publisher(keys.detections, express=True, congestion_control=block)
    start_pub = session.declare_publisher(keys.start_poses, congestion_control=block)
    score = TrackingScore()
    tracked: queue.SimpleQueue = queue.SimpleQueue()
    if detections:
        subscribers.append(session.declare_subscriber(keys.tracked_poses, lambda s: tracked.put(s.payload.to_bytes())))
    step_s: list[float] = []
    late_steps = 0
    missing_actions = 0
    phase = "waiting"
    last_status = 0.0

    def publish_status() -> None:
        nonlocal last_status
        last_status = time.monotonic()
        status = HubStatus(
            time.time(), phase, settings.mode, settings.seed, sim.step, settings.hz,
            settings.model.dynamics, list(sim.members), rejects.counts(), version,
        )  # fmt: skip
        status_pub.put(status.encode())

    def publish_formation() -> None:
        formation_pub.put(replace(sim.formation_spec, stamp=time.time()).encode())

    observed_step = -1
    stopped: set[int] = set()

    truths: dict[int, tuple[dict, dict]] = {}

    def publish_observations() -> None:
        nonlocal observed_step
        observed_step = sim.step
        if detections:  # the tracker makes the observations from these
            frame, truth = sim.camera(time.time())
            camera_pub.put(frame.encode())
            assert sim.pool is not None
            true_xy = {f: sim.pool.xy_cm[0, i].copy() for i, f in enumerate(sim.members)}
            true_heading = {f: float(sim.pool.heading_rad[0, i]) for i, f in enumerate(sim.members)}
            score.add_raw(frame.detections, truth, true_xy)
            truths[sim.step] = (true_xy, true_heading)
            return
        for msg in sim.observations(time.time()):
            publishers[msg.fish].put(msg.encode())

    def score_tracker() -> None:
        """Score the tracker's poses that have arrived against the truth of their frames."""
        while True:
            try:
                poses = TrackedPoses.decode(tracked.get_nowait())
            except queue.Empty:
                return
            except MessageError as e:
                rejects.reject(keys.tracked_poses, e.reason, str(e))
                continue
            truth = truths.pop(poses.frame, None)
            if truth is not None:
                score.add_poses(poses.to_dict(), *truth)
            for old in [k for k in truths if k < poses.frame - 50]:
                truths.pop(old)

    def take_changes() -> None:
        """Apply membership and formation changes at a step boundary."""
        with inbox.lock:
            alive = sorted(inbox.alive)
        before = set(sim.members)
        if settings.on_leave == "stop" and sim.pool is not None:
            gone = sorted(before - set(alive))
            for f in gone:
                if f not in stopped:
                    log.warning("fish %d's controller is gone at step %d: safe stop until it returns", f, sim.step)
            for f in stopped - set(gone):
                log.info("fish %d's controller is back at step %d", f, sim.step)
            stopped.clear()
            stopped.update(gone)
            alive = sorted(before | set(alive))
        if sim.set_members(alive):
            log.info("fish in the pool at step %d: %s", sim.step, alive)
            if sim.pool is not None:
                entering = sim.members if sim.step == 0 else [f for f in sim.members if f not in before]
                if entering:
                    start_pub.put(sim.start_poses(time.time(), entering).encode())
            for f in alive:
                if f not in publishers:
                    publishers[f] = session.declare_publisher(keys.obs(f), express=True, congestion_control=block)
            with inbox.lock:
                inbox.members = set(sim.members)
            publish_status()
        while True:
            try:
                spec = inbox.formations.get_nowait()
            except queue.Empty:
                break
            if sim.set_formation(spec):
                log.info("formation %s R_C=%.1f cm in force from step %d", spec.name, spec.radius_cm, sim.step)
                publish_formation()

    started = time.monotonic()
    waited_since = time.monotonic()
    next_tick = None
    period = 1.0 / settings.hz
    publish_formation()
    publish_status()
    try:
        while not stop.is_set():
            if settings.steps is not None and sim.step >= settings.steps:
                break
            elapsed_s = time.monotonic() - started
            if settings.duration_s is not None and phase == "running" and elapsed_s > settings.duration_s:
                break
            if time.monotonic() - last_status > 1.0:
                publish_status()
                publish_formation()  # for processes that came late (a tracker needs it)
                if sim.pool is not None and detections and sim.step == 0:
                    start_pub.put(sim.start_poses(time.time()).encode())
            take_changes()
            if phase == "waiting":
                if len(sim.members) < settings.min_fish:
                    if settings.start_timeout_s and time.monotonic() - waited_since > settings.start_timeout_s:
                        raise ShoalError(
                            f"only {len(sim.members)} of {settings.min_fish} fish joined within "
                            f"{settings.start_timeout_s:g} s: {sim.members}"
                        )
                    inbox.changed.wait(0.05)
                    inbox.changed.clear()
                    continue
                phase, started = "running", time.monotonic()
                log.info("running %s with %d fish, seed %d", settings.mode, len(sim.members), settings.seed)
                publish_status()
            if sim.pool is None:  # fewer than two fish: wait for more
                inbox.changed.wait(0.05)
                inbox.changed.clear()
                continue

            if lockstep:
                t0 = time.perf_counter()
                with inbox.lock:
                    inbox.expected_step, inbox.actions = sim.step, {}
                publish_observations()
                deadline = time.monotonic() + settings.deadline_s
                with inbox.lock:
                    while not stop.is_set():
                        waiting = inbox.members & inbox.alive - inbox.actions.keys()
                        remaining = deadline - time.monotonic()
                        if not waiting or remaining <= 0:
                            break
                        inbox.lock.wait(min(remaining, 0.1))
                    actions, inbox.expected_step = dict(inbox.actions), -1
                if stop.is_set():
                    break
            else:
                if observed_step != sim.step:
                    publish_observations()
                now = time.monotonic()
                if next_tick is None:
                    next_tick = now
                if now < next_tick:
                    stop.wait(next_tick - now)
                    continue
                t0 = time.perf_counter()
                if now - next_tick > 0.5 * period:
                    late_steps += 1
                next_tick += period
                if next_tick < now - period:  # fell far behind: do not try to catch up in a burst
                    next_tick = now + period
                with inbox.lock:
                    actions = {
                        f: a
                        for f, (k, a) in inbox.latest.items()
                        if f in inbox.members and sim.step - k <= settings.stale_steps
                    }
            applied_state = sim.state(time.time(), None, [])
            applied, late = sim.advance(actions)
            missing_actions += len(late)
            late_alive = [f for f in late if f not in stopped]
            if late_alive and lockstep:
                log.warning(
                    "step %d: no action from fish %s by the deadline; safe stop applied", sim.step - 1, late_alive
                )
            state_pub.put(replace(applied_state, action=applied, late=late).encode())
            if not lockstep:
                publish_observations()
            step_s.append(time.perf_counter() - t0)
            if detections:
                score_tracker()
        if sim.pool is not None:
            state_pub.put(sim.state(time.time(), None, []).encode())
        phase = "done"
        publish_status()
    finally:
        for s in subscribers:
            s.undeclare()
    times_ms = np.asarray(step_s) * 1e3
    summary = {
        "steps": sim.step,
        "mode": settings.mode,
        "seed": settings.seed,
        "fish": list(sim.members),
        "results": sim.rows(),
        "radius_cm": sim.resolved_formation().radius_cm,
        "step_ms": {
            "median": float(np.median(times_ms)) if len(times_ms) else None,
            "p99": float(np.percentile(times_ms, 99)) if len(times_ms) else None,
        },
        "late_steps": late_steps,
        "missing_actions": missing_actions,
        "watchdog_actions": inbox.watchdog_actions,
        "rejected": rejects.counts(),
    }
    if detections:
        time.sleep(0.05)
        score_tracker()
        summary["tracking"] = score.summary()
    log.info("done after %d steps", sim.step)
    return summary, sim.segment()


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set `stop` (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())


def publish_formation(
    session,
    radius_cm: float,
    slots: str | list[float] = "equal",
    centre_cm: tuple[float, float] = POOL_CENTRE_CM,
    namespace: str = "shoal",
    wait_s: float = 3.0,
) -> int | None:
    """Publish a new formation; return the first step whose swarm state shows it (None if none within wait_s)."""
    slots_rad = _preset_or_list(slots)
    spec = FormationMessage(
        time.time(), list(centre_cm), float(radius_cm), slots_rad, slots if isinstance(slots, str) else "custom"
    )
    Formation(spec.radius_cm, tuple(slots_rad or (0.0, 1.0)), tuple(spec.centre_cm))  # refuse a bad one here
    keys = Keys(namespace)
    seen: queue.SimpleQueue = queue.SimpleQueue()
    with session.declare_subscriber(keys.state, lambda sample: seen.put(sample.payload.to_bytes())):
        session.put(keys.formation, spec.encode())
        deadline = time.monotonic() + wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                state = SwarmState.decode(seen.get(timeout=remaining))
            except (queue.Empty, MessageError):
                continue
            f = state.formation
            # slots that do not fit the fish count are replaced by equal spacing: only radius and centre show
            slots_shown = slots_rad is None or len(slots_rad) != len(state.fish) or f["slots_rad"] == slots_rad
            if f["radius_cm"] == spec.radius_cm and f["centre_cm"] == spec.centre_cm and slots_shown:
                return state.step
    return None
