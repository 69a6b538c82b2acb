"""Learning: every registered algorithm trains, beats a random policy, exports a numpy policy that matches torch."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the learning tests need torch (the dev extra installs it)")

from agents import load_policy  # noqa: E402
from agents.features import N_FEATURES, features  # noqa: E402
from agents.learn.algorithms import ALGORITHMS  # noqa: E402
from agents.learn.greedy_eval import case_episodes  # noqa: E402
from agents.learn.settings import TrainSettings  # noqa: E402
from agents.learn.train import train  # noqa: E402
from agents.policy_file import load_policy_file, save_policy  # noqa: E402
from simhub import Pool, ShoalError, run_episodes  # noqa: E402

QUICK = {"warmup": 1000, "buffer_size": 20_000, "batch_size": 256}
TINY = {"n_envs": 16, "time_budget_s": 0.0, "select_every": 0, "ensemble": 1}
"""Settings of a tiny run: 16 episodes a round, no time budget, no greedy evaluation, one network (not the recipe's
ensemble)."""


class RandomPolicy:
    name = "random"
    takes_fish_ids = False

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def reset(self):
        pass

    def act(self, obs):
        return self.rng.integers(0, 15, obs.shape[:-1])


def _formation_error(policy, n_fish=3):
    results = run_episodes(policy, n_fish, 300, episodes=4, seed=77, radius_cm=75.0)
    return float(np.mean([r.rows()[0]["err_t_rms"] + r.rows()[0]["err_f_rms"] for r in results]))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A short training of every algorithm on one seed, shared by the tests below."""
    runs = {}
    for name in ALGORITHMS:
        out = tmp_path_factory.mktemp(name)
        settings = TrainSettings(algo=name, episodes=64, seed=3, checkpoint_every=1, stream_rule="mod", **TINY)
        runs[name] = (train(settings, out, progress=False, config_overrides=QUICK), settings, out)
    return runs


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_a_short_training_beats_a_random_policy(trained, name):
    result, _, out = trained[name]
    assert (out / "train.csv").read_text().count("\n") == 65
    assert (out / "curve.png").read_bytes()[:4] == b"\x89PNG"
    learned = _formation_error(load_policy(result.policy_path))
    random = _formation_error(RandomPolicy(0))
    assert learned < random, (learned, random)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_numpy_export_matches_torch_within_1e_5(trained, name, tmp_path):
    from agents.learn.algorithms import algorithm_class

    _, settings, out = trained[name]
    cls = algorithm_class(name)
    algo = cls(3, N_FEATURES, cls.config_class(), seed=0)
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    algo.load_state_dict(state["algo_state"])
    policy = load_policy_file(save_policy(tmp_path / "p.npz", algo.export(), name))
    pool = Pool(3, n_envs=64, seed=5)
    obs = pool.reset()
    for _ in range(30):
        obs = pool.step(policy.act(obs)).obs
    with torch.no_grad():
        torch_scores = algo.greedy_scores(torch.from_numpy(features(obs))).numpy()
    numpy_scores = policy.q_values(obs)
    np.testing.assert_allclose(numpy_scores, torch_scores, atol=1e-5, rtol=1e-5)
    assert np.array_equal(numpy_scores.argmax(-1), torch_scores.argmax(-1))


def test_fish_i_uses_stream_i_mod_3_on_more_fish(trained):
    policy = load_policy(trained["c2vdn"][0].policy_path)
    pool = Pool(10, seed=1)
    obs = pool.reset()[0]
    scores10 = policy.q_values(obs)
    for i in range(10):
        # Put fish i's observation in position i mod 3 of a 3-fish batch: the same stream must answer.
        three = np.repeat(obs[i : i + 1], 3, axis=0)
        np.testing.assert_allclose(scores10[i], policy.q_values(three)[i % 3], atol=1e-12)
    assert policy.act(obs).shape == (10,)


