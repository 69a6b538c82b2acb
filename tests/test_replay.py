"""Recordings: golden files verify bit for bit, a change to the observation code is caught, files carry real schemas."""

import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_edit import rewrite
from procs import SHOAL

from replay.info import info
from replay.recording import read_recording
from replay.verify import verify
from simhub.errors import ShoalError
from simhub.wire.messages import MESSAGE_TYPES, SwarmState, decode_any
from simhub.wire.session import client_session

GOLDEN = Path(__file__).parent / "golden"
CLASSICAL = GOLDEN / "lockstep_3fish_classical.mcap"
DEFAULT = GOLDEN / "lockstep_4fish_default.mcap"


@pytest.mark.parametrize("path", [CLASSICAL, DEFAULT], ids=lambda p: p.name)
def test_a_golden_recording_verifies_bit_for_bit(path):
    verdict = verify(path)
    assert verdict.ok, verdict.first_divergence
    fish = 3 if path == CLASSICAL else 4
    assert verdict.checked == {"actions": 100 * fish, "links": 100 * fish, "states": 101, "observations": 100 * fish}


def test_a_deliberate_change_to_the_observation_code_makes_verify_fail(monkeypatch):
    import simhub.observation

    original = simhub.observation.FormationObserver.observe_planes  # what every observation goes through

    def nudged(self, poses):
        values, neighbours = original(self, poses)
        values[2] += 1e-9  # d_i off by 10 nm
        return values, neighbours

    monkeypatch.setattr(simhub.observation.FormationObserver, "observe_planes", nudged)
    verdict = verify(CLASSICAL)
    assert not verdict.ok
    d = verdict.first_divergence
    assert d["check"] == "simulator" and d["step"] == 0 and d["field"] == "values[2]"
    assert d["recorded"] != d["replayed"] and abs(d["recorded"] - d["replayed"]) < 1e-6


def test_another_policy_diverges_at_the_first_different_action():
    verdict = verify(CLASSICAL, policy="default")
    assert not verdict.ok and verdict.first_divergence["check"] == "controller"
    assert set(verdict.first_divergence) == {"check", "step", "fish", "field", "recorded", "replayed"}


