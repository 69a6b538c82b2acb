"""The embedded Zenoh router every shoal process connects to (eclipse-zenoh in router mode; no zenohd)."""

from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from pathlib import Path

from simhub.wire.session import DEFAULT_ENDPOINT, open_session, zenoh_config

log = logging.getLogger("shoal.router")


@contextmanager
def router_session(listen: list[str] | None = None, config_file: str | Path | None = None, multicast: bool = False):
    """The router's own Zenoh session, open while the block runs (a recorder may subscribe on it: no extra hop).

    With RUST_LOG set (e.g. `RUST_LOG=warn`) Zenoh's own log goes to stderr: why a TLS handshake
    or a credential was refused is only said there.
    """
    import zenoh

    zenoh.try_init_log_from_env()
    endpoints = listen or ([] if config_file else [DEFAULT_ENDPOINT])
    conf = zenoh_config("router", listen=endpoints, config_file=config_file, multicast=multicast)
    with open_session(conf, "shoal router") as session:
        log.info("router %s listening on %s", session.zid(), ", ".join(endpoints) or "the config's endpoints")
        yield session
    log.info("router stopped")


def run_router(
    listen: list[str] | None = None,
    config_file: str | Path | None = None,
    multicast: bool = False,
    stop: threading.Event | None = None,
) -> None:
    """Serve as the swarm's router until `stop` is set (the caller decides what sets it, e.g. SIGTERM)."""
    stop = stop or threading.Event()
    with router_session(listen, config_file, multicast):
        print("router ready", flush=True)
        stop.wait()
