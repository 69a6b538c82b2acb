"""Zenoh runtime figures: lockstep step time as a ratio to the bare-Zenoh floor, realtime lateness, agent RSS, start-up.

    python benchmarks/bench_runtime.py                       # the full set (about 12 min on 2 cores)
    python benchmarks/bench_runtime.py --fish 3 10 --rounds 5 --realtime-fish --starts 0

Every launch is real: a router process, a hub process and one agent process per fish on
loopback. Each lockstep row alternates, round by round, a launch with a run of the floor
(benchmarks/bench_floor.py: the same graph, keys, payload sizes and Zenoh options with no
shoal code on the path) for the same fish count; each round's ratio compares two runs of the
same minute, and the row quotes the median ratio. A raw ping-pong round trip between two
client processes of their own router is measured in every round too.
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
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_floor import run_floor, runtime_payloads  # noqa: E402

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


TARGETS = {3: 2.5, 10: 2.0}
"""Issue 15: lockstep median step at most this many times the floor's, by fish count."""
P99_TARGET = 3.0
"""Issue 15: lockstep p99 at most this many times the floor's p99."""
REALTIME_HZ = 25.0
REALTIME_LATE_LIMIT = 0.01
"""Issue 15: realtime at 25 Hz with under 1% late steps."""


def lockstep_row(n: int, rounds: int, steps: int, policy: str) -> dict:
    """Launches of n fish alternating with floor runs of n echoes, `rounds` of each; medians and paired ratios."""
    payloads = runtime_payloads(n)
    runs = []
    for r in range(rounds):
        rtt = ping_pong_ms()
        got: dict = {}
        for what in ("floor", "shoal") if r % 2 == 0 else ("shoal", "floor"):  # neither always first
            if what == "floor":
                got[what] = run_floor(n, steps, payloads)
            else:
                got[what] = launch(LaunchSettings(fish=n, policy=policy, steps=steps, start_timeout_s=180), quiet)
        runs.append({"rtt_ms": rtt, **got})
    return lockstep_figures(n, runs)


def lockstep_figures(n: int, runs: list[dict]) -> dict:
    """One lockstep row from its rounds: each a dict of rtt_ms, a floor result and a launch summary."""
    floor = [r["floor"] for r in runs]
    shoal = [r["shoal"] for r in runs]
    med = lambda xs: float(np.median(xs))  # noqa: E731
    shoal_median = [s["step_ms"]["median"] for s in shoal]
    shoal_p99 = [s["step_ms"]["p99"] for s in shoal]
    floor_median = [f["step_median_ms"] for f in floor]
    floor_p99 = [f["step_p99_ms"] for f in floor]
    ratios = [s / f for s, f in zip(shoal_median, floor_median, strict=True)]
    p99_ratios = [s / f for s, f in zip(shoal_p99, floor_p99, strict=True)]
    agents = [a for s in shoal for a in s["agents"]]
    steps = shoal[0]["steps"]
    rtt = med([r["rtt_ms"] for r in runs])
    return {
        "fish": n,
        "rounds": len(runs),
        "steps": steps,
        "rtt_ms": rtt,
        "step_median_ms": med(shoal_median),
        "step_p99_ms": med(shoal_p99),
        "floor_step_median_ms": med(floor_median),
        "floor_step_p99_ms": med(floor_p99),
        "ratio_to_floor": med(ratios),
        "ratio_to_floor_range": [min(ratios), max(ratios)],
        "p99_ratio_to_floor": med(p99_ratios),
        "ratio": med(shoal_median) / rtt,
        "missing_actions": sum(s["missing_actions"] for s in shoal),
        "floor_missed_answers": sum(f["missed_answers"] for f in floor),
        "agent_rss_mb_max": max(a["rss_mb"] for a in agents),
        "agent_cpu_ms_per_action_incl_start": med(
            [1e3 * sum(a["cpu_s"] or 0.0 for a in s["agents"]) / max(s["steps"] * n, 1) for s in shoal]
        ),
        "agent_cpu_s_startup": med([a["cpu_s_startup"] for a in agents if a["cpu_s_startup"] is not None]),
        "agent_cpu_ms_per_action": med(
            [1e3 * a["cpu_s_steps"] / max(steps - 1, 1) for a in agents if a["cpu_s_steps"] is not None]
        ),
        "floor_echo_startup_cpu_s": med([f["echo_startup_cpu_s"]["median"] for f in floor]),
        "floor_echo_cpu_ms_per_round": med([f["echo_cpu_us_per_round"]["median"] / 1e3 for f in floor]),
        "floor_cpu_us_per_message": {
            k: med([f["cpu_us_per_message"][k] for f in floor]) for k in floor[0]["cpu_us_per_message"]
        },
        "floor_cpu_us_per_step": {
            k: med([f["cpu_us_per_step"][k] for f in floor]) for k in floor[0]["cpu_us_per_step"]
        },
        "floor_payload_bytes": floor[0]["payload_bytes"],
        "by_round": [
            {
                "rtt_ms": r["rtt_ms"],
                "floor_median_ms": f,
                "floor_p99_ms": fp,
                "shoal_median_ms": sm,
                "shoal_p99_ms": sp,
                "ratio": sm / f,
            }
            for r, f, fp, sm, sp in zip(runs, floor_median, floor_p99, shoal_median, shoal_p99, strict=True)
        ],
    }


