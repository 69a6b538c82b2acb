"""A run in two stages: the recipe, then its networks fine-tuned with the classical controller as teacher."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the learning tests need torch (the dev extra installs it)")

from agents.learn.ensemble import (  # noqa: E402
    CROWD_SCREEN_SEED_OFFSET,
    SCREEN_SEED_OFFSET,
    _screen_in_parallel,
    crowd_screen,
    lost_screen,
    member_settings,
    screened_merge,
)
from agents.learn.settings import TrainSettings  # noqa: E402
from agents.learn.stages import TEACH_SEED_OFFSET, teach_overrides, teach_settings  # noqa: E402
from agents.learn.train import apply_overrides, train  # noqa: E402
from simhub import ShoalError  # noqa: E402

QUICK = {"warmup": 500, "buffer_size": 20_000, "batch_size": 128}
SMALL = dict(
    algo="c2vdn", seed=3, n_envs=16, time_budget_s=0.0, select_every=1, select_episodes=1, select_steps=60, ensemble=1
)


def _rows(path):
    return list(csv.DictReader(open(path)))


def test_a_taught_second_stage_starts_from_the_first_and_exports_its_own_best(tmp_path):
    settings = TrainSettings(episodes=48, teach_episodes=32, **SMALL)
    result = train(settings, tmp_path, progress=False, config_overrides=QUICK)
    first, second = _rows(tmp_path / "train.csv"), _rows(tmp_path / "teach" / "train.csv")
    assert result.episodes == 80 and len(second) == 32
    # OUT/train.csv: both stages, the second's episodes and wall time after the first's
    stages = [int(r["stage"]) for r in first]
    assert stages == [1] * 48 + [2] * 32
    assert [int(r["episode"]) for r in first] == list(range(1, 81))
    walls = [float(r["wall_s"]) for r in first]
    assert walls == sorted(walls)
    # the second stage: the teacher on (its loss logged), exploration restarted at teach_epsilon
    assert all(r["teacher_loss"] for r in second if r.get("td_loss")) and any(r.get("teacher_loss") for r in second)
    assert not any(r.get("teacher_loss") for r in first if r["stage"] == "1")
    assert max(float(r["epsilon"]) for r in second) <= 0.1
    saved = json.loads((tmp_path / "teach" / "settings.json").read_text())
    assert saved["config"]["teacher_weight"] == 1.0 and saved["config"]["teacher_gate_cm"] == 8.0
    assert saved["config"]["epsilon_start"] == 0.1
    assert saved["settings"]["seed"] == 3 + TEACH_SEED_OFFSET
    assert saved["settings"]["init_from"] == str(tmp_path / "checkpoint.pt")
    # the exported policy: the taught stage's best evaluation, copied to OUT/policy.npz; the first stage's kept
    evaluated = [r for r in second if r.get("eval_score")]
    best = min(evaluated, key=lambda r: float(r["eval_score"]))
    assert result.exported_episodes == 48 + int(best["episode"])
    with np.load(tmp_path / "policy.npz") as a, np.load(tmp_path / "teach" / "policy.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in a.files)
    with np.load(tmp_path / "first_stage.npz") as a, np.load(tmp_path / "policy.npz") as b:
        assert not all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")
    assert (tmp_path / "curve.png").stat().st_size > 10_000


def test_the_taught_stage_starts_from_the_first_stages_networks(tmp_path):
    """With no learning step in the second stage (its warm-up never reached), it exports the first's last networks."""
    settings = TrainSettings(episodes=32, teach_episodes=16, **{**SMALL, "select_every": 0})
    train(settings, tmp_path, progress=False, config_overrides={**QUICK, "warmup": 5000})
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["algo_state"]["online"]
    with np.load(tmp_path / "policy.npz") as taught:
        assert np.array_equal(taught["streams/0/W"], state["advantage.layers.0.weight"].numpy())
    with np.load(tmp_path / "first_stage.npz") as a, np.load(tmp_path / "policy.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")


def test_a_resumed_two_stage_run_continues_the_taught_stage(tmp_path):
    settings = TrainSettings(episodes=32, teach_episodes=32, checkpoint_every=1, **{**SMALL, "select_every": 0})
    train(settings, tmp_path, progress=False, config_overrides=QUICK)
    again = train(settings, tmp_path, resume=True, progress=False, config_overrides=QUICK)
    assert again.episodes == 64  # both stages were done: nothing more to train
    assert len(_rows(tmp_path / "teach" / "train.csv")) == 32 and len(_rows(tmp_path / "train.csv")) == 64


