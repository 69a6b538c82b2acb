"""The wire contract: key expressions, the typed and versioned messages, their JSON Schemas, and decoding.

Every message is a JSON object with "type" and "version". Its JSON Schema (draft 2020-12)
is the one source of truth: `decode` checks a payload against the same schema that
`json_schema` exports, so what a recording's channel declares is what the code accepts.
A payload that fails is refused with a `MessageError` whose `reason` is a short, countable
word (`json`, `type`, `version`, `schema`, `size`). docs/protocol.md describes every field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from simhub.actions import STOP
from simhub.errors import ShoalError
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, OBS_SIZE

PROTOCOL_VERSION = 1
"""Bumped when any message changes incompatibly."""
DEFAULT_NAMESPACE = "shoal"
MAX_PAYLOAD_BYTES = 1 << 20
"""Payloads above this are refused before parsing (a huge array must not cost the receiver memory)."""
MAX_FISH = 1024
"""The most fish a swarm message may list."""
SAFE_STOP = STOP
"""The safe action (-1): CPG amplitude 0 on every joint, i.e. stop swimming. Not one of the 15 actions."""
ACTION_SOURCES = ("policy", "watchdog")
MODES = ("lockstep", "realtime")
HUB_PHASES = ("waiting", "running", "done")
REJECT_REASONS = (
    "size", "json", "type", "version", "schema", "cpg", "other-fish", "not-member", "stale", "duplicate", "layout",
    "formation", "key",
)  # fmt: skip
"""Why a message can be refused; each is counted separately (docs/protocol.md says what each means)."""


class MessageError(ShoalError):
    """A payload that is not a valid message; `reason` is one countable word."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# --- key expressions --------------------------------------------------------------------------
@dataclass(frozen=True)
class Keys:
    """The key expressions of one swarm, under a namespace (default 'shoal')."""

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        ns = self.namespace
        if not ns or any(c in ns for c in "*$?#") or ns.startswith("/") or ns.endswith("/") or "//" in ns:
            raise ShoalError(f"namespace must be a plain key expression like 'shoal' or 'lab/pool1', got {ns!r}")

    def obs(self, fish: int | str) -> str:
        """Hub or tracker to fish: the fish's observation of one step."""
        return f"{self.namespace}/fish/{fish}/obs"

    def action(self, fish: int | str) -> str:
        """Fish to hub: the CPG action answering one observation."""
        return f"{self.namespace}/fish/{fish}/action"

    def alive(self, fish: int | str) -> str:
        """The liveliness token a fish's controller holds while it runs."""
        return f"{self.namespace}/fish/{fish}/alive"

    @property
    def state(self) -> str:
        """Hub to all: every fish's true pose and applied action of one step."""
        return f"{self.namespace}/swarm/state"

    @property
    def formation(self) -> str:
        """The formation in force; publishing one changes it."""
        return f"{self.namespace}/swarm/formation"

    @property
    def hub_status(self) -> str:
        """Hub to all, once a second and on change: mode, seed, members, rejection counts."""
        return f"{self.namespace}/hub/status"

    @property
    def detections(self) -> str:
        """Overhead camera (or its simulation) to tracker: the unlabelled detections of one frame."""
        return f"{self.namespace}/camera/detections"

    @property
    def start_poses(self) -> str:
        """Known poses of fish entering the pool (the tracker's start-up)."""
        return f"{self.namespace}/hub/start"

    @property
    def tracked_poses(self) -> str:
        """Tracker to all: every tracked fish's filtered pose of one frame."""
        return f"{self.namespace}/tracker/poses"

    @property
    def everything(self) -> str:
        """Every key of the swarm."""
        return f"{self.namespace}/**"

    def fish_id(self, key: str) -> int | None:
        """The fish id in a `fish/{id}/...` key of this namespace, or None."""
        prefix = f"{self.namespace}/fish/"
        if not key.startswith(prefix):
            return None
        head = key[len(prefix) :].split("/", 1)[0]
        return int(head) if head.isdigit() else None


# --- schema pieces ----------------------------------------------------------------------------
def _number(description: str, **bounds: float) -> dict:
    return {"type": "number", "description": description, **bounds}


def _integer(description: str, **bounds: int) -> dict:
    return {"type": "integer", "description": description, **bounds}


