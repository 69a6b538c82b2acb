"""Reading a recording: every message with its topic, schema name and times; the metadata; the run's states.

A file that is not MCAP, or that does not end with MCAP's closing magic (a recorder killed
before it finished), is refused with one line that points to `shoal replay recover`.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from simhub.errors import ShoalError

MAGIC = b"\x89MCAP0\r\n"
HUB_METADATA = "shoal.hub"
"""The metadata record with the hub's last status, written when a recorder finishes."""


@dataclass(frozen=True)
class Entry:
    """One recorded message."""

    topic: str
    schema: str | None
    """The channel's schema name (a shoal message type, foxglove.SceneUpdate), or None if it had none."""
    log_time_ns: int
    publish_time_ns: int
    data: bytes

    def json(self) -> dict | None:
        """The message as a dict, or None if it is not a JSON object."""
        try:
            value = json.loads(self.data)
        except (ValueError, UnicodeDecodeError, RecursionError):
            return None
        return value if isinstance(value, dict) else None


@dataclass
class Recording:
    """A whole recording in memory, in file order (which is receive order)."""

    path: Path
    entries: list[Entry] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def of_type(self, schema: str) -> list[dict]:
        """Every message of one schema, decoded, in order; undecodable ones skipped."""
        out = []
        for e in self.entries:
            if e.schema == schema:
                value = e.json()
                if value is not None:
                    out.append(value)
        return out

    def channel_counts(self) -> Counter:
        """Messages per (topic, schema)."""
        return Counter((e.topic, e.schema) for e in self.entries)

    def run_info(self) -> dict:
        """What the run was: seed, mode, dynamics, policy, from metadata and the hub's messages."""
        info: dict = {}
        for status in self.of_type("shoal.HubStatus")[-1:]:
            info.update({k: status.get(k) for k in ("seed", "mode", "dynamics", "hz", "shoal_version")})
        hub = self.metadata.get(HUB_METADATA, {})
        for k in ("seed", "mode", "dynamics", "hz", "shoal_version"):
            if info.get(k) is None and k in hub:
                info[k] = json.loads(hub[k])
        run = self.metadata.get("shoal.run", {})
        for k, v in run.items():
            info.setdefault(k, v)
        return info


def _refuse(path: Path, why: str) -> ShoalError:
    return ShoalError(
        f"{path} is {why}: if a recorder was killed while writing it, "
        f"`shoal replay recover {path} -o FIXED.mcap` keeps its complete chunks"
    )


def read_recording(path: str | Path, allow_truncated: bool = False) -> Recording:
    """Every message and metadata record of an MCAP file; ShoalError if it is not a whole MCAP file."""
    path = Path(path)
    if not path.is_file():
        raise ShoalError(f"recording {str(path)!r} does not exist")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise ShoalError(f"{path} is not an MCAP file (it does not start with MCAP's magic bytes)")
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - len(MAGIC)))
        complete = f.read() == MAGIC
        if not complete and not allow_truncated:
            raise _refuse(path, "truncated (no MCAP footer)")
        f.seek(0)
        recording = Recording(path)
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str | None]] = {}
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id))
                elif isinstance(record, Message):
                    topic, schema = channels.get(record.channel_id, ("?", None))
                    recording.entries.append(
                        Entry(topic, schema, record.log_time, record.publish_time, bytes(record.data))
                    )
                elif isinstance(record, Metadata):
                    recording.metadata[record.name] = dict(record.metadata)
        except Exception as e:  # noqa: BLE001 - a damaged file can fail in the reader or the decompressor
            if not allow_truncated:
                raise _refuse(path, f"damaged ({type(e).__name__}: {str(e)[:80]})") from None
    return recording


def readable_versions() -> set[int]:
    """The protocol versions whose recordings this shoal reads (their messages have today's fields)."""
    from simhub.wire.messages import READABLE_VERSIONS

    return set(READABLE_VERSIONS)


def check_versions(path, messages: list[dict], what: str) -> None:
    """A one-line ShoalError if any of `messages` is of a protocol version this shoal cannot read."""
    unknown = {m.get("version") for m in messages} - readable_versions()
    if unknown:
        raise ShoalError(
            f"{path} holds {what} of protocol version {sorted(unknown, key=str)}, this shoal reads version(s) "
            f"{sorted(readable_versions())}: use the shoal release that recorded it"
        )


def segments(states: list[dict]) -> list[list[dict]]:
    """Consecutive swarm states with the same fish and formation, in order."""
    out: list[list[dict]] = []
    for state in states:
        key = (state["fish"], state["formation"])
        if out and (out[-1][-1]["fish"], out[-1][-1]["formation"]) == key:
            out[-1].append(state)
        else:
            out.append([state])
    return out


def segment_episode(segment: list[dict], seed: int = 0, task=None):
    """A segment of swarm states as an evaluated episode (simhub.episode.EpisodeResult)."""
    import numpy as np

    from simhub.episode import evaluate_poses
    from simhub.formation import Formation

    f = segment[0]["formation"]
    formation = Formation(f["radius_cm"], tuple(f["slots_rad"]), tuple(f["centre_cm"]), f["name"])
    xy = np.array([s["xy_cm"] for s in segment], dtype=float)
    heading = np.array([s["heading_rad"] for s in segment], dtype=float)
    actions = np.array([s["action"] for s in segment[:-1]], dtype=np.int64).reshape(len(segment) - 1, -1)
    return evaluate_poses(formation, xy, heading, actions, seed, task)