def test_resume_continues_from_the_checkpoint(tmp_path):
    settings = TrainSettings(algo="vdn", episodes=32, seed=1, checkpoint_every=1, **TINY)
    train(settings, tmp_path, progress=False, config_overrides=QUICK)
    with pytest.raises(ShoalError, match="already holds a training run"):
        train(settings, tmp_path, progress=False)
    longer = TrainSettings(algo="vdn", episodes=48, seed=1, checkpoint_every=1, **TINY)
    result = train(longer, tmp_path, resume=True, progress=False, config_overrides=QUICK)
    assert result.episodes == 48
    episodes = [int(line.split(",")[0]) for line in (tmp_path / "train.csv").read_text().splitlines()[1:]]
    assert episodes == list(range(1, 49))
    with pytest.raises(ShoalError, match="checkpoint .* is for algo='vdn', not 'dqn'"):
        train(TrainSettings(algo="dqn", episodes=48, seed=1, **TINY), tmp_path, resume=True, progress=False)


def test_a_corrupt_checkpoint_is_refused_and_left_as_it_was(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ShoalError, match="corrupt or not a shoal checkpoint"):
        train(TrainSettings(algo="c2vdn", episodes=16, **TINY), tmp_path, resume=True, progress=False)
    assert (tmp_path / "checkpoint.pt").read_bytes() == b"not a checkpoint"
    with pytest.raises(ShoalError, match="cannot resume: no checkpoint"):
        train(TrainSettings(algo="c2vdn", episodes=16, **TINY), tmp_path / "empty", resume=True, progress=False)


def test_policy_files_of_another_layout_or_format_are_refused(trained, tmp_path):
    source = trained["dqn"][0].policy_path
    with np.load(source) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["obs_layout_version"] = 99
    arrays["meta"] = np.array(json.dumps(meta))
    other = tmp_path / "other.npz"
    np.savez(other, **arrays)
    with pytest.raises(ShoalError, match="is for observation layout version 99; this shoal expects 1"):
        load_policy(other)
    garbage = tmp_path / "garbage.npz"
    garbage.write_text("hello")
    with pytest.raises(ShoalError, match="is not a shoal policy"):
        load_policy(garbage)
    with pytest.raises(ShoalError, match="policy must be one of classical, default, mixed, explore or a policy file"):
        load_policy(tmp_path / "missing.npz")


