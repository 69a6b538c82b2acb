"""Fault figures for docs/reliability.md: how fast a kill -9 is noticed, fish stop, and what a killed recorder loses.

    python benchmarks/bench_faults.py      # about 2 min

Real processes on loopback: a router, a realtime hub, agents, a recorder; faults injected with SIGKILL.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import threading
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.recording import read_recording  # noqa: E402
from replay.recover import recover  # noqa: E402
from shoal.launch import Child, free_endpoint  # noqa: E402
from simhub.wire.messages import FishAction  # noqa: E402
from simhub.wire.session import client_session  # noqa: E402


def quiet(_line: str) -> None:
    """Child logs are not shown."""


def agent_kills(repeats: int) -> list[float]:
    """Seconds from SIGKILL of an agent to its liveliness token going away (what the hub acts on)."""
    endpoint = free_endpoint()
    router = Child("router", ["router", "--listen", endpoint], quiet)
    router.ready.wait(10)
    out = []
    with client_session(endpoint, "bench") as session:
        for r in range(repeats):
            gone = threading.Event()
            stamp: list[float] = []
            sub = session.liveliness().declare_subscriber(
                f"shoal/fish/{r}/alive",
                lambda s, g=gone, st=stamp: (
                    (st.append(time.monotonic()), g.set()) if str(s.kind).endswith("DELETE") else None
                ),
            )
            agent = Child(f"agent {r}", ["agent", "--id", str(r), "--connect", endpoint], quiet)
            agent.ready.wait(10)
            time.sleep(0.3)
            t0 = time.monotonic()
            os.kill(agent.pid, signal.SIGKILL)
            gone.wait(5)
            out.append(stamp[0] - t0 if stamp else float("nan"))
            agent.popen.wait()
            sub.undeclare()
    router.stop()
    return out


def hub_kills(repeats: int, watchdog_s: float) -> list[float]:
    """Seconds from SIGKILL of the hub to the agent's first safe stop on the wire."""
    endpoint = free_endpoint()
    router = Child("router", ["router", "--listen", endpoint], quiet)
    router.ready.wait(10)
    out = []
    argv = ["agent", "--connect", endpoint, "--watchdog", str(watchdog_s)]
    agents = [Child(f"agent {i}", [*argv, "--id", str(i)], quiet) for i in range(2)]
    with client_session(endpoint, "bench") as session:
        safe: list[float] = []
        policy: list[float] = []

        def on_action(sample) -> None:
            a = FishAction.decode(sample.payload.to_bytes())
            (safe if a.source == "watchdog" else policy).append(time.monotonic())

        session.declare_subscriber("shoal/fish/0/action", on_action)
        for _ in range(repeats):
            hub = Child("hub", ["hub", "--connect", endpoint, "--min-fish", "2", "--mode", "realtime"], quiet)
            deadline = time.monotonic() + 20
            while (not policy or policy[-1] < time.monotonic() - 0.2) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            t0 = time.monotonic()
            os.kill(hub.pid, signal.SIGKILL)
            hub.popen.wait()
            while not any(t > t0 for t in safe) and time.monotonic() < t0 + 5:
                time.sleep(0.01)
            out.append(min((t for t in safe if t > t0), default=float("nan")) - t0)
    for a in agents:
        a.stop()
    router.stop()
    return out


def recorder_kills(repeats: int) -> list[float]:
    """Seconds of recording lost when the recorder is killed: kill time minus the last recovered message."""
    out = []
    for r in range(repeats):
        endpoint = free_endpoint()
        router = Child("router", ["router", "--listen", endpoint], quiet)
        router.ready.wait(10)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "killed.mcap"
            recorder = Child("recorder", ["record", "-o", str(path), "--connect", endpoint], quiet)
            recorder.ready.wait(15)
            hub = Child("hub", ["hub", "--connect", endpoint, "--min-fish", "2", "--mode", "realtime"], quiet)
            agents = [Child(f"agent {i}", ["agent", "--id", str(i), "--connect", endpoint], quiet) for i in range(2)]
            time.sleep(3.0 + 0.37 * r)  # kill at different points of the flush cycle
            killed = time.time()
            os.kill(recorder.pid, signal.SIGKILL)
            recorder.popen.wait()
            kept = recover(path, Path(tmp) / "fixed.mcap")
            last = read_recording(Path(tmp) / "fixed.mcap").entries[-1].log_time_ns / 1e9
            out.append(killed - last)
            assert kept["messages"] > 0
            for c in [*agents, hub]:
                c.stop()
        router.stop()
    return out


def main() -> None:
    results = {"date": date.today().isoformat()}
    a = agent_kills(10)
    results["agent_kill_to_token_gone_s"] = {"median": float(np.median(a)), "max": float(np.max(a)), "all": a}
    print(json.dumps(results["agent_kill_to_token_gone_s"]))
    h = hub_kills(5, 0.3)
    results["hub_kill_to_safe_stop_s"] = {
        "watchdog_s": 0.3,
        "median": float(np.median(h)),
        "max": float(np.max(h)),
        "all": h,
    }
    print(json.dumps(results["hub_kill_to_safe_stop_s"]))
    k = recorder_kills(5)
    results["recorder_kill_lost_s"] = {"median": float(np.median(k)), "max": float(np.max(k)), "all": k}
    print(json.dumps(results["recorder_kill_lost_s"]))
    out = ROOT / "docs" / "runtime" / "bench_faults.json"
    out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
