"""The Foxglove view of a run: a `foxglove.SceneUpdate` per swarm state and the `world` -> `pool` transform.

Every message is built with `foxglove-sdk`'s own classes, so a recording or a live view carries
Foxglove's full schema (protobuf, the SDK's encoding) rather than a hand-made subset. The scene
draws what `shoal replay plot` draws: the pool's walls, the target circle, each fish's slot, each
fish at body size (44.3 cm long, a body width wide) with a heading arrow and its id, and the
links to its two observed neighbours. Foxglove works in metres; the pool frame `pool` has its
origin at the pool's corner (x right, y up, z out of the water), and `world` is centred on the pool.
"""

from __future__ import annotations

import math

from foxglove import Schema
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from simhub.actions import action_name
from simhub.config import BODY_LENGTH_CM, ModelConfig, TaskConfig

SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_TOPIC = "/foxglove/scene"
TF_TOPIC = "/tf"
SCHEMAS: dict[str, Schema] = {SCENE_TOPIC: SceneUpdate.get_schema(), TF_TOPIC: FrameTransform.get_schema()}
"""The SDK's schema (name, encoding 'protobuf', a FileDescriptorSet) of each Foxglove topic, by topic."""
WORLD_FRAME = "world"
POOL_FRAME = "pool"
"""The robot's length (docs/model.md: the paper gives it); a fish is drawn as a box this long."""
BODY_HEIGHT_CM = 5.0
"""How tall the box is drawn (the paper gives no height; only its top view matters)."""
CIRCLE_SEGMENTS = 72
SLOT_DISC_CM = 8.0
"""A slot is drawn as a flat disc this wide in its fish's colour (the plot: a hollow marker)."""
TF_EVERY_STATES = 25
"""The transform is sent with the first state and then every this many states, so a late viewer gets it."""
TAB10 = ("1f77b4", "ff7f0e", "2ca02c", "d62728", "9467bd", "8c564b", "e377c2", "7f7f7f", "bcbd22", "17becf")
"""Matplotlib's tab10, the plot's colours: fish i gets TAB10[i % 10] (the plot's, when the ids are 0..N-1)."""

_NO_TURN = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_IDENTITY = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_NO_TURN)
_GREY = Color(r=0.6, g=0.6, b=0.6, a=1.0)
_WALL = Color(r=0.85, g=0.85, b=0.85, a=1.0)
_LINK = Color(r=0.2, g=0.5, b=1.0, a=0.6)
_WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)


def fish_color(fish: int, alpha: float = 0.85) -> Color:
    """The colour of fish `fish`: the plot's tab10 colour of that id."""
    code = TAB10[int(fish) % len(TAB10)]
    r, g, b = (int(code[k : k + 2], 16) / 255.0 for k in (0, 2, 4))
    return Color(r=r, g=g, b=b, a=alpha)


def timestamp(stamp_s: float) -> Timestamp:
    """A Foxglove timestamp from a message's `stamp` (s since the Unix epoch)."""
    sec = int(stamp_s)
    return Timestamp(sec, min(int(round((stamp_s - sec) * 1e9)), 999_999_999))


def _point(x_cm: float, y_cm: float, z_cm: float = 0.0) -> Point3:
    return Point3(x=x_cm / 100.0, y=y_cm / 100.0, z=z_cm / 100.0)


def _yaw(yaw_rad: float) -> Quaternion:
    half = 0.5 * yaw_rad
    return Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _pose(x_cm: float, y_cm: float, z_cm: float, orientation: Quaternion = _NO_TURN) -> Pose:
    return Pose(position=Vector3(x=x_cm / 100.0, y=y_cm / 100.0, z=z_cm / 100.0), orientation=orientation)


def _line(kind: LinePrimitiveLineType, points: list[Point3], color: Color, thickness_cm: float) -> LinePrimitive:
    return LinePrimitive(type=kind, pose=_IDENTITY, thickness=thickness_cm / 100.0, points=points, color=color)


def _ring(cx_cm: float, cy_cm: float, radius_cm: float, segments: int) -> list[Point3]:
    step = 2 * math.pi / segments
    return [
        _point(cx_cm + radius_cm * math.cos(step * k), cy_cm + radius_cm * math.sin(step * k)) for k in range(segments)
    ]


def pool_transform(stamp_s: float, model: ModelConfig | None = None) -> FrameTransform:
    """`world` -> `pool`: the pool's corner at (-width/2, -height/2), so `world` has its origin at the pool's centre."""
    model = model or ModelConfig()
    return FrameTransform(
        timestamp=timestamp(stamp_s),
        parent_frame_id=WORLD_FRAME,
        child_frame_id=POOL_FRAME,
        translation=Vector3(x=-model.pool_width_cm / 200.0, y=-model.pool_height_cm / 200.0, z=0.0),
        rotation=_NO_TURN,
    )


def slot_points_cm(state: dict) -> list[tuple[float, float]]:
    """Each fish's slot, the pattern turned so that the first fish's slot lies at its angle (as the plot does)."""
    f = state["formation"]
    cx, cy = f["centre_cm"]
    slots = f["slots_rad"]
    if not slots or not state["xy_cm"]:
        return []
    x0, y0 = state["xy_cm"][0]
    turn = math.atan2(y0 - cy, x0 - cx) - slots[0]
    r = f["radius_cm"]
    return [(cx + r * math.cos(a + turn), cy + r * math.sin(a + turn)) for a in slots]


def scene_action_name(index: int | None) -> str:
    """The name of an action (simhub.actions.action_name), 'none' after the last step."""
    return "none" if index is None else action_name(index)