def _array(items: dict, description: str, n_min: int, n_max: int) -> dict:
    return {"type": "array", "items": items, "minItems": n_min, "maxItems": n_max, "description": description}


_FISH_ID = _integer("fish id", minimum=0, maximum=2**31 - 1)
_STAMP = _number("wall-clock time of publication, seconds since the Unix epoch", minimum=0)
_STEP = _integer("control step index (1/25 s each) of the run", minimum=0)
_COORD = _number("cm in the pool frame", minimum=-1e6, maximum=1e6)
_ANGLE = _number("rad", minimum=-1e3, maximum=1e3)

_FORMATION_FIELDS = {
    "centre_cm": _array(_COORD, "target circle centre (x, y) in cm", 2, 2),
    "radius_cm": _number("target radius R_C in cm", exclusiveMinimum=0, maximum=1e4),
    "slots_rad": {
        "type": ["array", "null"],
        "items": _ANGLE,
        "minItems": 2,
        "maxItems": MAX_FISH,
        "description": "one slot angle per fish in id order (rad, CCW from +x); null = equal spacing for the live fish",
    },
    "name": {"type": "string", "maxLength": 64, "description": "preset name or 'custom'"},
}


class Message:
    """Base of every message type: a frozen dataclass with a JSON Schema and a name on the wire."""

    TYPE: ClassVar[str]
    FIELDS: ClassVar[dict[str, dict]]
    DESCRIPTION: ClassVar[str]

    @classmethod
    def json_schema(cls) -> dict:
        """The JSON Schema (draft 2020-12) of this message type."""
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"https://shoal.invalid/schemas/{cls.TYPE}/v{PROTOCOL_VERSION}",
            "title": cls.TYPE,
            "description": cls.DESCRIPTION,
            "type": "object",
            "properties": {
                "type": {"const": cls.TYPE},
                "version": {"const": PROTOCOL_VERSION},
                **cls.FIELDS,
            },
            "required": ["type", "version", *cls.FIELDS],
            "additionalProperties": False,
        }

    def to_dict(self) -> dict:
        """The message as a plain JSON-ready dict."""
        out = {"type": self.TYPE, "version": PROTOCOL_VERSION}
        for name in self.FIELDS:
            out[name] = getattr(self, name)
        return out

    def encode(self) -> bytes:
        """Compact JSON bytes; floats round-trip exactly (repr), NaN and infinities are refused."""
        try:
            return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False).encode()
        except ValueError as e:
            raise ShoalError(f"{self.TYPE} has a non-finite number and cannot be sent: {e}") from None

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview | str) -> Message:
        """The message in `payload`, or MessageError naming why it is refused."""
        data = parse(payload)
        kind = data.get("type")
        if kind != cls.TYPE:
            raise MessageError("type", f"expected type {cls.TYPE!r}, got {str(kind)[:40]!r}")
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict) -> Message:
        """The message in an already-parsed dict, checked against the schema."""
        if data.get("version") != PROTOCOL_VERSION:
            raise MessageError(
                "version", f"{cls.TYPE} version must be {PROTOCOL_VERSION}, got {str(data.get('version'))[:20]!r}"
            )
        checker = cls.__dict__.get("_checker")
        if checker is None:
            checker = compile_schema(cls.json_schema())
            cls._checker = checker  # type: ignore[attr-defined]
        checker(data, "$")
        return cls(**{name: data[name] for name in cls.FIELDS})  # type: ignore[call-arg]


# --- the message types ------------------------------------------------------------------------
@dataclass(frozen=True)
class FishObservation(Message):
    """One fish's observation at one step, as the simulation hub or the tracker computed it."""

    TYPE: ClassVar[str] = "shoal.FishObservation"
    DESCRIPTION: ClassVar[str] = "Hub or tracker to fish: the 11 observation values of one step."
    FIELDS: ClassVar[dict[str, dict]] = {
        "fish": _FISH_ID,
        "step": _STEP,
        "stamp": _STAMP,
        "layout": {"const": OBS_LAYOUT_VERSION, "description": "observation layout version"},
        "values": _array(
            _number("cm or rad, see field order", minimum=-1e6, maximum=1e6),
            "the observation in the order " + ", ".join(OBS_FIELDS),
            OBS_SIZE,
            OBS_SIZE,
        ),
        "neighbours": _array(_FISH_ID, "ids of the two neighbours j, k the values refer to", 2, 2),
    }

    fish: int
    step: int
    stamp: float
    layout: int
    values: list[float]
    neighbours: list[int]


