"""The Foxglove view of a run: a `foxglove.SceneUpdate` (JSON Schema as Foxglove defines it) per swarm state.

Each fish is an arrow at its true pose, the target circle a line loop, each fish's slot a
short cross, and each fish's two neighbour links line segments. Foxglove works in metres;
the pool frame is called "pool" (x right, y up, z out of the water), origin at the corner.
"""

from __future__ import annotations

import json
import math

SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_ID = "pool"
CIRCLE_SEGMENTS = 72
ARROW_CM = 10.0
"""A fish is drawn as an arrow one body width long (shaft 6 cm, head 4 cm), centred on its pose."""

_NUMBER = {"type": "number"}


def _object(title: str, description: str, properties: dict, required: list[str] | None = None) -> dict:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
    }


def _xyz(title: str) -> dict:
    return _object(title, "x, y, z", {k: _NUMBER for k in "xyz"})


def _color() -> dict:
    return _object("foxglove.Color", "A color in RGBA format, each in [0, 1]", {k: _NUMBER for k in "rgba"})


def _pose() -> dict:
    return _object(
        "foxglove.Pose",
        "A position and orientation",
        {
            "position": _xyz("foxglove.Vector3"),
            "orientation": _object("foxglove.Quaternion", "x, y, z, w", {k: _NUMBER for k in "xyzw"}),
        },
    )


def _time(title: str, signed: bool) -> dict:
    sec = {"type": "integer"} if signed else {"type": "integer", "minimum": 0}
    return {
        "type": "object",
        "title": title,
        "properties": {"sec": sec, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
    }


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def scene_update_schema() -> dict:
    """The JSON Schema of foxglove.SceneUpdate: fields and types as Foxglove's schema defines them.

    The primitives this project draws (arrows, lines) are spelled out; the others are listed
    as arrays of objects, which is all a viewer needs to accept the empty lists sent for them.
    """
    arrow = _object(
        "foxglove.ArrowPrimitive",
        "A primitive representing an arrow",
        {
            "pose": _pose(),
            "shaft_length": _NUMBER,
            "shaft_diameter": _NUMBER,
            "head_length": _NUMBER,
            "head_diameter": _NUMBER,
            "color": _color(),
        },
    )
    line = _object(
        "foxglove.LinePrimitive",
        "A primitive representing a series of points connected by lines",
        {
            "type": {"title": "foxglove.LineType", "enum": [0, 1, 2], "description": "0 strip, 1 loop, 2 list"},
            "pose": _pose(),
            "thickness": _NUMBER,
            "scale_invariant": {"type": "boolean"},
            "points": _array(_xyz("foxglove.Point3")),
            "color": _color(),
            "colors": _array(_color()),
            "indices": _array({"type": "integer", "minimum": 0}),
        },
    )
    other = {"type": "object"}
    entity = _object(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene",
        {
            "timestamp": _time("time", signed=False),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": _time("duration", signed=True),
            "frame_locked": {"type": "boolean"},
            "metadata": _array(
                _object(
                    "foxglove.KeyValuePair",
                    "A key and its value",
                    {"key": {"type": "string"}, "value": {"type": "string"}},
                )
            ),
            "arrows": _array(arrow),
            "cubes": _array(other),
            "spheres": _array(other),
            "cylinders": _array(other),
            "lines": _array(line),
            "triangles": _array(other),
            "texts": _array(other),
            "models": _array(other),
        },
    )
    deletion = _object(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        {
            "timestamp": _time("time", signed=False),
            "type": {
                "title": "foxglove.SceneEntityDeletionType",
                "enum": [0, 1],
                "description": "0 matching id, 1 all",
            },
            "id": {"type": "string"},
        },
    )
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **_object(
            SCENE_UPDATE,
            "An update to the entities displayed in a 3D scene",
            {"deletions": _array(deletion), "entities": _array(entity)},
        ),
    }


def _palette(i: int) -> dict:
    hue = (0.61803398875 * i) % 1.0  # golden-ratio hues: distinct colours for any number of fish
    r, g, b = (0.5 + 0.5 * math.cos(2 * math.pi * (hue + shift)) for shift in (0.0, 1 / 3, 2 / 3))
    return {"r": r, "g": g, "b": b, "a": 1.0}


