"""Ensembles: members trained side by side, merged into one policy file whose Q is the mean of theirs."""

import csv
import json

import numpy as np
import pytest

from agents import load_policy
from agents.policy_file import NumpyPolicy, PolicyWeights, ensemble_weights, load_policy_file
from simhub import Pool, ShoalError

OLD_DEFAULT = "docs/runtime/default-mixed-2026-12-15.npz"
"""A single run's policy file (3 streams): the default until 2026-12-22, now one member of the shipped ensemble."""


def _obs(n_fish: int, seed: int) -> np.ndarray:
    pool = Pool(n_fish, n_envs=4, seed=seed)
    obs = pool.reset()
    classical = load_policy("classical")
    for _ in range(40):
        obs = pool.step(classical.act(obs)).obs
    return obs


@pytest.mark.parametrize("n_fish", [3, 10])
def test_a_merged_policy_gives_the_mean_of_its_members_q_values_and_their_argmax(n_fish):
    members = [load_policy(OLD_DEFAULT), load_policy("mixed")]
    merged = NumpyPolicy(ensemble_weights([m.weights for m in members]), dict(members[0].meta))
    assert merged.weights.n_streams == 6
    obs = _obs(n_fish, seed=11)
    mean_q = np.mean([m.q_values(obs) for m in members], axis=0)
    np.testing.assert_allclose(merged.q_values(obs), mean_q, rtol=0, atol=1e-9)  # the value networks averaged too
    np.testing.assert_array_equal(merged.act(obs), mean_q.argmax(axis=-1))
    one = obs[0, 0]
    assert merged.act_one(list(one), 0) == int(mean_q[0, 0].argmax())  # the fish process's path agrees
    # the two members disagree somewhere, so the test would notice a merge that kept only one of them
    assert (members[0].act(obs) != members[1].act(obs)).any()


def test_members_of_another_shape_or_head_are_refused():
    default = load_policy(OLD_DEFAULT).weights
    narrower = PolicyWeights(default.head, [(w[:, :, :32], b[:, :32]) for w, b in default.streams[:1]]
                             + default.streams[1:], default.value)  # fmt: skip
    with pytest.raises(ShoalError, match="share head and layer shapes"):
        ensemble_weights([default, narrower])
    with pytest.raises(ShoalError, match="share head and layer shapes"):
        ensemble_weights([default, PolicyWeights("q", default.streams, [])])
    with pytest.raises(ShoalError, match="at least one member"):
        ensemble_weights([])


def test_an_ensemble_needs_the_mean_stream_rule():
    pytest.importorskip("torch")
    from agents.learn.settings import TrainSettings

    with pytest.raises(ShoalError, match="ensemble=2 .* stream_rule 'mean', got 'mod'"):
        TrainSettings(ensemble=2, stream_rule="mod")
    with pytest.raises(ShoalError, match="ensemble must be an integer >= 1, got 0"):
        TrainSettings(ensemble=0)


