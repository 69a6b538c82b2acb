"""Zenoh runtime figures: lockstep step time beside a raw ping-pong round trip, realtime lateness, agent RSS, start-up.

    python benchmarks/bench_runtime.py                       # the full set (about 10 min)
    python benchmarks/bench_runtime.py --fish 2 10 --realtime-s 10 --starts 3

Every launch is real: a router process, a hub process and one agent process per fish on
loopback. The round trip is measured between two client processes of their own router
just before each lockstep run, so each ratio compares figures from the same minute.
"""

from __future__ import annotations

import argparse
import json
import platform
import queue
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shoal.launch import Child, LaunchSettings, free_endpoint, launch  # noqa: E402
from simhub.wire.keys import Keys  # noqa: E402
from simhub.wire.messages import FishObservation  # noqa: E402
from simhub.wire.session import client_session  # noqa: E402


def quiet(_line: str) -> None:
    """Child logs are not shown during a benchmark."""


def pong(endpoint: str) -> None:
    """The far end of the ping-pong: answer every ping on bench/ping with the same bytes on bench/pong."""
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    with client_session(endpoint, "pong") as session:
        pub = session.declare_publisher("bench/pong", express=True)
        session.declare_subscriber("bench/ping", lambda s: inbox.put(s.payload.to_bytes()))
        print("pong ready", flush=True)
        while (payload := inbox.get()) != b"stop":
            pub.put(payload)


def ping_pong_ms(round_trips: int = 1000) -> float:
    """Median round trip (ms) between this process and a pong process, both clients of a router process."""
    endpoint = free_endpoint()
    router = Child("router", ["router", "--listen", endpoint], quiet)
    router.ready.wait(10)
    far = subprocess.Popen([sys.executable, __file__, "--pong", endpoint], stdout=subprocess.PIPE, text=True)
    assert far.stdout is not None and far.stdout.readline().strip() == "pong ready"
    answers: queue.SimpleQueue = queue.SimpleQueue()
    times = []
    with client_session(endpoint, "ping") as session:
        session.declare_subscriber("bench/pong", lambda s: answers.put(None))
        pub = session.declare_publisher("bench/ping", express=True)
        payload = b"x" * 300  # about the size of an observation
        for i in range(round_trips + 50):
            t0 = time.perf_counter()
            pub.put(payload)
            answers.get(timeout=5)
            if i >= 50:  # warm-up
                times.append(time.perf_counter() - t0)
        pub.put(b"stop")
    far.wait(10)
    router.stop()
    return float(np.median(times) * 1e3)


def start_to_first_action_s(repeats: int) -> list[float]:
    """Seconds from starting `shoal agent` to its first action on the wire, observations arriving at 50 Hz."""
    endpoint = free_endpoint()
    router = Child("router", ["router", "--listen", endpoint], quiet)
    router.ready.wait(10)
    keys = Keys()
    out = []
    with client_session(endpoint, "bench") as session:
        for r in range(repeats):
            fish = 100 + r
            got: queue.SimpleQueue = queue.SimpleQueue()
            sub = session.declare_subscriber(keys.action(fish), lambda s, q=got: q.put(time.monotonic()))
            pub = session.declare_publisher(keys.obs(fish))
            t0 = time.monotonic()
            agent = Child(f"agent {fish}", ["agent", "--id", str(fish), "--connect", endpoint], quiet)
            step, first = 0, None
            while first is None and time.monotonic() - t0 < 10:
                values = [0.0, 0.1, 5.0, 50, 50, 0.1, 0.2, 0.3, 0.4, 50, 50]
                pub.put(FishObservation(fish, step, time.time(), 1, values, [0, 1]).encode())
                step += 1
                try:
                    first = got.get(timeout=0.02)
                except queue.Empty:
                    pass
            out.append((first or float("nan")) - t0)
            agent.stop()
            sub.undeclare()
            pub.undeclare()
    router.stop()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fish", type=int, nargs="+", default=[2, 3, 10, 30, 100])
    parser.add_argument("--steps", type=int, default=300, help="lockstep steps per run")
    parser.add_argument("--realtime-fish", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--realtime-s", type=float, default=30.0)
    parser.add_argument("--starts", type=int, default=5, help="agent start-up repeats")
    parser.add_argument("--policy", default="default")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime"), help="folder for the JSON and the PNG")
    parser.add_argument("--pong", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pong:
        pong(args.pong)
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"date": date.today().isoformat(), "machine": f"{platform.processor() or platform.machine()}"}
    results["lockstep"] = []
    for n in tqdm(args.fish, desc="lockstep"):
        rtt = ping_pong_ms()
        summary = launch(LaunchSettings(fish=n, policy=args.policy, steps=args.steps, start_timeout_s=180), quiet)
        row = {
            "fish": n,
            "rtt_ms": rtt,
            "step_median_ms": summary["step_ms"]["median"],
            "step_p99_ms": summary["step_ms"]["p99"],
            "ratio": summary["step_ms"]["median"] / rtt,
            "missing_actions": summary["missing_actions"],
            "agent_rss_mb_max": max(a["rss_mb"] for a in summary["agents"]),
            "agent_cpu_ms_per_action_incl_start": 1e3
            * sum(a["cpu_s"] or 0.0 for a in summary["agents"])
            / max(summary["steps"] * n, 1),
        }
        results["lockstep"].append(row)
        tqdm.write(json.dumps(row))
    results["realtime"] = []
    for n in tqdm(args.realtime_fish, desc=f"realtime {args.realtime_s:g} s"):
        summary = launch(
            LaunchSettings(
                fish=n, policy=args.policy, mode="realtime", duration_s=args.realtime_s, start_timeout_s=180
            ),
            quiet,
        )
        steps = summary["steps"]
        agent_cpu_s = sum(a["cpu_s"] or 0.0 for a in summary["agents"])
        row = {
            "fish": n,
            "hz": 25.0,
            "duration_s": args.realtime_s,
            "steps": steps,
            "rate_hz": steps / args.realtime_s,
            "late_steps": summary["late_steps"],
            "late_fraction": summary["late_steps"] / max(steps, 1),
            "missing_action_fraction": summary["missing_actions"] / max(steps * n, 1),
            "tick_median_ms": summary["step_ms"]["median"],
            "tick_p99_ms": summary["step_ms"]["p99"],
            "cpu_s": {"agents": agent_cpu_s, **summary["cpu_s"]},
            "agent_rss_mb_max": max(a["rss_mb"] for a in summary["agents"]),
        }
        results["realtime"].append(row)
        tqdm.write(json.dumps(row))
    starts = start_to_first_action_s(args.starts)
    results["agent_start_s"] = {"median": float(np.median(starts)), "max": float(np.max(starts)), "all": starts}
    tqdm.write(json.dumps(results["agent_start_s"]))
    (out / "bench_runtime.json").write_text(json.dumps(results, indent=2) + "\n")
    plot(results, out / "lockstep_step_time.png")
    print(json.dumps(results, indent=2))


def plot(results: dict, path: Path) -> None:
    """Lockstep step time (median, p99) against fish count, beside the round trip measured with each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["lockstep"]
    n = [r["fish"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, [r["step_median_ms"] for r in rows], "o-", label="lockstep step, median")
    ax.plot(n, [r["step_p99_ms"] for r in rows], "s--", label="lockstep step, p99")
    ax.plot(n, [3 * r["rtt_ms"] for r in rows], "k:", label="3 x ping-pong round trip")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fish (one agent process each)")
    ax.set_ylabel("ms")
    ax.set_title(f"shoal lockstep over Zenoh, {results['date']}, 2 cores")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
