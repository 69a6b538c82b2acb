"""benchmarks/speed_in_formation.py: its spacing-error bins, and the classical speed it swaps in."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import speed_in_formation  # noqa: E402

from agents import load_policy  # noqa: E402
from agents.classical import ClassicalController  # noqa: E402
from simhub import Pool  # noqa: E402
from simhub.actions import TURNS  # noqa: E402


def test_the_classical_law_keeps_the_middle_speed_exactly_within_its_band():
    row = speed_in_formation.speed_shares(load_policy("classical"), 4, 80.0, 1, 20000)
    assert abs(sum(b["share"] for b in row["bins"]) - 1.0) < 1e-9
    for b in row["bins"]:
        if not b["share"]:
            continue
        band = b["from_cm"] >= -3.0 and b["to_cm"] <= 3.0
        below = b["to_cm"] <= -3.0
        expected = [0.0, 1.0, 0.0] if band else [1.0, 0.0, 0.0] if below else [0.0, 0.0, 1.0]
        assert b["levels"] == expected, b


def test_the_override_takes_the_laws_speed_within_the_gate_and_the_policy_beyond_it():
    obs = Pool(10, n_envs=16, seed=3).reset()
    policy = load_policy("default")
    always = speed_in_formation.ClassicalSpeedInFormation(policy, gate_cm=1e9).act(obs)
    assert np.array_equal(always // len(TURNS), ClassicalController().act(obs) // len(TURNS))
    q = policy.q_values(obs)
    best_at_level = np.take_along_axis(q, always[..., None], axis=-1)[..., 0]
    same_level = (np.arange(q.shape[-1]) // len(TURNS)) == (always // len(TURNS))[..., None]
    assert np.array_equal(best_at_level, np.where(same_level, q, -np.inf).max(axis=-1))  # its own best turn there
    never = speed_in_formation.ClassicalSpeedInFormation(policy, gate_cm=-1.0).act(obs)
    assert np.array_equal(never, policy.act(obs))


def test_a_learned_policys_bins_give_the_middle_levels_shortfall_within_the_levels_span():
    row = speed_in_formation.speed_shares(load_policy("default"), 4, 80.0, 1, 20000)
    filled = [b for b in row["bins"] if b["share"]]
    assert filled and all("middle_shortfall_median" in b for b in filled)
    for b in filled:
        assert 0.0 <= b["middle_shortfall_median"] <= b["level_spread_median"] + 1e-12
    streams = row["streams_in_formation"]  # the default's fish act on the mean of its six streams
    assert [r["stream"] for r in streams] == list(range(load_policy("default").weights.n_streams))
    assert all(abs(sum(r["levels"]) - 1.0) < 1e-9 and r["middle_shortfall_median"] >= 0.0 for r in streams)
    classical = speed_in_formation.speed_shares(load_policy("classical"), 4, 80.0, 1, 20000)
    assert not any("middle_shortfall_median" in b for b in classical["bins"])  # no values to read
    assert "streams_in_formation" not in classical
