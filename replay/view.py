"""`shoal view`: a running swarm served live to Foxglove by the Foxglove SDK's WebSocket server.

It is one more Zenoh subscriber (swarm state, every fish's observation and action) and serves:
`/foxglove/scene` and `/tf` as a recording has them (replay.foxglove), and as JSON with a JSON
Schema, so that Foxglove's Plot panel reads every value by name: `/fish/{id}/obs` (the 11
observation values by the paper's names), `/fish/{id}/action` (index, name, CPG parameters),
`/fish/{id}/errors` and `/swarm/errors` (the formation errors of each step, simhub.metrics).
Each message is logged at its own `stamp`, so one step's topics line up in a plot.

Zenoh callbacks only queue the sample; this process's loop, woken every 10 ms, decodes, checks
(the protocol's schemas: a malformed or foreign message is dropped and counted) and logs. A
sample is decoded only if it names a fish not advertised yet or a subscribed channel needs it,
the scene is drawn at most `scene_max_hz` times a second of wall time (a lockstep run steps far
faster than anyone can watch; realtime's 25 Hz is drawn whole), and `shoal view` runs at nice 10:
a viewer must not slow the run it watches (docs/benchmarks.md, "The live view").
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from simhub.actions import action_name
from simhub.config import TaskConfig
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.metrics import step_errors
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, FormationObserver
from simhub.wire.keys import Keys
from simhub.wire.messages import MESSAGE_TYPES, FishAction, FishObservation, SwarmState
from simhub.wire.schema import MessageError, parse
from simhub.wire.session import RejectLog

if TYPE_CHECKING:
    import foxglove

# The Foxglove SDK (and replay.foxglove, built on it) is imported when a view starts, not when
# the `shoal` parser reads ViewSettings' defaults: every `shoal agent` would pay ~50 ms for it.

log = logging.getLogger("shoal.view")

SWARM_ERRORS_TOPIC = "/swarm/errors"
POLL_S = 0.01
"""The loop looks at its queue this often when it is empty: one wake-up per 10 ms, not one per sample."""


@dataclass(frozen=True)
class ViewSettings:
    """Where `shoal view` serves and how often it draws; every field is one of its options."""

    port: int = 8765
    """The WebSocket port Foxglove connects to (Foxglove's default); 0 picks a free one."""
    host: str = "127.0.0.1"
    """The address served on: loopback by default; 0.0.0.0 to let other machines connect."""
    scene_max_hz: float = 30.0
    """Most scenes drawn per second of wall time; the newest state is drawn, the others skipped."""
    nice: int = 10
    """The view's CPU priority below the run's (os.nice): a viewer must not slow the swarm it watches."""

    def __post_init__(self) -> None:
        if isinstance(self.port, bool) or int(self.port) != self.port or not 0 <= self.port <= 65535:
            raise ShoalError(f"--port must be a TCP port 0..65535, got {self.port!r}")
        if not self.scene_max_hz > 0:
            raise ShoalError(f"--scene-hz must be > 0, got {self.scene_max_hz!r}")
        if not 0 <= self.nice <= 19:
            raise ShoalError(f"--nice must be 0..19, got {self.nice!r}")


def fish_topic(fish: int, what: str) -> str:
    """The view's topic of one fish: what is 'obs', 'action' or 'errors'."""
    return f"/fish/{fish}/{what}"


def _number(description: str) -> dict:
    return {"type": "number", "description": description}


def _schema(name: str, description: str, properties: dict) -> dict:
    return {"title": name, "description": description, "type": "object", "properties": properties,
            "required": list(properties)}  # fmt: skip


_HEAD = {
    "fish": {"type": "integer", "description": "fish id"},
    "step": {"type": "integer", "description": "the step"},
    "stamp": _number("the message's stamp, s since the Unix epoch"),
}
OBS_SCHEMA = _schema(
    "shoal.view.Observation",
    "A fish's observation of one step, each value by its name in the paper (docs/model.md)",
    {
        **_HEAD,
        **{f: _number("cm" if f.startswith("d") else "rad, in [-pi, pi], CCW positive") for f in OBS_FIELDS},
        "neighbours": {"type": "array", "items": {"type": "integer"}, "description": "fish ids j, k"},
    },
)
ACTION_SCHEMA = _schema(
    "shoal.view.Action",
    "A fish's action answering one step",
    {
        **_HEAD,
        "action": {"type": "integer", "description": "Table I index 0..14, -1 = safe stop"},
        "name": {"type": "string", "description": "speed/turn, or 'safe_stop'"},
        "source": {"type": "string", "description": "policy or watchdog"},
        "amplitude_rad": {"type": "array", "items": {"type": "number"}, "description": "R_1..3"},
        "offset_rad": {"type": "array", "items": {"type": "number"}, "description": "X_1..3"},
        "frequency_hz": _number("f"),
    },
)
FISH_ERRORS_SCHEMA = _schema(
    "shoal.view.FishErrors",
    "One fish's formation errors at one step, from true poses",
    {
        **_HEAD,
        "tracking_cm": _number("|d_i0 - R_C|: distance to the target circle, cm"),
        "formation_cm": _number("RMS over its two nearest fish of |d_ij - d_hat_ij|, cm"),
    },
)
SWARM_ERRORS_SCHEMA = _schema(
    "shoal.view.SwarmErrors",
    "The swarm's formation errors at one step, from true poses (one step of err_t and err_f)",
    {
        "step": _HEAD["step"],
        "stamp": _HEAD["stamp"],
        "fish": {"type": "integer", "description": "fish in the pool"},
        "err_t_cm2": _number("mean over fish of (d_i0 - R_C)^2: this step's term of err_t, cm^2"),
        "err_f_cm2": _number("mean over fish of sum_j (d_ij - d_hat_ij)^2 / 2: this step's term of err_f, cm^2"),
        "tracking_rms_cm": _number("sqrt(err_t_cm2), cm"),
        "formation_rms_cm": _number("sqrt(err_f_cm2), cm"),
        "late": {"type": "integer", "description": "fish whose action missed this step"},
    },
)
_FISH_SCHEMAS = {"obs": OBS_SCHEMA, "action": ACTION_SCHEMA, "errors": FISH_ERRORS_SCHEMA}


class StepErrors:
    """Each fish's squared errors of one swarm state, by the metrics' own formulas; the formation's terms kept."""

    def __init__(self, task: TaskConfig) -> None:
        self.task = task
        self._formation: dict | None = None
        self._observer = None

    def of(self, state: dict) -> tuple[np.ndarray, np.ndarray] | None:
        """(tracking_sq_cm2, formation_sq_cm2), one per fish (simhub.metrics.step_errors); None under two fish."""
        if len(state["fish"]) < 2:
            return None
        f = state["formation"]
        if f != self._formation:  # d_hat_ij and the neighbour rule change only with the formation
            formation = Formation(f["radius_cm"], tuple(f["slots_rad"]), tuple(f["centre_cm"]), f["name"])
            self._formation, self._observer = f, FormationObserver.of_formation(formation, self.task)
        o = self._observer
        xy = np.asarray([state["xy_cm"]], dtype=float)
        err = step_errors(xy, o.centre_cm, o.radius_cm, o.expected_cm, o.ring)
        return err.tracking_sq_cm2[0], err.formation_sq_cm2[0]


class LiveView:
    """Decoded shoal messages in, Foxglove channels out (no network of its own: a test can feed it)."""

    def __init__(self, context: foxglove.Context, settings: ViewSettings | None = None, task=None) -> None:
        from replay.foxglove import SCENE_TOPIC, SCHEMAS, TF_TOPIC, SceneEncoder

        self.context = context
        self.settings = settings or ViewSettings()
        self.task = task or TaskConfig()
        self.scenes = SceneEncoder(task=self.task)
        self.errors = StepErrors(self.task)
        self.scene_topics = (SCENE_TOPIC, TF_TOPIC)
        self.channels = {topic: self._channel(topic, SCHEMAS[topic]) for topic in self.scene_topics}
        self.channels[SWARM_ERRORS_TOPIC] = self._channel(SWARM_ERRORS_TOPIC, SWARM_ERRORS_SCHEMA)
        self.fish: set[int] = set()
        """The fish whose channels are advertised."""
        self.counts: Counter[str] = Counter()
        self._last_scene_s = -1e9
        self._pending_state: dict | None = None

    def _channel(self, topic: str, schema) -> foxglove.Channel:
        """A channel on this view's context: a JSON Schema dict gives JSON, an SDK schema its encoding (protobuf)."""
        import foxglove

        if isinstance(schema, dict):
            name, encoding, data = schema["title"], "json", json.dumps(schema).encode()
            schema = foxglove.Schema(name=name, encoding="jsonschema", data=data)
        else:
            encoding = schema.encoding
        return foxglove.Channel(topic, schema=schema, message_encoding=encoding, context=self.context)

    def _advertise(self, fish: int) -> None:
        """A fish's three channels, advertised when a valid message first names it."""
        if fish not in self.fish:
            self.fish.add(fish)
            for what, schema in _FISH_SCHEMAS.items():
                self.channels[fish_topic(fish, what)] = self._channel(fish_topic(fish, what), schema)

    def _watched(self, topic: str) -> bool:
        return self.channels[topic].has_sinks()

    def wants(self, kind: str, fish: int | None = None) -> bool:
        """Whether a message of `kind` ('state', 'obs', 'action') would change what a client gets: it may name a
        fish not advertised yet, or a subscribed channel needs it. Nothing else is decoded."""
        drawing = any(self._watched(t) for t in self.scene_topics)
        if kind == "state":
            errors = self._watched(SWARM_ERRORS_TOPIC) or any(self._watched(fish_topic(f, "errors")) for f in self.fish)
            return drawing or errors
        if fish not in self.fish:
            return True
        if kind == "obs":
            return drawing or self._watched(fish_topic(fish, "obs"))
        return self._watched(fish_topic(fish, "action"))

    def _log(self, topic: str, data: dict, stamp_s: float) -> None:
        self.channels[topic].log(json.dumps(data, separators=(",", ":")).encode(), log_time=int(stamp_s * 1e9))
        self.counts[topic] += 1

    def on_observation(self, msg: FishObservation) -> None:
        """A fish's observation: its named values on /fish/{id}/obs; its neighbours for the scene's links."""
        self._advertise(msg.fish)
        self.scenes.on_observation(msg.fish, msg.neighbours)
        topic = fish_topic(msg.fish, "obs")
        if self._watched(topic):
            named = dict(zip(OBS_FIELDS, msg.values, strict=True))
            data = {"fish": msg.fish, "step": msg.step, "stamp": msg.stamp, **named, "neighbours": msg.neighbours}
            self._log(topic, data, msg.stamp)

    def on_action(self, msg: FishAction) -> None:
        """A fish's action on /fish/{id}/action: its index, name and CPG parameters."""
        self._advertise(msg.fish)
        topic = fish_topic(msg.fish, "action")
        if self._watched(topic):
            data = {"fish": msg.fish, "step": msg.step, "stamp": msg.stamp, "action": msg.action,
                    "name": action_name(msg.action), "source": msg.source, **msg.cpg}  # fmt: skip
            self._log(topic, data, msg.stamp)

    def on_state(self, state: dict) -> None:
        """A swarm state (schema-checked, as a dict): each fish's and the swarm's errors; the scene when due."""
        for f in state["fish"]:
            self._advertise(int(f))
        topics = [fish_topic(int(f), "errors") for f in state["fish"]]
        if self._watched(SWARM_ERRORS_TOPIC) or any(self._watched(t) for t in topics):
            self._log_errors(state, topics)
        self._pending_state = state
        self.draw()

    def _log_errors(self, state: dict, topics: list[str]) -> None:
        errors = self.errors.of(state)
        if errors is None:
            return
        tracking_sq, formation_sq = errors
        stamp, step = state["stamp"], state["step"]
        for f, topic, t2, f2 in zip(state["fish"], topics, tracking_sq.tolist(), formation_sq.tolist(), strict=True):
            if self._watched(topic):
                data = {"fish": int(f), "step": step, "stamp": stamp, "tracking_cm": t2**0.5,
                        "formation_cm": (f2 / 2) ** 0.5}  # fmt: skip
                self._log(topic, data, stamp)
        if self._watched(SWARM_ERRORS_TOPIC):
            err_t, err_f = float(tracking_sq.mean()), float(formation_sq.mean() / 2)
            data = {"step": step, "stamp": stamp, "fish": len(state["fish"]), "err_t_cm2": err_t,
                    "err_f_cm2": err_f, "tracking_rms_cm": err_t**0.5, "formation_rms_cm": err_f**0.5,
                    "late": len(state["late"])}  # fmt: skip
            self._log(SWARM_ERRORS_TOPIC, data, stamp)

    def draw(self, now_s: float | None = None) -> bool:
        """Draw the newest state not drawn yet if a scene is due and someone watches; True if one was drawn."""
        state = self._pending_state
        if state is None or not any(self.channels[t].has_sinks() for t in self.scene_topics):
            return False
        now_s = time.monotonic() if now_s is None else now_s
        if now_s - self._last_scene_s < 1.0 / self.settings.scene_max_hz:
            return False
        self._last_scene_s, self._pending_state = now_s, None
        for topic, data in self.scenes.messages(state):
            self.channels[topic].log(data, log_time=int(state["stamp"] * 1e9))
            self.counts[topic] += 1
        return True


INBOX_MAX = 10_000
"""Samples the view holds unread before it drops the oldest: a view that falls behind loses the past, not memory."""


class ViewNode:
    """The Zenoh side of `shoal view`: callbacks queue raw samples; `drain` checks them and feeds the LiveView."""

    KINDS = {"obs": FishObservation, "action": FishAction}

    def __init__(self, view: LiveView, namespace: str) -> None:
        self.view = view
        self.keys = Keys(namespace)
        self.inbox: deque[tuple[str, bytes]] = deque(maxlen=INBOX_MAX)
        self.behind = 0
        """Samples dropped unread because the inbox was full (the view fell behind)."""
        self.rejects = RejectLog(log)
        self.unwatched = 0
        """Samples not decoded because no client needed them."""

    def on_sample(self, sample) -> None:
        """Zenoh callback: queue the key and payload, nothing else (the oldest goes if the inbox is full)."""
        if len(self.inbox) == INBOX_MAX:
            self.behind += 1
        self.inbox.append((str(sample.key_expr), sample.payload.to_bytes()))

    def handle(self, key: str, payload: bytes) -> None:
        """Decode and check one sample and hand it to the view; a bad one is counted and dropped."""
        kind = "state" if key == self.keys.state else key.rsplit("/", 1)[-1]
        expected = SwarmState if kind == "state" else self.KINDS.get(kind)
        if expected is None:
            self.rejects.reject(key, "key", "not a key the view subscribes to")
            return
        if not self.view.wants(kind, self.keys.fish_id(key)):
            self.unwatched += 1
            return
        try:
            data = parse(payload)
            if data.get("type") != expected.TYPE:
                raise MessageError("type", f"expected {expected.TYPE} on {key}, got {str(data.get('type'))[:40]!r}")
            msg = MESSAGE_TYPES[expected.TYPE].from_dict(data)
        except MessageError as e:
            self.rejects.reject(key, "malformed", str(e))
            return
        if isinstance(msg, SwarmState):
            self.view.on_state(data)
        elif self.keys.fish_id(key) != msg.fish:
            self.rejects.reject(key, "wrong fish", f"fish {msg.fish} on {key}")
        elif isinstance(msg, FishObservation) and msg.layout != OBS_LAYOUT_VERSION:
            self.rejects.reject(
                key, "layout", f"observation layout {msg.layout}, this view names layout {OBS_LAYOUT_VERSION}'s"
            )
        elif isinstance(msg, FishObservation):
            self.view.on_observation(msg)
        else:
            self.view.on_action(msg)

    def drain(self) -> int:
        """Handle every queued sample, then draw a scene if one is due; returns how many samples."""
        n = 0
        inbox = self.inbox
        while inbox:
            self.handle(*inbox.popleft())
            n += 1
        self.view.draw()  # a state skipped by the rate limit is drawn once it is due
        return n


def start_server(context: foxglove.Context, settings: ViewSettings):
    """The SDK's WebSocket server on settings.host:port, or a one-line ShoalError saying why not."""
    import foxglove

    try:
        return foxglove.start_server(name="shoal", host=settings.host, port=settings.port, context=context)
    except RuntimeError as e:
        reason = str(e).removeprefix("FoxgloveError: ")
        hint = "; choose another with --port" if "in use" in reason else ""
        raise ShoalError(f"cannot serve Foxglove on {settings.host}:{settings.port}: {reason}{hint}") from None


def run_view(session, settings: ViewSettings, namespace: str = "shoal", stop: threading.Event | None = None) -> dict:
    """Serve the swarm under `namespace` until `stop` is set; returns what was logged and refused."""
    import foxglove

    stop = stop or threading.Event()
    context = foxglove.Context()
    server = start_server(context, settings)
    port = server.port
    node = ViewNode(LiveView(context, settings), namespace)
    keys = node.keys
    subscribers = []
    try:
        for key in (keys.state, keys.obs("*"), keys.action("*")):
            subscribers.append(session.declare_subscriber(key, node.on_sample))
        print(f"serving {namespace} to Foxglove at ws://{settings.host}:{port}", flush=True)
        print("view ready", flush=True)
        while not stop.is_set():
            if not node.drain():
                stop.wait(POLL_S)
    finally:
        for s in subscribers:
            s.undeclare()
        server.stop()
    return {
        "logged": dict(node.view.counts),
        "refused": node.rejects.counts(),
        "unwatched": node.unwatched,
        "behind": node.behind,
        "port": port,
    }
