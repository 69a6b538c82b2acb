"""Checking a payload before it becomes a message: size, JSON, and a compiled checker for each JSON Schema.

A payload that fails is refused with a `MessageError` whose `reason` is a short, countable
word from REJECT_REASONS; docs/protocol.md says what each means.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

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


def number(description: str, **bounds: float) -> dict:
    """A JSON Schema number with a description and bounds."""
    return {"type": "number", "description": description, **bounds}


def integer(description: str, **bounds: int) -> dict:
    """A JSON Schema integer with a description and bounds."""
    return {"type": "integer", "description": description, **bounds}


def array(items: dict, description: str, n_min: int, n_max: int) -> dict:
    """A JSON Schema array of `items` with n_min..n_max entries."""
    return {"type": "array", "items": items, "minItems": n_min, "maxItems": n_max, "description": description}


def _refuse_constant(name: str) -> float:
    raise MessageError("json", f"non-finite number {name} is not allowed")


def parse(payload: bytes | bytearray | memoryview | str) -> dict:
    """The JSON object in `payload`; MessageError for oversize, non-UTF-8, non-JSON, NaN or non-objects."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError("size", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        text = payload if isinstance(payload, str) else bytes(payload).decode("utf-8")
        data = json.loads(text, parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise MessageError("json", f"not JSON: {str(e)[:80]}") from None
    if not isinstance(data, dict):
        raise MessageError("json", f"expected a JSON object, got {type(data).__name__}")
    return data


_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "integer": (int,),
    "number": (int, float),
}

Checker = Callable[[Any, str], None]


def _fail(path: str, what: str) -> None:
    raise MessageError("schema", f"{path}: {what}")


def compile_schema(schema: dict) -> Checker:
    """A function checking a value against `schema` (the subset of JSON Schema these messages use).

    Compiled once per message type, so decoding walks no schema dicts.
    """
    checks: list[Checker] = []
    if "const" in schema:
        const = schema["const"]

        def check_const(v: Any, path: str) -> None:
            if type(v) is not type(const) or v != const:
                _fail(path, f"must be {const!r}, got {str(v)[:40]!r}")

        checks.append(check_const)
    if "enum" in schema:
        options = schema["enum"]

        def check_enum(v: Any, path: str) -> None:
            if not isinstance(v, str | int | float | type(None)) or v not in options:
                _fail(path, f"must be one of {options}, got {str(v)[:40]!r}")

        checks.append(check_enum)
    if "type" in schema:
        kinds = [schema["type"]] if isinstance(schema["type"], str) else list(schema["type"])
        allowed = tuple(t for k in kinds for t in _JSON_TYPES[k])
        refuse_float = "integer" in kinds and "number" not in kinds

        def check_type(v: Any, path: str) -> None:
            if not isinstance(v, allowed) or (type(v) is bool and "boolean" not in kinds):
                _fail(path, f"must be {' or '.join(kinds)}, got {type(v).__name__}")
            if refuse_float and type(v) is float:
                _fail(path, f"must be integer, got {v!r}")

        checks.append(check_type)
    low, high = schema.get("minimum", -math.inf), schema.get("maximum", math.inf)
    above = schema.get("exclusiveMinimum", -math.inf)
    if {"minimum", "maximum", "exclusiveMinimum"} & schema.keys() or schema.get("type") == "number":

        def check_bounds(v: Any, path: str) -> None:
            if isinstance(v, int | float) and type(v) is not bool:
                if not math.isfinite(v):
                    _fail(path, f"must be finite, got {v!r}")
                if not low <= v <= high:
                    _fail(path, f"must be in [{low}, {high}], got {v!r}")
                if not v > above:
                    _fail(path, f"must be > {above}, got {v!r}")

        checks.append(check_bounds)
    if "maxLength" in schema:
        longest = schema["maxLength"]

        def check_length(v: Any, path: str) -> None:
            if isinstance(v, str) and len(v) > longest:
                _fail(path, f"must be at most {longest} characters")

        checks.append(check_length)
    if "items" in schema or "minItems" in schema or "maxItems" in schema:
        n_min, n_max = schema.get("minItems", 0), schema.get("maxItems", MAX_FISH)
        items = schema.get("items", {})
        item = compile_schema(items) if items else None
        # Arrays of bounded numbers (the poses and observations) take a fast path; a failure is re-checked slowly.
        simple = set(items) <= {"type", "minimum", "maximum", "description"}
        fast = simple and items.get("type") in ("number", "integer")
        lo, hi = items.get("minimum", -math.inf), items.get("maximum", math.inf)
        numeric = (int,) if items.get("type") == "integer" else (int, float)

        def check_items(v: Any, path: str) -> None:
            if isinstance(v, list):
                if not n_min <= len(v) <= n_max:
                    _fail(path, f"must have {n_min}..{n_max} items, got {len(v)}")
                if item is None:
                    return
                if fast and all(type(x) in numeric and lo <= x <= hi for x in v):
                    return
                for i, x in enumerate(v):
                    item(x, f"{path}[{i}]")

        checks.append(check_items)
    if "properties" in schema or "additionalProperties" in schema:
        properties = {name: compile_schema(sub) for name, sub in schema.get("properties", {}).items()}
        required = tuple(schema.get("required", ()))
        extra = schema.get("additionalProperties", True)
        extra_check = compile_schema(extra) if isinstance(extra, dict) else None

        def check_object(v: Any, path: str) -> None:
            if not isinstance(v, dict):
                return
            for name in required:
                if name not in v:
                    _fail(path, f"missing field {name!r}")
            for name, x in v.items():
                sub = properties.get(name)
                if sub is not None:
                    sub(x, f"{path}.{name}")
                elif extra is False:
                    _fail(path, f"unexpected field {str(name)[:40]!r}")
                elif extra_check is not None:
                    extra_check(x, f"{path}.{name}")

        checks.append(check_object)

    def check_all(v: Any, path: str = "$") -> None:
        for c in checks:
            c(v, path)

    return check_all