def test_load_policy_runs_with_torch_unimportable(trained):
    path = trained["maddpg"][0].policy_path
    code = f"""
import sys
sys.modules["torch"] = None  # any import of torch now fails
import numpy as np
from agents import load_policy
from simhub import Pool
for name in ({str(path)!r}, "classical", "default"):
    policy = load_policy(name)
    obs = Pool(4, seed=0).reset()[0]
    actions = policy.act(obs)
    assert actions.shape == (4,) and actions.min() >= 0 and actions.max() < 15
print("ok", "torch" in sys.modules and sys.modules["torch"] is not None)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok False"


def test_the_mean_stream_rule_gives_every_fish_the_mean_of_the_streams(trained, tmp_path):
    result = trained["c2vdn"][0]
    mod = load_policy(result.policy_path)
    mean = load_policy_file(save_policy(tmp_path / "mean.npz", mod.weights, "c2vdn", stream_rule="mean"))
    obs = Pool(10, seed=1).reset()[0]
    per_stream = [mod._scores(np.repeat(obs[i : i + 1], 3, axis=0), None, with_value=False) for i in range(10)]
    expected = np.array([s.mean(axis=0) for s in per_stream])  # row k of a 3-fish batch is stream k
    np.testing.assert_allclose(mean._scores(obs, None, with_value=False), expected, atol=1e-10)
    np.testing.assert_array_equal(mean.act(obs), mean.act(obs[::-1])[::-1])  # ids do not matter


def test_a_run_with_evaluations_logs_them_and_exports_the_best(tmp_path):
    settings = TrainSettings(algo="c2vdn", episodes=64, seed=2, n_envs=16, time_budget_s=0.0, select_every=1,
                             select_episodes=1, select_fish_episodes=6, select_steps=100, ensemble=1)  # fmt: skip
    result = train(settings, tmp_path, progress=False, config_overrides=QUICK)
    rows = [json.loads(json.dumps(r)) for r in csv.DictReader(open(tmp_path / "train.csv"))]
    evaluated = [r for r in rows if r.get("eval_score")]
    assert len(evaluated) == 4  # one a round once the warm-up is done, on the selection seeds
    assert all(float(r["eval_err_t"]) > 0 and "eval_30f_err_f" in r for r in evaluated)
    best = min(evaluated, key=lambda r: float(r["eval_score"]))
    assert result.exported_episodes == int(best["episode"])
    for r in evaluated:  # the score: errors, lost fish and near-collisions per episode, each case
        cases = [k[len("eval_") : -len("_err_t")] for k in r if k.endswith("_err_t") and k != "eval_err_t"]
        episodes = {c: case_episodes(int(c.split("f")[0]), 1, 6) for c in cases}  # 3 and 4 fish: 2; 10, 30: 1
        expected = sum(float(r[f"eval_{c}_err_t"]) + float(r[f"eval_{c}_err_f"]) + 100.0 * int(r[f"eval_{c}_lost"])
                       + 2.0 * int(r[f"eval_{c}_collisions"]) / episodes[c] for c in cases)  # fmt: skip
        assert float(r["eval_score"]) == pytest.approx(expected, abs=0.01 * len(cases))
        assert int(r["eval_collisions"]) == sum(int(r[f"eval_{c}_collisions"]) for c in cases)
    saved = json.loads((tmp_path / "settings.json").read_text())
    assert saved["classical"]["err_t"] > 0  # the classical controller on the same seeds, the figure's reference
    with np.load(result.policy_path) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["episodes"] == result.exported_episodes and meta["trained_episodes"] == 64
    kept = sorted((tmp_path / "evaluated").glob("episode_*.npz"))  # every evaluated policy, to choose again
    assert [int(p.stem.split("_")[1]) for p in kept] == [int(r["episode"]) for r in evaluated]
    chosen = load_policy(tmp_path / "evaluated" / f"episode_{result.exported_episodes:06d}.npz")
    obs = Pool(4, seed=3).reset()[0]
    np.testing.assert_array_equal(chosen.act(obs), load_policy(result.policy_path).act(obs))


def test_a_selection_case_runs_enough_episodes_to_hold_select_fish_episodes():
    assert [case_episodes(n, 12, 192) for n in (3, 4, 10, 30)] == [64, 48, 20, 12]
    assert [case_episodes(n, 12, 0) for n in (3, 30)] == [12, 12]
    with pytest.raises(ShoalError, match="select_fish_episodes must be an integer >= 0, got -1"):
        TrainSettings(select_fish_episodes=-1)


def test_a_loss_that_becomes_nan_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    from agents.learn.value_based import ValueBased

    settings = TrainSettings(algo="vdn", episodes=48, seed=1, checkpoint_every=1, **TINY)
    original, calls = ValueBased.update, {"n": 0}

    def poisoned(self, batch):
        calls["n"] += 1
        losses = original(self, batch)
        return {**losses, "td_loss": float("nan")} if calls["n"] > 50 else losses

    monkeypatch.setattr(ValueBased, "update", poisoned)
    with pytest.raises(ShoalError, match="training diverged: td_loss became nan") as info:
        train(settings, tmp_path, progress=False, config_overrides=QUICK)
    assert "last good checkpoint is kept" in str(info.value) and "\n" not in str(info.value)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert 0 < state["episodes_done"] < 48  # the rounds before the NaN
    assert all(torch.isfinite(p).all() for p in state["algo_state"]["online"].values())


def test_a_training_run_is_a_pure_function_of_its_seed_and_settings(tmp_path):
    settings = TrainSettings(algo="c2vdn", episodes=32, seed=4, **TINY)
    for run in ("a", "b"):
        train(settings, tmp_path / run, progress=False, config_overrides=QUICK)
    rewards = [[row["reward"] for row in csv.DictReader(open(tmp_path / run / "train.csv"))] for run in ("a", "b")]
    assert rewards[0] == rewards[1] and len(rewards[0]) == 32
    with np.load(tmp_path / "a" / "policy.npz") as a, np.load(tmp_path / "b" / "policy.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")


def test_a_pool_of_other_than_the_stream_count_gets_the_mean_of_the_streams_as_a_policy_file_does(trained):
    """Training on 5 fish with 3 streams: each fish through every stream, averaged; the exported file agrees."""
    from agents.learn.common import EnsembleMLP

    torch.manual_seed(0)
    net = EnsembleMLP(3, N_FEATURES, 16, 15)
    x = torch.randn(4, 5, N_FEATURES)
    each = torch.stack([net(x[:, i : i + 1].expand(4, 3, N_FEATURES)) for i in range(5)], dim=1)  # (4, 5, 3, 15)
    torch.testing.assert_close(net(x), each.mean(dim=2))
    algo = trained["c2vdn"][0]
    policy = load_policy(algo.policy_path)
    mean = load_policy_file(save_policy(algo.out_dir / "as-mean.npz", policy.weights, "c2vdn", stream_rule="mean"))
    obs = Pool(5, seed=4).reset()[0]
    state = torch.load(algo.out_dir / "checkpoint.pt", weights_only=True)["algo_state"]
    c2vdn = ALGORITHMS["c2vdn"](3, N_FEATURES, ALGORITHMS["c2vdn"].config_class(), seed=0)
    c2vdn.load_state_dict(state)
    with torch.no_grad():
        q = c2vdn.greedy_scores(torch.from_numpy(features(obs)[None]))[0].numpy()
    np.testing.assert_array_equal(q.argmax(axis=-1), mean.act(obs))


def test_mixed_fish_rounds_alternate_between_the_two_counts_and_fill_a_buffer_each(tmp_path):
    from agents.learn.train import Trainer

    settings = TrainSettings(algo="c2vdn", episodes=64, seed=5, mixed_fish=5, **TINY)
    trainer = Trainer(settings, tmp_path, progress=False, config_overrides=QUICK)
    trainer.run()
    sizes = {n: b.size for n, b in trainer.buffers.items()}
    assert set(sizes) == {3, 5} and sizes[3] > 0 and sizes[5] > 0  # two rounds of each
    assert trainer.buffers[5].sample(8).features.shape[1:] == (5, N_FEATURES)
    with pytest.raises(ShoalError, match=r"mixed_fish: number of fish must be an integer >= 2, got 1"):
        TrainSettings(mixed_fish=1)
    # the recipe mixes 3- and 5-fish rounds; MADDPG's critic sees exactly n_fish, so it does not, and says so
    assert TrainSettings().mixed_fish == 5 and TrainSettings(algo="vdn").mixed_fish == 5
    assert TrainSettings(algo="maddpg").mixed_fish == 0 and TrainSettings(mixed_fish=0).mixed_fish == 0
    with pytest.raises(ShoalError, match=r"mixed_fish=5: maddpg's critic sees exactly n_fish fish; give mixed_fish=0"):
        TrainSettings(algo="maddpg", mixed_fish=5)


def test_mixed_fish_takes_a_list_and_the_rounds_cycle_through_every_count(tmp_path):
    from agents.learn.train import Trainer, apply_overrides

    settings, _ = apply_overrides(TrainSettings(algo="c2vdn", episodes=48, seed=5, **TINY), {"mixed_fish": [4, 5]})
    assert settings.mixed_fish == (4, 5) and settings.mixed_counts == (4, 5)
    trainer = Trainer(settings, tmp_path, progress=False, config_overrides=QUICK)
    trainer.run()
    assert {n: b.size > 0 for n, b in trainer.buffers.items()} == {3: True, 4: True, 5: True}  # a round of each
    with pytest.raises(ShoalError, match=r"--set mixed_fish: setting mixed_fish takes a int like 5, got \[4, 'a'\]"):
        apply_overrides(TrainSettings(), {"mixed_fish": [4, "a"]})
    with pytest.raises(ShoalError, match=r"mixed_fish: number of fish must be an integer >= 2, got 1"):
        TrainSettings(mixed_fish=(4, 1))


def test_observation_of_inverts_features_where_the_classical_law_reads_them():
    from agents.classical import ClassicalController
    from agents.features import observation_of

    pool = Pool(5, n_envs=32, seed=5)
    obs = pool.reset()
    rng = np.random.default_rng(1)
    for _ in range(40):
        obs = pool.step(rng.integers(0, 15, (32, 5))).obs
    back = observation_of(features(obs))
    kept = np.abs(features(obs)[..., 3:5]) < 10  # distance errors inside the clip come back to float32 rounding
    assert np.allclose(back[..., 3:5][kept], obs[..., 3:5][kept], atol=1e-4)
    assert np.allclose(np.delete(back, [3, 4], axis=-1), np.delete(obs, [3, 4], axis=-1), atol=1e-4)
    law = ClassicalController()
    assert np.array_equal(law.act(back), law.act(obs))


@pytest.mark.parametrize("name", ["c2vdn", "dqn"])
def test_the_teacher_term_pulls_the_greedy_actions_toward_the_classical_controllers(name):
    from agents.classical import ClassicalController
    from agents.features import observation_of
    from agents.learn.algorithms import algorithm_class
    from agents.learn.common import Batch

    pool = Pool(3, n_envs=256, seed=9)
    feats = features(pool.reset())
    taught = ClassicalController().act(observation_of(feats))
    cls = algorithm_class(name)
    agreement = {}
    for weight in (0.0, 10.0):
        algo = cls(3, N_FEATURES, cls.config_class(teacher_weight=weight), seed=0)
        # Rewards 0 everywhere: the TD error alone has no reason to prefer any action.
        batch = Batch(
            *(
                torch.from_numpy(a)
                for a in (
                    feats,
                    np.random.default_rng(0).integers(0, 15, feats.shape[:2]),
                    np.zeros(feats.shape[:2], np.float32),
                    feats,
                )
            )
        )
        for _ in range(150):
            losses = algo.update(batch)
        assert ("teacher_loss" in losses) == (weight > 0)
        agreement[weight] = float((algo.act(feats, epsilon=0.0) == taught).mean())
    assert agreement[10.0] > 0.75 > agreement[0.0] + 0.5, agreement


def _teacher_batch(n_envs: int = 64):
    """(features, the c2vdn class, a batch of them with random actions and no reward): the teacher gate's tests."""
    from agents.learn.algorithms import algorithm_class
    from agents.learn.common import Batch

    feats = features(Pool(3, n_envs=n_envs, seed=9).reset())
    actions = np.random.default_rng(0).integers(0, 15, feats.shape[:2])
    batch = Batch(*(torch.from_numpy(a) for a in (feats, actions, np.zeros(feats.shape[:2], np.float32), feats)))
    return feats, algorithm_class("c2vdn"), batch


