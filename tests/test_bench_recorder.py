"""benchmarks/bench_recorder.py: its bare subscriber and `shoal record` count the same messages of one tiny run."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_recorder  # noqa: E402


def test_the_bare_subscriber_and_the_recorder_each_count_every_message_of_the_same_publishers(tmp_path):
    cycle = tmp_path / "cycle.json"
    cycle.write_text(json.dumps(bench_recorder.payload_cycle(steps=2)))
    steps = 15  # 315 messages: 10 observations, 10 actions and a state a step
    bare = bench_recorder.throughput_run("bare", steps, cycle, 1, tmp_path)
    recorded = bench_recorder.throughput_run("recorder", steps, cycle, 2, tmp_path)  # the fish shared by two
    for run in (bare, recorded):
        assert run["published"] == steps * 21
        assert run["received"] == run["published"] and run["dropped"] == 0
        assert run["received_per_s"] > 0 and run["cpu_us_per_message"]["receiver"] > 0
    assert bare["shoal_modules_in_bare_children"] == recorded["shoal_modules_in_bare_children"] == []
    assert recorded["written_per_s"] <= recorded["received_per_s"]
    assert list(tmp_path.glob("*.mcap")) == []  # each run's recording removed once counted


def test_a_py_spy_profile_is_summarised_by_thread_self_and_inclusive_share(tmp_path):
    stacks = tmp_path / "stacks.txt"
    stacks.write_text("main;drain (r.py:1);write (r.py:2) 3\nmain;drain (r.py:1) 1\nzenoh;on_sample (r.py:9) 4\n")
    got = bench_recorder.summarise_profile(stacks)
    assert got["samples"] == 8
    assert got["threads"] == [["main", 0.5], ["zenoh", 0.5]]
    assert dict(map(tuple, got["self"])) == {
        "on_sample (r.py:9)": 0.5,
        "write (r.py:2)": 0.375,
        "drain (r.py:1)": 0.125,
    }
    assert dict(map(tuple, got["inclusive"]))["drain (r.py:1)"] == 0.5


def test_each_recording_arm_of_the_cost_pairs_records_every_state(tmp_path):
    for arm in bench_recorder.RECORD_ARMS:
        row = bench_recorder.launch_run(arm, 3, 30, "classical", tmp_path)
        assert row["steps"] == 30 and row["states_lost"] == 0 and row["messages_recorded"] > 30 * 7
        assert ("recorder" in row["cpu_s"]) == (arm == "record-process")
    assert list(tmp_path.glob("*.mcap")) == []
