"""Editing a recording for a test: copy an MCAP file with its messages passed through a function."""

import json
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer


def rewrite(src: Path, dst: Path, change, keep_metadata: bool = True) -> Path:
    """Copy a recording, passing each (schema name, message dict) through `change` (None drops the message)."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        writer = Writer(out)
        writer.start(profile="shoal")
        ids: dict = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, sid)
            if channel.message_encoding != "json":  # Foxglove's protobuf channels are copied as they are
                writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
                continue
            changed = change(schema.name if schema else None, json.loads(message.data))
            if changed is not None:
                writer.add_message(
                    ids[channel.id], message.log_time, json.dumps(changed).encode(), message.publish_time
                )
        if keep_metadata:
            for m in reader.iter_metadata():
                writer.add_metadata(m.name, m.metadata)
        writer.finish()
    return dst
