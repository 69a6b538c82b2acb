"""The `shoal` command as a user runs it: real subprocesses, real files."""

import json
import shutil
import subprocess
import sys

import pytest

SHOAL = [shutil.which("shoal")] if shutil.which("shoal") else [sys.executable, "-m", "shoal.cli"]
ROW_KEYS = {"fish", "window", "err_t", "err_f", "err_t_rms", "err_f_rms", "collisions"}


def shoal(*args, cwd=None):
    return subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_help_lists_the_subcommands():
    out = shoal("--help")
    assert out.returncode == 0
    assert "sim" in out.stdout and "demo" in out.stdout


def test_sim_json_prints_one_row_per_window():
    out = shoal(
        "sim", "--fish", "4", "--policy", "classical", "--steps", "400", "--seed", "3", "--radius", "80", "--json"
    )
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["results"]
    assert [r["window"] for r in rows] == ["full", "steady"]
    assert all(set(r) == ROW_KEYS and r["fish"] == 4 for r in rows)
    assert rows[1]["err_t_rms"] < rows[0]["err_t_rms"]  # the transient is in the full window only


def test_sim_is_deterministic_across_processes():
    a = shoal("sim", "--seed", "9", "--steps", "200", "--json")
    b = shoal("sim", "--seed", "9", "--steps", "200", "--json")
    assert a.returncode == 0 and a.stdout == b.stdout


def test_sim_table_and_plot(tmp_path):
    png = tmp_path / "run.png"
    out = shoal("sim", "--fish", "3", "--steps", "300", "--slots", "isosceles_right", "--plot", str(png))
    assert out.returncode == 0, out.stderr
    assert "steady" in out.stdout and "err_t_rms" in out.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_runs_the_main_job_and_says_what_it_is(tmp_path):
    out = shoal("demo", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "4 agent processes" in out.stdout and "shoal launch --fish 4" in out.stdout
    assert "1500 steps, lockstep" in out.stdout and "steady" in out.stdout and "peak RSS MB" in out.stdout
    assert str(tmp_path / "shoal-demo.png") in out.stdout
    assert (tmp_path / "shoal-demo.png").stat().st_size > 10_000
    assert "agent 3 |" in out.stderr  # each process's log, prefixed
    assert (tmp_path / "shoal-demo.mcap").stat().st_size > 100_000
    check = shoal("replay", "verify", "shoal-demo.mcap", "--json", cwd=tmp_path)
    assert check.returncode == 0 and json.loads(check.stdout)["checked"]["states"] == 1501


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--radius", "0"], "radius_cm must be a finite number > 0, got 0.0"),
        (["--fish", "1"], "number of fish must be an integer >= 2, got 1"),
        (["--fish", "3", "--slots", "0,90"], "slot list must have one angle per fish (3), got 2"),
        (["--steps", "0"], "steps must be an integer >= 1, got 0"),
        (["--policy", "nope"], "policy must be one of classical, default, mixed, explore or a policy file, got 'nope'"),
        (["--radius", "nan"], "radius_cm must be a finite number > 0, got nan"),
        (["--slots", "a,b"], "expected a preset"),
        (["--dynamics", "euler"], "dynamics must be table, cpg, reference, reference-b or learned:MODEL, got 'euler'"),
    ],
)
def test_bad_input_is_one_line_and_a_non_zero_exit(args, message):
    out = shoal("sim", *args)
    assert out.returncode == 2
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
