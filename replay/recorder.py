"""`shoal record`: every sample under the namespace to MCAP, one channel per key, with its message type's JSON Schema.

log_time is when a sample reached the router (its Zenoh timestamp, ns since the Unix epoch; the
recorder's clock on arrival for a sample without one and for liveliness changes); publish_time is the same (the
message's own `stamp` is in its JSON). The file is written by the Foxglove SDK's MCAP writer (Rust: 3.2-3.9 us CPU a
message where mcap's pure-Python Writer took 7.4-9.2, `benchmarks/bench_recorder.py`'s writing side). Chunks are
zstd-compressed and closed at least every `flush_s` seconds, so a recorder killed mid-run loses at most about that
much (`shoal replay recover` keeps the rest). Beside the raw channels, swarm states are also drawn, at most `scene_hz`
per second of log time (SCENE_HZ, what a display shows; 0: every state), as a
`foxglove.SceneUpdate` on `/foxglove/scene` with the `world` -> `pool` `foxglove.FrameTransform`
on `/tf` (replay.foxglove): those two channels carry the Foxglove SDK's protobuf schemas and
encoding, the shoal channels JSON and their JSON Schemas (a message of no known type goes, as it came, on a
channel of its key with the schema `{}`, shoal.Unchecked); the camera's images (`NAMESPACE/camera/image`,
simhub.render) are `foxglove.CompressedImage` (JPEG) as they came, under the SDK's schema. Run metadata goes
in MCAP metadata records:
`shoal.run` at the start (what the recorder was told), `shoal.hub` at the end (the hub's
last status: seed, mode, dynamics, members).

Samples wait in each subscriber's Zenoh FIFO channel until this process's main loop takes and writes them;
the one Python callback, for liveliness tokens, only appends to a deque.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections import deque
from pathlib import Path

import foxglove
import zenoh
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import CompressedImage

from replay.foxglove import SCHEMAS, SceneEncoder
from replay.recording import HUB_METADATA
from simhub.errors import ShoalError
from simhub.render import image_key
from simhub.wire.keys import Keys
from simhub.wire.messages import MESSAGE_TYPES, LivelinessChange

log = logging.getLogger("shoal.record")

PROFILE = "shoal"
"""The MCAP profile: the shoal protocol's JSON messages and schemas (docs/protocol.md), beside Foxglove's scene."""
RUN_METADATA = "shoal.run"
FLUSH_S = 1.0
SCENE_HZ = 30.0
"""States drawn as a Foxglove scene per second of log time at most: drawing is most of the recorder's work, and a
lockstep run's hundreds of states a second are more than any display shows (every state is recorded raw)."""
CHUNK_BYTES = 4 << 20
FIFO_SAMPLES = 1 << 15
"""Samples a subscriber's channel holds for the writing thread; when it is full, Zenoh waits (nothing is dropped)."""
TAKE_BATCH = 4096
"""Samples taken from one subscriber before the others' turn."""
IDLE_S = 0.002
"""The writing thread's sleep when every channel is empty."""
QUIET_S = 0.2
"""On stop, the recorder keeps writing until no sample has arrived for this long."""
SHUTDOWN_S = 2.0
"""From stop (SIGTERM) to exit at most this long: the file is finished first, then the session may take what is left."""
FINISH_RESERVE_S = 0.6
"""Of SHUTDOWN_S, kept for finishing the file and undeclaring (the quiet wait ends earlier if it must)."""
IMAGE_SCHEMA = CompressedImage.get_schema()
UNCHECKED_SCHEMA = foxglove.Schema(name="shoal.Unchecked", encoding="jsonschema", data=b"{}")
"""The schema of a channel for messages of no known type (malformed, foreign): `{}`, recorded as they came."""
MALLOC_ARENAS = 2
"""glibc malloc arenas the recorder keeps (M_ARENA_MAX): payloads allocated on Zenoh's threads and freed on the
writing thread otherwise spread over one arena per thread, and a 10-fish soak's RSS grew by half as much again."""
_M_ARENA_MAX = -8
_TYPE_PREFIX = b'{"type":"'
_NEIGHBOURS = re.compile(rb'"fish":(\d+).*"neighbours":\[(\d+),(\d+)\]')


