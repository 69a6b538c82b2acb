"""verify checks the link (the hub applied what the fish sent) and gives an honest verdict: ok, partial, diverged."""

import json
import subprocess
from pathlib import Path

from mcap_edit import rewrite
from procs import SHOAL

from replay.info import info
from replay.verify import stored_verdict, verify

GOLDEN = Path(__file__).parent / "golden"
DEFAULT = GOLDEN / "lockstep_4fish_default.mcap"


def test_a_golden_recording_checks_every_link_and_is_ok():
    verdict = verify(DEFAULT)
    assert verdict.verdict == "ok" and verdict.exit_code == 0 and verdict.skipped == []
    assert verdict.checked["links"] == verdict.checked["actions"] == 400


def test_an_applied_action_that_no_fish_sent_is_a_link_divergence(tmp_path):
    def swap(name, d):
        if name == "shoal.SwarmState" and d["step"] == 30:
            d["action"][1] = (d["action"][1] + 1) % 15
        return d

    changed = rewrite(DEFAULT, tmp_path / "applied.mcap", swap)
    d = verify(changed).first_divergence
    assert (d["check"], d["step"], d["fish"], d["field"]) == ("link", 30, 1, "action")
    assert d["replayed"] != [d["recorded"]]


def test_a_changed_action_without_metadata_is_caught_not_called_ok(tmp_path):
    def nudge(name, d):
        if name == "shoal.FishAction" and d["fish"] == 2 and d["step"] == 40:
            d["action"] = (d["action"] + 3) % 15
        return d

    bare = rewrite(DEFAULT, tmp_path / "bare.mcap", lambda name, d: d, keep_metadata=False)
    verdict = verify(bare)
    assert verdict.verdict == "partial" and [s["check"] for s in verdict.skipped] == ["controllers"]
    assert "--policy" in verdict.skipped[0]["why"]
    changed = rewrite(DEFAULT, tmp_path / "changed.mcap", nudge, keep_metadata=False)
    d = verify(changed).first_divergence
    assert (d["check"], d["step"], d["fish"]) == ("link", 40, 2)
    out = subprocess.run([*SHOAL, "replay", "verify", str(bare), "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 3 and json.loads(out.stdout)["verdict"] == "partial"
    out = subprocess.run([*SHOAL, "replay", "verify", str(bare), "--policy", "default"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert out.returncode == 0 and out.stdout.startswith("OK")
    stored = stored_verdict(bare)
    assert stored["verdict"] == "ok" and stored["current"]
    assert info(bare, reference=False)["verify"]["verdict"] == "ok"
    bare.write_bytes(changed.read_bytes())
    assert stored_verdict(bare)["current"] is False  # the file changed since its verify


def test_a_realtime_run_checks_the_link_and_is_partial(tmp_path):
    path = tmp_path / "rt.mcap"
    run = subprocess.run([*SHOAL, "launch", "--fish", "3", "--mode", "realtime", "--duration", "3", "--policy",
                          "classical", "--record", str(path)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stderr
    verdict = verify(path)
    assert verdict.verdict == "partial", verdict.format()
    assert [s["check"] for s in verdict.skipped] == ["simulator"] and verdict.checked["links"] > 100


def test_bad_recordings_get_one_line_naming_what_is_wrong_and_what_to_do(tmp_path):
    empty = rewrite(DEFAULT, tmp_path / "empty.mcap",
                    lambda name, d: None if name in ("shoal.SwarmState", "shoal.FishObservation") else d)  # fmt: skip
    old = rewrite(
        DEFAULT, tmp_path / "old.mcap", lambda name, d: {**d, "version": 0} if name == "shoal.SwarmState" else d
    )
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(DEFAULT.read_bytes()[:15_000])
    for path, what in ((empty, "nothing to verify"), (old, "protocol version [0]"), (junk, "not an MCAP file"),
                       (cut, "shoal replay recover")):  # fmt: skip
        out = subprocess.run([*SHOAL, "replay", "verify", str(path)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and what in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
