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
        "--set",
        "select_every=0",
    )
    assert done.returncode == 0, done.stderr
    assert {"train.csv", "curve.png", "checkpoint.pt", "policy.npz", "settings.json"} <= {p.name for p in out.iterdir()}
    assert "note: the time budget" not in done.stdout  # every episode ran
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


def test_a_run_the_time_budget_cuts_short_says_so_and_resumes_with_a_larger_one(tmp_path):
    out = tmp_path / "run"
    args = ("train", "--algo", "dqn", "--episodes", "32", "--envs", "16", "--out", str(out), "--set", "warmup=500",
            "--set", "select_every=0")  # fmt: skip
    cut = shoal(*args, "--time-budget", "0.001")
    assert cut.returncode == 0, cut.stderr
    assert "note: the time budget (0.001 s) ended training at 16 of 32 episodes" in cut.stdout
    more = shoal(*args, "--time-budget", "600", "--resume")
    assert more.returncode == 0, more.stderr
    assert "trained dqn: 32 episodes" in more.stdout and "note: the time budget" not in more.stdout


def test_a_run_can_start_from_another_runs_checkpoint_in_another_model(tmp_path):
    import numpy as np

    first, second = tmp_path / "first", tmp_path / "second"
    common = ("train", "--algo", "dqn", "--episodes", "16", "--set", "warmup=500", "--set", "select_every=0")
    assert shoal(*common, "--out", str(first)).returncode == 0
    # No learning step (the warm-up is never reached): the exported networks are the ones started from.
    done = shoal("train", "--algo", "dqn", "--episodes", "16", "--set", "warmup=1000000", "--set", "select_every=0",
                 "--dynamics", "reference",
                 "--init", str(first / "checkpoint.pt"), "--out", str(second))  # fmt: skip
    assert done.returncode == 0, done.stderr
    with np.load(first / "policy.npz") as a, np.load(second / "policy.npz") as b:
        weights = [k for k in a.files if k != "meta"]
        assert weights and all(np.array_equal(a[k], b[k]) for k in weights)
    other = shoal("train", "--algo", "vdn", "--episodes", "16", "--init", str(first / "checkpoint.pt"),
                  "--out", str(tmp_path / "third"))  # fmt: skip
    assert other.returncode == 2 and "is for algo='dqn', not 'vdn'" in other.stderr


def test_a_run_can_start_from_a_shipped_policy_file_and_refuses_what_it_cannot_fine_tune(tmp_path):
    import numpy as np

    from agents.registry import DEFAULT_POLICY, MIXED_POLICY

    # No learning step: the networks exported are the shipped policy's, bit for bit (value network included).
    done = shoal("train", "--algo", "c2vdn", "--episodes", "16", "--set", "warmup=1000000", "--set", "select_every=0",
                 "--set", "mixed_fish=0", "--init", "mixed", "--out", str(tmp_path / "a"))  # fmt: skip
    assert done.returncode == 0, done.stderr
    with np.load(MIXED_POLICY) as a, np.load(tmp_path / "a" / "policy.npz") as b:
        weights = [k for k in a.files if k != "meta"]
        assert any(k.startswith("value/") for k in weights)
        assert all(np.array_equal(a[k], b[k]) for k in weights)
    for algo, message in (("vdn", "a c2vdn policy, not vdn"), ("ddpg", "a c2vdn policy, not ddpg")):
        refused = shoal("train", "--algo", algo, "--episodes", "16", "--init", str(MIXED_POLICY),
                        "--out", str(tmp_path / algo))  # fmt: skip
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
    # The shipped default is itself an ensemble of two runs (6 streams).
    refused = shoal(
        "train", "--algo", "c2vdn", "--episodes", "16", "--init", str(DEFAULT_POLICY), "--out", str(tmp_path / "m")
    )
    assert refused.returncode == 2 and "has 6 streams, this run trains 3 agents" in refused.stderr, refused.stderr