_CPG_FIELDS = {
    "amplitude_rad": _array(_number("rad", minimum=0, maximum=10), "R_1..3, joint swing amplitudes", 3, 3),
    "offset_rad": _array(_number("rad", minimum=-10, maximum=10), "X_1..3, joint offsets (+ bends left)", 3, 3),
    "frequency_hz": _number("f, joint swing frequency", minimum=0, maximum=100),
}


@dataclass(frozen=True)
class FishAction(Message):
    """A fish's CPG action answering the observation of one step (or the watchdog's safe stop)."""

    TYPE: ClassVar[str] = "shoal.FishAction"
    DESCRIPTION: ClassVar[str] = "Fish to hub: the action index and its CPG parameters answering one observation step."
    FIELDS: ClassVar[dict[str, dict]] = {
        "fish": _FISH_ID,
        "step": _integer("the observation step this answers; -1 if none was seen yet", minimum=-1),
        "stamp": _STAMP,
        "action": _integer("action index 0..14 (Table I), or -1 = safe stop (CPG amplitude 0)", minimum=-1, maximum=14),
        "cpg": {
            "type": "object",
            "description": "the CPG parameters of the action",
            "properties": _CPG_FIELDS,
            "required": list(_CPG_FIELDS),
            "additionalProperties": False,
        },
        "source": {"enum": list(ACTION_SOURCES), "description": "'policy', or 'watchdog' for a safe stop"},
    }

    fish: int
    step: int
    stamp: float
    action: int
    cpg: dict
    source: str


@dataclass(frozen=True)
class FormationMessage(Message):
    """The formation in force: circle centre and radius, and the slots (or equal spacing)."""

    TYPE: ClassVar[str] = "shoal.Formation"
    DESCRIPTION: ClassVar[str] = "The formation in force; publishing one on the formation key changes it."
    FIELDS: ClassVar[dict[str, dict]] = {"stamp": _STAMP, **_FORMATION_FIELDS}

    stamp: float
    centre_cm: list[float]
    radius_cm: float
    slots_rad: list[float] | None
    name: str


@dataclass(frozen=True)
class SwarmState(Message):
    """Every fish's true pose at one step, the action applied to it at that step, and the formation."""

    TYPE: ClassVar[str] = "shoal.SwarmState"
    DESCRIPTION: ClassVar[str] = (
        "Hub to all: true poses at step k, the actions applied at k (null after the last step), and the formation."
    )
    FIELDS: ClassVar[dict[str, dict]] = {
        "step": _STEP,
        "stamp": _STAMP,
        "seed": _integer("seed of the run", minimum=0, maximum=2**63 - 1),
        "mode": {"enum": list(MODES)},
        "fish": _array(_FISH_ID, "fish ids, in the order of the arrays below", 0, MAX_FISH),
        "xy_cm": _array(_array(_COORD, "x, y", 2, 2), "true positions in cm", 0, MAX_FISH),
        "heading_rad": _array(_ANGLE, "true headings in rad (CCW from +x)", 0, MAX_FISH),
        "action": {
            "type": ["array", "null"],
            "items": {"type": "integer", "minimum": -1, "maximum": 14},
            "maxItems": MAX_FISH,
            "description": "action applied to each fish at this step (-1 = safe stop); null at the final step",
        },
        "late": _array(_FISH_ID, "fish whose action missed the step and got the safe stop", 0, MAX_FISH),
        "formation": {
            "type": "object",
            "properties": _FORMATION_FIELDS,
            "required": list(_FORMATION_FIELDS),
            "additionalProperties": False,
            "description": "the formation in force; slots_rad resolved for these fish",
        },
    }

    step: int
    stamp: float
    seed: int
    mode: str
    fish: list[int]
    xy_cm: list[list[float]]
    heading_rad: list[float]
    action: list[int] | None
    late: list[int]
    formation: dict


