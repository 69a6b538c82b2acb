"""Debugging a run from its recording: errors per fish, one fish step by step, what-if, compare, info's findings."""

import json
import math
import subprocess
from pathlib import Path

import pytest
from mcap.writer import Writer
from procs import SHOAL

from replay.errors import errors
from replay.info import info
from replay.recording import read_recording
from replay.show import show
from simhub.actions import STOP, action
from simhub.errors import ShoalError
from simhub.observation import OBS_FIELDS

GOLDEN = Path(__file__).parent / "golden"
CLASSICAL = GOLDEN / "lockstep_3fish_classical.mcap"
DEFAULT = GOLDEN / "lockstep_4fish_default.mcap"
CENTRE, R_C = (150.0, 100.0), 80.0
STRAIGHT = 7  # middle/straight


def _pose(k: int) -> tuple[list, list]:
    """Fish 0 on the circle, fish 1 at the left wall (70 cm outside), fish 2 on the circle until step 15, then beside
    fish 0 (a near-collision)."""
    a2 = 2 * math.pi / 3
    fish2 = [CENTRE[0] + R_C * math.cos(a2), CENTRE[1] + R_C * math.sin(a2)] if k < 15 else [CENTRE[0] + R_C, 105.0]
    return [[CENTRE[0] + R_C, 100.0], [0.0, 100.0], fish2], [math.pi / 2, 0.0, 0.0]


def _write_recording(path: Path, mode: str = "realtime", version: int = 1, steps: int = 20) -> Path:
    """A small hand-made recording with known geometry: 3 fish, fish 2 late at steps 5 and 6."""
    formation = {"centre_cm": list(CENTRE), "radius_cm": R_C, "slots_rad": [0.0, 2.0944, 4.1888], "name": "equal"}
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="shoal")
        channels = {}

        def put(topic: str, kind: str, msg: dict, k: int) -> None:
            if topic not in channels:
                sid = writer.register_schema(kind, "jsonschema", b"{}")
                channels[topic] = writer.register_channel(topic, "json", sid)
            writer.add_message(channels[topic], (k + 1) * 40_000_000, json.dumps(msg).encode(), (k + 1) * 40_000_000)

        for k in range(steps + 1):
            xy, heading = _pose(k)
            late = [2] if k in (5, 6) else []
            acts = None if k == steps else [STRAIGHT, STRAIGHT, STOP if late else STRAIGHT]
            obs = {
                "type": "shoal.FishObservation",
                "version": version,
                "fish": 0,
                "step": k,
                "stamp": 1.0,
                "layout": 1,
                "values": [0.1 * (j + 1) for j in range(11)],
                "neighbours": [2, 1],
            }
            put("shoal/fish/0/obs", "shoal.FishObservation", obs, k)
            if acts is not None:
                act = {
                    "type": "shoal.FishAction",
                    "version": version,
                    "fish": 0,
                    "step": k,
                    "stamp": 1.0,
                    "action": STRAIGHT,
                    "cpg": {},
                    "source": "policy",
                }
                put("shoal/fish/0/action", "shoal.FishAction", act, k)
            state = {
                "type": "shoal.SwarmState",
                "version": version,
                "step": k,
                "stamp": 1.0,
                "seed": 5,
                "mode": mode,
                "fish": [0, 1, 2],
                "xy_cm": xy,
                "heading_rad": heading,
                "action": acts,
                "late": late,
                "formation": formation,
            }
            put("shoal/swarm/state", "shoal.SwarmState", state, k)
        writer.add_metadata("shoal.run", {"policy": "classical", "seed": "5", "mode": mode})
        writer.finish()
    return path


@pytest.fixture
def made(tmp_path):
    return _write_recording(tmp_path / "made.mcap")


def test_errors_per_fish_name_the_wall_the_reach_and_the_near_collision(made):
    out = errors(made, "steady")
    assert out["window_steps"] == [11, 20]
    rows = {r["id"]: r for r in out["fish"]}
    assert rows[0]["err_t"] == pytest.approx(0.0, abs=1e-18) and rows[0]["wall_steps"] == 0
    off = rows[1]
    assert off["worst_d_cm"] == pytest.approx(-70.0) and off["first_off_step"] == 11
    assert off["wall_steps"] == 10 and off["beyond_r_e_steps"] == 10 and off["err_t"] == pytest.approx(4900.0)
    assert [rows[i]["near_collisions"] for i in (0, 1, 2)] == [1, 0, 1]
    assert out["swarm"]["collisions"] == 1 and out["swarm"]["fish"] == 3
    full = {r["id"]: r for r in errors(made, "full")["fish"]}
    assert full[2]["near_collisions"] == 1 and full[1]["first_off_step"] == 1


def test_per_fish_errors_average_to_the_swarm_row_of_every_other_command():
    for path in (CLASSICAL, DEFAULT):
        out = errors(path, "steady")
        n = len(out["fish"])
        assert sum(r["err_t"] for r in out["fish"]) / n == pytest.approx(out["swarm"]["err_t"], rel=1e-12)
        assert sum(r["err_f"] for r in out["fish"]) / n == pytest.approx(out["swarm"]["err_f"], rel=1e-12)
        assert out["swarm"] == next(r for r in info(path, reference=False)["results"] if r["window"] == "steady")


