"""What the hub publishes and how often: the formation on change (and once a second only for a tracker), start poses
once per join with only the joiners. The hub's own loop on a fake session, then one real recorded launch."""

import queue
import subprocess
import time
from types import SimpleNamespace

import numpy as np
import pytest
import zenoh
from procs import SHOAL

import simhub.hub
from agents.classical import ClassicalController
from replay.recording import read_recording
from simhub.hub import FORMATION_PERIOD_S, STATUS_PERIOD_S, HubNode, HubSettings
from simhub.swarm import SwarmSettings
from simhub.wire.cpg import cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import CameraFrame, FishAction, FishObservation, FormationMessage, StartPoses, SwarmState

KEYS = Keys()
STEP_S = 0.25
"""How far the fake clock moves per step in the periodic tests (four steps a second)."""


class Sample:
    """What a Zenoh callback is handed, as far as the hub reads it."""

    def __init__(self, key: str, payload: bytes = b"", kind=zenoh.SampleKind.PUT) -> None:
        self.key_expr, self.kind = key, kind
        self.payload = SimpleNamespace(to_bytes=lambda: payload)


class FakeSession:
    """A Zenoh session with no network: every put is kept by key; a script reacts to what the hub publishes.

    The fish answer each observation (or camera frame) at once with the classical controller's action, so a
    lockstep hub never waits; `on_state[k]` runs when the state of step k goes out, `on_waiting` while the hub
    waits, so fish can join one at a time before the start as controllers do.
    """

    def __init__(self) -> None:
        self.puts: dict[str, list[bytes]] = {}
        self.put_times: dict[str, list[float]] = {}
        self.clock = None
        self.node: HubNode | None = None
        self.on_state: dict[int, object] = {}
        self.to_join_before_start: list[int] = []
        self.law = ClassicalController()
        self.actions: queue.SimpleQueue[Sample] = queue.SimpleQueue()
        """The hub's action channel (a Zenoh FIFO channel in a real session)."""

    def declare_publisher(self, key, **_):
        return SimpleNamespace(put=lambda payload: self._put(str(key), payload))

    def declare_subscriber(self, key, handler, **_):
        if callable(handler):
            return SimpleNamespace(undeclare=lambda: None)
        channel = self.actions
        try_recv = lambda: None if channel.empty() else channel.get()  # noqa: E731
        return SimpleNamespace(recv=channel.get, try_recv=try_recv, undeclare=lambda: None)

    def put(self, key, payload, **_):
        """The hub's waker nudging its loop (session-local)."""
        self.actions.put(Sample(str(key), payload))

    def liveliness(self):
        return self

    def join(self, fish: int) -> None:
        self.node.inbox.on_alive(Sample(KEYS.alive(fish)))

    def _put(self, key: str, payload: bytes) -> None:
        self.puts.setdefault(key, []).append(payload)
        self.put_times.setdefault(key, []).append(self.clock.now if self.clock else time.monotonic())
        node = self.node
        if key == KEYS.hub_status and node.phase == "waiting" and self.to_join_before_start:
            self.join(self.to_join_before_start.pop(0))
        elif key == KEYS.state:
            step = SwarmState.decode(payload).step
            if self.clock is not None:
                self.clock.now += STEP_S
            if step in self.on_state:
                self.on_state.pop(step)(self)
        elif key == KEYS.detections:
            self._answer(CameraFrame.decode(payload).frame, node.sim.observations(0.0))
        elif key.endswith("/obs"):
            self._answer(FishObservation.decode(payload).step, [FishObservation.decode(payload)])

    def _answer(self, step: int, observations: list[FishObservation]) -> None:
        actions = self.law.act(np.array([o.values for o in observations]))
        for o, a in zip(observations, actions.tolist(), strict=True):
            msg = FishAction(o.fish, step, 0.0, a, cpg_parameters(a), "policy")
            self.actions.put(Sample(KEYS.action(o.fish), msg.encode()))

    def decoded(self, key: str, cls) -> list:
        return [cls.decode(p) for p in self.puts.get(key, [])]


def run_hub(session: FakeSession, steps: int, output: str = "observations") -> HubNode:
    settings = HubSettings(swarm=SwarmSettings(seed=3, radius_cm=70.0), min_fish=3, steps=steps, output=output)
    node = session.node = HubNode(session, settings)
    session.to_join_before_start = [0, 2, 1]
    node.run()
    return node