def test_an_ensemble_run_trains_its_members_and_merges_their_selected_networks(tmp_path):
    pytest.importorskip("torch")
    from agents.learn.settings import TrainSettings
    from agents.learn.train import train

    quick = {"warmup": 1000, "buffer_size": 20_000, "batch_size": 256}
    settings = TrainSettings(algo="c2vdn", episodes=48, seed=1, n_envs=16, time_budget_s=0.0, select_every=1,
                             select_episodes=1, select_steps=100, ensemble=2, ensemble_teach_episodes=())  # fmt: skip
    result = train(settings, tmp_path, progress=False, config_overrides=quick)
    assert [m["seed"] for m in result.members] == [2, 3]  # seed * ensemble + k: ensembles of other seeds share none
    merged = load_policy_file(result.policy_path)
    assert merged.weights.n_streams == 6 and merged.meta["members"] == result.members
    chosen = []
    for k in range(2):
        with open(tmp_path / f"member{k}" / "train.csv", newline="") as f:
            evals = [row for row in csv.DictReader(f) if row.get("eval_score")]
        assert evals  # the member ran its own greedy evaluations and exported its best
        best = min(evals, key=lambda row: float(row["eval_score"]))
        assert result.members[k]["exported_episodes"] == int(best["episode"])
        chosen.append(load_policy(tmp_path / f"member{k}" / "evaluated" / f"episode_{int(best['episode']):06d}.npz"))
    obs = _obs(4, seed=5)
    expected = np.mean([p.q_values(obs) for p in chosen], axis=0)
    np.testing.assert_allclose(merged.q_values(obs), expected, rtol=0, atol=1e-9)
    summary = json.loads((tmp_path / "ensemble.json").read_text())
    assert summary["ensemble_evaluation"]["eval_err_t"] > 0 and len(summary["member_evaluations"]) == 2
    with open(tmp_path / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {row["member"] for row in rows} == {"0", "1"} and len(rows) == 96
    assert (tmp_path / "curve.png").stat().st_size > 10_000
    with pytest.raises(ShoalError, match="already holds a training run"):
        train(settings, tmp_path, progress=False, config_overrides=quick)
    from dataclasses import replace

    with pytest.raises(ShoalError, match="other ensemble, ensemble_teach_episodes, seed"):
        train(replace(settings, ensemble=3, seed=0), tmp_path, resume=True, progress=False, config_overrides=quick)


def test_shoal_ensemble_merges_policy_files_and_refuses_ones_that_differ_in_one_line(tmp_path):
    import shutil
    import subprocess
    import sys

    shoal = [shutil.which("shoal")] if shutil.which("shoal") else [sys.executable, "-m", "shoal.cli"]
    out = tmp_path / "merged.npz"
    done = subprocess.run([*shoal, "ensemble", "-o", str(out), OLD_DEFAULT,
                           "agents/policies/mixed.npz"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    merged, members = load_policy(out), [load_policy(OLD_DEFAULT), load_policy("mixed")]
    assert [m["path"] for m in merged.meta["members"]] == [OLD_DEFAULT, "agents/policies/mixed.npz"]
    obs = _obs(4, seed=9)
    np.testing.assert_allclose(merged.q_values(obs), np.mean([m.q_values(obs) for m in members], axis=0), atol=1e-9)
    mod_rule = "docs/runtime/default-8000ep-2026-12-13.npz"  # fish i uses stream i mod 3
    bad = subprocess.run([*shoal, "ensemble", "-o", str(tmp_path / "x.npz"), OLD_DEFAULT, mod_rule],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode != 0 and not (tmp_path / "x.npz").exists()
    assert bad.stderr.count("\n") == 1 and "stream_rule" in bad.stderr and "must share it" in bad.stderr


def test_a_member_that_predates_a_meta_key_merges_with_one_that_names_its_default(tmp_path):
    from agents.policy_file import save_ensemble, save_policy

    default = load_policy(OLD_DEFAULT)
    assert "neighbours" not in default.meta  # shipped before the key
    meta = {"neighbours": "nearest", "obs_smoothing": 1.0}
    named = save_policy(tmp_path / "named.npz", default.weights, "c2vdn", meta, stream_rule="mean")
    save_ensemble(tmp_path / "merged.npz", [OLD_DEFAULT, named])
    ring = save_policy(tmp_path / "ring.npz", default.weights, "c2vdn", {"neighbours": "ring"}, stream_rule="mean")
    with pytest.raises(ShoalError, match="has neighbours 'ring', the first member .* 'nearest'"):
        save_ensemble(tmp_path / "x.npz", [OLD_DEFAULT, ring])


def test_ensemble_teachers_gives_each_member_its_own_teacher_weight_and_refuses_what_cannot_be():
    from agents.learn.ensemble import member_overrides, member_settings
    from agents.learn.settings import TrainSettings
    from agents.learn.train import apply_overrides

    settings, config = apply_overrides(TrainSettings(), {"ensemble": 2, "ensemble_teachers": [0, 1], "lr": 3e-4})
    assert settings.ensemble_teachers == (0.0, 1.0) and member_settings(settings, 1).ensemble_teachers == ()
    assert [member_overrides(settings, config, k) for k in (0, 1)] == [
        {"lr": 3e-4, "teacher_weight": 0.0},
        {"lr": 3e-4, "teacher_weight": 1.0},
    ]
    for overrides, message in (
        ({"ensemble": 2, "ensemble_teachers": [1]}, "needs one teacher_weight per member (2), got [1.0]"),
        ({"ensemble": 2, "ensemble_teachers": [0, -1]}, "ensemble_teachers must be a finite number >= 0"),
        ({"ensemble": 2, "ensemble_teachers": [0, True]}, "takes a tuple"),
    ):
        with pytest.raises(ShoalError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            apply_overrides(TrainSettings(), overrides)
    with pytest.raises(ShoalError, match="ddpg has no teacher term"):
        apply_overrides(TrainSettings(algo="ddpg", mixed_fish=0), {"ensemble": 2, "ensemble_teachers": [0, 1]})