@dataclass(frozen=True)
class HubStatus(Message):
    """What the hub is doing: its run parameters, members, and what it refused."""

    TYPE: ClassVar[str] = "shoal.HubStatus"
    DESCRIPTION: ClassVar[str] = "Hub to all, once a second and on change: run parameters, members, rejections."
    FIELDS: ClassVar[dict[str, dict]] = {
        "stamp": _STAMP,
        "phase": {"enum": list(HUB_PHASES)},
        "mode": {"enum": list(MODES)},
        "seed": _integer("seed of the run", minimum=0, maximum=2**63 - 1),
        "step": _STEP,
        "hz": _number("control rate", exclusiveMinimum=0),
        "dynamics": {"type": "string", "maxLength": 1024},
        "fish": _array(_FISH_ID, "fish in the pool", 0, MAX_FISH),
        "rejected": {
            "type": "object",
            "additionalProperties": {"type": "integer", "minimum": 0},
            "description": "messages refused so far, by reason",
        },
        "shoal_version": {"type": "string", "maxLength": 64},
    }

    stamp: float
    phase: str
    mode: str
    seed: int
    step: int
    hz: float
    dynamics: str
    fish: list[int]
    rejected: dict
    shoal_version: str


@dataclass(frozen=True)
class LivelinessChange(Message):
    """A liveliness token appearing or disappearing, as the recorder writes it (tokens carry no payload)."""

    TYPE: ClassVar[str] = "shoal.Liveliness"
    DESCRIPTION: ClassVar[str] = "Recorder only: a liveliness token under the namespace appeared (alive) or went away."
    FIELDS: ClassVar[dict[str, dict]] = {
        "stamp": _STAMP,
        "key": {"type": "string", "maxLength": 256, "description": "the token's key expression"},
        "alive": {"type": "boolean", "description": "true when it appeared, false when it went away"},
    }

    stamp: float
    key: str
    alive: bool


_DETECTION = {
    "type": "object",
    "properties": {
        "x_cm": _COORD,
        "y_cm": _COORD,
        "heading_rad": {"type": ["number", "null"], "minimum": -1e3, "maximum": 1e3, "description": "rad, or null"},
        "confidence": _number("detector confidence", minimum=0, maximum=1),
    },
    "required": ["x_cm", "y_cm", "heading_rad", "confidence"],
    "additionalProperties": False,
    "description": "one unlabelled detection in the pool frame",
}


@dataclass(frozen=True)
class CameraFrame(Message):
    """One overhead-camera frame's unlabelled detections."""

    TYPE: ClassVar[str] = "shoal.CameraFrame"
    DESCRIPTION: ClassVar[str] = "Camera (or the hub's simulated camera) to tracker: the detections of one frame."
    FIELDS: ClassVar[dict[str, dict]] = {
        "frame": _integer("frame index; the simulated camera uses the control step", minimum=0),
        "stamp": _STAMP,
        "detections": _array(_DETECTION, "unlabelled detections, in no particular order", 0, MAX_FISH),
    }

    frame: int
    stamp: float
    detections: list[dict]


@dataclass(frozen=True)
class StartPoses(Message):
    """Where fish enter the pool: the tracker seeds a track for each at its pose (start-up, joins)."""

    TYPE: ClassVar[str] = "shoal.StartPoses"
    DESCRIPTION: ClassVar[str] = "Hub (or an operator) to tracker: known poses of fish entering the pool at a step."
    FIELDS: ClassVar[dict[str, dict]] = {
        "step": _STEP,
        "stamp": _STAMP,
        "fish": _array(_FISH_ID, "fish ids", 0, MAX_FISH),
        "xy_cm": _array(_array(_COORD, "x, y", 2, 2), "positions in cm", 0, MAX_FISH),
        "heading_rad": _array(_ANGLE, "headings in rad", 0, MAX_FISH),
    }

    step: int
    stamp: float
    fish: list[int]
    xy_cm: list[list[float]]
    heading_rad: list[float]


TRACK_STATUS = ("tracking", "coasting", "lost")