def join_and_change(session: FakeSession) -> None:
    """Fish 3 joins after step 10's state; R_C becomes 60 cm after step 20's."""
    session.on_state[10] = lambda s: s.join(3)
    formation = FormationMessage(0.0, [150.0, 100.0], 60.0, None, "equal")
    session.on_state[20] = lambda s: s.node.inbox.on_formation(Sample(KEYS.formation, formation.encode()))


@pytest.mark.parametrize("output", ["observations", "detections"])
def test_start_poses_go_once_at_the_start_for_all_and_once_per_later_join_for_the_joiner_only(output):
    session = FakeSession()
    join_and_change(session)
    run_hub(session, steps=30, output=output)
    starts = session.decoded(KEYS.start_poses, StartPoses)
    states = session.decoded(KEYS.state, SwarmState)
    assert [(s.step, s.fish) for s in starts] == [(0, [0, 1, 2]), (11, [3])]
    first, joined = states[0], next(s for s in states if 3 in s.fish)
    assert starts[0].xy_cm == first.xy_cm and starts[0].heading_rad == first.heading_rad
    assert joined.step == 11 and starts[1].xy_cm == [joined.xy_cm[3]]
    assert starts[1].heading_rad == [joined.heading_rad[3]]


def test_without_a_tracker_the_formation_goes_out_at_the_start_and_on_each_change_only(monkeypatch):
    session = FakeSession()
    session.clock = fake_clock(monkeypatch)
    join_and_change(session)
    run_hub(session, steps=60)  # 15 s on the fake clock
    formations = session.decoded(KEYS.formation, FormationMessage)
    assert [f.radius_cm for f in formations] == [70.0, 60.0]  # the join changes no formation message
    assert len(session.puts[KEYS.hub_status]) >= 60 * STEP_S / (STATUS_PERIOD_S + STEP_S)  # the status repeats


def test_with_a_tracker_the_formation_is_also_repeated_once_a_period(monkeypatch):
    session = FakeSession()
    session.clock = fake_clock(monkeypatch)
    join_and_change(session)
    run_hub(session, steps=60, output="detections")
    formations = session.decoded(KEYS.formation, FormationMessage)
    gaps = np.diff(session.put_times[KEYS.formation])
    changes = 0
    for gap, before, after in zip(gaps, formations[:-1], formations[1:], strict=True):
        if after.radius_cm != before.radius_cm:
            changes += 1  # the change goes out at the step boundary it takes effect at
            assert gap < FORMATION_PERIOD_S
        else:  # a repeat: the first step boundary more than a period after the last one
            assert FORMATION_PERIOD_S < gap <= FORMATION_PERIOD_S + STEP_S
    assert changes == 1 and formations[0].radius_cm == 70.0
    # at steps 0 (the start), 5, 10, 15, 20, 21 (the change), then 26, 31, ..., 56: the run ends at 60
    assert len(formations) == 13


def fake_clock(monkeypatch) -> SimpleNamespace:
    """The hub's monotonic clock moved only by the fake session, STEP_S per step."""
    clock = SimpleNamespace(now=1000.0)
    fake_time = SimpleNamespace(time=time.time, perf_counter=time.perf_counter, monotonic=lambda: clock.now)
    monkeypatch.setattr(simhub.hub, "time", fake_time)
    return clock


def test_a_recorded_launch_holds_one_formation_and_one_start_message_with_every_fish(tmp_path):
    path = tmp_path / "run.mcap"
    out = subprocess.run([*SHOAL, "launch", "--fish", "4", "--policy", "default", "--steps", "100", "--seed", "1",
                          "--record", str(path)], capture_output=True, text=True, timeout=180)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    rec = read_recording(path)
    counts = {topic: n for (topic, _), n in rec.channel_counts().items()}
    assert counts[KEYS.formation] == 1 and counts[KEYS.start_poses] == 1
    (start,) = rec.of_type("shoal.StartPoses")
    first = rec.of_type("shoal.SwarmState")[0]
    assert start["step"] == 0 and start["fish"] == [0, 1, 2, 3] and start["xy_cm"] == first["xy_cm"]
