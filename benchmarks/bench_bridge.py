"""The radio bridge's round trip: action -> Zenoh -> bridge -> frame -> pty -> emulator -> pty -> telemetry.

    python benchmarks/bench_bridge.py                         # 3 alternating rounds of 200 actions each
    python benchmarks/bench_bridge.py --rounds 5 --samples 300 --out bridge.json

Processes, all started once and alive for every measurement: `shoal router`, `shoal firmware`
(fish 0, on a pty), `shoal bridge --id 0` on that pty, and two baselines that import only the
standard library and zenoh: a **pty echo** that answers each 48-byte command frame written to
its pty with the 51 bytes of a telemetry frame, and a **Zenoh echo** that answers each action on
`shoal/fish/1/action` with a telemetry message of the same size on `shoal/fish/1/telemetry` (a
callback queues, the main thread publishes, as the bridge does). This process plays the agent:
it publishes fish 0's action for step k (express, congestion control BLOCK, as `shoal agent`),
waits for the telemetry acknowledging step k, and times the round trip; for the pty echo it
writes the frame with pyserial and reads the reply. Every sample is paced at the control rate,
25 Hz, and the three modes alternate round by round, so that all three see the same machine.

The bridge's own `round_trip_s` (frame written to the port -> reply read, inside the bridge) is
reported beside it: the serial part alone, to compare with the pty echo.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PACE_S = 0.04
"""One action per control step (1/25 s), as an agent sends them."""
TIMEOUT_S = 5.0

PTY_ECHO = r"""
import os, sys, tty
reply = bytes.fromhex(sys.argv[1])
master, slave = os.openpty()
tty.setraw(slave)
print(os.ttyname(slave), flush=True)
pending = 0
while True:
    data = os.read(master, 4096)
    if not data:
        break
    pending += len(data)
    while pending >= 48:
        pending -= 48
        os.write(master, reply)
"""

ZENOH_ECHO = r"""
import json, queue, sys, zenoh
endpoint, reply = sys.argv[1], bytes.fromhex(sys.argv[2])
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
with zenoh.open(conf) as session:
    inbox = queue.SimpleQueue()
    pub = session.declare_publisher("shoal/fish/1/telemetry", express=True)
    sub = session.declare_subscriber("shoal/fish/1/action", lambda s: inbox.put(s.payload.to_bytes()))
    print("zenoh echo ready", flush=True)
    while True:
        inbox.get()
        pub.put(reply)
"""


def _start(args: list[str], ready: str) -> tuple[subprocess.Popen, str]:
    """A child process and the first line of its output containing `ready`."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    deadline = time.monotonic() + 60
    for line in proc.stdout:  # type: ignore[union-attr]
        if ready in line:
            threading.Thread(target=proc.stdout.read, daemon=True).start()  # type: ignore[union-attr] - keep it drained
            return proc, line.strip()
        if time.monotonic() > deadline:
            break
    raise SystemExit(f"{' '.join(args[:4])} did not print {ready!r}")


