"""What `shoal view` costs a lockstep run: the hub's step median without a view, with an unwatched view, and watched.

    python benchmarks/bench_view.py              # 3 fish, 300 steps, 5 alternating rounds (about 3 min)
    python benchmarks/bench_view.py --rounds 1   # a smoke run

Every run is a real `shoal launch --fish 3 --steps 300` (router, hub, three agents on loopback),
in rounds of three alternating runs: no view; `--view` with no client; `--view` with a Foxglove
WebSocket client (plain `websockets`, this process) subscribed to every channel it advertises.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import socket
import sys
import threading
from datetime import date
from pathlib import Path

import numpy as np
import websockets

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shoal.launch import LaunchSettings, launch  # noqa: E402

CASES = ("without", "view_unwatched", "view_watched")


def quiet(_line: str) -> None:
    """Child logs are not shown during a benchmark."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Watcher(threading.Thread):
    """A Foxglove WebSocket client that subscribes to every advertised channel and counts what it receives."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port, self.received, self.channels = port, 0, 0
        self.done = threading.Event()

    def run(self) -> None:
        asyncio.run(self._watch())

    async def _watch(self) -> None:
        while not self.done.is_set():
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"])
                break
            except OSError:
                await asyncio.sleep(0.02)
        else:
            return
        async with ws:
            while not self.done.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(frame, bytes):
                    self.received += 1
                    continue
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = [{"id": self.channels + i + 1, "channelId": c["id"]} for i, c in enumerate(op["channels"])]
                    self.channels += len(subs)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def one_run(case: str, seed: int) -> dict:
    """One launch of the case; its step median, the view's CPU and what the client received."""
    port = free_port() if case != "without" else None
    watcher = Watcher(port) if case == "view_watched" else None
    if watcher:
        watcher.start()
    summary = launch(LaunchSettings(fish=3, steps=300, seed=seed, view_port=port), quiet)
    if watcher:
        watcher.done.set()
        watcher.join(5)
    return {
        "case": case,
        "seed": seed,
        "step_median_ms": summary["step_ms"]["median"],
        "step_p99_ms": summary["step_ms"]["p99"],
        "view_cpu_s": summary["cpu_s"].get("view"),
        "client_messages": watcher.received if watcher else None,
        "client_channels": watcher.channels if watcher else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_view.json"))
    args = parser.parse_args()
    runs = []
    for r in range(args.rounds):
        for case in CASES:  # alternating, so that the machine's drift falls on every case alike
            runs.append(one_run(case, seed=r))
            print(json.dumps(runs[-1]), flush=True)
    medians = {c: float(np.median([x["step_median_ms"] for x in runs if x["case"] == c])) for c in CASES}
    results = {
        "date": date.today().isoformat(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "command": "python benchmarks/bench_view.py" + (f" --rounds {args.rounds}" if args.rounds != 5 else ""),
        "step_median_ms": medians,
        "ratio_unwatched": medians["view_unwatched"] / medians["without"],
        "ratio_watched": medians["view_watched"] / medians["without"],
        "runs": runs,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps({k: v for k, v in results.items() if k != "runs"}, indent=2))


if __name__ == "__main__":
    main()