class SceneEncoder:
    """The scene of a stream of swarm states; remembers each fish's observed neighbours and the formation's circle."""

    def __init__(self, model: ModelConfig | None = None, task: TaskConfig | None = None) -> None:
        self.model = model or ModelConfig()
        self.task = task or TaskConfig()
        self.neighbours: dict[int, list[int]] = {}
        """Fish id -> its two neighbours, from its latest observation."""
        self._states = 0
        w, h = self.model.pool_width_cm, self.model.pool_height_cm
        walls = [_point(0, 0), _point(w, 0), _point(w, h), _point(0, h)]
        self._walls = _line(LinePrimitiveLineType.LineLoop, walls, _WALL, 1.5)
        self._body = Vector3(x=BODY_LENGTH_CM / 100.0, y=self.task.body_width_cm / 100.0, z=BODY_HEIGHT_CM / 100.0)
        self._disc = Vector3(x=SLOT_DISC_CM / 100.0, y=SLOT_DISC_CM / 100.0, z=0.005)
        self._circle_of: dict | None = None
        self._circle = self._walls
        self._colors: dict[tuple[int, float], Color] = {}

    def on_observation(self, fish: int, neighbours: list[int]) -> None:
        """Remember the neighbours a fish's observation names (drawn as links with the next state)."""
        self.neighbours[int(fish)] = [int(j) for j in neighbours]

    def _color(self, fish: int, alpha: float) -> Color:
        key = (fish, alpha)
        if key not in self._colors:
            self._colors[key] = fish_color(fish, alpha)
        return self._colors[key]

    def _formation(self, state: dict, when: Timestamp) -> SceneEntity:
        f = state["formation"]
        if f != self._circle_of:  # the circle's points are built once per formation
            cx, cy = f["centre_cm"]
            ring = _ring(cx, cy, f["radius_cm"], CIRCLE_SEGMENTS)
            self._circle, self._circle_of = _line(LinePrimitiveLineType.LineLoop, ring, _GREY, 0.6), f
        slots = [
            CylinderPrimitive(pose=_pose(sx, sy, 0.25), size=self._disc, bottom_scale=1.0, top_scale=1.0,
                              color=self._color(fish, 0.6))
            for fish, (sx, sy) in zip(state["fish"], slot_points_cm(state), strict=False)
        ]  # fmt: skip
        meta = [
            KeyValuePair(key="name", value=str(f["name"])),
            KeyValuePair(key="radius_cm", value=f"{f['radius_cm']:g}"),
        ]
        return SceneEntity(
            timestamp=when, frame_id=POOL_FRAME, id="formation", lines=[self._circle], cylinders=slots, metadata=meta
        )

    def _fish(self, state: dict, when: Timestamp) -> SceneEntity:
        """Every fish: a body-sized box along its heading, a heading arrow from its centre past its nose, its id."""
        cubes, arrows, texts = [], [], []
        half_cm = BODY_LENGTH_CM / 2
        for f, (x, y), h in zip(state["fish"], state["xy_cm"], state["heading_rad"], strict=True):
            f, turn = int(f), _yaw(h)
            cubes.append(
                CubePrimitive(pose=_pose(x, y, BODY_HEIGHT_CM / 2, turn), size=self._body, color=self._color(f, 0.85))
            )
            arrows.append(
                ArrowPrimitive(pose=_pose(x, y, BODY_HEIGHT_CM + 0.5, turn), shaft_length=0.7 * half_cm / 100.0,
                               shaft_diameter=0.02, head_length=0.5 * half_cm / 100.0, head_diameter=0.06, color=_WHITE)
            )  # fmt: skip
            texts.append(
                TextPrimitive(pose=_pose(x, y, BODY_HEIGHT_CM + 12.0), billboard=True, font_size=18.0,
                              scale_invariant=True, color=_WHITE, text=str(f))
            )  # fmt: skip
        actions = state.get("action") or [None] * len(state["fish"])
        meta = [KeyValuePair(key="step", value=str(state["step"]))]
        named = zip(state["fish"], actions, strict=False)
        meta += [KeyValuePair(key=f"action {f}", value=scene_action_name(a)) for f, a in named]
        return SceneEntity(
            timestamp=when, frame_id=POOL_FRAME, id="fish", cubes=cubes, arrows=arrows, texts=texts, metadata=meta
        )

    def _links(self, state: dict, when: Timestamp) -> SceneEntity:
        where = {f: xy for f, xy in zip(state["fish"], state["xy_cm"], strict=True)}
        points: list[Point3] = []
        for f in state["fish"]:
            for j in self.neighbours.get(f, []):
                if j in where and j != f:
                    points += [_point(*where[f], BODY_HEIGHT_CM + 1.0), _point(*where[j], BODY_HEIGHT_CM + 1.0)]
        lines = [_line(LinePrimitiveLineType.LineList, points, _LINK, 0.8)] if points else []
        return SceneEntity(timestamp=when, frame_id=POOL_FRAME, id="links", lines=lines)

    def scene(self, state: dict) -> SceneUpdate:
        """The SceneUpdate of one SwarmState (a decoded dict): entities pool, formation, links and fish.

        Each update replaces those four entities whole, so a fish that left is simply not drawn again.
        """
        when = timestamp(state["stamp"])
        pool = SceneEntity(timestamp=when, frame_id=POOL_FRAME, id="pool", lines=[self._walls])
        return SceneUpdate(
            entities=[pool, self._formation(state, when), self._links(state, when), self._fish(state, when)]
        )

    def messages(self, state: dict) -> list[tuple[str, bytes]]:
        """(topic, protobuf bytes) for one state: its scene, and the pool's transform when one is due."""
        out = [(SCENE_TOPIC, self.scene(state).encode())]
        if self._states % TF_EVERY_STATES == 0:
            out.append((TF_TOPIC, pool_transform(state["stamp"], self.model).encode()))
        self._states += 1
        return out