def test_the_time_budget_is_split_between_the_stages_by_their_episodes():
    settings = TrainSettings(episodes=24_000, teach_episodes=6_000, time_budget_s=3000.0, teach_action_repeat=None)
    assert settings.stage_budgets_s() == pytest.approx((2400.0, 600.0))
    assert TrainSettings(time_budget_s=900.0).stage_budgets_s() == (900.0, 900.0)
    teach = teach_settings(settings, tmp := __import__("pathlib").Path("/x"))
    assert (teach.episodes, teach.teach_episodes, teach.time_budget_s) == (6_000, 0, pytest.approx(600.0))
    assert teach.init_from == str(tmp / "checkpoint.pt")
    assert teach_overrides(settings, {"lr": 3e-4}) == {"lr": 3e-4, "teacher_weight": 1.0, "teacher_gate_cm": 8.0,
                                                       "teacher_close_cm": settings.teach_close_cm,
                                                       "teacher_close_teaches": settings.teach_close_teaches,
                                                       "teacher_in_formation": "nothing",
                                                       "teacher_margin_rule": settings.teach_margin_rule,
                                                       "epsilon_start": 0.1}  # fmt: skip


def test_the_taught_stage_holds_its_decisions_for_teach_action_repeat_steps():
    settings = TrainSettings(episodes=24_000, teach_episodes=6_000, time_budget_s=3000.0, teach_action_repeat=2)
    teach = teach_settings(settings, __import__("pathlib").Path("/x"))
    assert (teach.action_repeat, teach.teach_action_repeat) == (2, None)
    # the budget follows the decisions: 24,000 / 4 against 6,000 / 2
    assert settings.stage_budgets_s() == pytest.approx((3000.0 * 6 / 9, 3000.0 * 3 / 9))
    same, _ = apply_overrides(TrainSettings(teach_episodes=6_000), {"teach_action_repeat": None})
    assert teach_settings(same, __import__("pathlib").Path("/x")).action_repeat == same.action_repeat


def test_the_taught_stage_starts_bunched_at_teach_bunched_start_fraction():
    settings = TrainSettings(episodes=24_000, teach_episodes=6_000, teach_bunched_start_fraction=0.6)
    teach = teach_settings(settings, __import__("pathlib").Path("/x"))
    assert (teach.bunched_start_fraction, teach.teach_bunched_start_fraction) == (0.6, None)
    assert teach.task().bunched_start_fraction == 0.6 and settings.task().bunched_start_fraction == 0.3
    own, _ = apply_overrides(TrainSettings(teach_episodes=6_000), {"teach_bunched_start_fraction": None})
    assert teach_settings(own, __import__("pathlib").Path("/x")).bunched_start_fraction == own.bunched_start_fraction


def test_ensemble_teach_episodes_gives_each_member_its_own_taught_stage():
    settings, _ = apply_overrides(TrainSettings(), {"ensemble": 2, "ensemble_teach_episodes": [0, 6144]})
    assert [member_settings(settings, k).teach_episodes for k in (0, 1)] == [0, 6144]
    assert member_settings(settings, 1).ensemble_teach_episodes == ()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"teach_episodes": -1}, "teach_episodes must be an integer >= 0, got -1"),
        ({"ensemble": 2, "ensemble_teach_episodes": [6144]}, "needs one teach_episodes per member (2), got [6144]"),
        ({"teach_epsilon": 2.0}, "teach_epsilon must be in [0, 1], got 2.0"),
        ({"teach_weight": -1.0}, "teach_weight must be a finite number >= 0"),
        ({"teach_action_repeat": 0}, "teach_action_repeat must be an integer >= 1, got 0"),
        ({"teach_action_repeat": 7}, "episode_steps (300) must be a multiple of teach_action_repeat (7)"),
        ({"teach_bunched_start_fraction": 1.5}, "teach_bunched_start_fraction must be in [0, 1] (None: the run"),
    ],
)
def test_bad_taught_stage_settings_are_one_line(overrides, message):
    with pytest.raises(ShoalError) as info:
        apply_overrides(TrainSettings(), overrides)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_taught_stage_needs_a_value_based_algorithm():
    with pytest.raises(ShoalError, match="teach_episodes: ddpg has no teacher term"):
        TrainSettings(algo="ddpg", teach_episodes=100)
    with pytest.raises(ShoalError, match=r"--set ensemble_teach_episodes: setting ensemble_teach_episodes takes"):
        apply_overrides(TrainSettings(), {"ensemble": 2, "ensemble_teach_episodes": [0, 1.5]})
    with pytest.raises(ShoalError, match=r"--set ensemble: setting ensemble takes a int like 1, got 'two'"):
        apply_overrides(TrainSettings(), {"ensemble": "two"})


