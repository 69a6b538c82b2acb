"""The wire contract: every message round-trips, its schema is what decoding enforces, and bad payloads are refused."""

import json
import math
from dataclasses import fields

import pytest
from hypothesis import given
from hypothesis import strategies as st

from simhub.wire.cpg import SAFE_STOP, check_action_cpg, cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import (
    MESSAGE_TYPES,
    FishAction,
    FishObservation,
    FormationMessage,
    HubStatus,
    SwarmState,
    all_schemas,
    decode_any,
)
from simhub.wire.schema import MAX_PAYLOAD_BYTES, MessageError

EXAMPLES = [
    FishObservation(3, 7, 1.7e9, 1, [0.1 * i for i in range(11)], [1, 4]),
    FishAction(3, 7, 1.7e9, 12, cpg_parameters(12), "policy"),
    FishAction(3, -1, 1.7e9, SAFE_STOP, cpg_parameters(SAFE_STOP), "watchdog"),
    FormationMessage(1.7e9, [150.0, 100.0], 80.0, None, "equal"),
    FormationMessage(1.7e9, [150.0, 100.0], 60.0, [0.0, 2.0, 4.0], "custom"),
    SwarmState(
        5,
        1.7e9,
        0,
        "lockstep",
        [0, 2],
        [[1.5, 2.25], [3.0, 4.0]],
        [0.1, -3.0],
        [4, -1],
        [2],
        {"centre_cm": [150.0, 100.0], "radius_cm": 80.0, "slots_rad": [0.0, 3.14], "name": "equal"},
    ),  # fmt: skip
    HubStatus(1.7e9, "running", "realtime", 3, 10, 25.0, "table", [0, 1], {"stale": 2}, "0.1.0"),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_every_message_round_trips_exactly(message):
    payload = message.encode()
    assert type(message).decode(payload) == message
    assert decode_any(payload) == message
    assert json.loads(payload)["type"] == message.TYPE and json.loads(payload)["version"] == 1


def test_floats_round_trip_bit_for_bit():
    values = [math.pi, 1 / 3, -0.0, 5e-324, 1e6 - 1e-9, 0.1 + 0.2, 2.0, 3.0, 4.0, 5.0, 6.0]
    msg = FishObservation(0, 0, 0.0, 1, values, [1, 2])
    back = FishObservation.decode(msg.encode())
    assert [v.hex() for v in back.values] == [float(v).hex() for v in values]


def test_schemas_list_exactly_the_dataclass_fields():
    schemas = all_schemas()
    assert set(schemas) == set(MESSAGE_TYPES)
    for name, cls in MESSAGE_TYPES.items():
        schema = schemas[name]
        assert set(schema["properties"]) == {"type", "version"} | {f.name for f in fields(cls)}
        assert set(schema["required"]) == set(schema["properties"])
        assert schema["additionalProperties"] is False
        json.dumps(schema)  # exportable as plain JSON


def good_obs() -> dict:
    return json.loads(EXAMPLES[0].encode())


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d.pop("step"), "schema"),
        (lambda d: d.update(extra=1), "schema"),
        (lambda d: d.update(step="7"), "schema"),
        (lambda d: d.update(step=True), "schema"),
        (lambda d: d.update(step=-1), "schema"),
        (lambda d: d.update(fish=2.5), "schema"),
        (lambda d: d.update(values=d["values"][:10]), "schema"),
        (lambda d: d.update(values=[*d["values"][:10], "x"]), "schema"),
        (lambda d: d.update(values=[*d["values"][:10], 1e300]), "schema"),
        (lambda d: d.update(neighbours=[1]), "schema"),
        (lambda d: d.update(layout=2), "schema"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.update(type="shoal.FishAction"), "type"),
    ],
)
def test_a_wrong_observation_is_refused_with_a_countable_reason(mutate, reason):
    data = good_obs()
    mutate(data)
    with pytest.raises(MessageError) as info:
        FishObservation.decode(json.dumps(data).encode())
    assert info.value.reason == reason
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"not json",
        b"\xff\xfe",
        b"[1, 2]",
        b'"text"',
        b'{"type": "shoal.FishObservation", "values": [NaN]}',
        b'{"a": Infinity}',
        b'{"a": -Infinity}',
        b"[" * 100_000,
    ],
)
def test_non_json_nan_and_non_objects_are_refused(payload):
    with pytest.raises(MessageError):
        decode_any(payload)


def test_an_overflowing_number_is_refused():
    data = good_obs()
    text = json.dumps(data).replace(str(data["values"][3]), "1e999", 1)
    with pytest.raises(MessageError, match="finite"):
        FishObservation.decode(text.encode())


def test_an_oversize_payload_is_refused_before_parsing():
    with pytest.raises(MessageError) as info:
        decode_any(b" " * (MAX_PAYLOAD_BYTES + 1))
    assert info.value.reason == "size"


def test_an_action_whose_cpg_parameters_do_not_match_table_i_is_refused():
    msg = FishAction(0, 1, 0.0, 3, cpg_parameters(4), "policy")
    with pytest.raises(MessageError) as info:
        check_action_cpg(msg)
    assert info.value.reason == "cpg"
    check_action_cpg(FishAction(0, 1, 0.0, 3, cpg_parameters(3), "policy"))
    with pytest.raises(MessageError):
        FishAction.decode(json.dumps({**json.loads(EXAMPLES[1].encode()), "action": 15}).encode())


def test_the_safe_stop_has_zero_amplitude():
    cpg = cpg_parameters(SAFE_STOP)
    assert cpg["amplitude_rad"] == [0.0, 0.0, 0.0] and cpg["frequency_hz"] == 0.0


def test_keys_live_under_the_namespace_and_name_the_fish():
    keys = Keys("lab/pool1")
    assert keys.obs(4) == "lab/pool1/fish/4/obs" and keys.action(4) == "lab/pool1/fish/4/action"
    assert keys.fish_id("lab/pool1/fish/12/alive") == 12
    assert keys.fish_id("lab/pool1/fish/x/alive") is None and keys.fish_id("other/fish/1/obs") is None
    for bad in ("", "a/*", "/a", "a/", "a//b"):
        with pytest.raises(ValueError, match="namespace"):
            Keys(bad)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=30,
)


@given(st.binary(max_size=300))
def test_random_bytes_never_crash_the_decoder(payload):
    try:
        decode_any(payload)
    except MessageError:
        pass


@given(st.sampled_from(EXAMPLES), st.text(min_size=1, max_size=12), json_values)
def test_a_mutated_valid_message_is_either_valid_or_refused(message, field, value):
    data = json.loads(message.encode())
    target = field if field in data and field not in ("type", "version") else sorted(data)[len(field) % len(data)]
    data[target] = value
    try:
        decoded = decode_any(json.dumps(data).encode())
    except MessageError:
        return
    assert json.loads(decoded.encode()) == data  # accepted only if it is a whole, valid message


def test_the_protocol_doc_describes_every_field_and_every_rejection_reason():
    from pathlib import Path

    from simhub.wire.schema import REJECT_REASONS

    doc = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    for name, cls in MESSAGE_TYPES.items():
        assert f"`{name}`" in doc
        for field in cls.FIELDS:
            assert f"| `{field}` |" in doc, f"docs/protocol.md does not describe {name}.{field}"
    for reason in REJECT_REASONS:
        assert f"| `{reason}` |" in doc, f"docs/protocol.md does not explain rejection reason {reason!r}"
