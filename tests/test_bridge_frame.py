"""The radio frames without a device: the layout is the documented one, and no corrupted, truncated or reordered
frame is ever passed on or applied, on either end (fuzzed with hypothesis)."""

import binascii
import logging
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from agents.radio.bridge import WATCHDOG_S, BridgeCore
from agents.radio.firmware import FirmwareCore, FirmwareSettings
from agents.radio.frame import (
    FRAME_BYTES,
    FRAME_REASONS,
    KIND_COMMAND,
    KIND_TELEMETRY,
    MAGIC,
    Command,
    FrameError,
    FrameReader,
    Telemetry,
    decode_frame,
)
from simhub.cpg import CPG, CPGState
from simhub.wire.cpg import SAFE_STOP, cpg_parameters
from simhub.wire.messages import FishAction, FishTelemetry
from simhub.wire.schema import MessageError
from simhub.wire.session import RejectLog

DOC = (Path(__file__).parents[1] / "docs" / "bridge.md").read_text()
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def command(seq: int, action: int = 12, fish: int = 3, session: int = 77) -> Command:
    """Table I's action as the bridge sends it (float32 values, so decoding gives the same numbers back)."""
    cpg = cpg_parameters(action)
    back = struct.unpack("<7f", struct.pack("<7f", *cpg["amplitude_rad"], *cpg["offset_rad"], cpg["frequency_hz"]))
    return Command(fish, session, seq, action, back[:3], back[3:6], back[6])


def reader(kind: int = KIND_COMMAND) -> FrameReader:
    return FrameReader(kind, RejectLog(logging.getLogger("test.frames")), "test")


def rejected(r: FrameReader) -> int:
    return sum(r.rejects.counts().values())


# --- the layout -------------------------------------------------------------------------------
def test_a_command_frame_is_the_bytes_docs_bridge_md_lays_out():
    frame = command(1).encode()
    assert len(frame) == FRAME_BYTES[KIND_COMMAND] == 48
    assert frame.hex(" ") in DOC  # the worked example in the doc is this frame, byte for byte
    assert frame[:2] == MAGIC and frame[2] == len(frame) - 7  # length counts version .. end of payload
    version, kind, session, fish, seq = struct.unpack_from("<BBHII", frame, 3)
    assert (version, kind, session, fish, seq) == (1, KIND_COMMAND, 77, 3, 1)
    assert struct.unpack_from("<I", frame, 44)[0] == binascii.crc32(frame[2:44])  # CRC-32 of length .. payload


def test_a_telemetry_frame_is_the_bytes_docs_bridge_md_lays_out():
    t = Telemetry(3, 9, 5, 77, 4, 12, True, 1234, 8400, (0.5, -0.25, 0.125), 1, 2, 3)
    frame = t.encode()
    assert len(frame) == FRAME_BYTES[KIND_TELEMETRY] == 51
    assert frame.hex(" ") in DOC
    assert decode_frame(frame) == t
    assert struct.unpack_from("<I", frame, 47)[0] == binascii.crc32(frame[2:47])


def test_the_doc_explains_every_reason_a_frame_is_dropped():
    for reason in FRAME_REASONS:
        assert f"| `{reason}` |" in DOC, reason


@given(
    st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1), st.integers(1, 2**32 - 1), st.integers(SAFE_STOP, 14),
    st.tuples(*[f32.filter(lambda v: v >= 0)] * 3), st.tuples(*[f32] * 3), f32.filter(lambda v: v >= 0),
)  # fmt: skip
def test_any_command_round_trips_exactly(session, fish, seq, action, amplitude, offset, frequency):
    c = Command(fish, session, seq, action, amplitude, offset, frequency)
    assert decode_frame(c.encode()) == c


def resealed(frame: bytes, at: int, value: int) -> bytes:
    """`frame` with byte `at` set to `value` and a CRC that matches again."""
    body = frame[2:at] + bytes([value]) + frame[at + 1 : -4]
    return frame[:2] + body + struct.pack("<I", binascii.crc32(body))


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda b: b[:20] + bytes([b[20] ^ 0x01]) + b[21:], "crc"),
        (lambda b: resealed(b, 3, 2), "version"),
        (lambda b: resealed(b, 4, 7), "kind"),
        (lambda b: resealed(b, 4, KIND_TELEMETRY), "length"),  # a telemetry frame is 3 bytes longer
        (lambda b: b[:2] + b"\x10" + b[3:], "length"),
        (lambda b: resealed(b, 15, 15), "value"),  # action 15: past Table I
    ],
)
def test_a_wrong_frame_is_refused_with_its_reason(edit, reason):
    with pytest.raises(FrameError) as info:
        decode_frame(edit(command(1).encode()))
    assert info.value.reason == reason and "\n" not in str(info.value)


