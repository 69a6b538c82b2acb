"""A test-side relay between two Zenoh routers that delays and drops messages: the wire's faults, on demand.

    hub ── router A ══ relay (delay, loss) ══ router B ── agents

Observations, swarm states and hub status go A -> B; actions go B -> A; the agents'
liveliness tokens on B are mirrored as tokens on A (not delayed: the network layer's own
keep-alive would notice a dead link, not a slow one). Each message is dropped with
probability `loss` and otherwise delivered `delay_s` later, from the relay's own loop.
Run it as `python tests/wire_relay.py A B DELAY_S LOSS SEED`.
"""

from __future__ import annotations

import heapq
import queue
import random
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from simhub.wire.session import client_session  # noqa: E402

DOWNSTREAM = ("shoal/fish/*/obs", "shoal/swarm/**", "shoal/hub/**")
UPSTREAM = ("shoal/fish/*/action",)


def relay(a: str, b: str, delay_s: float, loss: float, seed: int, stop: threading.Event) -> dict:
    """Relay until `stop`; returns counts of relayed and dropped messages."""
    import zenoh

    rng = random.Random(seed)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    counts = {"relayed": 0, "dropped": 0}
    with client_session(a, "relay A") as sa, client_session(b, "relay B") as sb:
        remote = zenoh.Locality.REMOTE
        drop = zenoh.CongestionControl.DROP  # a relay must never block: it is the lossy wire
        for key in DOWNSTREAM:
            sa.declare_subscriber(key, lambda s: inbox.put(("b", str(s.key_expr), s.payload.to_bytes())),
                                  allowed_origin=remote)  # fmt: skip
        for key in UPSTREAM:
            sb.declare_subscriber(key, lambda s: inbox.put(("a", str(s.key_expr), s.payload.to_bytes())),
                                  allowed_origin=remote)  # fmt: skip
        sb.liveliness().declare_subscriber(
            "shoal/fish/*/alive", lambda s: inbox.put(("token", str(s.key_expr), s.kind == zenoh.SampleKind.PUT)),
            history=True,
        )  # fmt: skip
        tokens: dict[str, object] = {}
        pending: list[tuple[float, int, str, str, bytes]] = []
        order = 0
        print("relay ready", flush=True)
        last_report = time.monotonic()
        while not stop.is_set():
            if time.monotonic() - last_report > 0.5:
                print(f"relay counts: {counts}", flush=True)  # the caller may SIGKILL it: the last line is the tally
                last_report = time.monotonic()
            try:
                side, key, payload = inbox.get(timeout=0.001)
                if side == "token":
                    if payload and key not in tokens:
                        tokens[key] = sa.liveliness().declare_token(key)
                    elif not payload and key in tokens:
                        tokens.pop(key).undeclare()
                elif rng.random() < loss:
                    counts["dropped"] += 1
                else:
                    order += 1
                    heapq.heappush(pending, (time.monotonic() + delay_s, order, side, key, payload))
            except queue.Empty:
                pass
            now = time.monotonic()
            while pending and pending[0][0] <= now:
                _, _, side, key, payload = heapq.heappop(pending)
                (sb if side == "b" else sa).put(key, payload, congestion_control=drop)
                counts["relayed"] += 1
        for t in tokens.values():
            t.undeclare()
    return counts


if __name__ == "__main__":
    import faulthandler

    faulthandler.register(signal.SIGUSR1)
    from shoal.process import install_stop_signals

    stop = threading.Event()
    install_stop_signals(stop)
    result = relay(sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), stop)
    print(f"relay stopped: {result}", flush=True)
