"""The typed, versioned messages of the wire contract and their JSON Schemas (draft 2020-12).

Every message is a JSON object with "type" and "version". Its JSON Schema is the one source of
truth: `decode` checks a payload against the same schema that `json_schema` exports, so what a
recording's channel declares is what the code accepts (simhub.wire.schema compiles the check).
docs/protocol.md describes every field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from simhub.actions import N_ACTIONS
from simhub.errors import ShoalError
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, OBS_SIZE
from simhub.wire.cpg import SAFE_STOP
from simhub.wire.schema import MAX_FISH, MessageError, array, compile_schema, integer, number, parse

PROTOCOL_VERSION = 1
"""Bumped when any message changes incompatibly."""
ACTION_SOURCES = ("policy", "watchdog")
MODES = ("lockstep", "realtime")
HUB_PHASES = ("waiting", "running", "done")


# --- schema pieces ----------------------------------------------------------------------------
_FISH_ID = integer("fish id", minimum=0, maximum=2**31 - 1)
_STAMP = number("wall-clock time of publication, seconds since the Unix epoch", minimum=0)
_STEP = integer("control step index (1/25 s each) of the run", minimum=0)
_COORD = number("cm in the pool frame", minimum=-1e6, maximum=1e6)
_ANGLE = number("rad", minimum=-1e3, maximum=1e3)

_FORMATION_FIELDS = {
    "centre_cm": array(_COORD, "target circle centre (x, y) in cm", 2, 2),
    "radius_cm": number("target radius R_C in cm", exclusiveMinimum=0, maximum=1e4),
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
        "values": array(
            number("cm or rad, see field order", minimum=-1e6, maximum=1e6),
            "the observation in the order " + ", ".join(OBS_FIELDS),
            OBS_SIZE,
            OBS_SIZE,
        ),
        "neighbours": array(_FISH_ID, "ids of the two neighbours j, k the values refer to", 2, 2),
    }

    fish: int
    step: int
    stamp: float
    layout: int
    values: list[float]
    neighbours: list[int]


_CPG_FIELDS = {
    "amplitude_rad": array(number("rad", minimum=0, maximum=10), "R_1..3, joint swing amplitudes", 3, 3),
    "offset_rad": array(number("rad", minimum=-10, maximum=10), "X_1..3, joint offsets (+ bends left)", 3, 3),
    "frequency_hz": number("f, joint swing frequency", minimum=0, maximum=100),
}


@dataclass(frozen=True)
class FishAction(Message):
    """A fish's CPG action answering the observation of one step (or the watchdog's safe stop)."""

    TYPE: ClassVar[str] = "shoal.FishAction"
    DESCRIPTION: ClassVar[str] = "Fish to hub: the action index and its CPG parameters answering one observation step."
    FIELDS: ClassVar[dict[str, dict]] = {
        "fish": _FISH_ID,
        "step": integer("the observation step this answers; -1 if none was seen yet", minimum=-1),
        "stamp": _STAMP,
        "action": integer(
            f"action index 0..{N_ACTIONS - 1} (Table I), or -1 = safe stop (CPG amplitude 0)",
            minimum=SAFE_STOP,
            maximum=N_ACTIONS - 1,
        ),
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
        "seed": integer("seed of the run", minimum=0, maximum=2**63 - 1),
        "mode": {"enum": list(MODES)},
        "fish": array(_FISH_ID, "fish ids, in the order of the arrays below", 0, MAX_FISH),
        "xy_cm": array(array(_COORD, "x, y", 2, 2), "true positions in cm", 0, MAX_FISH),
        "heading_rad": array(_ANGLE, "true headings in rad (CCW from +x)", 0, MAX_FISH),
        "action": {
            "type": ["array", "null"],
            "items": {"type": "integer", "minimum": SAFE_STOP, "maximum": N_ACTIONS - 1},
            "maxItems": MAX_FISH,
            "description": "action applied to each fish at this step (-1 = safe stop); null at the final step",
        },
        "late": array(_FISH_ID, "fish whose action missed the step and got the safe stop", 0, MAX_FISH),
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
        "seed": integer("seed of the run", minimum=0, maximum=2**63 - 1),
        "step": _STEP,
        "hz": number("control rate", exclusiveMinimum=0),
        "dynamics": {"type": "string", "maxLength": 1024},
        "fish": array(_FISH_ID, "fish in the pool", 0, MAX_FISH),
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
        "confidence": number("detector confidence", minimum=0, maximum=1),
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
        "frame": integer("frame index; the simulated camera uses the control step", minimum=0),
        "stamp": _STAMP,
        "detections": array(_DETECTION, "unlabelled detections, in no particular order", 0, MAX_FISH),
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
        "fish": array(_FISH_ID, "fish ids", 0, MAX_FISH),
        "xy_cm": array(array(_COORD, "x, y", 2, 2), "positions in cm", 0, MAX_FISH),
        "heading_rad": array(_ANGLE, "headings in rad", 0, MAX_FISH),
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
        "frame": integer("the camera frame these poses are for", minimum=0),
        "stamp": _STAMP,
        "fish": array(_FISH_ID, "fish ids, in the order of the arrays below", 0, MAX_FISH),
        "xy_cm": array(array(_COORD, "x, y", 2, 2), "filtered positions in cm", 0, MAX_FISH),
        "heading_rad": array(_ANGLE, "filtered headings in rad", 0, MAX_FISH),
        "speed_cm_s": array(number("cm/s", minimum=-1e4, maximum=1e4), "filtered speeds", 0, MAX_FISH),
        "covariance_xy_cm2": array(
            array(number("cm^2", minimum=-1e12, maximum=1e12), "xx, xy, yy", 3, 3),
            "position covariance per fish",
            0,
            MAX_FISH,
        ),
        "status": array({"enum": list(TRACK_STATUS)}, "tracking, coasting (no detection) or lost", 0, MAX_FISH),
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


def decode_any(payload: bytes | bytearray | memoryview | str) -> Message:
    """Any known message, by its "type"."""
    data = parse(payload)
    kind = data.get("type")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise MessageError("type", f"unknown message type {str(data.get('type'))[:40]!r}")
    return cls.from_dict(data)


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