def test_c2vdns_defaults_are_the_recipe_two_members_each_taught_after():
    recipe = TrainSettings()
    assert (recipe.members, recipe.teach_plan, recipe.time_budget_s) == (2, (4608, 4608), 3150.0)
    assert [member_settings(recipe, k).teach_episodes for k in (0, 1)] == [4608, 4608]
    member_budget = 3150.0 * 0.95  # the merge's reserve kept
    assert member_settings(recipe, 1).stage_budgets_s() == pytest.approx(  # by decisions: 16,896 / 4 and 4,608 / 4
        (member_budget * 16_896 / 21_504, member_budget * 4_608 / 21_504)
    )
    assert recipe.teach_action_repeat is None  # the taught stage holds the run's own 4 steps
    assert teach_settings(member_settings(recipe, 1), __import__("pathlib").Path("/x")).action_repeat == 4
    three, _ = apply_overrides(recipe, {"ensemble": 3})
    assert three.teach_plan == (4608, 4608, 4608)  # the recipe's None follows the ensemble it is given
    shorter, _ = apply_overrides(recipe, {"episodes": 1000})
    assert shorter.teach_plan == (273, 273)
    assert apply_overrides(recipe, {"ensemble_teach_episodes": []})[0].teach_plan == (0, 0)
    assert apply_overrides(recipe, {"ensemble_teach_episodes": [0, 6144]})[0].teach_plan == (0, 6144)  # 2026-12-22's
    for one in (TrainSettings(algo="dqn"), TrainSettings(init_from="mixed"), TrainSettings(stream_rule="mod"),
                TrainSettings(ensemble=1)):  # fmt: skip
        assert (one.members, one.teach_plan, one.taught) == (1, (0,), False)
    assert TrainSettings(ensemble=1, teach_episodes=100).teach_plan == (100,)


def test_an_ensemble_merges_its_taught_members_taught_stage(tmp_path):
    from agents.policy_file import load_policy_file

    settings = TrainSettings(episodes=32, **{**SMALL, "ensemble": 2}, ensemble_teach_episodes=(0, 32),
                             merge_first_stages=False)  # fmt: skip
    result = train(settings, tmp_path, progress=False, config_overrides=QUICK)
    assert not (tmp_path / "member0" / "teach").exists() and (tmp_path / "member1" / "teach" / "policy.npz").exists()
    assert [m["trained_episodes"] for m in result.members] == [32, 64]
    merged = load_policy_file(result.policy_path)
    with np.load(tmp_path / "member1" / "teach" / "policy.npz") as taught:
        assert np.array_equal(merged.weights.streams[0][0][3:], taught["streams/0/W"])  # streams 3-5: member 1's
    summary = json.loads((tmp_path / "ensemble.json").read_text())
    assert int(summary["member_evaluations"][1]["stage"]) == 2  # the taught member's exported evaluation


def test_the_screened_merge_keeps_the_candidates_without_a_lost_fish_or_else_the_taught():
    taught, firsts = ["t0", "t1"], ["f0", "f1"]
    assert screened_merge(taught, firsts, {"t0": 0, "t1": 0, "f0": 0, "f1": 2}) == ["t0", "t1", "f0"]
    assert screened_merge(taught, firsts, {"t0": 1, "t1": 0, "f0": 0, "f1": 0}) == ["t1", "f0", "f1"]
    assert screened_merge(taught, firsts, {"t0": 1, "t1": 3, "f0": 5, "f1": 2}) == taught
    crowded = {"f0": 30, "f1": 9}  # a first stage joins with no more near-collisions than the classical's (10)
    assert screened_merge(taught, firsts, {"t0": 0, "t1": 0, "f0": 0, "f1": 0}, crowded, 10) == ["t0", "t1", "f1"]
    assert screened_merge(taught, firsts, {"t0": 0, "t1": 0, "f0": 0, "f1": 1}, crowded, 10) == taught


def test_the_lost_fish_screen_counts_the_episode_that_lost_a_fish():
    old = Path(__file__).resolve().parents[1] / "docs/runtime/default-8000ep-2026-12-13.npz"
    default = Path(__file__).resolve().parents[1] / "agents/policies/default.npz"
    at = TrainSettings(select_seed=10002 - SCREEN_SEED_OFFSET, screen_episodes=1)  # tests/test_lost_fish.py's case
    assert lost_screen(old, at) == 1
    # the ensemble screens its candidates one a process (a core each): the counts of this process
    assert _screen_in_parallel(lost_screen, [old, default], at) == {old: 1, default: 0}
    assert lost_screen(old, TrainSettings(screen_episodes=0)) == 0  # no screen: nothing run, every candidate passes


