"""What a refused payload is: the countable reasons, the size limit, and the one-line reason text.

A payload that fails is refused with a `MessageError` whose `reason` is a short, countable
word from REJECT_REASONS; docs/protocol.md says what each means. The checks themselves are the
message Structs' constraints (simhub.wire.messages), run by msgspec.
"""

from __future__ import annotations

from typing import Any

import msgspec

from simhub.errors import ShoalError

MAX_PAYLOAD_BYTES = 1 << 20
"""Payloads above this are refused before parsing (a huge array must not cost the receiver memory)."""
MAX_FISH = 1024
"""The most fish a swarm message may list."""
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


def check_size(payload: bytes | bytearray | memoryview | str) -> None:
    """MessageError('size') if `payload` is over MAX_PAYLOAD_BYTES."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError("size", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")


def refusal(error: Exception) -> str:
    """msgspec's reason as one short printable line: what was wrong, then where (`$.field[i]`)."""
    text = str(error).replace("Number out of range", "Number out of range (must be finite)")
    what, _, where = text.partition(" - at `")
    line = what[:120] + (f" - at `{where[:80]}" if where else "")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in line)


def parse(payload: bytes | bytearray | memoryview | str) -> dict:
    """The JSON object in `payload`; MessageError for oversize, non-UTF-8, non-JSON, NaN or non-objects."""
    check_size(payload)
    try:
        data: Any = msgspec.json.decode(payload)
    except msgspec.DecodeError as e:
        raise MessageError("json", f"not JSON: {refusal(e)}") from None
    if not isinstance(data, dict):
        raise MessageError("json", f"expected a JSON object, got {type(data).__name__}")
    return data
