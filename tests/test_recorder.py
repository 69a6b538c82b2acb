"""The recorder's counts add up, and it finishes its file and exits within its deadline after SIGTERM."""

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from procs import SHOAL, free_endpoint, wait_until

from replay.recorder import SHUTDOWN_S, Recorder, limit_malloc_arenas
from replay.recording import read_recording
from replay.verify import verify
from simhub.errors import ShoalError
from simhub.wire.messages import MESSAGE_TYPES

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
    assert summary["received"] == len(fed) and 0 < summary["drawn"] < states  # scenes at most SCENE_HZ of log time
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


def test_chunks_close_at_the_flush_interval_and_a_bad_one_is_a_one_line_error(tmp_path):
    """Each drain after flush_s closes a chunk (one chunk index each in the summary); --flush-s must be > 0."""
    fed = [e for e in read_recording(GOLDEN).entries if e.schema == "shoal.SwarmState"][:40]
    chunks = {}
    for flush_s in (1e-9, 1e9):
        path = tmp_path / f"flush-{flush_s:g}.mcap"
        recorder = Recorder(path, flush_s=flush_s)
        for e in fed:
            recorder.write(e.topic, e.data, e.log_time_ns)
            recorder.drain()
        recorder.finish()
        with open(path, "rb") as f:
            chunks[flush_s] = len(make_reader(f).get_summary().chunk_indexes)
    assert chunks[1e-9] >= len(fed) and chunks[1e9] == 1
    with pytest.raises(ShoalError, match=r"--flush-s must be > 0 s, got -1"):
        Recorder(tmp_path / "bad.mcap", flush_s=-1)
    out = subprocess.run([*SHOAL, "record", "-o", str(tmp_path / "x.mcap"), "--flush-s", "0"], capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert out.returncode == 2 and out.stderr.strip() == "shoal record: error: --flush-s must be > 0 s, got 0.0"
    assert limit_malloc_arenas()  # glibc here: the cap the recorder sets is accepted


def test_every_message_comes_back_byte_for_byte_and_one_of_no_known_type_gets_the_unchecked_schema(tmp_path):
    """The SDK's writer keeps each message's bytes, key and log time, in order; publish_time is the log time."""
    path = tmp_path / "round.mcap"
    recorder = Recorder(path, scene_hz=0)
    fed = [(e.topic, e.data, e.log_time_ns) for e in read_recording(GOLDEN).entries if e.schema.startswith("shoal.")]
    bad = ("shoal/fish/0/action", b'{"type":"shoal.NoSuchThing","x":1}', fed[10][2])
    fed.insert(11, bad)
    for topic, data, log_time_ns in fed:
        recorder.write(topic, data, log_time_ns)
    recorder.finish()
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "shoal"
        summary = reader.get_summary()
        got = [(c.topic, bytes(m.data), m.log_time, m.publish_time, s.name if s else None)
               for s, c, m in reader.iter_messages(log_time_order=False) if not c.topic.startswith("/")]  # fmt: skip
    assert [(t, d, lt) for t, d, lt, _, _ in got] == fed
    assert all(pt == lt for _, _, lt, pt, _ in got)
    assert got[11][4] == "shoal.Unchecked" and {g[4] for g in got[:11]} <= set(MESSAGE_TYPES)
    unchecked = [s for s in summary.schemas.values() if s.name == "shoal.Unchecked"]
    assert len(unchecked) == 1 and unchecked[0].data == b"{}"
    assert len(summary.chunk_indexes) >= 1 and summary.statistics.message_count == len(got) + recorder.drawn


@pytest.mark.parametrize("where", ["router", "process"])
def test_a_launch_records_on_the_router_s_own_session_or_in_a_process_and_both_verify(tmp_path, where):
    path = tmp_path / f"{where}.mcap"
    out = subprocess.run([*SHOAL, "launch", "--fish", "3", "--policy", "classical", "--steps", "60", "--seed", "2",
                          "--record", str(path), "--record-in", where, "--json"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    assert ("recorder" in summary["cpu_s"]) == (where == "process")  # in the router, its CPU is the router's
    rec = read_recording(path)
    assert rec.metadata["shoal.run"].get("recorded_by") == ("shoal router" if where == "router" else None)
    assert rec.metadata["shoal.run"]["launched_by"] == "shoal launch"
    assert verify(path).ok
    observations = [e for e in rec.entries if e.schema == "shoal.FishObservation"]
    assert len(observations) == 3 * 60
    lags_s = [(e.log_time_ns - e.json()["stamp"] * 1e9) / 1e9 for e in observations]
    assert 0 <= min(lags_s) and max(lags_s) < 1.0  # log_time: when the router had it, after the hub stamped it


def test_recording_options_on_a_router_without_record_are_a_one_line_error():
    out = subprocess.run([*SHOAL, "router", "--meta", "a=b", "--scene-hz", "5"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert out.returncode != 0
    assert (
        out.stderr.strip()
        .splitlines()[-1]
        .endswith("--meta, --scene-hz only go with --record FILE: the router records nothing without it")
    )


def test_sigterm_finishes_the_file_within_the_deadline_while_the_swarm_goes_on_publishing(procs, tmp_path):
    from simhub.wire.session import client_session

    endpoint = free_endpoint()
    assert procs("router", "--listen", endpoint).ready.wait(15)
    path = tmp_path / "busy.mcap"
    recorder = procs("record", "-o", str(path), "--connect", endpoint)
    assert recorder.ready.wait(15)
    flooding, sent = threading.Event(), [0]
    payload = read_recording(GOLDEN).of_type("shoal.SwarmState")[0]

    def flood() -> None:
        with client_session(endpoint, "flood") as session:
            pub = session.declare_publisher("shoal/swarm/state")
            data = json.dumps(payload).encode()
            while not flooding.is_set():
                pub.put(data)
                sent[0] += 1
            pub.undeclare()

    thread = threading.Thread(target=flood)
    thread.start()
    try:
        wait_until(lambda: sent[0] > 2000, 20, "the flood to start")
        signalled = time.monotonic()
        recorder.popen.send_signal(signal.SIGTERM)
        assert recorder.popen.wait(20) == 0
        took = time.monotonic() - signalled
    finally:
        flooding.set()
        thread.join(10)
    # The flood's publisher and the router take the cores the recorder's teardown needs (3.6 s once, with two
    # trainings beside the suite); a drain-until-empty loop never exits at all (the wait above fails at 20 s).
    assert took < SHUTDOWN_S + 3.0, f"exited {took:.2f} s after SIGTERM with messages still arriving"
    assert len(read_recording(path).of_type("shoal.SwarmState")) > 0  # whole: footer and summary written