def test_verify_on_the_command_line_exits_non_zero_on_divergence():
    out = subprocess.run([*SHOAL, "replay", "verify", str(CLASSICAL), "--policy", "default", "--json"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 1
    report = json.loads(out.stdout)
    assert report["ok"] is False and report["first_divergence"]["field"] in ("action", "cpg")
    ok = subprocess.run(
        [*SHOAL, "replay", "verify", str(CLASSICAL), "--json"], capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0 and json.loads(ok.stdout)["ok"] is True


def test_every_channel_carries_its_json_schema_and_every_message_fits_it():
    with open(DEFAULT, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            if channel.message_encoding != "json":
                continue  # Foxglove's scene and transform (protobuf): tests/test_scene.py checks them
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            assert json.loads(schema.data) == MESSAGE_TYPES[schema.name].json_schema()
        validators: dict[int, jsonschema.Draft202012Validator] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                data = json.loads(message.data)  # a plain JSON library reads every shoal message
                check = validators.setdefault(schema.id, jsonschema.Draft202012Validator(json.loads(schema.data)))
                check.validate(data)  # a maintained validator: each message fits the schema its channel carries
                assert decode_any(message.data).TYPE == schema.name
            assert message.publish_time > 0 and message.log_time > 0
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["shoal.run"]["policy"] == "default" and json.loads(metadata["shoal.hub"]["seed"]) == 1


def test_info_reports_the_run_and_its_error_rows():
    summary = info(CLASSICAL)
    assert summary["fish"] == [0, 1, 2] and summary["seed"] == 3 and summary["mode"] == "lockstep"
    assert summary["steps"] == 100 and summary["policy"] == "classical" and len(summary["formations"]) == 1
    from agents import ClassicalController
    from simhub import run_episode

    assert summary["results"] == run_episode(ClassicalController(), 3, 100, seed=3, radius_cm=80.0).rows()
    topics = {c["topic"]: c for c in summary["channels"]}
    assert topics["shoal/swarm/state"]["messages"] == 101 and topics["shoal/fish/1/action"]["messages"] == 100


def test_a_recording_of_another_observation_layout_is_named_not_diverged(tmp_path):
    other = tmp_path / "layout2.mcap"
    rewrite(CLASSICAL, other, lambda name, d: {**d, "layout": 2} if name == "shoal.FishObservation" else d)
    with pytest.raises(ShoalError, match="observation layout"):
        verify(other)


def test_a_changed_state_is_reported_with_step_fish_field_and_values(tmp_path):
    changed = tmp_path / "changed.mcap"

    def move(name, d):
        if name == "shoal.SwarmState" and d["step"] == 40:
            d["xy_cm"][1][0] += 1e-6
        return d

    rewrite(CLASSICAL, changed, move)
    d = verify(changed).first_divergence
    assert (d["check"], d["step"], d["fish"], d["field"]) == ("simulator", 40, 1, "xy_cm")


def test_not_mcap_and_truncated_files_get_one_line_pointing_to_recover(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(CLASSICAL.read_bytes()[:20_000])
    for path, what in ((junk, "not an MCAP file"), (cut, "recover")):
        out = subprocess.run([*SHOAL, "replay", "info", str(path)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and what in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_plot_writes_a_png_and_a_gif(tmp_path):
    out = subprocess.run(
        [*SHOAL, "replay", "plot", str(DEFAULT), "-o", str(tmp_path / "p.png"), "--gif", str(tmp_path / "p.gif")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "p.gif").read_bytes()[:6] == b"GIF89a"


def test_play_republishes_a_recording_in_order_with_filters(swarm):
    endpoint, _ = swarm
    got = []
    done = threading.Condition()
    with client_session(endpoint, "test") as session:

        def on_state(sample):
            with done:
                got.append(SwarmState.decode(sample.payload.to_bytes()).step)
                done.notify_all()

        session.declare_subscriber("shoal/swarm/state", on_state)
        out = subprocess.run([*SHOAL, "replay", "play", str(CLASSICAL), "--fast", "--keys", "shoal/swarm/*",
                              "--connect", endpoint], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert out.returncode == 0, out.stderr
        with done:
            done.wait_for(lambda: len(got) >= 101, timeout=10)
        assert got == list(range(101))
        rec = read_recording(CLASSICAL)
        obs = [e for e in rec.entries if e.topic == "shoal/fish/0/obs"]
        end_s = (obs[49].log_time_ns - rec.entries[0].log_time_ns) / 1e9  # just after fish 0's 50th observation
        half = subprocess.run([*SHOAL, "replay", "play", str(CLASSICAL), "--fast", "--keys", "shoal/fish/0/obs",
                               "--end", f"{end_s + 1e-6:.9f}", "--connect", endpoint], capture_output=True, text=True,
                              timeout=60)  # fmt: skip
        assert half.returncode == 0, half.stderr
        assert int(half.stdout.split()[1]) == 50


def test_a_lockstep_run_with_a_join_and_a_formation_change_verifies(swarm, tmp_path):
    endpoint, start = swarm
    path = tmp_path / "changes.mcap"
    recorder = start("record", "-o", str(path), "--connect", endpoint, "--meta", "policy=classical")
    assert recorder.ready.wait(15)
    # Runs until stopped, so that a third agent and `shoal formation` start mid-run however fast steps are.
    hub = start("hub", "--connect", endpoint, "--min-fish", "2", "--steps", "1000000", "--deadline", "5", "--json")
    for i in (0, 1):
        start("agent", "--id", str(i), "--policy", "classical", "--connect", endpoint)
    with client_session(endpoint, "test") as session:
        seen, joined = threading.Event(), threading.Event()

        def on_state(sample) -> None:
            seen.set()
            if 2 in SwarmState.decode(sample.payload.to_bytes()).fish:
                joined.set()

        session.declare_subscriber("shoal/swarm/state", on_state)
        assert seen.wait(20)
        start("agent", "--id", "2", "--policy", "classical", "--connect", endpoint)
        assert joined.wait(20)  # fish 2 swims before the formation changes
        form = subprocess.run([*SHOAL, "formation", "--radius", "65", "--connect", endpoint],
                              capture_output=True, text=True, timeout=30)  # fmt: skip
        assert form.returncode == 0, form.stderr  # it returns once a state shows the new formation
    assert hub.stop() == 0
    assert recorder.stop() == 0
    summary = info(path)
    assert summary["fish"] == [0, 1, 2] and len(summary["formations"]) >= 2
    verdict = verify(path)
    assert verdict.ok, verdict.first_divergence
    assert verdict.checked["states"] == len(read_recording(path).of_type("shoal.SwarmState")) > 2
    from replay.whatif import rerun  # whatif re-runs the join and the formation change as the hub did

    rec = read_recording(path)
    again = rerun(rec, {})
    assert [(s["fish"], s["xy_cm"], s["formation"]) for s in again] == [
        (s["fish"], s["xy_cm"], s["formation"]) for s in rec.of_type("shoal.SwarmState")
    ]


def test_a_killed_recorder_loses_at_most_about_a_second(swarm, tmp_path):
    endpoint, start = swarm
    path = tmp_path / "killed.mcap"
    recorder = start("record", "-o", str(path), "--connect", endpoint)
    assert recorder.ready.wait(15)
    start("hub", "--connect", endpoint, "--min-fish", "2", "--mode", "realtime")
    for i in (0, 1):
        start("agent", "--id", str(i), "--policy", "classical", "--connect", endpoint)
    with client_session(endpoint, "test") as session:
        states, cond = [], threading.Condition()

        def on_state(_sample) -> None:
            with cond:
                states.append(time.time())
                cond.notify_all()

        session.declare_subscriber("shoal/swarm/state", on_state)
        with cond:
            assert cond.wait_for(lambda: states and states[-1] - states[0] >= 3.0, timeout=30)
        killed_at = time.time()
        os.kill(recorder.popen.pid, signal.SIGKILL)
        recorder.popen.wait(10)
    with pytest.raises(ShoalError, match="recover"):
        read_recording(path)
    fixed = tmp_path / "fixed.mcap"
    out = subprocess.run([*SHOAL, "replay", "recover", str(path), "-o", str(fixed)], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert out.returncode == 0, out.stderr
    kept = read_recording(fixed)
    last = kept.entries[-1].log_time_ns / 1e9
    assert killed_at - last < 1.6, f"lost {killed_at - last:.2f} s"
    assert len(kept.of_type("shoal.SwarmState")) > 40
    assert "shoal.run" in kept.metadata and "rebuilt" in kept.metadata["shoal.hub"]  # the summary rebuilt
    assert json.loads(kept.metadata["shoal.hub"]["step"]) == kept.of_type("shoal.SwarmState")[-1]["step"]
    assert "the hub summary rebuilt" in out.stdout
    shutil.copy(fixed, tmp_path / "again.mcap")
    assert info(tmp_path / "again.mcap")["mode"] == "realtime"