@dataclass(frozen=True)
class TrackedPoses(Message):
    """The tracker's filtered pose of every fish it tracks, for one frame."""

    TYPE: ClassVar[str] = "shoal.TrackedPoses"
    DESCRIPTION: ClassVar[str] = "Tracker to all: filtered poses, speeds, position covariances and status of one frame."
    FIELDS: ClassVar[dict[str, dict]] = {
        "frame": _integer("the camera frame these poses are for", minimum=0),
        "stamp": _STAMP,
        "fish": _array(_FISH_ID, "fish ids, in the order of the arrays below", 0, MAX_FISH),
        "xy_cm": _array(_array(_COORD, "x, y", 2, 2), "filtered positions in cm", 0, MAX_FISH),
        "heading_rad": _array(_ANGLE, "filtered headings in rad", 0, MAX_FISH),
        "speed_cm_s": _array(_number("cm/s", minimum=-1e4, maximum=1e4), "filtered speeds", 0, MAX_FISH),
        "covariance_xy_cm2": _array(
            _array(_number("cm^2", minimum=-1e12, maximum=1e12), "xx, xy, yy", 3, 3),
            "position covariance per fish",
            0,
            MAX_FISH,
        ),
        "status": _array({"enum": list(TRACK_STATUS)}, "tracking, coasting (no detection) or lost", 0, MAX_FISH),
    }

    frame: int
    stamp: float
    fish: list[int]
    xy_cm: list[list[float]]
    heading_rad: list[float]
    speed_cm_s: list[float]
    covariance_xy_cm2: list[list[float]]
    status: list[str]


MESSAGE_TYPES: dict[str, type[Message]] = {
    m.TYPE: m
    for m in (
        FishObservation, FishAction, FormationMessage, SwarmState, HubStatus, LivelinessChange, CameraFrame,
        StartPoses, TrackedPoses,
    )
}  # fmt: skip


# --- parsing and checking ---------------------------------------------------------------------
def _refuse_constant(name: str) -> float:
    raise MessageError("json", f"non-finite number {name} is not allowed")