def test_show_names_each_observation_the_action_and_a_late_safe_stop(made):
    rows = show(made, 2, from_s=0.2, to_s=0.24)["rows"]
    assert [r["step"] for r in rows] == [5, 6]
    assert all(r["late"] and r["source"] == "safe stop (late)" and r["action_name"] == "safe_stop" for r in rows)
    mine = show(made, 0, every=5)["rows"]
    assert [r["step"] for r in mine] == [0, 5, 10, 15, 20]
    first = mine[0]
    assert list(first["obs"]) == list(OBS_FIELDS) and first["obs"]["d_i"] == pytest.approx(0.3)
    assert first["action_name"] == action(STRAIGHT).name == "middle/straight" and first["source"] == "policy"
    assert mine[-1]["action"] is None and first["neighbours"] == [2, 1]
    assert first["d_i_cm"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ShoalError, match=r"fish 7 is not in .* its fish are \[0, 1, 2\]"):
        show(made, 7)
    with pytest.raises(ShoalError, match="no recorded state between 9"):
        show(made, 0, from_s=9.0)


def test_info_lists_what_is_abnormal(made):
    summary = info(made)
    assert summary["worst_fish"]["id"] == 1 and summary["late"]["fish_steps"] == 2
    notes = " | ".join(summary["abnormal"])
    assert "fish 1 is off the circle" in notes and "2 late (step, fish) pairs" in notes
    assert summary["reference"] is None  # a realtime run has no on-the-spot reference
    assert summary["streams"] == {
        "0": "classical (one rule, no streams)",
        "1": "classical (one rule, no streams)",
        "2": "classical (one rule, no streams)",
    }


def test_a_classical_recording_is_its_own_reference_and_the_shipped_policy_names_its_streams():
    summary = info(CLASSICAL)
    steady = next(r for r in summary["results"] if r["window"] == "steady")
    assert {k: steady[k] for k in ("err_t", "err_f", "collisions")} == {
        k: summary["reference"][k] for k in ("err_t", "err_f", "collisions")
    }
    assert not any("classical" in note for note in summary["abnormal"])  # it is its own reference
    streams = info(DEFAULT, reference=False)["streams"]
    assert set(streams) == {"0", "1", "2", "3"} and all("stream" in s for s in streams.values())


def test_whatif_without_a_change_is_the_recording_and_a_swap_changes_the_swapped_fish():
    from replay.whatif import rerun, whatif

    rec = read_recording(DEFAULT)
    again = rerun(rec, {})
    recorded = rec.of_type("shoal.SwarmState")
    assert [(s["xy_cm"], s["heading_rad"], s["action"]) for s in again] == [
        (s["xy_cm"], s["heading_rad"], s["action"]) for s in recorded
    ]
    same = whatif(None, {1: "default"}, recording=rec)
    assert same["recorded"] == same["whatif"]
    swapped = whatif(None, {1: "classical"}, recording=rec)
    assert swapped["whatif"]["fish"][1]["err_t"] != swapped["recorded"]["fish"][1]["err_t"]
    assert swapped["policies"] == {"1": "classical"}


def test_compare_with_the_recorded_policy_agrees_everywhere_and_with_another_does_not():
    from replay.whatif import compare

    own = compare(CLASSICAL, "classical")
    for row in own["fish"]:
        assert row["all"]["agree"] == 1.0 and row["all"]["steps"] == 100 and row["all"]["turn_bias"] == 0.0
        assert sum(row[r]["steps"] for r in ("on_circle", "off_circle", "beyond_r_e")) == 100
    other = compare(CLASSICAL, "default")
    assert min(row["all"]["agree"] for row in other["fish"]) < 1.0


def test_whatif_refuses_a_realtime_run_and_an_old_protocol_in_one_line(made, tmp_path):
    out = subprocess.run(
        [*SHOAL, "replay", "whatif", str(made), "--fish", "1", "--policy", "classical"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "realtime run" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    old = _write_recording(tmp_path / "old.mcap", version=0)
    out = subprocess.run([*SHOAL, "replay", "errors", str(old)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "protocol version [0]" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = subprocess.run(
        [*SHOAL, "replay", "whatif", str(DEFAULT), "--fish", "1", "--fish", "2", "--policy", "x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "one --policy per --fish" in out.stderr


def test_the_debugging_commands_on_the_command_line(tmp_path):
    """The commands of docs/debugging.md, in the order a user runs them, on a small recording."""

    def run(*args: str) -> str:
        out = subprocess.run([*SHOAL, "replay", *args], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        return out.stdout

    summary = json.loads(run("info", str(DEFAULT), "--json"))
    assert summary["reference"]["policy"] == "classical" and summary["worst_fish"]["id"] in (0, 1, 2, 3)
    rows = json.loads(run("errors", str(DEFAULT), "--per-fish", "--json"))
    worst = max(rows["fish"], key=lambda r: r["err_t"])["id"]
    assert worst == summary["worst_fish"]["id"]
    assert "fish" not in json.loads(run("errors", str(DEFAULT), "--json"))
    text = run("show", str(DEFAULT), "--fish", str(worst), "--from", "1", "--to", "1.2")
    assert len(text.strip().splitlines()) == 2 + 6 and "alpha_i" in text  # header lines + steps 25..30
    png = tmp_path / "whatif.png"
    text = run("whatif", str(DEFAULT), "--fish", str(worst), "--policy", "classical", "--plot", str(png))
    assert png.stat().st_size > 10_000 and "swarm whatif" in text and "classical" in text
    text = run("compare", str(DEFAULT), "--policy", "classical")
    assert "on_circle" in text and len(text.strip().splitlines()) == 4 + 4
