"""The typed, versioned messages of the wire contract: msgspec Structs whose constraints are the checks.

Every message is a JSON object with "type" (the Struct's tag) and "version". Each field's type
carries its bounds (`msgspec.Meta`), so one declaration is both what `decode` enforces and what
`json_schema` exports: a recording's channel declares exactly what the code accepts.
docs/protocol.md describes every field and the versions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, get_args

import msgspec
from msgspec import UNSET, Meta, Struct
from msgspec.structs import asdict, force_setattr

from simhub.actions import N_ACTIONS
from simhub.errors import ShoalError
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, OBS_SIZE
from simhub.wire.cpg import SAFE_STOP
from simhub.wire.schema import MAX_FISH, MessageError, check_size, refusal

PROTOCOL_VERSION = 2
"""Bumped when the bytes of any message change (2: msgspec's encoding; the fields are version 1's)."""
READABLE_VERSIONS = (1, PROTOCOL_VERSION)
"""Versions `from_dict` reads (recordings, files): version 1 has today's fields. The live wire (`decode`) takes
PROTOCOL_VERSION only."""
MAX_STAMP_S = 1e12
"""The latest stamp a message may carry, s since the epoch (finite, and exact when sent as an integer)."""
MAX_HZ = 1e6
"""The highest control rate a hub status may report."""

Mode = Literal["lockstep", "realtime"]
Source = Literal["policy", "watchdog"]
Phase = Literal["waiting", "running", "done"]
TrackStatus = Literal["tracking", "coasting", "lost"]
MODES: tuple[str, ...] = get_args(Mode)
ACTION_SOURCES: tuple[str, ...] = get_args(Source)
HUB_PHASES: tuple[str, ...] = get_args(Phase)
TRACK_STATUS: tuple[str, ...] = get_args(TrackStatus)

# --- field types: a type and its bounds, each with the description its schema shows -----------------------
FishId = Annotated[int, Meta(ge=0, le=2**31 - 1, description="fish id")]
Stamp = Annotated[float, Meta(ge=0, le=MAX_STAMP_S, description="wall-clock time of publication, s since the epoch")]
Step = Annotated[int, Meta(ge=0, description="control step index (1/25 s each) of the run")]
Seed = Annotated[int, Meta(ge=0, le=2**63 - 1, description="seed of the run")]
Coord = Annotated[float, Meta(ge=-1e6, le=1e6, description="cm in the pool frame")]
Angle = Annotated[float, Meta(ge=-1e3, le=1e3, description="rad")]
ActionIndex = Annotated[int, Meta(ge=SAFE_STOP, le=N_ACTIONS - 1)]
XY = Annotated[list[Coord], Meta(min_length=2, max_length=2, description="x, y")]
FishIds = Annotated[list[FishId], Meta(max_length=MAX_FISH)]
XYs = Annotated[list[XY], Meta(max_length=MAX_FISH)]
Angles = Annotated[list[Angle], Meta(max_length=MAX_FISH)]
Slots = Annotated[
    list[Angle] | None,
    Meta(description="one slot angle per fish in id order (rad, CCW from +x); null = equal spacing for the live fish"),
]
Radius = Annotated[float, Meta(gt=0, le=1e4, description="target radius R_C in cm")]
FormationName = Annotated[str, Meta(max_length=64, description="preset name or 'custom'")]
Amplitudes = Annotated[list[Annotated[float, Meta(ge=0, le=10)]], Meta(min_length=3, max_length=3)]
Offsets = Annotated[list[Annotated[float, Meta(ge=-10, le=10)]], Meta(min_length=3, max_length=3)]
Values = Annotated[
    list[Annotated[float, Meta(ge=-1e6, le=1e6, description="cm or rad, see field order")]],
    Meta(min_length=OBS_SIZE, max_length=OBS_SIZE, description="the observation in the order " + ", ".join(OBS_FIELDS)),
]
Neighbours = Annotated[
    list[FishId], Meta(min_length=2, max_length=2, description="ids of the two neighbours j, k the values refer to")
]
Covariance = Annotated[
    list[Annotated[float, Meta(ge=-1e12, le=1e12, description="cm^2")]],
    Meta(min_length=3, max_length=3, description="xx, xy, yy"),
]


class Message(Struct, frozen=True, forbid_unknown_fields=True, tag_field="type", kw_only=True):
    """Base of every message type: a frozen Struct tagged with its name on the wire ("type")."""

    TYPE: ClassVar[str]
    """The name on the wire, e.g. "shoal.FishAction" (the Struct's tag)."""
    FIELDS: ClassVar[tuple[str, ...]]
    """The message's own fields in order (without "type" and "version")."""
    _decoder: ClassVar[msgspec.json.Decoder]
    LITERAL_STRINGS: ClassVar[bool] = False
    """True for a type whose only strings are fixed values (its tag, literals, field names): in its bytes,
    '"type"' and '"version"' can only be keys, so `decode` may check their presence by a bytes search."""

    version: Literal[PROTOCOL_VERSION] = PROTOCOL_VERSION  # type: ignore[valid-type]
    """Required on the wire: `decode` checks it (with "type") before the fields; a constructor fills it in."""

    @classmethod
    def json_schema(cls) -> dict:
        """The JSON Schema (draft 2020-12) of this message type, generated from the Struct."""
        generated = msgspec.json.schema(cls)
        body = _inline(generated, generated.get("$defs", {}))
        properties = {k: v for k, v in body["properties"].items() if k not in ("type", "version")}
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"https://shoal.invalid/schemas/{cls.TYPE}/v{PROTOCOL_VERSION}",
            "title": cls.TYPE,
            "description": body.get("description", ""),
            "type": "object",
            "properties": {"type": {"const": cls.TYPE}, "version": {"const": PROTOCOL_VERSION}, **properties},
            "required": ["type", "version", *properties],
            "additionalProperties": False,
        }

    def to_dict(self) -> dict:
        """The message as a plain JSON-ready dict."""
        out: dict = {"type": self.TYPE, "version": PROTOCOL_VERSION}
        for name in self.FIELDS:
            out[name] = getattr(self, name)
        return out

    def encode(self) -> bytes:
        """Compact JSON bytes; floats round-trip exactly (shortest repr), NaN and infinities are refused."""
        out = _ENCODER.encode(self)
        if b"null" in out and not _finite(self.to_dict()):  # msgspec writes a non-finite float as null
            raise ShoalError(f"{self.TYPE} has a non-finite number and cannot be sent")
        return out

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview | str) -> Message:
        """The message in `payload`, or MessageError naming why it is refused."""
        if cls.LITERAL_STRINGS and type(payload) is bytes:  # one decode for a good message (a fish's, the hub's)
            check_size(payload)
            try:
                message = cls._decoder.decode(payload)
            except (msgspec.DecodeError, msgspec.ValidationError):
                message = None  # below, the envelope's checks name why, as for any payload
            # decoded, the tag and version are right where present; both must be (their keys, by LITERAL_STRINGS)
            if message is not None and b'"version"' in payload and b'"type"' in payload:
                return message
        kind, version = _envelope(payload)
        if kind != cls.TYPE:
            raise MessageError("type", f"expected type {cls.TYPE!r}, got {_shown(kind)!r}")
        _check_version(cls.TYPE, version, (PROTOCOL_VERSION,))
        return _checked(cls._decoder.decode, payload)

    @classmethod
    def from_dict(cls, data: dict) -> Message:
        """The message in an already-parsed dict (a recording's, a file's): any of READABLE_VERSIONS."""
        if not isinstance(data, dict):
            raise MessageError("json", f"expected a JSON object, got {type(data).__name__}")
        if data.get("type") != cls.TYPE:
            raise MessageError("type", f"expected type {cls.TYPE!r}, got {str(data.get('type'))[:40]!r}")
        version = data.get("version", UNSET)
        _check_version(cls.TYPE, version, READABLE_VERSIONS)
        if version != PROTOCOL_VERSION:
            data = {**data, "version": PROTOCOL_VERSION}
        return _checked(lambda d: msgspec.convert(d, cls), data)