def test_the_teacher_gate_leaves_agents_in_formation_to_the_td_error_alone():
    feats, cls, batch = _teacher_batch()
    gap_error_cm = np.abs(feats[..., 3:5]).max(axis=-1) * 10.0
    losses = {}
    for gate in (0.0, float(np.median(gap_error_cm)), float(gap_error_cm.max()) + 1.0):
        algo = cls(3, N_FEATURES, cls.config_class(teacher_weight=1.0, teacher_gate_cm=gate), seed=0)
        losses[gate] = algo.update(batch)["teacher_loss"]
    everyone, half, nobody = losses.values()
    assert nobody == 0.0 and 0.0 < half < everyone, losses


def test_the_teacher_teaches_a_crowded_agent_under_the_gate_when_told_to():
    feats, cls, batch = _teacher_batch()
    observed_cm = feats[..., 3:5] * 10.0 + feats[..., 11:13] * 100.0
    nearest_cm = observed_cm.min(axis=-1)
    gate = float((np.abs(feats[..., 3:5]).max(axis=-1) * 10.0).max()) + 1.0  # no agent taught by its gap error
    losses = {}
    for close in (0.0, float(np.median(nearest_cm)), float(nearest_cm.max()) + 1.0):
        config = cls.config_class(teacher_weight=1.0, teacher_gate_cm=gate, teacher_close_cm=close)
        losses[close] = cls(3, N_FEATURES, config, seed=0).update(batch)["teacher_loss"]
    nobody, half, everyone = losses.values()
    assert nobody == 0.0 and 0.0 < half < everyone, losses
    config = cls.config_class(teacher_weight=1.0, teacher_gate_cm=gate, teacher_close_cm=float(nearest_cm.max()) + 1.0,
                              teacher_close_teaches="speed")  # fmt: skip
    speed_only = cls(3, N_FEATURES, config, seed=0).update(batch)["teacher_loss"]
    assert 0.0 < speed_only < everyone  # the best action at the law's speed is never further off than the law's own


