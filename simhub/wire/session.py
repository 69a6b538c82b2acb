"""Zenoh sessions for shoal's processes: the config every process uses, a bounded open, and the rejection log.

Processes are Zenoh clients of one router (`shoal router`), multicast scouting off unless
asked for. Nothing here is called from inside a subscriber callback: callbacks only hand
samples to the process's own loop.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import Counter
from pathlib import Path

from simhub.errors import ShoalError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where `shoal router` listens and every other process connects unless told otherwise."""
DEFAULT_TLS_ENDPOINT = "tls/" + DEFAULT_ENDPOINT.partition("/")[2]
"""The same over TLS: where `shoal keys --tls` has the router listen unless told otherwise."""
CONNECT_TIMEOUT_S = 5.0
"""How long a client waits for its router before giving up with an error."""
OBSERVATIONS_EXPRESS = False
"""Whether the observations the hub and the tracker publish, N in a row each step, are `express` (each written at
once): not, so that Zenoh writes a step's observations in as few batches as it can (docs/benchmarks.md: at 100
fish in real time the hub's tick median fell from 10-13 to 2-3 ms; lockstep step times within noise)."""

ONE_LINK_RUNTIME = "(rx: (worker_threads: 1))"
"""Zenoh's runtime for a process with one link, to its router (a fish process): one receiving thread, not
Zenoh's two. Inside 10-fish lockstep runs, agents with it beside agents without it used 0.94-0.96x the CPU
(docs/benchmarks.md). Zenoh reads it from the ZENOH_RUNTIME environment variable when the first session opens."""


def use_one_link_runtime() -> None:
    """Have this process's Zenoh runtime take ONE_LINK_RUNTIME, unless ZENOH_RUNTIME already says otherwise;
    before its first session opens."""
    os.environ.setdefault("ZENOH_RUNTIME", ONE_LINK_RUNTIME)


def zenoh_config(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: str | Path | None = None,
    multicast: bool = False,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
):
    """A zenoh.Config: `mode` client/peer/router, endpoints, optional json5 file, multicast scouting off."""
    import zenoh

    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ShoalError(f"Zenoh config file {str(path)!r} does not exist")
        try:
            conf = zenoh.Config.from_file(str(path))
        except zenoh.ZError as e:
            raise ShoalError(f"Zenoh config file {str(path)!r} is not a valid json5 config: {e}") from None
    else:
        conf = zenoh.Config()
    try:
        conf.insert_json5("mode", json.dumps(mode))
        if config_file is None or not multicast:
            conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
            conf.insert_json5("connect/timeout_ms", json.dumps(int(connect_timeout_s * 1000)))
            conf.insert_json5("connect/exit_on_failure", json.dumps(True))
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
            conf.insert_json5("listen/exit_on_failure", json.dumps(True))
    except zenoh.ZError as e:
        raise ShoalError(f"bad Zenoh endpoint in connect={connect!r} listen={listen!r}: {e}") from None
    return conf


def open_session(conf, what: str = "session"):
    """zenoh.open with a one-line ShoalError when the router cannot be reached or an endpoint is bad."""
    import zenoh

    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        text = str(e).split(" at /", 1)[0]
        try:
            endpoints = json.loads(conf.get_json("connect/endpoints")) or json.loads(conf.get_json("listen/endpoints"))
        except Exception:  # noqa: BLE001 - only for the message
            endpoints = []
        where = ", ".join(endpoints) or "the configured endpoints"
        hint = ""
        if "connect" in text.lower():
            tls = any(e.startswith("tls/") for e in endpoints)
            # A refused certificate looks like a timeout from here: the handshake is retried until it.
            hint = (
                " (is `shoal router` running there, and is this config's certificate one of its CA? `shoal keys --tls`)"
                if tls
                else " (is `shoal router` running there?)"
            )
        raise ShoalError(f"{what}: cannot open a Zenoh session on {where}: {text}{hint}") from None


def client_session(connect: str, what: str, config_file: str | Path | None = None):
    """A client session connected to the router at `connect`, or a one-line ShoalError after a bounded wait.

    `config_file` is a Zenoh json5 config merged underneath (e.g. a credential from `shoal keys`).
    """
    return open_session(zenoh_config("client", connect=[connect], config_file=config_file), what)


class RejectLog:
    """Counts refused messages by reason and logs the first of each (key, reason) once."""

    def __init__(self, logger: logging.Logger) -> None:
        self._logger = logger
        self._lock = threading.Lock()
        self._seen: set[tuple[str, str]] = set()
        self.by_reason: Counter[str] = Counter()

    def reject(self, key: str, reason: str, detail: str) -> None:
        """Count one refused message on `key` for `reason`; log it if this (key, reason) is new."""
        with self._lock:
            self.by_reason[reason] += 1
            first = (key, reason) not in self._seen
            self._seen.add((key, reason))
        if first:
            self._logger.warning("dropped a message on %s: %s (%s); further ones are counted", key, reason, detail)

    @property
    def total(self) -> int:
        """Messages refused so far."""
        return sum(self.by_reason.values())

    def counts(self) -> dict[str, int]:
        """Refused messages by reason."""
        with self._lock:
            return dict(self.by_reason)
