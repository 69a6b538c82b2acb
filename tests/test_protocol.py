"""The wire contract: every message round-trips, its schema is what decoding enforces, and bad payloads are refused."""

import json
import math

import jsonschema
import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simhub.errors import ShoalError
from simhub.wire.cpg import SAFE_STOP, check_action_cpg, cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import (
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    CameraFrame,
    FishAction,
    FishObservation,
    FormationMessage,
    HubStatus,
    StartPoses,
    SwarmState,
    TrackedPoses,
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
    CameraFrame(4, 1.7e9, [{"x_cm": 10.0, "y_cm": 20.0, "heading_rad": None, "confidence": 0.5}]),
    StartPoses(0, 1.7e9, [0, 1], [[1.0, 2.0], [3.0, 4.0]], [0.5, -0.5]),
    TrackedPoses(3, 1.7e9, [0], [[1.0, 2.0]], [0.5], [1.25], [[1.0, 0.0, 1.0]], ["coasting"]),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_every_message_round_trips_exactly(message):
    payload = message.encode()
    assert type(message).decode(payload) == message
    assert decode_any(payload) == message
    assert json.loads(payload)["type"] == message.TYPE and json.loads(payload)["version"] == PROTOCOL_VERSION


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
        assert set(schema["properties"]) == {"type"} | {f.name for f in msgspec.structs.fields(cls)}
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
        (lambda d: d.update(version=PROTOCOL_VERSION + 1), "version"),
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


# --- msgspec's decoder against the contract: floats, non-finite numbers, unknown fields, versions, the schema ---
def _obs_bytes(values: list[float]) -> bytes:
    return FishObservation(0, 0, 0.0, 1, values, [1, 2]).encode()


@given(st.lists(st.floats(min_value=-1e6, max_value=1e6), min_size=11, max_size=11))
def test_any_double_in_range_round_trips_bit_for_bit_through_shoal_and_a_plain_json_reader(values):
    payload = _obs_bytes(values)
    for back in (FishObservation.decode(payload).values, json.loads(payload)["values"]):
        assert [v.hex() for v in back] == [float(v).hex() for v in values]


def test_a_hundred_thousand_random_doubles_round_trip_bit_for_bit():
    import numpy as np

    rng = np.random.default_rng(15)
    bits = rng.integers(0, 2**64, size=110_000, dtype=np.uint64)
    doubles = bits.view(np.float64)
    doubles = doubles[np.isfinite(doubles) & (np.abs(doubles) <= 1e6)].tolist()  # ~ half of all exponents fit
    doubles += (rng.uniform(-1e6, 1e6, 50_000)).tolist() + (rng.uniform(0, 1e12, 10_000)).tolist()
    assert len(doubles) > 100_000
    for start in range(0, len(doubles) - 11, 11):
        chunk = [min(max(v, -1e6), 1e6) for v in doubles[start : start + 11]]
        assert FishObservation.decode(_obs_bytes(chunk)).values == chunk  # == on floats: same bits but for -0.0
    stamps = [v for v in doubles if 0 <= v <= 1e12][:5000]
    for stamp in stamps:
        back = FishObservation.decode(FishObservation(0, 0, stamp, 1, [0.0] * 11, [1, 2]).encode()).stamp
        assert back.hex() == stamp.hex()


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "nan", "inf"])
def test_nan_and_infinity_are_refused_as_json(token):
    text = EXAMPLES[0].encode().decode().replace('"values":[0.0', f'"values":[{token}', 1)
    assert token in text
    with pytest.raises(MessageError) as info:
        FishObservation.decode(text.encode())
    assert info.value.reason == "json"