def test_the_ordinal_margin_grows_with_the_speed_levels_between_an_action_and_the_teachers():
    from agents.learn.value_based import teacher_margins

    taught = torch.tensor([12, 2, 7])  # high straight, low straight, middle straight
    flat, ordinal = (teacher_margins(taught, 0.5, rule) for rule in ("flat", "ordinal"))
    assert torch.equal(flat.sum(dim=-1), torch.full((3,), 7.0))  # 0.5 for each of the 14 others
    assert ordinal[0].tolist() == [1.0] * 5 + [0.5] * 7 + [0.0] + [0.5] * 2
    assert ordinal[1].tolist() == [0.5] * 2 + [0.0] + [0.5] * 7 + [1.0] * 5
    assert ordinal[2].tolist() == flat[2].tolist()  # the middle level is one level from either other
    _, cls, _ = _teacher_batch()
    q = torch.tensor([[0.0] * 5 + [0.9] * 5 + [1.0] * 5])  # the levels' best values 0, 0.9, 1.0; the law's: low
    shortfall = {rule: cls(3, N_FEATURES, cls.config_class(teacher_margin=0.5, teacher_margin_rule=rule), seed=0)
                 ._speed_shortfall(q, torch.tensor([2])).item() for rule in ("flat", "ordinal")}  # fmt: skip
    assert shortfall == pytest.approx({"flat": 1.5, "ordinal": 2.0})  # the high level is two from the low one


