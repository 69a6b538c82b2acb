"""What `shoal view` costs a lockstep run: the hub's step median without a view, with an unwatched view, and watched.

    python benchmarks/bench_view.py              # 3 fish, 300 steps, 7 alternating rounds (about 4 min)
    python benchmarks/bench_view.py --rounds 1   # a smoke run

Every run is a real `shoal launch --fish 3 --steps 300` (router, hub, three agents on loopback),
in rounds of three alternating runs: no view; `--view` with no client; `--view` with a Foxglove
WebSocket client subscribed to every channel it advertises. The client (plain `websockets`) is
a process of its own at nice 19: Foxglove normally runs on the operator's machine, and here it
shares the run's two cores; its CPU time is reported beside the view's.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import resource
import socket
import subprocess
import sys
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


async def watch(port: int, seconds: float) -> tuple[int, int]:
    """Subscribe to every channel the server advertises until it closes (or `seconds`); (messages, channels)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            if loop.time() > end:
                return 0, 0
            await asyncio.sleep(0.02)
    received = channels = 0
    async with ws:
        while loop.time() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.2)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, bytes):
                received += 1
                continue
            op = json.loads(frame)
            if op["op"] == "advertise":
                subs = [{"id": channels + i + 1, "channelId": c["id"]} for i, c in enumerate(op["channels"])]
                channels += len(subs)
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    return received, channels


def one_run(case: str, seed: int) -> dict:
    """One launch of the case; its step median, the view's CPU and what the client received."""
    port = free_port() if case != "without" else None
    client = None
    if case == "view_watched":
        client = subprocess.Popen([sys.executable, __file__, "--watch", str(port)], stdout=subprocess.PIPE, text=True,
                                  preexec_fn=lambda: os.nice(19))  # fmt: skip
    summary = launch(LaunchSettings(fish=3, steps=300, seed=seed, view_port=port), quiet)
    watched = json.loads(client.communicate(timeout=60)[0]) if client else {}
    return {
        "case": case,
        "seed": seed,
        "step_median_ms": summary["step_ms"]["median"],
        "step_p99_ms": summary["step_ms"]["p99"],
        "view_cpu_s": summary["cpu_s"].get("view"),
        **watched,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_view.json"))
    parser.add_argument("--watch", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.watch:  # the client process: until the view stops (the launch ends), then its counts
        received, channels = asyncio.run(watch(args.watch, 40.0))
        cpu = resource.getrusage(resource.RUSAGE_SELF)
        print(json.dumps({"client_messages": received, "client_channels": channels,
                          "client_cpu_s": round(cpu.ru_utime + cpu.ru_stime, 2)}))  # fmt: skip
        return
    runs = []
    for r in range(args.rounds):
        for case in CASES:  # alternating, so that the machine's drift falls on every case alike
            runs.append(one_run(case, seed=r))
            print(json.dumps(runs[-1]), flush=True)
    medians = {c: float(np.median([x["step_median_ms"] for x in runs if x["case"] == c])) for c in CASES}
    results = {
        "date": date.today().isoformat(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "command": "python benchmarks/bench_view.py" + (f" --rounds {args.rounds}" if args.rounds != 7 else ""),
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
