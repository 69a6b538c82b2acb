"""Soak: a long realtime run with recording; every process's RSS near its start and near its end, and no message lost.

    python benchmarks/bench_soak.py                      # 30 min, 10 fish, 25 Hz (docs/runtime/soak.json)
    python benchmarks/bench_soak.py --duration 120 --out /tmp/soak.json   # a quick look

RSS is read from /proc/PID/status (VmRSS) for every process under `shoal launch` (router, hub,
recorder, agents) `--warmup` s after the start and `--before-end` s before the run's end. Lost
messages: swarm states the recorder holds against the hub's steps, and each fish's recorded
actions against the actions its agent says it published.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.recording import read_recording  # noqa: E402

_AGENT_STOPPED = re.compile(r"agent (\d+) stopped: (\{.*\})")


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (from /proc/*/stat parent ids)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            parents[int(stat.parent.name)] = int(fields[1])
        except (OSError, IndexError, ValueError):
            continue
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        children = [c for c, parent in parents.items() if parent == p]
        out += children
        frontier += children
    return out


def rss_mb(pid: int) -> float | None:
    """VmRSS of a process in MB, None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def role(pid: int) -> str | None:
    """'router', 'hub', 'recorder', 'agent N' from a process's command line; None for anything else."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    args = [a.decode() for a in argv if a]
    if "shoal" not in " ".join(args):
        return None
    for name in ("router", "hub", "record", "agent"):
        if name in args:
            if name == "agent" and "--id" in args:
                return f"agent {args[args.index('--id') + 1]}"
            return "recorder" if name == "record" else name
    return None


def sample(pid: int) -> dict[str, float]:
    """RSS in MB by role of every shoal process under `pid`."""
    out = {}
    for child in descendants(pid):
        name, rss = role(child), rss_mb(child)
        if name is not None and rss is not None:
            out[name] = rss
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1800.0, help="run length in s (default 1800)")
    ap.add_argument("--fish", type=int, default=10)
    ap.add_argument("--warmup", type=float, default=30.0, help="first RSS sample this long after the start")
    ap.add_argument("--before-end", type=float, default=15.0, help="last RSS sample this long before the end")
    ap.add_argument("--every", type=float, default=60.0, help="an RSS sample every this many s (the series)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "soak.json"))
    args = ap.parse_args()
    from tqdm import tqdm

    with tempfile.TemporaryDirectory() as tmp:
        record = Path(tmp) / "soak.mcap"
        cmd = [sys.executable, "-m", "shoal", "launch", "--fish", str(args.fish), "--mode", "realtime",
               "--duration", str(args.duration), "--policy", "default", "--record", str(record), "--json"]  # fmt: skip
        started = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp)
        samples: dict[str, dict[str, float]] = {}
        series: list[dict] = []
        next_series = args.warmup
        with tqdm(total=int(args.duration), desc="soak", unit="s") as bar:
            while proc.poll() is None:
                elapsed = time.monotonic() - started
                bar.update(int(elapsed) - bar.n)
                if "start" not in samples and elapsed >= args.warmup:
                    samples["start"] = sample(proc.pid)
                if elapsed >= next_series:
                    series.append({"t_s": round(elapsed, 1), **{k: round(v, 2) for k, v in sample(proc.pid).items()}})
                    next_series += args.every
                if elapsed >= args.duration - args.before_end and "start" in samples:
                    samples["end"] = sample(proc.pid)
                    break
                time.sleep(1.0)
        stdout, stderr = proc.communicate(timeout=args.duration + 300)
        if proc.returncode != 0:
            sys.exit(f"shoal launch exited {proc.returncode}: {stderr[-2000:]}")
        summary = json.loads(stdout)
        rec = read_recording(record)
        states = rec.of_type("shoal.SwarmState")
        published = {int(m.group(1)): json.loads(m.group(2)) for m in _AGENT_STOPPED.finditer(stderr)}
        recorded_actions = {}
        for a in rec.of_type("shoal.FishAction"):
            recorded_actions[a["fish"]] = recorded_actions.get(a["fish"], 0) + 1
    lost_actions = {
        str(f): p.get("actions", 0) + p.get("safe_actions", 0) - recorded_actions.get(f, 0)
        for f, p in published.items()
    }
    rows = {
        name: {"start_mb": round(samples["start"][name], 1), "end_mb": round(samples["end"].get(name, float("nan")), 1)}
        for name in sorted(samples["start"])
    }
    for row in rows.values():
        row["growth_mb"] = round(row["end_mb"] - row["start_mb"], 2)
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "duration_s": args.duration,
        "fish": args.fish,
        "steps": summary["steps"],
        "late_steps": summary["late_steps"],
        "step_ms": summary["step_ms"],
        "states_recorded": len(states),
        "states_lost": summary["steps"] + 1 - len(states),
        "actions_lost": lost_actions,
        "agents_reporting": len(published),
        "rss": rows,
        "worst_growth_mb": max(r["growth_mb"] for r in rows.values()),
        "series": series,
        "command": " ".join(["python", "benchmarks/bench_soak.py", *sys.argv[1:]]),
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{'process':<10}{'start MB':>10}{'end MB':>10}{'growth':>9}")
    for name, r in rows.items():
        print(f"{name:<10}{r['start_mb']:>10.1f}{r['end_mb']:>10.1f}{r['growth_mb']:>+9.2f}")
    print(f"steps {result['steps']}, late {result['late_steps']}, states lost {result['states_lost']}, "
          f"actions lost {sum(lost_actions.values())} (of {len(published)} agents); written to {args.out}")  # fmt: skip


if __name__ == "__main__":
    main()