def test_the_flat_margin_pushes_the_middle_level_lowest_past_the_gate_and_the_ordinal_one_does_not():
    from agents.classical import ClassicalController
    from agents.features import observation_of

    feats, cls, batch = _teacher_batch(n_envs=256)
    past_gate = np.abs(feats[..., 3:5]).max(axis=-1) * 10.0 > 8.0
    levels = ClassicalController().act(observation_of(feats))[past_gate] // 5
    assert np.mean(levels != 1) > 0.9  # past the gate the law picks the low or the high level
    lowest_middle = {}
    for rule in ("flat", "ordinal"):
        config = cls.config_class(teacher_weight=10.0, teacher_gate_cm=8.0, teacher_margin_rule=rule)
        algo = cls(3, N_FEATURES, config, seed=0)
        for _ in range(150):
            algo.update(batch)
        with torch.no_grad():
            q = algo.q_values(algo.online, torch.from_numpy(feats)).numpy()
        best_per_level = q.reshape(*q.shape[:2], 3, 5).max(axis=-1)[past_gate]
        lowest_middle[rule] = float(np.mean(best_per_level.argmin(axis=-1) == 1))
    assert lowest_middle["flat"] > 0.5 > 0.15 > lowest_middle["ordinal"], lowest_middle


def test_the_teacher_teaches_agents_in_formation_their_speed_when_told_to():
    feats, cls, batch = _teacher_batch()
    gap_error_cm = np.abs(feats[..., 3:5]).max(axis=-1) * 10.0
    losses = {}
    for gate, in_formation in ((float(gap_error_cm.max()) + 1.0, "nothing"), (float(gap_error_cm.max()) + 1.0, "speed"),
                               (0.0, "nothing")):  # fmt: skip
        config = cls.config_class(teacher_weight=1.0, teacher_gate_cm=gate, teacher_in_formation=in_formation)
        losses[(gate > 0, in_formation)] = cls(3, N_FEATURES, config, seed=0).update(batch)["teacher_loss"]
    nobody, speed_only, everyone = losses.values()
    assert nobody == 0.0 and 0.0 < speed_only < everyone, losses  # every agent in formation: its speed alone taught
    with pytest.raises(ShoalError, match="teacher_in_formation must be one of nothing, speed, got 'turn'"):
        cls.config_class(teacher_in_formation="turn")


def test_the_torch_free_list_of_value_based_algorithms_is_the_registrys():
    from agents.learn.settings import VALUE_BASED_ALGORITHMS
    from agents.learn.value_based import ValueBased

    assert sorted(VALUE_BASED_ALGORITHMS) == sorted(n for n, c in ALGORITHMS.items() if issubclass(c, ValueBased))