def check_flush_s(flush_s: float) -> float:
    """The chunk interval if it is a positive number of seconds, else a one-line ShoalError."""
    if not flush_s > 0:
        raise ShoalError(f"--flush-s must be > 0 s, got {flush_s!r}")
    return flush_s


def check_scene_hz(scene_hz: float) -> float:
    """scene_hz, or a one-line error: a number of states drawn per second, >= 0 (0: every state)."""
    if not scene_hz >= 0 or scene_hz == float("inf"):
        raise ShoalError(f"--scene-hz must be a number >= 0 (0: draw every state), got {scene_hz!r}")
    return scene_hz


def message_type(payload: bytes) -> str | None:
    """The "type" of a JSON message, read without parsing when it comes first (as shoal writes it)."""
    if payload.startswith(_TYPE_PREFIX):
        end = payload.find(b'"', len(_TYPE_PREFIX))
        if end > 0:
            return payload[len(_TYPE_PREFIX) : end].decode("ascii", "replace")
    try:
        data = json.loads(payload)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    kind = data.get("type") if isinstance(data, dict) else None
    return kind if isinstance(kind, str) else None


def message_schema(kind: str | None) -> foxglove.Schema:
    """The JSON Schema a channel of messages of type `kind` carries; UNCHECKED_SCHEMA for no known type."""
    if kind not in MESSAGE_TYPES:
        return UNCHECKED_SCHEMA
    data = json.dumps(MESSAGE_TYPES[kind].json_schema()).encode()
    return foxglove.Schema(name=kind, encoding="jsonschema", data=data)


def open_writer(path: Path, context: foxglove.Context):
    """The Foxglove SDK's MCAP writer at `path` for `context`'s channels: the shoal profile, zstd chunks of CHUNK_BYTES,
    no compression threads beside the swarm's."""
    options = MCAPWriteOptions(profile=PROFILE, chunk_size=CHUNK_BYTES, compression=MCAPCompression.Zstd,
                               compression_threads=0)  # fmt: skip
    return foxglove.open_mcap(path, context=context, writer_options=options)