def _cpu_model() -> str:
    """The CPU's model name (Linux), else what platform says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _quantiles(values: list[float]) -> dict:
    ordered = sorted(values)
    return {
        "n": len(ordered),
        "median_ms": round(statistics.median(ordered) * 1e3, 4),
        "p99_ms": round(ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e3, 4),
    }


class Receiver:
    """A subscriber whose callback only stamps and queues what arrives."""

    def __init__(self, session, key: str) -> None:
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.sub = session.declare_subscriber(
            key, lambda s: self.inbox.put((time.perf_counter(), s.payload.to_bytes()))
        )

    def drain(self) -> None:
        while not self.inbox.empty():
            self.inbox.get_nowait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--samples", type=int, default=200, help="actions per mode per round")
    parser.add_argument("--out", help="also write the results (JSON) here")
    args = parser.parse_args()

    import serial
    import zenoh

    from agents.radio.frame import Command, Telemetry
    from shoal.launch import free_endpoint
    from simhub.wire.cpg import cpg_parameters
    from simhub.wire.messages import FishAction, FishTelemetry
    from simhub.wire.session import client_session

    cpg = cpg_parameters(12)
    frame = Command(0, 1, 1, 12, cpg["amplitude_rad"], cpg["offset_rad"], cpg["frequency_hz"]).encode()
    reply = Telemetry(0, 2, 1, 1, 1, 12, False, 0, 8400, (0.1, 0.2, 0.3), 0, 0, 0).encode()
    telemetry = FishTelemetry(
        fish=1, stamp=time.time(), robot_time_s=12.345, acked_seq=123, acked_step=123, commanded_by="agent",
        action=12, joint_rad=[0.123456789, -0.23456789, 0.3456789], battery_v=8.123, robot_watchdog=False,
        round_trip_s=0.000456789, robot_rejected={"corrupt": 0, "invalid": 0, "stale": 0}, bridge_rejected={},
    ).encode()  # fmt: skip
    endpoint = free_endpoint()
    shoal = [sys.executable, "-m", "shoal"]
    children = []
    try:
        children.append(_start([*shoal, "router", "--listen", endpoint], "router ready")[0])
        fw, line = _start([*shoal, "firmware", "--id", "0"], "serial ")
        children.append(fw)
        port = line.split(" serial ", 1)[1]
        children.append(_start([*shoal, "bridge", "--id", "0", "--serial", port, "--connect", endpoint], "ready")[0])
        echo, echo_port = _start([sys.executable, "-c", PTY_ECHO, reply.hex()], "/dev/")
        children.append(echo)
        children.append(_start([sys.executable, "-c", ZENOH_ECHO, endpoint, telemetry.hex()], "ready")[0])
        results: dict[str, list[float]] = {"bridge": [], "pty_echo": [], "zenoh_echo": [], "bridge_serial": []}
        tick = threading.Event()
        with client_session(endpoint, "bench") as session, serial.Serial(echo_port, 115200, timeout=TIMEOUT_S) as line:
            block = zenoh.CongestionControl.BLOCK
            pubs = {f: session.declare_publisher(f"shoal/fish/{f}/action", express=True, congestion_control=block)
                    for f in (0, 1)}  # fmt: skip
            receivers = {f: Receiver(session, f"shoal/fish/{f}/telemetry") for f in (0, 1)}
            step = 0

            def zenoh_round_trip(fish: int) -> float:
                nonlocal step
                step += 1
                receivers[fish].drain()
                payload = FishAction(fish, step, time.time(), 12, cpg, "policy").encode()
                sent = time.perf_counter()
                pubs[fish].put(payload)
                while True:
                    arrived, data = receivers[fish].inbox.get(timeout=TIMEOUT_S)
                    if fish == 1:
                        return arrived - sent
                    message = FishTelemetry.decode(data)
                    if message.acked_step == step and message.commanded_by == "agent":
                        results["bridge_serial"].append(message.round_trip_s)
                        return arrived - sent

            def pty_round_trip() -> float:
                sent = time.perf_counter()
                line.write(frame)
                got = line.read(len(reply))
                assert got == reply, got
                return time.perf_counter() - sent

            for _ in range(5):  # warm up every path
                zenoh_round_trip(0), zenoh_round_trip(1), pty_round_trip()
                tick.wait(PACE_S)
            results["bridge_serial"].clear()
            for r in range(args.rounds):
                for mode, measure in (
                    ("pty_echo", pty_round_trip),
                    ("zenoh_echo", lambda: zenoh_round_trip(1)),
                    ("bridge", lambda: zenoh_round_trip(0)),
                ):
                    for _ in range(args.samples):
                        results[mode].append(measure())
                        tick.wait(PACE_S)
                print(f"round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    finally:
        for proc in reversed(children):
            proc.terminate()
        for proc in reversed(children):
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    summary = {name: _quantiles(values) for name, values in results.items()}
    floor = summary["pty_echo"]["median_ms"] + summary["zenoh_echo"]["median_ms"]
    summary["ratios"] = {
        "bridge_over_pty_echo": round(summary["bridge"]["median_ms"] / summary["pty_echo"]["median_ms"], 2),
        "bridge_over_zenoh_echo": round(summary["bridge"]["median_ms"] / summary["zenoh_echo"]["median_ms"], 2),
        "bridge_over_both_echoes": round(summary["bridge"]["median_ms"] / floor, 2),
        "bridge_serial_over_pty_echo": round(
            summary["bridge_serial"]["median_ms"] / summary["pty_echo"]["median_ms"], 2
        ),
        "bridge_p99_over_both_p99": round(
            summary["bridge"]["p99_ms"] / (summary["pty_echo"]["p99_ms"] + summary["zenoh_echo"]["p99_ms"]), 2
        ),
    }
    summary["run"] = {
        "date": time.strftime("%Y-%m-%d %H:%M"), "rounds": args.rounds, "samples_per_round": args.samples,
        "pace_s": PACE_S, "machine": _cpu_model(), "cpus": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()], "python": platform.python_version(),
    }  # fmt: skip
    text = json.dumps(summary, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
