"""The formation under delay and loss on the wire: realtime runs through tests/wire_relay.py.

    python benchmarks/bench_wire.py     # about 3 min

hub ── router A ══ relay (delay, loss) ══ router B ── 3 agents (classical), 25 Hz, 30 s each.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shoal.launch import Child, free_endpoint  # noqa: E402

SCENARIOS = [(0.0, 0.0), (0.02, 0.02), (0.05, 0.05), (0.1, 0.1)]
"""(one-way delay s, loss probability) per direction."""


def quiet(_line: str) -> None:
    """Child logs are not shown."""


def run(delay_s: float, loss: float, seconds: float, fish: int = 3, seed: int = 0, policy: str = "classical") -> dict:
    """One realtime run through the relay; the hub's summary."""
    a, b = free_endpoint(), free_endpoint()
    with tempfile.TemporaryDirectory() as tmp:
        summary_path = Path(tmp) / "summary.json"
        routers = [
            Child("router A", ["router", "--listen", a], quiet),
            Child("router B", ["router", "--listen", b], quiet),
        ]
        for r in routers:
            r.ready.wait(10)
        relay = subprocess.Popen(
            [sys.executable, str(ROOT / "tests" / "wire_relay.py"), a, b, str(delay_s), str(loss), str(seed)],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )  # fmt: skip
        assert relay.stdout is not None and relay.stdout.readline().strip() == "relay ready"
        hub = Child("hub", ["hub", "--connect", a, "--mode", "realtime", "--min-fish", str(fish), "--duration",
                            str(seconds), "--seed", str(seed), "--summary", str(summary_path)], quiet)  # fmt: skip
        agents = [Child(f"agent {i}", ["agent", "--id", str(i), "--policy", policy, "--connect", b], quiet)
                  for i in range(fish)]  # fmt: skip
        hub.popen.wait(seconds + 120)
        for c in agents:
            c.stop()
        time.sleep(0.6)
        relay.kill()  # a test helper: its last printed tally is what counts
        counts = relay.communicate()[0].strip().splitlines()[-1]
        for r in routers:
            r.stop()
        summary = json.loads(summary_path.read_text())
    steady = next(r for r in summary["results"] if r["window"] == "steady")
    return {
        "delay_s": delay_s,
        "loss": loss,
        "steps": summary["steps"],
        "steady": steady,
        "missing_action_fraction": summary["missing_actions"] / max(summary["steps"] * fish, 1),
        "relay": counts,
    }


def main() -> None:
    results = {"date": date.today().isoformat(), "runs": []}
    for delay_s, loss in SCENARIOS:
        t0 = time.monotonic()
        row = run(delay_s, loss, 30.0)
        row["wall_s"] = time.monotonic() - t0
        results["runs"].append(row)
        print(json.dumps(row), flush=True)
    (ROOT / "docs" / "runtime" / "bench_wire.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