class Recorder:
    """Writes samples handed over by Zenoh callbacks to one MCAP file."""

    def __init__(
        self,
        path: str | Path,
        meta: dict[str, str] | None = None,
        flush_s: float = FLUSH_S,
        image_topic: str = "",
        scene_hz: float = SCENE_HZ,
    ) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ShoalError(f"record output {str(self.path)!r} is a folder: give a file name, e.g. run.mcap")
        if self.path.exists():
            raise ShoalError(f"record output {str(self.path)!r} exists: choose another name or delete it first")
        self.flush_s = check_flush_s(flush_s)
        self._scene_period_ns = int(1e9 / check_scene_hz(scene_hz)) if scene_hz else 0
        self._last_scene_ns: int | None = None
        self.image_topic = image_topic
        """The key of the camera's images (protobuf, not JSON); '' for none."""
        self.meta = {k: str(v) for k, v in (meta or {}).items()}
        self.pending: deque[tuple[str, bytes, int]] = deque()
        self.counts: dict[str, int] = {}
        """Messages written per topic, the drawn Foxglove topics included: they add up to `written + drawn`."""
        self.written = 0
        """Messages received and written."""
        self.drawn = 0
        """Messages drawn from them for Foxglove (scene, transforms) and written."""
        self._channels: dict[tuple[str, str | None], foxglove.Channel] = {}
        self._scenes = SceneEncoder()
        self._observations: dict[str, bytes] = {}
        """The latest observation on each key since the last scene: its neighbours are read when one is drawn."""
        self._typed: dict[str, tuple[bytes, foxglove.Channel, str | None]] = {}
        """Per key, the last message's type prefix, its channel and type: the same prefix needs no lookup."""
        self._last_status: bytes | None = None
        self._context = foxglove.Context()
        """This file's own: its channels reach no other sink (a server, another recorder in the process)."""
        self._writer = open_writer(self.path, self._context)
        self._writer.write_metadata(RUN_METADATA, {"started": f"{time.time():.6f}", **self.meta})
        self._last_flush = time.monotonic()

    # samples: pulled from the subscribers' own FIFO channels by the writing thread, no Python callback in between
    def take(self, subscriber, limit: int = TAKE_BATCH) -> int:
        """Write up to `limit` samples that `subscriber` (declared with a FifoChannel) holds; how many it held."""
        n = 0
        while n < limit:
            sample = subscriber.try_recv()
            if sample is None:
                break
            stamp = sample.timestamp
            self.write(str(sample.key_expr), sample.payload.to_bytes(), _ntp64_ns(stamp) if stamp else time.time_ns())
            n += 1
        return n

    # handed over by callbacks: no zenoh, no I/O
    def on_liveliness(self, sample) -> None:
        """Zenoh callback for tokens: queue a shoal.Liveliness message on the token's key."""
        key = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        now = time.time()
        self.pending.append((key, LivelinessChange(now, key, alive).encode(), int(now * 1e9)))

    # the writing side
    def _channel(self, topic: str, kind: str | None) -> foxglove.Channel:
        """The JSON channel of `topic` for messages of type `kind`; one of no known type gets UNCHECKED_SCHEMA."""
        key = (topic, kind if kind in MESSAGE_TYPES else None)
        channel = self._channels.get(key)
        if channel is None:
            channel = foxglove.Channel(topic, message_encoding="json", schema=message_schema(key[1]),
                                       context=self._context)  # fmt: skip
            self._channels[key] = channel
        return channel

    def _foxglove_channel(self, topic: str, schema=None) -> foxglove.Channel:
        """The channel of a Foxglove topic, with the SDK's schema and encoding (protobuf)."""
        schema = schema or SCHEMAS[topic]
        key = (topic, schema.name)
        channel = self._channels.get(key)
        if channel is None:
            channel = foxglove.Channel(topic, message_encoding=schema.encoding, schema=schema, context=self._context)
            self._channels[key] = channel
        return channel

    def write(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        """Write one sample; a swarm state also gets its Foxglove scene."""
        if topic == self.image_topic:
            self._foxglove_channel(topic, IMAGE_SCHEMA).log(payload, log_time=log_time_ns)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self.written += 1
            return
        typed = self._typed.get(topic)
        if typed is not None and payload.startswith(typed[0]):
            channel, kind = typed[1], typed[2]
        else:
            kind = message_type(payload)
            channel = self._channel(topic, kind)
            if kind is not None and payload.startswith(prefix := b'{"type":"%s"' % kind.encode()):
                self._typed[topic] = (prefix, channel, kind)
        channel.log(payload, log_time=log_time_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.written += 1
        if kind == "shoal.FishObservation":
            self._observations[topic] = payload
        elif kind == "shoal.HubStatus":
            self._last_status = payload
        elif kind == "shoal.SwarmState":
            last = self._last_scene_ns
            if last is None or log_time_ns - last >= self._scene_period_ns or log_time_ns < last:
                self._write_scene(payload, log_time_ns)

    def _write_scene(self, payload: bytes, log_time_ns: int) -> None:
        for observation in self._observations.values():
            found = _NEIGHBOURS.search(observation)
            if found is not None:
                self._scenes.on_observation(int(found.group(1)), [int(found.group(2)), int(found.group(3))])
        self._observations.clear()
        try:
            drawn = self._scenes.messages(json.loads(payload))
        except Exception:  # noqa: BLE001 - the state is not schema-checked here: any malformed one is recorded raw
            return  # and just gets no drawing
        self._last_scene_ns = log_time_ns
        for topic, data in drawn:
            self._foxglove_channel(topic).log(data, log_time=log_time_ns)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self.drawn += 1

    def drain(self, subscribers=()) -> int:
        """Write the queued liveliness changes and what `subscribers` hold; flush a chunk if the last flush is flush_s
        old. Returns how many messages were written."""
        n = 0
        pending = self.pending
        while pending:
            self.write(*pending.popleft())
            n += 1
        for subscriber in subscribers:
            n += self.take(subscriber)
        if time.monotonic() - self._last_flush >= self.flush_s:
            self._writer.flush()
            self._last_flush = time.monotonic()
        return n

    def finish(self, subscribers=()) -> dict:
        """Write what is left (one pass: a swarm that goes on publishing cannot keep the file open), the hub metadata
        and the summary; close the file. Returns the counts."""
        self.drain(subscribers)
        if self._last_status is not None:
            try:
                status = json.loads(self._last_status)
                self._writer.write_metadata(HUB_METADATA, {k: json.dumps(v) for k, v in status.items()})
            except ValueError:
                pass
        self._writer.close()
        return {
            "messages": self.written + self.drawn,
            "received": self.written,
            "drawn": self.drawn,
            "channels": len(self._channels),
            "by_key": dict(self.counts),
        }


def _ntp64_ns(stamp) -> int:
    """A Zenoh timestamp (an HLC's NTP64 time since the Unix epoch) in ns."""
    return stamp.get_time_as_ntp64().as_nanos()


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """Cap glibc's malloc arenas for this process (before its threads start); False where there is no glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(_M_ARENA_MAX, arenas))
    except (OSError, AttributeError):
        return False


def run_recorder(
    session,
    path: str | Path,
    namespace: str = "shoal",
    keys: list[str] | None = None,
    meta: dict[str, str] | None = None,
    stop: threading.Event | None = None,
    flush_s: float = FLUSH_S,
    scene_hz: float = SCENE_HZ,
    ready_line: str = "recorder ready",
) -> dict:
    """Record until `stop` is set, closing a chunk every `flush_s` s, drawing `scene_hz` scenes a second; counts.

    `session` may be any shoal process's, the router's own included (`shoal router --record`): there the samples
    reach the recorder's channel without another hop, and the router's threads never wait for Python."""
    stop = stop or threading.Event()
    ns = Keys(namespace)
    run = {"namespace": namespace, "keys": json.dumps(keys or [ns.everything]), **(meta or {})}
    recorder = Recorder(path, run, flush_s, image_topic=image_key(namespace), scene_hz=scene_hz)
    samples = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(FIFO_SAMPLES)) for k in keys or [ns.everything]]
    tokens = session.liveliness().declare_subscriber(ns.everything, recorder.on_liveliness, history=True)
    subscribers = [*samples, tokens]
    log.info("recording %s to %s", ", ".join(keys or [ns.everything]), path)
    print(ready_line, flush=True)
    try:
        while not stop.is_set():
            if not recorder.drain(samples):
                stop.wait(IDLE_S)
        stopped = time.monotonic()
        quiet_since = stopped  # stopping: keep what is still on its way until the wire is quiet, or time is up
        while time.monotonic() - quiet_since < QUIET_S and time.monotonic() < stopped + SHUTDOWN_S - FINISH_RESERVE_S:
            if recorder.drain(samples):
                quiet_since = time.monotonic()
            else:
                time.sleep(IDLE_S)
    finally:
        summary = recorder.finish(samples)  # the file is whole before anything of Zenoh's can hang
        undeclared = threading.Thread(target=lambda: [s.undeclare() for s in subscribers], daemon=True)
        undeclared.start()
        undeclared.join(timeout=0.3)
    log.info(
        "recorded %d messages (%d received, %d drawn for Foxglove) on %d channels to %s",
        summary["messages"], summary["received"], summary["drawn"], summary["channels"], path,
    )  # fmt: skip
    return summary