@pytest.mark.parametrize("name", ["c2vdn", "ddpg"])
def test_a_checkpoints_optimiser_moments_load_but_the_runs_own_learning_rates_stay(name):
    from agents.learn.algorithms import algorithm_class
    from agents.learn.common import Batch

    cls = algorithm_class(name)
    first = cls(3, N_FEATURES, cls.config_class(), seed=0)
    if name == "c2vdn":  # one step, so that Adam holds moments to carry over
        feats = features(Pool(3, n_envs=32, seed=9).reset())
        actions = np.random.default_rng(0).integers(0, 15, feats.shape[:2])
        first.update(Batch(*(torch.from_numpy(a) for a in (feats, actions, np.ones(feats.shape[:2], np.float32),
                                                            feats))))  # fmt: skip
    slow = cls.config_class(lr=first.config.lr / 4, **({"critic_lr": 1e-5} if name == "ddpg" else {}))
    second = cls(3, N_FEATURES, slow, seed=1)
    second.load_state_dict(first.state_dict())
    optimisers = {k: m for k, m in second.modules().items() if isinstance(m, torch.optim.Optimizer)}
    assert optimisers
    for key, optimiser in optimisers.items():
        expected = slow.critic_lr if "critic" in key else slow.lr
        assert [g["lr"] for g in optimiser.param_groups] == [expected], key
    for key, module in second.modules().items():
        if key in optimisers and name == "c2vdn":
            saved = first.modules()[key].state_dict()["state"]
            assert saved and all(torch.equal(saved[i]["exp_avg"], s["exp_avg"])
                                 for i, s in module.state_dict()["state"].items())  # fmt: skip


@pytest.mark.parametrize("name", ["c2vdn", "vdn", "dqn"])
@pytest.mark.parametrize("n_agents", [3, 5])
def test_the_update_takes_the_loss_and_gradients_of_one_pass_over_both_halves(name, n_agents):
    """The chooser of the next action runs outside the graph: the same loss and gradients as the one online pass over
    this and the next features that the update made before (backward then ran over both halves, twice the work)."""
    import torch.nn.functional as F  # noqa: N812

    from agents.learn.algorithms import algorithm_class
    from agents.learn.common import Batch

    rng = np.random.default_rng(3)
    cls = algorithm_class(name)
    algo = cls(3, N_FEATURES, cls.config_class(), seed=0)
    batch = Batch(
        torch.from_numpy(rng.normal(size=(1024, n_agents, N_FEATURES)).astype(np.float32)),
        torch.from_numpy(rng.integers(0, 15, (1024, n_agents))),
        torch.from_numpy(rng.normal(size=(1024, n_agents)).astype(np.float32)),
        torch.from_numpy(rng.normal(size=(1024, n_agents, N_FEATURES)).astype(np.float32)),
    )
    cfg, n = algo.config, len(batch.features)
    online_q = algo.q_values(algo.online, torch.cat([batch.features, batch.next_features]))  # the one pass
    q_all, chooser = online_q[:n], online_q[n:].detach()
    q = q_all.gather(-1, batch.actions[..., None]).squeeze(-1)
    with torch.no_grad():
        next_target = algo.q_values(algo.target, batch.next_features)
        next_q = next_target.gather(-1, chooser.argmax(dim=-1, keepdim=True)).squeeze(-1)
    reward = batch.rewards * cfg.reward_scale
    if algo.team_reward:
        q, next_q, reward = q.sum(-1), next_q.sum(-1), reward.sum(-1)
    expected = F.huber_loss(q, reward + cfg.gamma**cfg.n_step * next_q, delta=cfg.huber_delta)
    params = list(algo.online.parameters())
    expected_grads = torch.autograd.grad(expected, params)
    captured = {}
    original_step = algo._step

    def capture(optimiser, loss, parameters):
        captured["loss"] = loss.detach().clone()
        captured["grads"] = torch.autograd.grad(loss, params, retain_graph=True)
        original_step(optimiser, loss, parameters)

    algo._step = capture
    algo.update(batch)
    assert torch.equal(captured["loss"], expected.detach())
    # Within float rounding (the weight gradients' sums may be blocked differently); at the recipe's batch of 1024
    # they are bit for bit the same on the 2-core EPYC of docs/benchmarks.md.
    pairs = zip(captured["grads"], expected_grads, strict=True)
    assert all(torch.allclose(a, b, rtol=1e-5, atol=1e-7) for a, b in pairs)
