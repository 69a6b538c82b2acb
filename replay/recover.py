"""`shoal replay recover`: a new, whole MCAP file from every complete record of one whose recorder was killed.

Every metadata record before the damage is kept. The hub's summary (`shoal.hub`, which a recorder
writes when it finishes) is rebuilt when it is missing: from the last recorded hub status, with the
step and fish of the last recorded swarm state.
"""

from __future__ import annotations

import json
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from replay.recording import HUB_METADATA
from simhub.errors import ShoalError

MAGIC = b"\x89MCAP0\r\n"


def recover(broken: str | Path, fixed: str | Path) -> dict:
    """Copy schemas, channels, messages and metadata up to the first damaged record; returns what was kept."""
    broken, fixed = Path(broken), Path(fixed)
    if not broken.is_file():
        raise ShoalError(f"recording {str(broken)!r} does not exist")
    if broken.resolve() == fixed.resolve():
        raise ShoalError("recover writes a new file: give -o a different path")
    with open(broken, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise ShoalError(f"{broken} is not an MCAP file (it does not start with MCAP's magic bytes)")
        f.seek(0)
        size = broken.stat().st_size
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        messages: list[Message] = []
        metadata: list[Metadata] = []
        stopped_by = None
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Metadata):
                    metadata.append(record)
        except Exception as e:  # noqa: BLE001 - the damage can surface in the reader or the decompressor
            stopped_by = f"{type(e).__name__}: {str(e)[:80]}"
    with open(fixed, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="shoal", library="shoal recover")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        channel_ids = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata)
            for cid, c in channels.items()
        }
        for m in messages:
            if m.channel_id in channel_ids:
                writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        for md in metadata:
            writer.add_metadata(md.name, dict(md.metadata))
        rebuilt = None
        if not any(md.name == HUB_METADATA for md in metadata):
            rebuilt = _hub_summary(messages, channels, schemas)
            if rebuilt is not None:
                writer.add_metadata(HUB_METADATA, rebuilt)
        writer.finish()
    span = (messages[-1].log_time - messages[0].log_time) / 1e9 if len(messages) > 1 else 0.0
    return {
        "file": str(fixed),
        "messages": len(messages),
        "channels": len(channels),
        "span_s": span,
        "last_log_time_ns": messages[-1].log_time if messages else None,
        "input_bytes": size,
        "complete": stopped_by is None,
        "stopped_at": stopped_by,
        "metadata": [md.name for md in metadata],
        "hub_summary_rebuilt": rebuilt is not None,
    }


def _hub_summary(messages: list[Message], channels: dict[int, Channel], schemas: dict[int, Schema]) -> dict | None:
    """The `shoal.hub` metadata from the last hub status and swarm state, or None if neither was recorded."""
    kind = {cid: schemas[c.schema_id].name if c.schema_id in schemas else None for cid, c in channels.items()}
    last: dict[str, dict] = {}
    for m in reversed(messages):
        name = kind.get(m.channel_id)
        if name in ("shoal.HubStatus", "shoal.SwarmState") and name not in last:
            try:
                value = json.loads(m.data)
            except ValueError:
                continue
            if isinstance(value, dict):
                last[name] = value
            if len(last) == 2:
                break
    if not last:
        return None
    summary = dict(last.get("shoal.HubStatus", {}))
    state = last.get("shoal.SwarmState")
    if state is not None:
        summary.update({k: state[k] for k in ("step", "fish", "seed", "mode") if k in state})
    summary["rebuilt"] = "by shoal replay recover from the last recorded hub status and swarm state"
    return {k: json.dumps(v) for k, v in summary.items()}


def format_recovered(kept: dict) -> str:
    """One line: what `recover` kept and where."""
    state = "it was complete" if kept["complete"] else f"stopped at the damage ({kept['stopped_at']})"
    meta = ", ".join(kept["metadata"]) or "none"
    rebuilt = "; the hub summary rebuilt from the last states" if kept["hub_summary_rebuilt"] else ""
    return (
        f"kept {kept['messages']} messages on {kept['channels']} channels, {kept['span_s']:.2f} s of recording, "
        f"metadata {meta}{rebuilt}, in {kept['file']}; {state}"
    )