def _plain(message: Message, name: str) -> None:
    """Hold a decoded nested Struct (or a list of them) as plain dicts: callers index it like any JSON object."""
    value = getattr(message, name)
    if isinstance(value, Struct):
        force_setattr(message, name, asdict(value))
    elif isinstance(value, list) and value and isinstance(value[0], Struct):
        force_setattr(message, name, [asdict(v) for v in value])


# --- the message types ------------------------------------------------------------------------
class FishObservation(Message, tag="shoal.FishObservation"):
    """Hub or tracker to fish: the 11 observation values of one step."""

    LITERAL_STRINGS: ClassVar[bool] = True

    fish: FishId
    step: Annotated[Step, Meta(description="the step it belongs to; the answer carries the same number")]
    stamp: Stamp
    layout: Annotated[Literal[OBS_LAYOUT_VERSION], Meta(description="observation layout version")]  # type: ignore[valid-type]
    values: Values
    neighbours: Neighbours


# The nested objects (CPG parameters, a state's formation, detections) are Structs so that msgspec checks them
# like the rest; a decoded message holds them as plain dicts (`_plain`), as callers and constructors use them.
class CpgParameters(Struct, frozen=True, forbid_unknown_fields=True):
    """The CPG parameters of the action."""

    amplitude_rad: Annotated[Amplitudes, Meta(description="R_1..3, joint swing amplitudes, rad")]
    offset_rad: Annotated[Offsets, Meta(description="X_1..3, joint offsets (+ bends left), rad")]
    frequency_hz: Annotated[float, Meta(ge=0, le=100, description="f, joint swing frequency")]


