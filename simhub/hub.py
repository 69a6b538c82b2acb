"""The hub node: the simulated pool of `simhub.swarm` served over Zenoh, in lockstep or at the wall clock.

Lockstep: publish step k's observations, wait for every live fish's step-k action (up to a
deadline, after which a missing fish gets the safe stop for that step), then step. With no
deadline missed, a run is a pure function of seed, policies and membership (every field of
every message but `stamp`). Realtime: step on the wall clock at `hz` with each fish's
latest action; an action older than `stale_steps` steps counts as missing.

Membership comes from liveliness tokens and is applied at step boundaries (simhub.swarm). Actions come
through a Zenoh FIFO channel that the loop itself receives from (simhub.hub_inbox: `HubInbox`, `HubWaker`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from array import array
from dataclasses import dataclass, field

import numpy as np
from msgspec.structs import replace

from simhub.actions import STEP_HZ
from simhub.camera import CameraError
from simhub.errors import ShoalError, require_choice, require_positive
from simhub.formation import POOL_CENTRE_CM, Formation, slot_list
from simhub.hub_inbox import ACTION_QUEUE, HubInbox, HubWaker
from simhub.render import SyntheticCamera, VideoSettings, image_key
from simhub.swarm import SwarmSettings, SwarmSim
from simhub.wire.keys import DEFAULT_NAMESPACE, Keys
from simhub.wire.messages import MODES, FormationMessage, HubStatus, SwarmState
from simhub.wire.schema import MessageError
from simhub.wire.session import OBSERVATIONS_EXPRESS, RejectLog

log = logging.getLogger("shoal.hub")

OUTPUTS = ("observations", "detections", "video")
ON_LEAVE = ("remove", "stop")
STATUS_PERIOD_S = 1.0
"""The hub's status is republished this often (and on every change of phase or membership), for processes that come
late: a Zenoh subscriber gets only what is published after it subscribed."""
FORMATION_PERIOD_S = 1.0
"""With `--output detections` the formation in force is also republished this often: a tracker that starts (or
restarts) after the hub has no other source for it. Otherwise it goes out at the start and on change only, as every
swarm state carries it (docs/protocol.md, "Late subscribers")."""
IDLE_WAIT_S = 0.05
"""How long the loop sleeps on its change event while it waits for fish."""
REALTIME_CATCH_UP = 0.5
"""A realtime step started later than this fraction of a period counts as late."""


@dataclass(frozen=True)
class HubSettings:
    """How the hub runs; every field is a command-line option of `shoal hub`."""

    swarm: SwarmSettings = field(default_factory=SwarmSettings)
    """The simulated pool: seed, starting formation, model, task, camera."""
    mode: str = "lockstep"
    """'lockstep' or 'realtime'."""
    hz: float = STEP_HZ
    """Realtime step rate (the model's 1/25 s step stays the physics step)."""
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
    namespace: str = DEFAULT_NAMESPACE
    on_leave: str = "remove"
    """When a controller's token goes: 'remove' the fish (the formation re-spaces) or 'stop' it in place
    (it gets the safe stop every step and resumes when a controller with its id comes back)."""
    output: str = "observations"
    """'observations': each fish's observation; 'detections': camera frames (simhub.camera); 'video': images."""
    video: VideoSettings = field(default_factory=VideoSettings)
    """With 'video': the synthetic camera's images, for `shoal camera --images` (simhub.render, docs/camera.md)."""

    def __post_init__(self) -> None:
        require_choice("mode", self.mode, MODES)
        require_choice("output", self.output, OUTPUTS)
        require_choice("on_leave", self.on_leave, ON_LEAVE)
        require_positive("hz", self.hz)
        require_positive("deadline_s", self.deadline_s)
        if self.steps is not None and (int(self.steps) != self.steps or self.steps < 1):
            raise ShoalError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.duration_s is not None:
            require_positive("duration_s", self.duration_s)
        if int(self.min_fish) != self.min_fish or self.min_fish < 2:
            raise ShoalError(f"min_fish must be an integer >= 2 (the task needs two fish), got {self.min_fish!r}")


class HubNode:
    """The hub on one Zenoh session: its publishers and subscribers, and the loop that steps the pool."""

    def __init__(self, session, settings: HubSettings, stop: threading.Event | None = None, version: str = ""):
        import zenoh

        self.session, self.settings, self.version = session, settings, version
        self.stop = stop or threading.Event()
        self.keys = Keys(settings.namespace)
        self.sim = SwarmSim(settings.swarm, settings.mode)
        self.rejects = RejectLog(log)
        self.inbox = HubInbox(self.keys, self.rejects)
        self.lockstep = settings.mode == "lockstep"
        self.detections = settings.output == "detections"
        swarm = settings.swarm
        self.images = SyntheticCamera(settings.video, swarm.seed, swarm.model) if settings.output == "video" else None
        self._block = zenoh.CongestionControl.BLOCK  # DROP (zenoh's default) loses messages in bursts
        keys, inbox = self.keys, self.inbox
        self.state_pub = session.declare_publisher(keys.state, congestion_control=self._block)
        self.status_pub = session.declare_publisher(keys.hub_status)
        self.formation_pub = session.declare_publisher(keys.formation, allowed_destination=zenoh.Locality.REMOTE)
        camera_key = keys.detections if self.images is None else image_key(keys.namespace)
        self.camera_pub = session.declare_publisher(camera_key, express=True, congestion_control=self._block)
        self.start_pub = session.declare_publisher(keys.start_poses, congestion_control=self._block)
        self.obs_pubs: dict[int, object] = {}
        self.action_sub = session.declare_subscriber(keys.action("*"), zenoh.handlers.FifoChannel(ACTION_QUEUE))
        self.waker = HubWaker(session, inbox, self.stop)
        self.subscribers = [
            self.action_sub,
            session.declare_subscriber(keys.formation, inbox.on_formation, allowed_origin=zenoh.Locality.REMOTE),
            session.liveliness().declare_subscriber(keys.alive("*"), inbox.on_alive, history=True),
        ]
        self.camera_error = CameraError()
        self.phase = "waiting"
        self.stopped: set[int] = set()
        """Fish whose controller is gone but which stay in the pool ('stop' on leave)."""
        self.step_s = array("d")
        """Every step's wall time in s (8 bytes a step: the summary's median and p99)."""
        self.late_steps = 0
        self.missing_actions = 0
        self.observed_step = -1
        self._last_status = 0.0
        self._last_formation = 0.0
        self._next_tick: float | None = None

    # --- what the hub publishes -----------------------------------------------------------
    def publish_status(self) -> None:
        """The hub's status: phase, run parameters, members, rejections."""
        self._last_status = time.monotonic()
        s, sim = self.settings, self.sim
        status = HubStatus(
            time.time(), self.phase, s.mode, s.swarm.seed, sim.step, s.hz, s.swarm.model.dynamics,
            list(sim.members), self.rejects.counts(), self.version,
        )  # fmt: skip
        self.status_pub.put(status.encode())

    def publish_formation(self) -> None:
        """The formation in force."""
        self._last_formation = time.monotonic()
        self.formation_pub.put(replace(self.sim.formation_spec, stamp=time.time()).encode())

    def publish_start_poses(self, fish: list[int]) -> None:
        """The true poses of fish entering the pool, for a tracker to begin their tracks at."""
        self.start_pub.put(self.sim.start_poses(time.time(), fish).encode())

    def publish_observations(self) -> None:
        """Each fish's observation of the current step, or the camera frame a tracker observes from."""
        sim = self.sim
        self.observed_step = sim.step
        if self.detections:
            frame, truth = sim.camera(time.time())
            self.camera_pub.put(frame.encode())
            self.camera_error.add(frame.detections, truth, {f: xy for f, (xy, _) in sim.true_poses().items()})
            return
        if self.images is not None:  # the rendered image of the true poses (its video file is finished at exit)
            self.camera_pub.put(**self.images.frame(sim.step, sim.true_poses(), time.time()))
            return
        for msg in sim.observations(time.time()):
            self.obs_pubs[msg.fish].put(msg.encode())

    # --- step boundaries ------------------------------------------------------------------
    def take_changes(self) -> None:
        """Apply membership and formation changes at a step boundary."""
        sim, inbox = self.sim, self.inbox
        with inbox.lock:
            alive = sorted(inbox.alive)
        before = set(sim.members)
        if self.settings.on_leave == "stop" and sim.pool is not None:
            alive = self._keep_stopped(before, alive)
        if sim.set_members(alive):
            log.info("fish in the pool at step %d: %s", sim.step, alive)
            if sim.pool is not None and self.phase == "running":  # before the start, _ready sends them once
                # a change at step 0 re-places every fish (Pool.reset in slot order): then all of them enter
                entering = sim.members if sim.step == 0 else [f for f in sim.members if f not in before]
                if entering:
                    self.publish_start_poses(entering)
            for f in alive:
                if f not in self.obs_pubs:
                    self.obs_pubs[f] = self.session.declare_publisher(
                        self.keys.obs(f), express=OBSERVATIONS_EXPRESS, congestion_control=self._block
                    )
            with inbox.lock:
                inbox.members = set(sim.members)
            self.publish_status()
        while True:
            try:
                spec = inbox.formations.get_nowait()
            except queue.Empty:
                break
            if sim.set_formation(spec):
                log.info("formation %s R_C=%.1f cm in force from step %d", spec.name, spec.radius_cm, sim.step)
                self.publish_formation()

    def _keep_stopped(self, before: set[int], alive: list[int]) -> list[int]:
        """'stop' on leave: fish whose controller went stay members, stopped; returns the members to keep."""
        gone = sorted(before - set(alive))
        for f in gone:
            if f not in self.stopped:
                log.warning("fish %d's controller is gone at step %d: safe stop until it returns", f, self.sim.step)
        for f in self.stopped - set(gone):
            log.info("fish %d's controller is back at step %d", f, self.sim.step)
        self.stopped = set(gone)
        return sorted(before | set(alive))

    def _wait_for_change(self) -> None:
        self.inbox.changed.wait(IDLE_WAIT_S)
        self.inbox.changed.clear()
        self.inbox.drain(self.action_sub)  # watchdog stops and early answers: counted, not left to pile up

    # --- collecting actions ---------------------------------------------------------------
    def lockstep_actions(self) -> dict[int, int] | None:
        """Publish this step's observations and wait for every live fish's action up to the deadline.

        Returns the actions that came, or None if the hub was asked to stop meanwhile.
        """
        inbox, sim, waker = self.inbox, self.sim, self.waker
        with inbox.lock:
            inbox.expected_step, inbox.actions = sim.step, {}
        self.publish_observations()
        deadline = time.monotonic() + self.settings.deadline_s
        waker.arm(deadline)
        while not self.stop.is_set() and inbox.waiting() and time.monotonic() < deadline:
            inbox.take(self.action_sub.recv())  # blocks in Zenoh (GIL released); the waker ends a wait that must end
        waker.disarm()
        with inbox.lock:
            actions, inbox.expected_step = dict(inbox.actions), -1
        return None if self.stop.is_set() else actions

    def realtime_actions(self) -> dict[int, int] | None:
        """On the wall clock: each fish's newest usable action once this step is due, or None if not yet due."""
        sim, inbox, period = self.sim, self.inbox, 1.0 / self.settings.hz
        if self.observed_step != sim.step:
            self.publish_observations()
        now = time.monotonic()
        if self._next_tick is None:
            self._next_tick = now
        if now < self._next_tick:
            self.stop.wait(self._next_tick - now)
            return None
        if now - self._next_tick > REALTIME_CATCH_UP * period:
            self.late_steps += 1
        self._next_tick += period
        if self._next_tick < now - period:  # fell far behind: do not try to catch up in a burst
            self._next_tick = now + period
        inbox.drain(self.action_sub)
        with inbox.lock:
            return {
                f: a
                for f, (k, a) in inbox.latest.items()
                if f in inbox.members and sim.step - k <= self.settings.stale_steps
            }

    def step(self, actions: dict[int, int], started: float) -> None:
        """Apply the actions, publish the state they were applied at, and time the step."""
        sim = self.sim
        applied_state = sim.state(time.time(), None, [])
        applied, late = sim.advance(actions)
        self.missing_actions += len(late)
        late_alive = [f for f in late if f not in self.stopped]
        if late_alive and self.lockstep:
            log.warning("step %d: no action from fish %s by the deadline; safe stop applied", sim.step - 1, late_alive)
        self.state_pub.put(replace(applied_state, action=applied, late=late).encode())
        if not self.lockstep:
            self.publish_observations()
        self.step_s.append(time.perf_counter() - started)

    # --- the loop -------------------------------------------------------------------------
    def _periodic(self) -> None:
        """The status once a period; the formation too when a tracker observes (see FORMATION_PERIOD_S)."""
        now = time.monotonic()
        if now - self._last_status > STATUS_PERIOD_S:
            self.publish_status()
        if self.settings.output != "observations" and now - self._last_formation > FORMATION_PERIOD_S:
            self.publish_formation()

    def _ready(self, waited_since: float) -> bool:
        """Whether enough fish are live to step (the first time, `min_fish`; later, two)."""
        s, sim = self.settings, self.sim
        if self.phase == "waiting":
            if len(sim.members) < s.min_fish:
                if s.start_timeout_s and time.monotonic() - waited_since > s.start_timeout_s:
                    raise ShoalError(
                        f"only {len(sim.members)} of {s.min_fish} fish joined within {s.start_timeout_s:g} s: "
                        f"{sim.members}"
                    )
                return False
            self.phase = "running"
            log.info("running %s with %d fish, seed %d", s.mode, len(sim.members), s.swarm.seed)
            # every fish enters at step 0; until now each join re-placed them all, so their poses go out once, here
            self.publish_start_poses(sim.members)
            self.publish_status()
        return sim.pool is not None  # fewer than two fish: wait for more

    def run(self) -> dict:
        """Serve the pool until the steps or duration are done or `stop` is set; returns the run summary."""
        s, sim = self.settings, self.sim
        waited_since = started = time.monotonic()
        self.publish_formation()
        self.publish_status()
        self.waker.thread.start()
        try:
            while not self.stop.is_set():
                if s.steps is not None and sim.step >= s.steps:
                    break
                if s.duration_s is not None and self.phase == "running" and time.monotonic() - started > s.duration_s:
                    break
                self._periodic()
                self.take_changes()
                was_waiting = self.phase == "waiting"
                if not self._ready(waited_since):
                    self._wait_for_change()
                    continue
                if was_waiting:
                    started = time.monotonic()
                t0 = time.perf_counter()
                actions = self.lockstep_actions() if self.lockstep else self.realtime_actions()
                if actions is None:
                    continue
                if not self.lockstep:
                    t0 = time.perf_counter()
                self.step(actions, t0)
            if sim.pool is not None:
                self.state_pub.put(sim.state(time.time(), None, []).encode())
            self.phase = "done"
            self.publish_status()
        finally:
            self.waker.ended.set()
            self.waker.thread.join()
            for sub in self.subscribers:
                sub.undeclare()
        log.info("done after %d steps", sim.step)
        return self.summary()

    def summary(self) -> dict:
        """Steps, error ROWs, step time median/p99 in ms, late steps, rejections (and the camera's error)."""
        times_ms = np.frombuffer(self.step_s, dtype=np.float64) * 1e3
        sim = self.sim
        summary = {
            "steps": sim.step,
            "mode": self.settings.mode,
            "seed": self.settings.swarm.seed,
            "fish": list(sim.members),
            "results": sim.rows(),
            "radius_cm": sim.resolved_formation().radius_cm,
            "step_ms": {
                "median": float(np.median(times_ms)) if len(times_ms) else None,
                "p99": float(np.percentile(times_ms, 99)) if len(times_ms) else None,
            },
            "late_steps": self.late_steps,
            "missing_actions": self.missing_actions,
            "watchdog_actions": self.inbox.watchdog_actions,
            "rejected": self.rejects.counts(),
        }
        if self.detections:
            summary["camera"] = self.camera_error.summary()
        return summary


def run_hub(session, settings: HubSettings, stop: threading.Event | None = None, version: str = ""):
    """Serve the simulated pool on `session`; returns (run summary, the run since the last change as an episode)."""
    node = HubNode(session, settings, stop, version)
    summary = node.run()
    return summary, node.sim.segment()


def publish_formation(
    session,
    radius_cm: float,
    slots: str | list[float] = "equal",
    centre_cm: tuple[float, float] = POOL_CENTRE_CM,
    namespace: str = DEFAULT_NAMESPACE,
    wait_s: float = 3.0,
) -> int | None:
    """Publish a new formation; return the first step whose swarm state shows it (None if none within wait_s)."""
    slots_rad = slot_list(slots)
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
