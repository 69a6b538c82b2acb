"""Record/replay figures: recorder throughput and drops, verify time, and what recording costs a lockstep run.

    python benchmarks/bench_replay.py            # about 5 min
    python benchmarks/bench_replay.py --quick    # smaller, for a smoke run

Real processes throughout: a router, `shoal record`, and publisher processes (or a whole
`shoal launch`) on loopback.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.recording import read_recording  # noqa: E402
from replay.verify import verify  # noqa: E402
from shoal.launch import Child, LaunchSettings, cpu_s, free_endpoint, launch  # noqa: E402
from simhub.wire.cpg import cpg_parameters  # noqa: E402
from simhub.wire.keys import Keys  # noqa: E402
from simhub.wire.messages import FishAction, FishObservation  # noqa: E402
from simhub.wire.session import client_session  # noqa: E402


def quiet(_line: str) -> None:
    """Child logs are not shown during a benchmark."""


def publish(endpoint: str, first_fish: int, n_fish: int, messages: int, hz: float | None) -> None:
    """Publisher process: observations and actions of n_fish fish, as fast as possible or at hz steps/s."""
    keys = Keys()
    with client_session(endpoint, "publisher") as session:
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        pubs = [
            (session.declare_publisher(keys.obs(f), congestion_control=block),
             session.declare_publisher(keys.action(f), congestion_control=block))
            for f in range(first_fish, first_fish + n_fish)
        ]  # fmt: skip
        values = [0.0, 0.1, 5.0, 50.0, 50.0, 0.1, 0.2, 0.3, 0.4, 50.0, 50.0]
        sent, step, t0 = 0, 0, time.monotonic()
        while sent < messages:
            for i, (obs_pub, act_pub) in enumerate(pubs):
                f = first_fish + i
                obs_pub.put(FishObservation(f, step, time.time(), 1, values, [0, 1]).encode())
                act_pub.put(FishAction(f, step, time.time(), 7, cpg_parameters(7), "policy").encode())
                sent += 2
            step += 1
            if hz:
                delay = t0 + step / hz - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        print(f"sent {sent}", flush=True)


def recorder_run(n_publishers: int, fish_each: int, messages_each: int, hz: float | None) -> dict:
    """Record what n_publishers publish; count what reached the file and at what rate."""
    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        router = Child("router", ["router", "--listen", endpoint], quiet)
        router.ready.wait(10)
        recorder = Child(
            "recorder", ["record", "-o", str(path), "--connect", endpoint, "--keys", "shoal/fish/**"], quiet
        )
        recorder.ready.wait(20)
        time.sleep(0.5)
        cpu_before = cpu_s(recorder.pid)
        pubs = [
            subprocess.Popen(
                [sys.executable, __file__, "--publish", endpoint, str(p * fish_each), str(fish_each),
                 str(messages_each), str(hz or 0)],
                stdout=subprocess.PIPE, text=True,
            )
            for p in range(n_publishers)
        ]  # fmt: skip
        sent = sum(int(p.communicate()[0].split()[1]) for p in pubs)
        time.sleep(1.0)
        cpu_used = cpu_s(recorder.pid) - cpu_before
        recorder.stop()
        router.stop()
        rec = read_recording(path)
        data = [e for e in rec.entries if "/fish/" in e.topic and e.schema != "shoal.Liveliness"]
        span = (data[-1].log_time_ns - data[0].log_time_ns) / 1e9
        return {
            "sent": sent,
            "recorded": len(data),
            "dropped": sent - len(data),
            "span_s": span,
            "rate_msgs_per_s": len(data) / span,
            "bytes": path.stat().st_size,
            "recorder_cpu_s_while_recording": cpu_used,
            "recorder_cpu_us_per_msg": 1e6 * cpu_used / max(len(data), 1),
            "recorder_capacity_msgs_per_s_one_core": len(data) / cpu_used,
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_replay.json"))
    parser.add_argument("--publish", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        endpoint, first, n, messages, hz = args.publish
        publish(endpoint, int(first), int(n), int(messages), float(hz) or None)
        return
    quick = args.quick
    results: dict = {"date": date.today().isoformat(), "machine": platform.machine()}
    bar = tqdm(total=4, desc="bench_replay")

    # 1. Throughput: two publishers flat out (BLOCK congestion control: nothing dropped at the source).
    results["throughput"] = recorder_run(2, 50, 20_000 if quick else 150_000, None)
    tqdm.write(json.dumps(results["throughput"]))
    bar.update()

    # 2. 100 fish x 25 Hz of observations and actions (5000 messages/s) for 30 s.
    seconds = 5 if quick else 30
    results["fish100_25hz"] = recorder_run(2, 50, 50 * 2 * 25 * seconds, 25.0)
    tqdm.write(json.dumps(results["fish100_25hz"]))
    bar.update()

    # 3. and 4. Lockstep 10 fish, 300 steps, with and without recording, alternating; verify each recording.
    runs = 1 if quick else 3
    with_record, without, verify_s = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(runs):
            plain = launch(LaunchSettings(fish=10, steps=300, seed=r), quiet)
            without.append(plain["step_ms"]["median"])
            path = Path(tmp) / f"run{r}.mcap"
            recorded = launch(LaunchSettings(fish=10, steps=300, seed=r, record=str(path)), quiet)
            with_record.append(recorded["step_ms"]["median"])
            for _ in range(5):
                verdict = verify(path)
                assert verdict.ok, verdict.first_divergence
                verify_s.append(verdict.wall_s)
    bar.update(2)
    results["lockstep_10_fish"] = {
        "step_median_ms_without": float(np.median(without)),
        "step_median_ms_with_record": float(np.median(with_record)),
        "cost_fraction": float(np.median(with_record) / np.median(without) - 1.0),
        "runs": {"without": without, "with_record": with_record},
    }
    results["verify_10_fish_300_steps_s"] = {"median": float(np.median(verify_s)), "max": float(np.max(verify_s))}
    bar.close()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