class FishAction(Message, tag="shoal.FishAction"):
    """Fish to hub: the action index and its CPG parameters answering one observation step."""

    LITERAL_STRINGS: ClassVar[bool] = True

    fish: FishId
    step: Annotated[int, Meta(ge=-1, description="the observation step this answers; -1 if none was seen yet")]
    stamp: Stamp
    action: Annotated[
        ActionIndex, Meta(description=f"action index 0..{N_ACTIONS - 1} (Table I), or -1 = safe stop (CPG amplitude 0)")
    ]
    cpg: CpgParameters
    """A dict once decoded; simhub.wire.cpg checks it is Table I's for the action."""
    source: Annotated[Source, Meta(description="'policy', or 'watchdog' for a safe stop")]

    def __post_init__(self) -> None:
        if type(self.cpg) is not dict:  # decoded: a CpgParameters Struct (a constructor passes the dict)
            _plain(self, "cpg")


class FormationMessage(Message, tag="shoal.Formation"):
    """The formation in force; publishing one on the formation key changes it."""

    stamp: Stamp
    centre_cm: Annotated[XY, Meta(description="target circle centre (x, y) in cm")]
    radius_cm: Radius
    slots_rad: Slots
    name: FormationName


class FormationSpec(Struct, frozen=True, forbid_unknown_fields=True):
    """The formation in force; slots_rad resolved for these fish."""

    centre_cm: Annotated[XY, Meta(description="target circle centre (x, y) in cm")]
    radius_cm: Radius
    slots_rad: Slots
    name: FormationName


class SwarmState(Message, tag="shoal.SwarmState"):
    """Hub to all: true poses at step k, the actions applied at k (null after the last step), and the formation."""

    step: Step
    stamp: Stamp
    seed: Seed
    mode: Mode
    fish: Annotated[FishIds, Meta(description="fish ids, in the order of the arrays below")]
    xy_cm: Annotated[XYs, Meta(description="true positions in cm")]
    heading_rad: Annotated[Angles, Meta(description="true headings in rad (CCW from +x)")]
    action: Annotated[
        Annotated[list[ActionIndex], Meta(max_length=MAX_FISH)] | None,
        Meta(description="action applied to each fish at this step (-1 = safe stop); null at the final step"),
    ]
    late: Annotated[FishIds, Meta(description="fish whose action missed the step and got the safe stop")]
    formation: FormationSpec

    def __post_init__(self) -> None:
        _plain(self, "formation")


class HubStatus(Message, tag="shoal.HubStatus"):
    """Hub to all, once a second and on change: run parameters, members, rejections."""

    stamp: Stamp
    phase: Phase
    mode: Mode
    seed: Seed
    step: Step
    hz: Annotated[float, Meta(gt=0, le=MAX_HZ, description="control rate")]
    dynamics: Annotated[str, Meta(max_length=1024)]
    fish: Annotated[FishIds, Meta(description="fish in the pool")]
    rejected: Annotated[dict[str, Annotated[int, Meta(ge=0)]], Meta(description="messages refused so far, by reason")]
    shoal_version: Annotated[str, Meta(max_length=64)]


class LivelinessChange(Message, tag="shoal.Liveliness"):
    """Recorder only: a liveliness token under the namespace appeared (alive) or went away."""

    stamp: Stamp
    key: Annotated[str, Meta(max_length=256, description="the token's key expression")]
    alive: Annotated[bool, Meta(description="true when it appeared, false when it went away")]