def realtime_row(n: int, duration_s: float, policy: str, agent_nice: int = 0) -> dict:
    """Shoal at 25 Hz for `duration_s` with n fish (agents at `agent_nice`), then the floor's graph at 25 Hz for as
    many steps."""
    settings = LaunchSettings(fish=n, policy=policy, mode="realtime", duration_s=duration_s, start_timeout_s=180,
                              agent_nice=agent_nice)  # fmt: skip
    summary = launch(settings, quiet)
    steps = summary["steps"]
    floor = run_floor(n, int(round(duration_s * REALTIME_HZ)), runtime_payloads(n), hz=REALTIME_HZ)
    return {
        "fish": n,
        "hz": REALTIME_HZ,
        "agent_nice": agent_nice,
        "duration_s": duration_s,
        "steps": steps,
        "rate_hz": steps / duration_s,
        "late_steps": summary["late_steps"],
        "late_fraction": summary["late_steps"] / max(steps, 1),
        "missing_action_fraction": summary["missing_actions"] / max(steps * n, 1),
        "tick_median_ms": summary["step_ms"]["median"],
        "tick_p99_ms": summary["step_ms"]["p99"],
        "cpu_s": {"agents": sum(a["cpu_s"] or 0.0 for a in summary["agents"]), **summary["cpu_s"]},
        "agents_cpu_s": summary["agents_cpu_s"],
        "agent_rss_mb_max": max(a["rss_mb"] for a in summary["agents"]),
        "floor_steps": floor["steps"],
        "floor_late_steps": floor["late_steps"],
        "floor_late_fraction": floor["late_fraction"],
        "floor_answers_per_step": floor["answers_per_step"],
        "floor_cpu_ms_per_step": {k: v / 1e3 for k, v in floor["cpu_us_per_step"].items()},
    }


def realtime_target(rows: list[dict]) -> dict:
    """Issue 15's realtime target: 100 fish under 1% late, or, where the floor cannot hold 100, the largest N the
    floor holds and shoal at that N."""
    held = [r["fish"] for r in rows if r["floor_late_fraction"] < REALTIME_LATE_LIMIT]
    shoal_held = [r["fish"] for r in rows if r["late_fraction"] < REALTIME_LATE_LIMIT]
    hundred = next((r for r in rows if r["fish"] == 100), None)
    floor_n = max(held, default=None)
    at_floor_n = next((r for r in rows if r["fish"] == floor_n), None)
    return {
        "late_limit": REALTIME_LATE_LIMIT,
        "largest_n_floor_holds": floor_n,
        "largest_n_shoal_holds": max(shoal_held, default=None),
        "shoal_late_fraction_at_floor_n": at_floor_n["late_fraction"] if at_floor_n else None,
        "floor_holds_100": hundred is not None and hundred["floor_late_fraction"] < REALTIME_LATE_LIMIT,
        "met": bool(at_floor_n and at_floor_n["late_fraction"] < REALTIME_LATE_LIMIT),
    }


def targets(rows: list[dict]) -> list[dict]:
    """Issue 15's lockstep targets (median and p99 against the floor) for the rows of 3 and 10 fish."""
    out = []
    for row in (r for r in rows if r["fish"] in TARGETS):
        for what, ratio, limit in (
            ("median step / floor median", row["ratio_to_floor"], TARGETS[row["fish"]]),
            ("p99 step / floor p99", row["p99_ratio_to_floor"], P99_TARGET),
        ):
            out.append({"fish": row["fish"], "what": what, "limit": limit, "ratio": ratio, "met": ratio <= limit})
    return out


def format_realtime(rows: list[dict]) -> str:
    """The realtime rows, shoal beside the floor, as a markdown table."""
    lines = [
        "| fish | steps | shoal late % | floor late % | actions missing % | tick median / p99 ms | "
        "CPU s: agents start-up / steps, router, hub | floor CPU ms a step: hub / router / echoes |",
        "|" + "---:|" * 8,
    ]
    for r in rows:
        a, c, f = r["agents_cpu_s"], r["cpu_s"], r["floor_cpu_ms_per_step"]
        lines.append(
            f"| {r['fish']} | {r['steps']} | {100 * r['late_fraction']:.2f} | {100 * r['floor_late_fraction']:.2f} | "
            f"{100 * r['missing_action_fraction']:.2f} | {r['tick_median_ms']:.1f} / {r['tick_p99_ms']:.1f} | "
            f"{a.get('startup', 0):.1f} / {a.get('steps', 0):.1f}, {c.get('router', 0):.1f}, {c.get('hub', 0):.1f} | "
            f"{f['hub']:.1f} / {f['router']:.1f} / {f['echoes']:.1f} |"
        )
    return "\n".join(lines)