def test_eval_of_the_shipped_default_and_classical_prints_a_table():
    ev = shoal("eval", "--policy", "default", "--fish", "4", "--episodes", "2", "--steps", "100")
    assert ev.returncode == 0, ev.stderr
    assert "steady" in ev.stdout and "+-" in ev.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--algo", "qmix", "--out", "x"], "invalid choice: 'qmix'"),
        (["train", "--algo", "vdn", "--out", "x", "--episodes", "0"], "episodes must be an integer >= 1, got 0"),
        (["train", "--algo", "vdn", "--out", "x", "--set", "colour=1"], "--set: unknown key(s) ['colour']; training "),
        (
            ["train", "--algo", "vdn", "--out", "x", "--set", 'gamma="high"'],
            "--set gamma: vdn hyperparameter gamma takes a float like 0.98, got 'high'",
        ),
        (
            ["train", "--algo", "c2vdn", "--out", "x", "--set", "n_envs=2.5"],
            "--set n_envs: setting n_envs takes a int like 64, got 2.5",
        ),
        (["train", "--algo", "c2vdn", "--out", "x", "--set", "lr"], "--set expects KEY=JSON_VALUE, got 'lr'"),
        (["train", "--algo", "vdn", "--out", "nowhere", "--resume"], "cannot resume: no checkpoint"),
        (
            ["eval", "--policy", "missing.npz"],
            "policy must be one of classical, default, mixed, explore or a policy file",
        ),  # fmt: skip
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
    assert "| vdn (1) |" in table and "| ddpg (1) |" in table and "| classical (1) |" in table
    assert "0.61 +- 0.58" not in table
    summary = json.loads((out / "table2.json").read_text())
    assert set(summary["table"]) == {"vdn", "ddpg", "classical"} and summary["wall_s"] > 0
    assert summary["paper"]["c2vdn"]["4"]["err_t"] == 0.61
    assert (out / "training_reward.png").read_bytes()[:4] == b"\x89PNG"

    # a look at a run still going: only the finished runs, nothing trained
    (out / "ddpg" / "seed0" / "eval.json").unlink()
    looked = shoal("reproduce", "--seeds", "1", "--episodes", "16", "--eval-episodes", "1", "--algo", "vdn",
                   "--algo", "ddpg", "--out", str(out), "--table-only", timeout=300)  # fmt: skip
    assert looked.returncode == 0, looked.stderr
    so_far = (out / "table2-so-far.md").read_text()
    assert "| vdn (1) |" in so_far and "| ddpg" not in so_far and so_far in looked.stdout
    assert (out / "table2.md").read_text() == table  # the finished run's table stays
    ledger = json.loads((out / "invocations.json").read_text())
    assert len(ledger) == 1 and ledger[0]["runs_finished"] == 2 and ledger[0]["wall_s"] == summary["wall_s"]
    assert ledger[0]["complete"] and ledger[0]["started"] <= ledger[0]["ended"]
    assert not (out / "ddpg" / "seed0" / "eval.json").exists()
    empty = shoal("reproduce", "--out", str(tmp_path / "nothing"), "--table-only", timeout=60)
    assert empty.returncode == 2 and "is not a folder of reproduce runs" in empty.stderr


def test_a_reproduce_invocation_cut_short_keeps_its_time_in_the_ledger(tmp_path):
    from agents.learn.reproduce import _log_invocation, _start_invocation, _wall_text

    first = _start_invocation(tmp_path)  # killed before its first run finished: started, no time yet
    ledger = json.loads((tmp_path / "invocations.json").read_text())
    assert first == 0 and ledger[0]["complete"] is False and ledger[0]["wall_s"] == 0.0
    _log_invocation(tmp_path, first, 600.0, 3)  # ... then its third run finished, and it was killed
    second = _start_invocation(tmp_path)
    ledger = _log_invocation(tmp_path, second, 300.0, 5, complete=True)
    assert [(i["wall_s"], i["runs_finished"], i["complete"]) for i in ledger] == [(600.0, 3, False), (300.0, 5, True)]
    assert _wall_text(ledger) == "15.0 min over 2 invocations (1 cut short)"
    assert _wall_text([{"ended": "x", "wall_s": 60.0, "runs_finished": 1}]) == "1.0 min"  # an older ledger's entry