class Detection(Struct, frozen=True, forbid_unknown_fields=True):
    """One unlabelled detection in the pool frame."""

    x_cm: Coord
    y_cm: Coord
    heading_rad: Annotated[Angle | None, Meta(description="rad, or null")]
    confidence: Annotated[float, Meta(ge=0, le=1, description="detector confidence")]


class CameraFrame(Message, tag="shoal.CameraFrame"):
    """Camera (or the hub's simulated camera) to tracker: the detections of one frame."""

    frame: Annotated[int, Meta(ge=0, description="frame index; the simulated camera uses the control step")]
    stamp: Stamp
    detections: Annotated[
        list[Detection], Meta(max_length=MAX_FISH, description="unlabelled detections, in no particular order")
    ]

    def __post_init__(self) -> None:
        _plain(self, "detections")


class StartPoses(Message, tag="shoal.StartPoses"):
    """Hub (or an operator) to tracker: known poses of fish entering the pool at a step."""

    step: Step
    stamp: Stamp
    fish: Annotated[FishIds, Meta(description="fish ids")]
    xy_cm: Annotated[XYs, Meta(description="positions in cm")]
    heading_rad: Annotated[Angles, Meta(description="headings in rad")]


class TrackedPoses(Message, tag="shoal.TrackedPoses"):
    """Tracker to all: filtered poses, speeds, position covariances and status of one frame."""

    frame: Annotated[int, Meta(ge=0, description="the camera frame these poses are for")]
    stamp: Stamp
    fish: Annotated[FishIds, Meta(description="fish ids, in the order of the arrays below")]
    xy_cm: Annotated[XYs, Meta(description="filtered positions in cm")]
    heading_rad: Annotated[Angles, Meta(description="filtered headings in rad")]
    speed_cm_s: Annotated[
        list[Annotated[float, Meta(ge=-1e4, le=1e4, description="cm/s")]],
        Meta(max_length=MAX_FISH, description="filtered speeds"),
    ]
    covariance_xy_cm2: Annotated[
        list[Covariance],
        Meta(max_length=MAX_FISH, description="position covariance per fish"),
    ]
    status: Annotated[
        list[TrackStatus], Meta(max_length=MAX_FISH, description="tracking, coasting (no detection) or lost")
    ]


Commander = Literal["agent", "bridge", "unknown"]
COMMANDERS: tuple[str, ...] = get_args(Commander)
JointAngles = Annotated[
    list[Annotated[float, Meta(ge=-10, le=10, description="rad")]],
    Meta(min_length=3, max_length=3, description="theta_1..3 = X_i + R_i sin(Phi_i), head to tail"),
]
FrameCounts = Annotated[
    dict[Annotated[str, Meta(max_length=32)], Annotated[int, Meta(ge=0)]],
    Meta(max_length=32, description="frames dropped so far, by reason (docs/bridge.md)"),
]


class FishTelemetry(Message, tag="shoal.FishTelemetry"):
    """Radio bridge to all: one reply of fish I's robot (its acknowledged command, battery, joint angles)."""

    fish: FishId
    stamp: Stamp
    robot_time_s: Annotated[float, Meta(ge=0, le=2**32 / 1000, description="the robot's clock at the reply, s")]
    acked_seq: Annotated[
        int, Meta(ge=0, le=2**32 - 1, description="sequence number of the command frame applied; 0 = none yet")
    ]
    acked_step: Annotated[
        int, Meta(ge=-1, description="observation step of the action that frame carried; -1 if none or unknown")
    ]
    commanded_by: Annotated[
        Commander,
        Meta(
            description="who sent that frame: 'agent' (a fish/I/action), 'bridge' (its watchdog's safe stop), 'unknown'"
        ),
    ]
    action: Annotated[ActionIndex, Meta(description="the action index the robot applies (-1 = safe stop)")]
    joint_rad: JointAngles
    battery_v: Annotated[float, Meta(ge=0, le=100, description="battery voltage, V")]
    robot_watchdog: Annotated[bool, Meta(description="true when the robot stopped itself: no valid command lately")]
    round_trip_s: Annotated[
        Annotated[float, Meta(ge=0, le=1e6)] | None,
        Meta(description="command frame written to this reply read, s; null unless this reply is the first to ack it"),
    ]
    robot_rejected: Annotated[FrameCounts, Meta(description="command frames the robot dropped, by reason")]
    bridge_rejected: Annotated[FrameCounts, Meta(description="reply frames the bridge dropped, by reason")]


