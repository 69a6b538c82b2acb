"""Every subscriber fed random and mutated payloads: no crash, no state change, a counted rejection."""

import json
import logging
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.classical import ClassicalController
from agents.controller import FishController
from replay.recorder import Recorder
from simhub.hub_inbox import HubInbox
from simhub.wire.cpg import cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import MESSAGE_TYPES, PROTOCOL_VERSION, CameraFrame, FishAction, FishObservation
from simhub.wire.schema import MessageError
from simhub.wire.session import RejectLog
from tracker.node import TrackerNode

KEYS = Keys()


class FakeSample:
    """What a zenoh callback receives, without zenoh."""

    class _Payload:
        def __init__(self, data: bytes) -> None:
            self._data = data

        def to_bytes(self) -> bytes:
            return self._data

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = self._Payload(data)


VALID = {
    "action": FishAction(1, 4, 1.0, 7, cpg_parameters(7), "policy").to_dict(),
    "obs": FishObservation(1, 4, 1.0, 1, [0.0, 0.1, 5.0, 50, 50, 0.1, 0.2, 0.3, 0.4, 50, 50], [0, 2]).to_dict(),
    "frame": CameraFrame(4, 1.0, [{"x_cm": 10.0, "y_cm": 20.0, "heading_rad": None, "confidence": 0.5}]).to_dict(),
}
nasty_numbers = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 2**64, -(2**63), 0.5, True, None])
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6) | nasty_numbers,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20,
)


def mutate(base: dict, field: str, value) -> bytes:
    data = dict(base)
    data[field if field in data else sorted(data)[len(field) % len(data)]] = value
    return json.dumps(data, allow_nan=True).encode()


payloads = st.one_of(
    st.binary(max_size=200),
    st.builds(
        lambda k, f, v: mutate(VALID[k], f, v), st.sampled_from(sorted(VALID)), st.text(max_size=10), json_values
    ),
    st.builds(lambda n: json.dumps({**VALID["obs"], "values": [0.0] * n}).encode(), st.integers(0, 5000)),
    st.builds(
        lambda t, v: json.dumps({"type": t, "version": v}).encode(),
        st.sampled_from(sorted(MESSAGE_TYPES)),
        st.sampled_from([PROTOCOL_VERSION, PROTOCOL_VERSION - 1]),  # today's with no fields, and the previous version
    ),
    st.sampled_from([json.dumps({**v, "version": PROTOCOL_VERSION - 1}).encode() for v in VALID.values()]),
)


def _inbox(lockstep: bool):
    inbox = HubInbox(KEYS, RejectLog(logging.getLogger("test")))
    inbox.members = {0, 1, 2}
    inbox.alive = {0, 1, 2}
    inbox.expected_step = 4 if lockstep else -1
    return inbox


@settings(max_examples=300)
@given(payloads, st.booleans())
def test_the_hubs_action_subscriber_refuses_what_is_not_a_valid_action(payload, lockstep):
    inbox = _inbox(lockstep)
    try:
        valid = FishAction.decode(payload)
        valid_for_fish_1 = valid.fish == 1 and valid.cpg == cpg_parameters(valid.action)
    except MessageError:
        valid_for_fish_1 = False
    inbox.take(FakeSample(KEYS.action(1), payload))
    accepted = len(inbox.actions) + len(inbox.latest) + inbox.watchdog_actions
    if valid_for_fish_1:
        assert accepted + inbox.rejects.total == 1  # used, or counted (e.g. stale for this step)
    else:
        assert accepted == 0 and inbox.rejects.total == 1  # nothing changed, one counted rejection


@settings(max_examples=200)
@given(payloads)
def test_the_hubs_formation_subscriber_never_crashes_and_counts(payload):
    inbox = _inbox(True)
    inbox.on_formation(FakeSample(KEYS.formation, payload))
    assert inbox.rejects.total + inbox.formations.qsize() == 1


@settings(max_examples=300)
@given(payloads)
def test_the_controller_answers_only_a_valid_observation_and_keeps_its_state_otherwise(payload):
    controller = FishController(1, ClassicalController())
    controller.last_step = 3
    try:
        msg = FishObservation.decode(payload)
    except MessageError:
        assert controller.last_step == 3
        return
    try:
        action = controller.on_observation(msg)
    except MessageError:
        assert controller.last_step == 3
        return
    assert 0 <= action.action < 15 and controller.last_step == msg.step


@settings(max_examples=200)
@given(payloads)
def test_the_tracker_refuses_bad_frames_before_they_touch_a_track(payload):
    node = TrackerNode()
    node.tracker.start(0, [100.0, 100.0], 0.0)
    before = node.tracker.tracks[0].filter.x.copy()
    try:
        frame = CameraFrame.decode(payload)
    except MessageError:
        assert (node.tracker.tracks[0].filter.x == before).all()
        return
    node.on_frame(frame)  # a valid frame (maybe with absurd coordinates) is tracked, never crashes
    assert all(map(math.isfinite, node.tracker.tracks[0].filter.x))


@settings(max_examples=200)
@given(payload=payloads)
def test_the_recorder_writes_any_payload_raw(tmp_path_factory, payload):
    path = tmp_path_factory.mktemp("rec") / "fuzz.mcap"
    recorder = Recorder(path)
    recorder.write("shoal/fish/1/action", payload, 1)
    recorder.write("shoal/swarm/state", payload, 2)
    summary = recorder.finish()
    assert summary["received"] == 2 and summary["messages"] == 2 + summary["drawn"]