@pytest.mark.parametrize("field", ["stamp", "values"])
def test_a_number_that_overflows_a_double_is_refused_as_not_finite(field):
    data = good_obs()
    data[field] = [*data["values"][:10], "BIG"] if field == "values" else "BIG"
    text = json.dumps(data).replace('"BIG"', "1e999")
    with pytest.raises(MessageError, match="finite") as info:
        FishObservation.decode(text.encode())
    assert info.value.reason == "schema" and f"$.{field}" in str(info.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_number_is_neither_sent_nor_read_from_a_dict(bad):
    with pytest.raises(ShoalError, match="non-finite"):
        FishObservation(0, 0, 0.0, 1, [0.0] * 10 + [bad], [1, 2]).encode()
    with pytest.raises(ShoalError, match="non-finite"):
        SwarmState(1, 0.0, 0, "lockstep", [0], [[0.0, bad]], [0.0], None, [], EXAMPLES[5].formation).encode()
    with pytest.raises(MessageError) as info:
        FishObservation.from_dict({**good_obs(), "stamp": bad})
    assert info.value.reason == "schema"


def test_a_legitimate_null_is_sent():
    state = SwarmState(1, 0.0, 0, "lockstep", [0], [[0.0, 1.0]], [0.0], None, [], EXAMPLES[5].formation)
    assert SwarmState.decode(state.encode()) == state


@pytest.mark.parametrize(
    ("message", "path"),
    [(EXAMPLES[0], ()), (EXAMPLES[1], ("cpg",)), (EXAMPLES[5], ("formation",)), (EXAMPLES[7], ("detections", 0))],
    ids=["top", "cpg", "formation", "detection"],
)
def test_an_unknown_field_is_refused_at_any_depth(message, path):
    data = json.loads(message.encode())
    target = data
    for step in path:
        target = target[step]
    target["extra"] = 1
    with pytest.raises(MessageError, match="unknown field `extra`") as info:
        decode_any(json.dumps(data).encode())
    assert info.value.reason == "schema"
    with pytest.raises(MessageError):
        type(message).from_dict(data)


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_a_message_of_the_previous_version_is_refused_on_the_wire_naming_both_versions(message):
    data = {**json.loads(message.encode()), "version": 1}
    for decode in (type(message).decode, decode_any):
        with pytest.raises(MessageError) as info:
            decode(json.dumps(data).encode())
        assert info.value.reason == "version"
        assert f"protocol version 1, this shoal speaks {PROTOCOL_VERSION}" in str(info.value)
    assert type(message).from_dict(data) == message  # a recording's version-1 message reads as today's


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
@pytest.mark.parametrize("key,reason", [("type", "type"), ("version", "version")])
def test_a_message_without_its_type_or_version_is_refused_by_its_own_decode(message, key, reason):
    # the observation's and the action's decode take a good message in one pass; these must still be refused
    data = json.loads(message.encode())
    assert type(message).decode(json.dumps(data).encode()) == message
    data.pop(key)
    with pytest.raises(MessageError) as info:
        type(message).decode(json.dumps(data).encode())
    assert info.value.reason == reason


@pytest.mark.parametrize("version", [None, True, 1.0, "2", 3, 0])
def test_a_missing_or_foreign_version_is_refused_as_version(version):
    data = good_obs()
    if version is None:
        data.pop("version")
    else:
        data["version"] = version
    with pytest.raises(MessageError) as info:
        FishObservation.decode(json.dumps(data).encode())
    assert info.value.reason == "version" and "this shoal speaks" in str(info.value)


@pytest.mark.parametrize("payload", [b'{"version": 2}', b'{"type": 3, "version": 2}', b'{"type": "shoal.Nope"}'])
def test_a_missing_or_unknown_type_is_refused_as_type(payload):
    for decode in (FishObservation.decode, decode_any):
        with pytest.raises(MessageError) as info:
            decode(payload)
        assert info.value.reason == "type"


def test_a_refusal_is_one_short_printable_line_even_for_hostile_field_names():
    data = {**good_obs(), "evil\nname" + "x" * 5000: 1}
    with pytest.raises(MessageError) as info:
        FishObservation.decode(json.dumps(data).encode())
    assert "\n" not in str(info.value) and len(str(info.value)) < 300


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_the_generated_schema_accepts_every_message_and_is_a_valid_draft_2020_12_schema(message):
    schema = type(message).json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.Draft202012Validator(schema).validate(json.loads(message.encode()))
    assert "$ref" not in json.dumps(schema)  # self-contained: an outside reader needs no resolver


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.pop("step"),
        lambda d: d.update(extra=1),
        lambda d: d.update(step="7"),
        lambda d: d.update(step=-1),
        lambda d: d.update(fish=2.5),
        lambda d: d.update(stamp=-1.0),
        lambda d: d.update(values=d["values"][:10]),
        lambda d: d.update(values=[*d["values"][:10], 1e300]),
        lambda d: d.update(neighbours=[1, 2, 3]),
        lambda d: d.update(layout=2),
        lambda d: d.update(version=1),
        lambda d: d.pop("version"),
        lambda d: d.update(type="shoal.FishAction"),
    ],
)
def test_what_the_schema_refuses_the_decoder_refuses(mutate):
    data = good_obs()
    mutate(data)
    assert not jsonschema.Draft202012Validator(FishObservation.json_schema()).is_valid(data)
    with pytest.raises(MessageError):
        FishObservation.decode(json.dumps(data).encode())


@given(st.sampled_from(EXAMPLES), st.text(min_size=1, max_size=12), json_values)
def test_what_the_decoder_accepts_the_schema_accepts(message, field, value):
    data = json.loads(message.encode())
    data[field if field in data else sorted(data)[len(field) % len(data)]] = value
    try:
        decoded = decode_any(json.dumps(data).encode())
    except MessageError:
        return
    jsonschema.Draft202012Validator(type(decoded).json_schema()).validate(data)


def test_shoal_schema_writes_the_schemas_generated_from_the_structs(tmp_path, capsys):
    from shoal.cli import main

    assert main(["schema", "--out", str(tmp_path)]) == 0
    for name, cls in MESSAGE_TYPES.items():
        assert json.loads((tmp_path / f"{name}.schema.json").read_text()) == cls.json_schema()
    capsys.readouterr()
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == all_schemas()
