"""The recorder's counts add up, and it finishes its file and exits within its deadline after SIGTERM."""

import signal
import time
from pathlib import Path

from mcap.reader import make_reader
from procs import free_endpoint

from replay.recorder import SHUTDOWN_S, Recorder
from replay.recording import read_recording

GOLDEN = Path(__file__).parent / "golden" / "lockstep_4fish_default.mcap"


def test_the_counts_add_up_with_the_foxglove_channels(tmp_path):
    path = tmp_path / "counts.mcap"
    recorder = Recorder(path)
    source = read_recording(GOLDEN)
    fed = [e for e in source.entries if e.schema and e.schema.startswith("shoal.")][:300]
    for e in fed:
        recorder.write(e.topic, e.data, e.log_time_ns)
    summary = recorder.finish()
    states = sum(1 for e in fed if e.schema == "shoal.SwarmState")
    assert summary["received"] == len(fed) and summary["drawn"] >= states > 0
    assert summary["messages"] == summary["received"] + summary["drawn"] == sum(summary["by_key"].values())
    with open(path, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == summary["messages"] and stats.channel_count == summary["channels"]


def test_sigterm_finishes_the_file_and_exits_within_the_deadline_even_with_the_router_gone(procs, tmp_path):
    endpoint = free_endpoint()
    router = procs("router", "--listen", endpoint)
    assert router.ready.wait(15)
    start = procs
    path = tmp_path / "term.mcap"
    recorder = start("record", "-o", str(path), "--connect", endpoint)
    assert recorder.ready.wait(15)
    start("formation", "--radius", "65", "--connect", endpoint).popen.wait(30)
    router.popen.kill()
    router.popen.wait(10)
    time.sleep(0.5)
    signalled = time.monotonic()
    recorder.popen.send_signal(signal.SIGTERM)
    assert recorder.popen.wait(20) == 0
    took = time.monotonic() - signalled
    assert took < SHUTDOWN_S + 1.5, f"exited {took:.2f} s after SIGTERM"  # + interpreter teardown on a busy machine
    rec = read_recording(path)  # whole: footer and summary written
    assert any(e.schema == "shoal.Formation" for e in rec.entries)
    line = next(line for line in recorder.lines if line.startswith("recorded "))
    assert "received" in line and "shoal.run" in rec.metadata
