"""`shoal replay recover`: a new, whole MCAP file from every complete record of one whose recorder was killed."""

from __future__ import annotations

from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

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
    }


def format_recovered(kept: dict) -> str:
    """One line: what `recover` kept and where."""
    state = "it was complete" if kept["complete"] else f"stopped at the damage ({kept['stopped_at']})"
    return (
        f"kept {kept['messages']} messages on {kept['channels']} channels, {kept['span_s']:.2f} s of recording, "
        f"in {kept['file']}; {state}"
    )