def _point(x_cm: float, y_cm: float, z_m: float = 0.0) -> dict:
    return {"x": x_cm / 100.0, "y": y_cm / 100.0, "z": z_m}


def _line(kind: int, points: list[dict], color: dict, thickness_m: float) -> dict:
    identity = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    return {
        "type": kind,
        "pose": identity,
        "thickness": thickness_m,
        "scale_invariant": False,
        "points": points,
        "color": color,
        "colors": [],
        "indices": [],
    }


def formation_lines(formation: dict) -> list[dict]:
    """The target circle (a line loop) and a small cross at each slot."""
    cx, cy = formation["centre_cm"]
    radius = formation["radius_cm"]
    step = 2 * math.pi / CIRCLE_SEGMENTS
    circle = [
        _point(cx + radius * math.cos(step * k), cy + radius * math.sin(step * k)) for k in range(CIRCLE_SEGMENTS)
    ]
    grey = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0}
    lines = [_line(1, circle, grey, 0.005)]
    slots = []
    for angle in formation["slots_rad"]:
        sx, sy = cx + radius * math.cos(angle), cy + radius * math.sin(angle)
        slots += [_point(sx - 3, sy), _point(sx + 3, sy), _point(sx, sy - 3), _point(sx, sy + 3)]
    if slots:
        lines.append(_line(2, slots, grey, 0.004))
    return lines


def scene_update(
    state: dict, neighbours: dict[int, list[int]] | None = None, static_lines: list[dict] | None = None
) -> dict:
    """The SceneUpdate drawing one SwarmState (a decoded dict); `neighbours` maps fish id -> its two neighbours.

    `static_lines` are the formation's lines if the caller has them already (they change only with it).
    """
    stamp = state["stamp"]
    sec = int(stamp)
    timestamp = {"sec": sec, "nsec": min(int(round((stamp - sec) * 1e9)), 999_999_999)}
    lines = list(static_lines) if static_lines is not None else formation_lines(state["formation"])
    where = {f: xy for f, xy in zip(state["fish"], state["xy_cm"], strict=True)}
    if neighbours:
        links = []
        for f, pair in neighbours.items():
            for j in pair:
                if f in where and j in where:
                    links += [_point(*where[f], 0.01), _point(*where[j], 0.01)]
        if links:
            lines.append(_line(2, links, {"r": 0.2, "g": 0.5, "b": 1.0, "a": 0.5}, 0.003))
    arrows = []
    for i, (f, (x, y), heading) in enumerate(zip(state["fish"], state["xy_cm"], state["heading_rad"], strict=True)):
        half = 0.5 * heading
        tail_x, tail_y = x - ARROW_CM / 2 * math.cos(heading), y - ARROW_CM / 2 * math.sin(heading)
        arrows.append(
            {
                "pose": {
                    "position": _point(tail_x, tail_y, 0.02),
                    "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
                },
                "shaft_length": 0.06,
                "shaft_diameter": 0.02,
                "head_length": 0.04,
                "head_diameter": 0.04,
                "color": _palette(int(f) if f is not None else i),
            }
        )
    entity = {
        "timestamp": timestamp,
        "frame_id": FRAME_ID,
        "id": "swarm",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "step", "value": str(state["step"])}],
        "arrows": arrows,
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": [],
        "models": [],
    }
    return {"deletions": [], "entities": [entity]}


class SceneEncoder:
    """Encodes scenes for a stream of states; the formation's lines are serialised once per formation."""

    _SLOT = "@static-lines@"

    def __init__(self) -> None:
        self._formation: dict | None = None
        self._static_json = ""

    def encode(self, state: dict, neighbours: dict[int, list[int]] | None = None) -> bytes:
        """The SceneUpdate of `state` as compact JSON bytes (the same JSON as `scene_update`)."""
        if state["formation"] != self._formation:
            self._formation = state["formation"]
            self._static_json = json.dumps(formation_lines(self._formation), separators=(",", ":"))[1:-1]
        scene = scene_update(state, neighbours, [self._SLOT])  # a marker where the static lines go
        text = json.dumps(scene, separators=(",", ":"))
        return text.replace(f'"{self._SLOT}"', self._static_json, 1).encode()