def format_lockstep(rows: list[dict]) -> str:
    """The lockstep rows with their ratios to the floor, as a markdown table."""
    lines = [
        "| fish | floor median / p99 ms | shoal median / p99 ms | median / floor (range) | p99 / floor p99 | "
        "RTT ms | agent CPU: start-up s, per action ms | echo: start-up s, per round ms | missed |",
        "|" + "---:|" * 9,
    ]
    for r in rows:
        lo, hi = r["ratio_to_floor_range"]
        lines.append(
            f"| {r['fish']} | {r['floor_step_median_ms']:.2f} / {r['floor_step_p99_ms']:.2f} | "
            f"{r['step_median_ms']:.2f} / {r['step_p99_ms']:.2f} | {r['ratio_to_floor']:.2f} ({lo:.2f}-{hi:.2f}) | "
            f"{r['p99_ratio_to_floor']:.2f} | {r['rtt_ms']:.3f} | "
            f"{r['agent_cpu_s_startup']:.2f}, {r['agent_cpu_ms_per_action']:.3f} | "
            f"{r['floor_echo_startup_cpu_s']:.2f}, {r['floor_echo_cpu_ms_per_round']:.3f} | "
            f"{r['missing_actions']} / {r['floor_missed_answers']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fish", type=int, nargs="+", default=[2, 3, 10, 30, 100])
    parser.add_argument("--steps", type=int, default=300, help="lockstep steps per run")
    parser.add_argument("--rounds", type=int, default=5, help="lockstep: launches and floor runs per fish count")
    parser.add_argument("--realtime-fish", type=int, nargs="*", default=[10, 30, 50, 70, 100])
    parser.add_argument("--realtime-s", type=float, default=30.0)
    parser.add_argument("--agent-nice", type=int, default=0, help="realtime rows: the agents' priority (shoal launch)")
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
    results["command"] = " ".join(["python", "benchmarks/bench_runtime.py", *sys.argv[1:]])
    results["lockstep"] = []
    for n in tqdm(args.fish, desc=f"lockstep, {args.rounds} rounds"):
        row = lockstep_row(n, args.rounds, args.steps, args.policy)
        results["lockstep"].append(row)
        tqdm.write(json.dumps({k: v for k, v in row.items() if k != "by_round"}))
    results["targets"] = targets(results["lockstep"])
    results["realtime"] = []
    for n in tqdm(args.realtime_fish, desc=f"realtime {args.realtime_s:g} s, shoal and the floor"):
        row = realtime_row(n, args.realtime_s, args.policy, args.agent_nice)
        results["realtime"].append(row)
        tqdm.write(json.dumps(row))
    results["realtime_target"] = realtime_target(results["realtime"])
    if args.starts:
        starts = start_to_first_action_s(args.starts)
        results["agent_start_s"] = {"median": float(np.median(starts)), "max": float(np.max(starts)), "all": starts}
        tqdm.write(json.dumps(results["agent_start_s"]))
    (out / "bench_runtime.json").write_text(json.dumps(results, indent=2) + "\n")
    plot(results, out / "lockstep_step_time.png")
    print(json.dumps(results, indent=2))
    print(format_lockstep(results["lockstep"]))
    for t in results["targets"]:
        verdict = "met" if t["met"] else "NOT met"
        print(f"{t['fish']} fish, {t['what']} <= {t['limit']:g}: {t['ratio']:.2f}, {verdict}")
    if results["realtime"]:
        print(format_realtime(results["realtime"]))
        t = results["realtime_target"]
        print(f"realtime 25 Hz: the floor holds up to {t['largest_n_floor_holds']} fish, shoal up to "
              f"{t['largest_n_shoal_holds']}: {'met' if t['met'] else 'NOT met'}")  # fmt: skip


def plot(results: dict, path: Path) -> None:
    """Lockstep step time (median, p99) against fish count, beside the floor's measured in the same rounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["lockstep"]
    n = [r["fish"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, [r["step_median_ms"] for r in rows], "o-", label="lockstep step, median")
    ax.plot(n, [r["step_p99_ms"] for r in rows], "s--", label="lockstep step, p99")
    ax.plot(n, [r["floor_step_median_ms"] for r in rows], "ko:", label="floor (bare Zenoh), median")
    ax.plot(n, [r["floor_step_p99_ms"] for r in rows], "k^:", label="floor (bare Zenoh), p99", alpha=0.6)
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