def test_shoal_train_says_what_each_screen_found_when_the_whole_merge_is_kept_or_not():
    from shoal.commands.learn import screen_lines

    merged = ["member0/policy.npz", "member1/policy.npz", "member0/first_stage.npz", "member1/first_stage.npz"]
    kept = {"whole": {"policy": "whole_merge.npz", "lost": 0, "near_collisions": 30, "classical_near_collisions": 43,
                      "passed": True}, "merged": merged}  # fmt: skip  # seed 7's OUT/ensemble.json, 2026-12-25
    assert screen_lines(kept) == [
        "screen of the whole merge (whole_merge.npz): 0 lost-fish episodes, 30 near-collisions against the classical "
        "controller's 43: kept", f"merged {', '.join(merged)}"]  # fmt: skip
    not_kept = {**kept, "whole": {**kept["whole"], "near_collisions": 130, "passed": False}, "episodes": 400,
                "seed": 31000, "case": "4 fish, R_C 80, 1500 steps", "lost": {"member0/first_stage.npz": 3},
                "merged": merged[:2]}  # fmt: skip
    lines = screen_lines(not_kept)
    assert lines[0].endswith("130 near-collisions against the classical controller's 43: not kept")
    assert lines[1:] == ["lost-fish screen (400 episodes, 4 fish, R_C 80, 1500 steps, from seed 31000): "
                         "member0/first_stage.npz 3", "merged member0/policy.npz, member1/policy.npz"]  # fmt: skip
    assert screen_lines({}) == []


def test_the_whole_merge_screen_judges_the_merge_of_every_candidate(tmp_path):
    from agents.learn.ensemble import _whole_merge_screen

    old = Path(__file__).resolve().parents[1] / "docs/runtime/default-mixed-2026-12-15.npz"
    at = TrainSettings(select_seed=21057 - SCREEN_SEED_OFFSET, screen_episodes=1, crowd_screen_episodes=0)
    screen = _whole_merge_screen(at, tmp_path, [old, old])  # it loses a fish there (tests/test_lost_fish.py)
    assert screen == {"policy": "whole_merge.npz", "lost": 1, "near_collisions": 0, "classical_near_collisions": 0,
                      "passed": False}  # fmt: skip
    assert (tmp_path / "whole_merge.npz").exists()
    assert _whole_merge_screen(TrainSettings(screen_episodes=0, crowd_screen_episodes=0), tmp_path, [old])["passed"]
    with pytest.raises(ShoalError, match="merge_screen must be one of candidates, whole, got 'all'"):
        TrainSettings(merge_screen="all")


def test_the_near_collision_screen_counts_what_the_protocol_counts():
    from agents import load_policy
    from agents.evaluate import evaluate

    at = TrainSettings(crowd_screen_episodes=2)
    seed = at.select_seed + CROWD_SCREEN_SEED_OFFSET
    first_stage = Path(__file__).resolve().parents[1] / "docs/runtime/default-mixed-2026-12-15.npz"
    protocol = evaluate(load_policy(str(first_stage)), "", [30], 90.0, 2, seed, 1500)[1]["collisions"]
    from agents.classical import ClassicalController

    # as the ensemble runs it: one policy a process, the classical controller among them
    counts = _screen_in_parallel(crowd_screen, [ClassicalController(), first_stage], at)
    assert counts[first_stage] == protocol > 0
    assert counts[ClassicalController()] == crowd_screen(ClassicalController(), at)  # the same as in this process
    assert crowd_screen(first_stage, TrainSettings(crowd_screen_episodes=0)) == 0


def test_an_ensemble_merges_the_first_stages_its_screen_passes(tmp_path):
    from agents.policy_file import load_policy_file

    settings = TrainSettings(episodes=32, **{**SMALL, "ensemble": 2}, ensemble_teach_episodes=(32, 32),
                             screen_episodes=2, crowd_screen_episodes=1)  # fmt: skip
    result = train(settings, tmp_path, progress=False, config_overrides=QUICK)
    screen = json.loads((tmp_path / "ensemble.json").read_text())["screen"]
    candidates = ["member0/policy.npz", "member1/policy.npz", "member0/first_stage.npz", "member1/first_stage.npz"]
    assert sorted(screen["lost"]) == sorted(candidates) and screen["episodes"] == 2
    crowd = screen.get("crowd", {"near_collisions": {"classical": 0}})  # run on the first stages without a lost fish
    near = {k: n for k, n in crowd["near_collisions"].items() if k != "classical"}
    assert sorted(near) == [p for p in candidates[2:] if screen["lost"][p] == 0]
    assert screen["merged"] == screened_merge(candidates[:2], candidates[2:], screen["lost"], near,
                                              crowd["near_collisions"]["classical"])  # fmt: skip
    merged = load_policy_file(result.policy_path)
    assert merged.weights.n_streams == 3 * len(screen["merged"])
    for k, name in enumerate(screen["merged"]):  # the merged streams are the screened policies', in order
        with np.load(tmp_path / name) as member:
            assert np.array_equal(merged.weights.streams[0][0][3 * k : 3 * k + 3], member["streams/0/W"])
    assert load_policy_file(result.policy_path).meta["screen"] == screen
