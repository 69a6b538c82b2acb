"""`shoal replay play`: republish a recording into Zenoh with its original timing (or faster, or looped).

Samples go back on their keys; liveliness changes (recorded as shoal.Liveliness) and the
Foxglove scene and transform are not samples of the swarm and are not republished.
"""

from __future__ import annotations

import threading
import time

from replay.recording import read_recording
from simhub.errors import ShoalError, require_positive

NOT_REPLAYED = ("shoal.Liveliness", "foxglove.SceneUpdate", "foxglove.FrameTransform")


def play(
    session,
    path,
    rate: float = 1.0,
    fast: bool = False,
    loop: bool = False,
    keys: list[str] | None = None,
    start_s: float = 0.0,
    end_s: float | None = None,
    stop: threading.Event | None = None,
) -> dict:
    """Republish; returns {"published", "loops", "wall_s"}."""
    import zenoh

    require_positive("rate", rate)
    stop = stop or threading.Event()
    rec = read_recording(path)
    if not rec.entries:
        raise ShoalError(f"{path} holds no messages")
    t_first = rec.entries[0].log_time_ns
    try:
        selectors = [zenoh.KeyExpr(k) for k in keys or []]
    except zenoh.ZError as e:
        raise ShoalError(f"--keys must be Zenoh key expressions, got {keys!r}: {e}") from None
    chosen = []
    for e in rec.entries:
        offset = (e.log_time_ns - t_first) / 1e9
        if e.schema in NOT_REPLAYED or offset < start_s or (end_s is not None and offset > end_s):
            continue
        if selectors and not any(s.intersects(zenoh.KeyExpr(e.topic)) for s in selectors):
            continue
        chosen.append((offset, e))
    if not chosen:
        raise ShoalError(f"nothing in {path} matches keys {keys} between {start_s} s and {end_s} s")
    published, loops = 0, 0
    t0 = time.monotonic()
    publishers: dict[str, object] = {}
    while not stop.is_set():
        base = time.monotonic()
        first = chosen[0][0]
        for offset, e in chosen:
            if not fast:
                delay = base + (offset - first) / rate - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            pub = publishers.get(e.topic)
            if pub is None:
                pub = publishers[e.topic] = session.declare_publisher(
                    e.topic, congestion_control=zenoh.CongestionControl.BLOCK
                )
            pub.put(e.data)
            published += 1
        loops += 1
        if not loop:
            break
    return {"published": published, "loops": loops, "wall_s": time.monotonic() - t0}