def parse(payload: bytes | bytearray | memoryview | str) -> dict:
    """The JSON object in `payload`; MessageError for oversize, non-UTF-8, non-JSON, NaN or non-objects."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError("size", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        text = payload if isinstance(payload, str) else bytes(payload).decode("utf-8")
        data = json.loads(text, parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise MessageError("json", f"not JSON: {str(e)[:80]}") from None
    if not isinstance(data, dict):
        raise MessageError("json", f"expected a JSON object, got {type(data).__name__}")
    return data


def decode_any(payload: bytes | bytearray | memoryview | str) -> Message:
    """Any known message, by its "type"."""
    data = parse(payload)
    kind = data.get("type")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise MessageError("type", f"unknown message type {str(data.get('type'))[:40]!r}")
    return cls.from_dict(data)


_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "integer": (int,),
    "number": (int, float),
}

Checker = Callable[[Any, str], None]


def _fail(path: str, what: str) -> None:
    raise MessageError("schema", f"{path}: {what}")


def compile_schema(schema: dict) -> Checker:
    """A function checking a value against `schema` (the subset of JSON Schema these messages use).

    Compiled once per message type, so decoding walks no schema dicts.
    """
    checks: list[Checker] = []
    if "const" in schema:
        const = schema["const"]

        def check_const(v: Any, path: str) -> None:
            if type(v) is not type(const) or v != const:
                _fail(path, f"must be {const!r}, got {str(v)[:40]!r}")

        checks.append(check_const)
    if "enum" in schema:
        options = schema["enum"]

        def check_enum(v: Any, path: str) -> None:
            if not isinstance(v, str | int | float | type(None)) or v not in options:
                _fail(path, f"must be one of {options}, got {str(v)[:40]!r}")

        checks.append(check_enum)
    if "type" in schema:
        kinds = [schema["type"]] if isinstance(schema["type"], str) else list(schema["type"])
        allowed = tuple(t for k in kinds for t in _JSON_TYPES[k])
        refuse_float = "integer" in kinds and "number" not in kinds

        def check_type(v: Any, path: str) -> None:
            if not isinstance(v, allowed) or (type(v) is bool and "boolean" not in kinds):
                _fail(path, f"must be {' or '.join(kinds)}, got {type(v).__name__}")
            if refuse_float and type(v) is float:
                _fail(path, f"must be integer, got {v!r}")

        checks.append(check_type)
    low, high = schema.get("minimum", -math.inf), schema.get("maximum", math.inf)
    above = schema.get("exclusiveMinimum", -math.inf)
    if {"minimum", "maximum", "exclusiveMinimum"} & schema.keys() or schema.get("type") == "number":

        def check_bounds(v: Any, path: str) -> None:
            if isinstance(v, int | float) and type(v) is not bool:
                if not math.isfinite(v):
                    _fail(path, f"must be finite, got {v!r}")
                if not low <= v <= high:
                    _fail(path, f"must be in [{low}, {high}], got {v!r}")
                if not v > above:
                    _fail(path, f"must be > {above}, got {v!r}")

        checks.append(check_bounds)
    if "maxLength" in schema:
        longest = schema["maxLength"]

        def check_length(v: Any, path: str) -> None:
            if isinstance(v, str) and len(v) > longest:
                _fail(path, f"must be at most {longest} characters")

        checks.append(check_length)
    if "items" in schema or "minItems" in schema or "maxItems" in schema:
        n_min, n_max = schema.get("minItems", 0), schema.get("maxItems", MAX_FISH)
        items = schema.get("items", {})
        item = compile_schema(items) if items else None
        # Arrays of bounded numbers (the poses and observations) take a fast path; a failure is re-checked slowly.
        simple = set(items) <= {"type", "minimum", "maximum", "description"}
        fast = simple and items.get("type") in ("number", "integer")
        lo, hi = items.get("minimum", -math.inf), items.get("maximum", math.inf)
        numeric = (int,) if items.get("type") == "integer" else (int, float)

        def check_items(v: Any, path: str) -> None:
            if isinstance(v, list):
                if not n_min <= len(v) <= n_max:
                    _fail(path, f"must have {n_min}..{n_max} items, got {len(v)}")
                if item is None:
                    return
                if fast and all(type(x) in numeric and lo <= x <= hi for x in v):
                    return
                for i, x in enumerate(v):
                    item(x, f"{path}[{i}]")

        checks.append(check_items)
    if "properties" in schema or "additionalProperties" in schema:
        properties = {name: compile_schema(sub) for name, sub in schema.get("properties", {}).items()}
        required = tuple(schema.get("required", ()))
        extra = schema.get("additionalProperties", True)
        extra_check = compile_schema(extra) if isinstance(extra, dict) else None

        def check_object(v: Any, path: str) -> None:
            if not isinstance(v, dict):
                return
            for name in required:
                if name not in v:
                    _fail(path, f"missing field {name!r}")
            for name, x in v.items():
                sub = properties.get(name)
                if sub is not None:
                    sub(x, f"{path}.{name}")
                elif extra is False:
                    _fail(path, f"unexpected field {str(name)[:40]!r}")
                elif extra_check is not None:
                    extra_check(x, f"{path}.{name}")

        checks.append(check_object)

    def check_all(v: Any, path: str = "$") -> None:
        for c in checks:
            c(v, path)

    return check_all


def all_schemas() -> dict[str, dict]:
    """Every message type's JSON Schema, by type name."""
    return {name: cls.json_schema() for name, cls in MESSAGE_TYPES.items()}


def cpg_parameters(action_index: int) -> dict:
    """The CPG parameters of an action index as sent on the wire (SAFE_STOP: amplitude, offset, f all 0)."""
    from simhub.actions import CPG_AMPLITUDE_RAD, CPG_FREQUENCY_HZ, CPG_OFFSET_RAD

    if action_index == SAFE_STOP:
        return {"amplitude_rad": [0.0, 0.0, 0.0], "offset_rad": [0.0, 0.0, 0.0], "frequency_hz": 0.0}
    return {
        "amplitude_rad": CPG_AMPLITUDE_RAD[action_index].tolist(),
        "offset_rad": CPG_OFFSET_RAD[action_index].tolist(),
        "frequency_hz": float(CPG_FREQUENCY_HZ[action_index]),
    }


_CPG_TABLE = {a: cpg_parameters(a) for a in range(SAFE_STOP, 15)}


def check_action_cpg(message: FishAction) -> None:
    """MessageError('cpg') unless the CPG parameters are exactly those of the action index."""
    if message.cpg != _CPG_TABLE[message.action]:
        raise MessageError("cpg", f"CPG parameters do not match action {message.action} of Table I")