MESSAGE_TYPES: dict[str, type[Message]] = {}
for _cls in (
    FishObservation, FishAction, FormationMessage, SwarmState, HubStatus, LivelinessChange, CameraFrame, StartPoses,
    TrackedPoses, FishTelemetry,
):  # fmt: skip
    _cls.TYPE = _cls.__struct_config__.tag  # type: ignore[assignment]
    _cls.FIELDS = tuple(f for f in _cls.__struct_fields__ if f != "version")
    _cls._decoder = msgspec.json.Decoder(_cls)  # created once per type: decoding reuses it
    MESSAGE_TYPES[_cls.TYPE] = _cls


class _Envelope(Struct):
    """What is checked before the fields: the type and the version (every other field skipped)."""

    type: Any = UNSET
    version: Any = UNSET


_ENVELOPE = msgspec.json.Decoder(_Envelope)


def _to_builtin(value: Any) -> Any:
    """enc_hook: a subclass of float or int (numpy.float64, say) as the plain number it is."""
    for base in (float, int):
        if isinstance(value, base):
            return base(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serializable")


_ENCODER = msgspec.json.Encoder(enc_hook=_to_builtin)


def _finite(value: Any) -> bool:
    """True unless a float in `value` (nested dicts and lists) is NaN or infinite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(map(_finite, value.values()))
    if isinstance(value, list | tuple):
        return all(map(_finite, value))
    return True


def _envelope(payload: bytes | bytearray | memoryview | str) -> tuple[Any, Any]:
    """The payload's "type" and "version" (UNSET if absent); MessageError if it is too big or not a JSON object."""
    check_size(payload)
    try:
        head = _ENVELOPE.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as e:
        raise MessageError("json", f"not a JSON object: {refusal(e)}") from None
    return head.type, head.version


def _shown(value: Any) -> str:
    """A payload's value as a refusal quotes it: at most 40 characters, None when absent."""
    return str(None if value is UNSET else value)[:40]


def _check_version(kind: str, version: Any, accepted: tuple[int, ...]) -> None:
    """MessageError('version') naming both versions unless `version` is one of `accepted`."""
    if type(version) is int and version in accepted:
        return
    got = "no protocol version" if version is UNSET else f"protocol version {_shown(version)[:20]}"
    raise MessageError("version", f"{kind} of {got}, this shoal speaks {PROTOCOL_VERSION}")


def _checked(decode: Any, data: Any) -> Message:
    """`decode(data)`, a field that is wrong becoming MessageError('schema') that names the field."""
    try:
        return decode(data)
    except msgspec.ValidationError as e:
        raise MessageError("schema", refusal(e)) from None
    except msgspec.DecodeError as e:
        raise MessageError("json", f"not JSON: {refusal(e)}") from None


def _inline(schema: Any, defs: dict) -> Any:
    """`schema` with every "$ref" to `defs` replaced by the definition (messages nest no recursive types)."""
    if isinstance(schema, list):
        return [_inline(s, defs) for s in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: _inline(v, defs) for k, v in schema.items() if k not in ("$ref", "$defs")}
    if "$ref" in schema:
        target = _inline(defs[schema["$ref"].rsplit("/", 1)[-1]], defs)
        out = {**target, **out}
    return out


def decode_any(payload: bytes | bytearray | memoryview | str) -> Message:
    """Any known message, by its "type"."""
    kind, version = _envelope(payload)
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise MessageError("type", f"unknown message type {_shown(kind)!r}")
    _check_version(cls.TYPE, version, (PROTOCOL_VERSION,))
    return _checked(cls._decoder.decode, payload)


def all_schemas() -> dict[str, dict]:
    """Every message type's JSON Schema, by type name."""
    return {name: cls.json_schema() for name, cls in MESSAGE_TYPES.items()}


def write_schemas(folder: str | Path) -> list[Path]:
    """Write one TYPE.schema.json per message type into `folder`; returns the files."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, schema in all_schemas().items():
        path = out / f"{name}.schema.json"
        path.write_text(json.dumps(schema, indent=2) + "\n")
        written.append(path)
    return written