def test_a_nan_parameter_with_a_valid_crc_is_a_value_error_not_a_command():
    c = Command(3, 77, 1, 12, (float("nan"), 0.1, 0.1), (0.0, 0.0, 0.0), 1.0)
    with pytest.raises(FrameError) as info:
        decode_frame(c.encode())
    assert info.value.reason == "value"


# --- the stream: fuzzed --------------------------------------------------------------------------
@given(st.binary(max_size=600))
def test_random_bytes_never_raise_and_never_yield_a_frame_that_was_not_sent(data):
    r = reader()
    frames = r.feed(data) + r.flush()
    for f in frames:
        assert f.encode() in data  # only a whole frame with a valid CRC that was in the bytes
    assert r.pending == 0


@given(st.lists(st.integers(SAFE_STOP, 14), min_size=1, max_size=12), st.data())
def test_corrupted_frames_are_counted_and_never_passed_on_the_rest_are(actions, data):
    frames = [command(i + 1, a).encode() for i, a in enumerate(actions)]
    hit = data.draw(st.sets(st.integers(0, len(frames) - 1)))
    stream = b""
    for i, frame in enumerate(frames):
        if i in hit:
            at = data.draw(st.integers(0, len(frame) - 1))
            frame = frame[:at] + bytes([frame[at] ^ data.draw(st.integers(1, 255))]) + frame[at + 1 :]
        stream += frame
    r = reader()
    got = r.feed(stream) + r.flush()
    assert [g.encode() for g in got] == [f for i, f in enumerate(frames) if i not in hit]
    if hit:
        assert rejected(r) + r.discarded_bytes > 0


@given(st.lists(st.integers(SAFE_STOP, 14), min_size=1, max_size=12), st.data())
def test_truncated_frames_are_counted_and_never_passed_on_and_do_not_hide_the_next(actions, data):
    frames = [command(i + 1, a).encode() for i, a in enumerate(actions)]
    cut = data.draw(st.sets(st.integers(0, len(frames) - 1), min_size=1))
    stream = b""
    for i, frame in enumerate(frames):
        if i in cut:
            start = data.draw(st.integers(0, len(frame) - 1))
            end = data.draw(st.integers(start + 1, len(frame) if start else len(frame) - 1))  # some bytes stay
            frame = frame[:start] + frame[end:]
        stream += frame
    # two cuts can splice back into the very bytes of a frame they cut (one's sync byte, the next one's rest): a
    # valid frame no reader could refuse, so not a case of this property
    assume(not any(frames[i] in stream for i in cut))
    r = reader()
    got = r.feed(stream) + r.flush()
    assert [g.encode() for g in got] == [f for i, f in enumerate(frames) if i not in cut]
    assert rejected(r) + r.discarded_bytes > 0


@given(st.lists(st.integers(SAFE_STOP, 14), min_size=1, max_size=8), st.lists(st.integers(1, 60), max_size=20))
def test_the_frames_do_not_depend_on_how_the_bytes_are_split_into_reads(actions, sizes):
    stream = b"".join(command(i + 1, a).encode() for i, a in enumerate(actions))
    r, got, at = reader(), [], 0
    for n in sizes:
        got += r.feed(stream[at : at + n])
        at += n
    got += r.feed(stream[at:]) + r.flush()
    assert got == [command(i + 1, a) for i, a in enumerate(actions)] and rejected(r) == 0


def test_a_frame_cut_short_by_the_next_is_counted_as_truncated():
    r = reader()
    assert r.feed(command(1).encode()[:30] + command(2).encode()) == [command(2)]
    assert r.rejects.counts() == {"truncated": 1}


def test_a_frame_left_incomplete_when_the_line_goes_quiet_is_truncated():
    r = reader()
    assert r.feed(command(1).encode()[:40]) == [] and r.pending == 40
    assert r.flush() == [] and r.rejects.counts() == {"truncated": 1} and r.pending == 0


def test_a_robot_hearing_its_own_kind_of_frame_refuses_it():
    r = reader(KIND_TELEMETRY)
    assert r.feed(command(1).encode()) == [] and r.rejects.counts() == {"kind": 1}


# --- the firmware end: what it applies --------------------------------------------------------
def firmware(**kw) -> FirmwareCore:
    return FirmwareCore(FirmwareSettings(fish_id=3, **kw), now_s=0.0, session=9)


