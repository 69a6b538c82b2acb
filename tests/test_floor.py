"""The bare-Zenoh floor (benchmarks/bench_floor.py) runs and measures; a launch splits agent CPU at the first action."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from simhub import hub_inbox
from simhub.wire.messages import FishAction, FishObservation, HubStatus, SwarmState
from simhub.wire.session import OBSERVATIONS_EXPRESS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_agent_ab  # noqa: E402
import bench_floor  # noqa: E402

SHOAL = [sys.executable, "-m", "shoal"]
ROOT = Path(__file__).resolve().parents[1]


def test_the_floor_sends_the_runtimes_own_messages_for_each_fish():
    payloads = bench_floor.runtime_payloads(3)
    assert [FishObservation.decode(p).fish for p in payloads["obs"]] == [0, 1, 2]
    assert [FishAction.decode(p).fish for p in payloads["action"]] == [0, 1, 2]
    assert SwarmState.decode(payloads["state"]).fish == [0, 1, 2]
    assert HubStatus.decode(payloads["status"]).fish == [0, 1, 2]
    assert bench_floor.OBS_EXPRESS == OBSERVATIONS_EXPRESS  # the same publisher options as the hub's
    # the same receiving as the hub's and an agent's
    assert (bench_floor.ACTION_QUEUE, bench_floor.WAKE_FISH) == (hub_inbox.ACTION_QUEUE, hub_inbox.WAKE_FISH)
    assert bench_floor.WAKER_POLL_S == hub_inbox.WAKER_POLL_S


def test_two_echoes_run_a_few_lockstep_steps_with_sane_figures_and_no_shoal_code_in_any_process():
    floor = bench_floor.run_floor(2, steps=30)
    assert floor["shoal_modules_in_children"] == []
    assert floor["missed_answers"] == 0
    assert 0 < floor["step_median_ms"] <= floor["step_p99_ms"] < 1000
    assert floor["payload_bytes"]["obs"] > 300 and floor["payload_bytes"]["state"] > 300
    assert all(0 < us < 100_000 for us in floor["cpu_us_per_message"].values())
    assert 0 < floor["echo_startup_cpu_s"]["median"] < 10
    assert floor["cpu_us_per_step"]["all"] == sum(floor["cpu_us_per_step"][k] for k in ("hub", "router", "echoes"))


def test_the_floor_runs_at_the_wall_clock_and_counts_its_late_steps_as_the_hub_does():
    import time

    started = time.monotonic()
    floor = bench_floor.run_floor(2, steps=25, hz=25.0)
    assert floor["hz"] == 25.0 and floor["steps"] == 25
    assert 0 <= floor["late_steps"] <= 25 and floor["late_fraction"] == floor["late_steps"] / 25
    assert 1.0 <= floor["answers_per_step"] <= 2.0  # each echo answers each tick's observation, the first tick none
    assert time.monotonic() - started >= 24 / 25  # paced by the clock, not as fast as it can


def test_the_launch_summary_splits_each_agents_cpu_into_start_up_and_steps():
    out = subprocess.run(
        [*SHOAL, "launch", "--fish", "2", "--policy", "classical", "--steps", "40", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    tick = 0.02  # cpu_s is read from /proc in clock ticks (user and system each truncated); the split is to the us
    for a in summary["agents"]:
        assert 0.05 < a["cpu_s_startup"] < a["cpu_s"] + tick  # the interpreter, imports and session cost something
        assert 0 < a["cpu_s_steps"] < a["cpu_s_startup"]  # 40 steps cost less than starting
        assert abs(a["cpu_s_startup"] + a["cpu_s_steps"] - a["cpu_s"]) < 2 * tick
    assert summary["agents_cpu_s"]["startup"] == sum(a["cpu_s_startup"] for a in summary["agents"])
    assert summary["agents_cpu_s"]["steps"] == sum(a["cpu_s_steps"] for a in summary["agents"])
    assert "agent 1 | agent 1 first action: cpu_s" in out.stderr


def test_agents_of_two_codes_run_side_by_side_and_each_ones_cpu_is_read_over_the_same_window():
    run = bench_agent_ab.one_run(2, ROOT, ROOT, {"ZENOH_RUNTIME": "(rx: (worker_threads: 1))"}, 0.5, 1.0)
    assert len(run["a_cpu_s"]) == len(run["b_cpu_s"]) == 1
    assert all(0 < s < 2.0 for s in run["a_cpu_s"] + run["b_cpu_s"])  # busy answering, within one core's window
    assert run["b_over_a"] == run["b_cpu_s"][0] / run["a_cpu_s"][0]
