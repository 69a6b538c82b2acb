"""`shoal train`, `shoal eval` and `shoal reproduce` as a user runs them (tiny budgets)."""

import json
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("torch", reason="shoal train needs torch (the dev extra installs it)")

SHOAL = [shutil.which("shoal")] if shutil.which("shoal") else [sys.executable, "-m", "shoal.cli"]
ROW_KEYS = {"fish", "window", "err_t", "err_f", "err_t_rms", "err_f_rms", "collisions", "policy", "episodes"}


def shoal(*args, cwd=None, timeout=300):
    return subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_train_then_eval_the_exported_policy(tmp_path):
    out = tmp_path / "run"
    done = shoal(
        "train",
        "--algo",
        "dqn",
        "--fish",
        "3",
        "--episodes",
        "16",
        "--seed",
        "2",
        "--out",
        str(out),
        "--set",
        "warmup=500",
    )
    assert done.returncode == 0, done.stderr
    assert {"train.csv", "curve.png", "checkpoint.pt", "policy.npz", "settings.json"} <= {p.name for p in out.iterdir()}
    again = shoal("train", "--algo", "dqn", "--episodes", "16", "--out", str(out))
    assert again.returncode == 2 and "already holds a training run" in again.stderr
    ev = shoal(
        "eval", "--policy", str(out / "policy.npz"), "--fish", "4", "--episodes", "2", "--steps", "100", "--json"
    )
    assert ev.returncode == 0, ev.stderr
    rows = json.loads(ev.stdout)["results"]
    assert [(r["fish"], r["window"]) for r in rows] == [(4, "full"), (4, "steady")]
    for r in rows:
        assert ROW_KEYS <= set(r) and r["episodes"] == 2
        assert all(f"{k}_std" in r for k in ("err_t", "err_f", "err_t_rms", "err_f_rms"))


def test_eval_of_the_shipped_default_and_classical_prints_a_table():
    ev = shoal("eval", "--policy", "default", "--fish", "4", "--episodes", "2", "--steps", "100")
    assert ev.returncode == 0, ev.stderr
    assert "steady" in ev.stdout and "+-" in ev.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--algo", "qmix", "--out", "x"], "invalid choice: 'qmix'"),
        (["train", "--algo", "vdn", "--out", "x", "--episodes", "0"], "episodes must be an integer >= 1, got 0"),
        (["train", "--algo", "vdn", "--out", "x", "--set", "colour=1"], "unknown vdn hyperparameter(s) ['colour']"),
        (["train", "--algo", "vdn", "--out", "nowhere", "--resume"], "cannot resume: no checkpoint"),
        (["eval", "--policy", "missing.npz"], "policy must be one of classical, default or a policy file"),
    ],
)
def test_bad_input_is_one_line_and_a_non_zero_exit(args, message, tmp_path):
    out = shoal(*args, cwd=tmp_path)
    assert out.returncode == 2
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_reproduce_writes_the_table_and_the_reward_figure(tmp_path):
    out = tmp_path / "repro"
    done = shoal(
        "reproduce",
        "--seeds",
        "1",
        "--episodes",
        "16",
        "--eval-episodes",
        "1",
        "--algo",
        "vdn",
        "--algo",
        "ddpg",
        "--out",
        str(out),
        "--workers",
        "2",
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    table = (out / "table2.md").read_text()
    assert "| vdn |" in table and "| ddpg |" in table and "| classical |" in table and "0.61 +- 0.58" not in table
    summary = json.loads((out / "table2.json").read_text())
    assert set(summary["table"]) == {"vdn", "ddpg", "classical"} and summary["wall_s"] > 0
    assert summary["paper"]["c2vdn"]["4"]["err_t"] == 0.61
    assert (out / "training_reward.png").read_bytes()[:4] == b"\x89PNG"