@given(st.permutations(list(range(1, 11))), st.lists(st.integers(SAFE_STOP, 14), min_size=10, max_size=10))
def test_reordered_commands_are_counted_as_stale_and_never_applied(order, actions):
    fw = firmware()
    applied = []
    for t, seq in enumerate(order):
        replies = fw.on_bytes(command(seq, actions[seq - 1]).encode(), now_s=0.01 * t)
        if replies:
            applied.append(seq)
            assert decode_frame(replies[0]).acked_seq == seq
    running_max = [s for i, s in enumerate(order) if s > max(order[:i], default=0)]
    assert applied == running_max  # only a frame newer than every one applied before
    assert fw.rejects.counts().get("stale", 0) == len(order) - len(applied)
    assert fw.applied.seq == 10 and fw.action == actions[9]
    assert decode_frame(fw.telemetry(1.0)).rejected_stale == len(order) - len(applied)


def test_a_bad_crc_changes_nothing_on_the_robot_and_is_reported_in_its_next_reply():
    fw = firmware()
    fw.on_bytes(command(1, 7).encode(), 0.0)
    before = (fw.applied, fw.action, [a.copy() for a in fw.target[:2]])
    bad = bytearray(command(2, 12).encode())
    bad[30] ^= 0x40
    assert fw.on_bytes(bytes(bad), 0.01) == [] and fw.flush(0.1) == []
    assert (fw.applied, fw.action) == before[:2]
    assert np.array_equal(fw.target[0], before[2][0]) and np.array_equal(fw.target[1], before[2][1])
    assert decode_frame(fw.telemetry(0.2)).rejected_corrupt == 1


def test_a_robot_refuses_commands_beyond_its_safety_limits_and_frames_for_another_robot():
    fw = firmware(max_amplitude_rad=0.4)
    assert fw.on_bytes(command(1, 12).encode(), 0.0) == []  # 0.5 rad on joint 3 > 0.4
    assert fw.on_bytes(command(2, 2, fish=4).encode(), 0.0) == []
    assert fw.applied is None and fw.rejects.counts() == {"limit": 1, "other-fish": 1}
    assert len(fw.on_bytes(command(3, 2).encode(), 0.0)) == 1  # within limits, addressed to it


def test_the_joint_angles_are_eq_1_s_cpg_stepped_at_the_control_rate():
    fw = firmware(control_hz=100.0)
    fw.on_bytes(command(1, 12).encode(), 0.0)
    cpg, state = CPG(), CPGState.at_rest()
    target = command(1, 12)
    for k in range(1, 51):
        fw.tick(k * 0.01)
        state = cpg.step(state, np.array(target.amplitude_rad), np.array(target.offset_rad), target.frequency_hz, 0.01)
    np.testing.assert_allclose(fw.state.joint_angles_rad(), state.joint_angles_rad(), rtol=0, atol=1e-12)
    reported = decode_frame(fw.telemetry(0.5)).joint_rad
    np.testing.assert_allclose(reported, state.joint_angles_rad(), atol=1e-6)  # float32 on the wire
    assert np.abs(state.joint_angles_rad()).max() > 0.1  # it swims


def test_a_robot_without_commands_stops_itself_and_says_so():
    fw = firmware(watchdog_s=0.5)
    fw.on_bytes(command(1, 12).encode(), 0.0)
    fw.tick(0.49)
    assert fw.action == 12 and not fw.robot_watchdog
    fw.tick(0.51)
    t = decode_frame(fw.telemetry(0.51))
    assert t.action == SAFE_STOP and t.robot_watchdog and float(np.max(fw.target[0])) == 0
    fw.on_bytes(command(2, 7).encode(), 0.6)
    assert fw.action == 7 and not fw.robot_watchdog


# --- the bridge end: actions to frames, replies to telemetry ------------------------------------
def action(step: int, a: int = 12, fish: int = 3) -> FishAction:
    return FishAction(fish, step, 1.7e9, a, cpg_parameters(a), "policy")


def test_the_bridge_refuses_another_fishs_action_a_forged_cpg_and_an_older_step():
    core = BridgeCore(3, 0.0, session=77)
    assert decode_frame(core.command(action(5), 0.0)).seq == 1
    forged = FishAction(3, 6, 1.7e9, 12, cpg_parameters(2), "policy")
    for msg, reason in ((action(6, fish=4), "other-fish"), (forged, "cpg"), (action(4), "stale")):
        with pytest.raises(MessageError) as info:
            core.command(msg, 0.0)
        assert info.value.reason == reason
    assert decode_frame(core.command(action(0), 0.0)).seq == 2  # step 0: a new run


