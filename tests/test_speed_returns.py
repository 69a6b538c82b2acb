"""benchmarks/speed_returns.py: its triplets swim the same episode until the branch, and only the branch differs."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import speed_returns  # noqa: E402

KEYS = [f"{who}_minus_middle_gamma{g}_cm" for who in ("own", "team") for g in speed_returns.GAMMAS]


def test_without_a_held_level_the_three_branches_return_the_same():
    row = speed_returns.speed_returns("classical", n_fish=4, pools=3, branch_step=30, hold=0, horizon=20)
    for key in KEYS:
        assert row[key] == {"low": [0.0, 0.0], "high": [0.0, 0.0]}, (key, row[key])


def test_a_held_level_changes_the_return_and_a_learned_policy_reports_its_q_values():
    row = speed_returns.speed_returns("default", n_fish=4, pools=3, branch_step=30, hold=4, horizon=20)
    assert all(row[key]["low"][0] != 0.0 and row[key]["high"][0] != 0.0 for key in KEYS), row
    below = row["q_below_best_median"]
    assert set(below) == {"low", "middle", "high"} and min(below.values()) >= 0.0