def test_the_bridge_watchdog_is_the_hubs_stale_steps_and_sends_the_safe_stop():
    core = BridgeCore(3, 0.0, session=77)
    assert WATCHDOG_S == pytest.approx(5 / 25)
    assert core.safe_stop_due(0.0, WATCHDOG_S)  # at start: a robot left swimming stops
    core.command(action(5), 1.0)
    assert not core.safe_stop_due(1.0 + WATCHDOG_S / 2, WATCHDOG_S)
    assert core.safe_stop_due(1.0 + WATCHDOG_S + 1e-9, WATCHDOG_S)
    stop = decode_frame(core.safe_stop(1.2))
    assert stop.action == SAFE_STOP and stop.amplitude_rad == (0, 0, 0) and stop.frequency_hz == 0


def reply(seq: int, acked_seq: int, session: int = 9, acked_session: int = 77, fish: int = 3) -> bytes:
    return Telemetry(
        fish, session, seq, acked_session, acked_seq, 12, False, 10 * seq, 8100, (0.1, 0.2, 0.3), 0, 0, 0
    ).encode()


def test_the_bridge_turns_each_valid_reply_into_telemetry_and_matches_its_acknowledgement():
    core = BridgeCore(3, 0.0, session=77)
    core.command(action(5), 1.0)
    core.safe_stop(1.005)
    first, again, stop = core.on_bytes(reply(1, 1) + reply(2, 1) + reply(3, 2), 1.01)
    assert (first.acked_step, first.commanded_by, first.round_trip_s) == (5, "agent", pytest.approx(0.01))
    assert again.round_trip_s is None  # only the first reply acknowledging a frame times it
    assert (stop.commanded_by, stop.acked_step) == ("bridge", 5)
    assert first.battery_v == 8.1 and first.joint_rad == pytest.approx([0.1, 0.2, 0.3]) and first.robot_time_s == 0.01
    assert FishTelemetry.decode(first.encode()) == first


def test_the_bridge_drops_reordered_and_foreign_replies_and_follows_a_rebooted_robot():
    core = BridgeCore(3, 0.0, session=77)
    core.command(action(5), 0.0)
    got = core.on_bytes(reply(5, 1) + reply(4, 1) + reply(6, 1, fish=4) + reply(1, 1, session=10), 0.1)
    assert [g.robot_time_s for g in got] == [0.05, 0.01]  # the reboot (session 10) starts its own sequence
    assert core.rejects.counts() == {"stale": 1, "other-fish": 1}
    assert got[-1].bridge_rejected == {"stale": 1, "other-fish": 1}
    older = core.on_bytes(reply(2, 1, acked_session=5), 0.2)[0]  # acknowledges a previous bridge's frame
    assert (older.commanded_by, older.acked_step) == ("unknown", -1)


def test_a_reply_outside_the_telemetry_messages_bounds_is_dropped_as_a_value():
    core = BridgeCore(3, 0.0, session=77)
    wild = Telemetry(3, 9, 1, 0, 0, 12, False, 0, 8100, (50.0, 0.0, 0.0), 0, 0, 0).encode()
    assert core.on_bytes(wild, 0.0) == [] and core.rejects.counts() == {"value": 1}


def test_the_hex_in_the_doc_is_not_stale():
    """Every 48- or 51-byte hex dump in docs/bridge.md decodes as a frame."""
    dumps = re.findall(r"((?:[0-9a-f]{2} ){47,50}[0-9a-f]{2})", DOC)
    assert dumps
    for dump in dumps:
        decode_frame(bytes.fromhex(dump))


def test_the_telemetry_message_is_in_shoal_schema_and_its_schema_is_what_decoding_enforces(capsys):
    import json

    import jsonschema

    from shoal.cli import main

    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)["shoal.FishTelemetry"]
    core = BridgeCore(3, 0.0, session=77)
    core.command(action(5), 0.0)
    message = core.on_bytes(reply(1, 1), 0.001)[0]
    data = json.loads(message.encode())
    jsonschema.Draft202012Validator(schema).validate(data)
    for field, wrong in (("joint_rad", [0.0, 0.0]), ("commanded_by", "policy"), ("acked_seq", -1)):
        bad = {**data, field: wrong}
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.Draft202012Validator(schema).validate(bad)
        with pytest.raises(MessageError):
            FishTelemetry.decode(json.dumps(bad).encode())
