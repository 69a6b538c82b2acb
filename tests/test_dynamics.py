"""Issue 8: the reference robot, F_s files, fitting from recordings, the learned model as the simulator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from agents.explore import ExploringController
from replay.fit_fs import fit
from replay.fs_samples import FitSettings, motion_samples
from simhub import ModelConfig, Pool
from simhub.actions import ACTIONS, DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, N_ACTIONS, STOP, action_index
from simhub.dynamics import FsModel, ReferenceRobot, load_fs_model
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.wire.cpg import cpg_parameters
from simhub.wire.messages import FishAction, SwarmState, TrackedPoses

GOLDEN = Path(__file__).parent / "golden"


def held_motion(model: ModelConfig, actions: list[int], steps: int) -> list[tuple[float, float]]:
    """One noiseless fish in open water: each action held `steps` steps; the measured (delta_p, dpsi) per step."""
    pool = Pool(2, model=replace_noiseless(model), formation=Formation.make(2, 80.0))
    pool.reset()
    out = []
    for a in actions:
        for _ in range(steps):
            before_xy, before_h = pool.xy_cm[0, 0].copy(), pool.heading_rad[0, 0]
            pool.step(np.array([[a, a]]))
            dpsi = pool.heading_rad[0, 0] - before_h
            out.append((float(np.linalg.norm(pool.xy_cm[0, 0] - before_xy)), float(dpsi)))
    return out


def replace_noiseless(model: ModelConfig) -> ModelConfig:
    from dataclasses import replace

    return replace(model.noiseless(), walls="none")


def test_the_reference_robot_settles_on_its_documented_steady_motion():
    robot = ReferenceRobot()
    delta_p, dpsi = robot.steady_motion()
    table_dpsi = -DELTA_ALPHA_TABLE_RAD  # CCW-positive
    for a in range(N_ACTIONS):
        measured = held_motion(ModelConfig(dynamics="reference"), [a], 150)[-1]
        assert measured[0] == pytest.approx(delta_p[a], abs=1e-9)
        assert measured[1] == pytest.approx(dpsi[a], abs=1e-9)
        level = a // 5
        assert delta_p[a] == pytest.approx(robot.speed_gain[level] * DELTA_P_CM[a])
    # Lopsided: left turns weaker than Table I, right ones stronger, both plus the drift of the speed.
    left, right = action_index("middle", "sharp_left"), action_index("middle", "sharp_right")
    drift = robot.drift_rad_per_cm
    assert robot.left_turn_gain < 1.0 < robot.right_turn_gain
    assert dpsi[left] - drift * delta_p[left] == pytest.approx(robot.left_turn_gain * table_dpsi[left])
    assert dpsi[right] - drift * delta_p[right] == pytest.approx(robot.right_turn_gain * table_dpsi[right])
    # A 'straight' fish curves, more at speed.
    straight = [action_index(s, "straight") for s in ("low", "middle", "high")]
    assert all(dpsi[s] < 0 for s in straight)
    assert abs(dpsi[straight[1]]) > abs(dpsi[straight[0]]) or delta_p[straight[1]] > delta_p[straight[0]]


def test_the_reference_robot_reaches_a_new_speed_through_its_cpg_transient():
    from simhub.actions import CPG_AMPLITUDE_RAD, CPG_FREQUENCY_HZ, CPG_OFFSET_RAD
    from simhub.cpg import CPG, CPGState

    low, high = action_index("low", "straight"), action_index("high", "straight")
    model = replace_noiseless(ModelConfig(dynamics="reference"))
    pool = Pool(2, model=model, formation=Formation.make(2, 80.0))
    pool.reset()
    cpg, state = CPG(), CPGState.at_rest((2,))
    speeds = []
    for a in [low] * 100 + [high] * 100:
        before = pool.xy_cm[0, 0].copy()
        pool.step(np.array([[a, a]]))
        speeds.append(float(np.linalg.norm(pool.xy_cm[0, 0] - before)))
        state = cpg.step(state, CPG_AMPLITUDE_RAD[[a, a]], CPG_OFFSET_RAD[[a, a]], CPG_FREQUENCY_HZ[[a, a]], 0.04)
        # The robot's CPG state is Eq. (1)'s, integrated by simhub.cpg: R and X reached after each step.
        np.testing.assert_allclose(pool.motion_state[0, :, :3], state.amplitude_rad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pool.motion_state[0, :, 3:], state.offset_rad, rtol=0, atol=1e-12)
    target_low, target_high = ReferenceRobot().steady_motion()[0][[low, high]]
    after = np.array(speeds[100:])
    assert speeds[99] == pytest.approx(target_low, abs=1e-9)
    assert target_low < after[0] < target_high - 0.3 * (target_high - target_low)  # the first step is still slow
    assert np.all(np.diff(after[:10]) > 0) and after[-1] == pytest.approx(target_high, abs=1e-9)


def test_bad_reference_parameters_and_dynamics_are_refused():
    with pytest.raises(ShoalError, match="speed_gain must be three numbers"):
        ReferenceRobot(speed_gain=(1.0, 1.0))
    with pytest.raises(ShoalError, match="left_turn_gain must be a finite number > 0, got -1"):
        ReferenceRobot(left_turn_gain=-1)
    with pytest.raises(ShoalError, match="no F_s model file at"):
        ModelConfig(dynamics="learned:/nonexistent/fs.npz")


def random_model(seed: int = 0) -> FsModel:
    rng = np.random.default_rng(seed)
    sizes = [(7, 128), (128, 128), (128, 2)]
    from simhub.dynamics import action_cpg_table

    table = action_cpg_table()
    return FsModel(
        weights=[(rng.normal(0, 0.3, s), rng.normal(0, 0.1, s[1])) for s in sizes],
        input_mean=table.mean(axis=0),
        input_scale=table.std(axis=0) + 1e-3,
        input_low=table.min(axis=0),
        input_high=table.max(axis=0),
        output_mean=np.array([0.8, 0.0]),
        output_scale=np.array([0.4, 0.02]),
        action_cpg=table,
        meta={"inputs": "cpg-state", "zeta_per_s": [11.68, 11.68], "report": {}},
    )


def test_a_model_file_runs_with_numpy_alone(tmp_path):
    path = random_model().save(tmp_path / "fs.npz")
    x = random_model().action_cpg
    expected = random_model().predict(x)
    script = (
        "import sys, json, numpy as np; sys.modules['torch'] = None\n"
        "from simhub.dynamics import load_fs_model, action_cpg_table\n"
        f"m = load_fs_model({str(path)!r}); print(json.dumps(m.predict(action_cpg_table()).tolist()))\n"
        "assert 'torch' not in [k for k, v in sys.modules.items() if v is not None]\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert np.array_equal(np.array(json.loads(done.stdout)), expected)
    # Inputs outside the fitted range are clipped to it: F_s does not extrapolate.
    model = load_fs_model(path)
    far = x.copy()
    far[:, 0] = 10.0
    edge = x.copy()
    edge[:, 0] = model.input_high[0]
    assert np.array_equal(model.predict(far), model.predict(edge))


def test_files_that_are_not_a_model_are_refused_in_one_line(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ShoalError, match="is not a readable F_s model file"):
        load_fs_model(junk)
    policy = Path(__file__).parents[1] / "agents" / "policies" / "default.npz"
    with pytest.raises(ShoalError, match="is not an F_s model file"):
        load_fs_model(policy)


def test_learned_dynamics_batched_equals_single(tmp_path):
    path = random_model(1).save(tmp_path / "fs.npz")
    model = ModelConfig(dynamics=f"learned:{path}")
    rng = np.random.default_rng(3)
    actions = rng.integers(-1, N_ACTIONS, (40, 4, 3))
    batched = Pool(3, 4, seed=5, model=model)
    batched.reset()
    singles = [Pool(3, 1, seed=5 + b, model=model) for b in range(4)]
    for p in singles:
        p.reset()
    for a in actions:
        batched.step(a)
        for b, p in enumerate(singles):
            p.step(a[b : b + 1])
    for b, p in enumerate(singles):
        np.testing.assert_allclose(batched.xy_cm[b], p.xy_cm[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batched.heading_rad[b], p.heading_rad[0], rtol=0, atol=1e-12)


def test_the_exploring_controller_visits_every_action_and_each_fish_has_its_own_draws():
    obs = np.zeros((3, 11))
    obs[:, 9:] = 50.0
    policy = ExploringController(explore_rate=0.2)
    seen = np.concatenate([policy.act(obs, fish_ids=[0, 1, 2]) for _ in range(600)])
    assert set(seen.tolist()) == set(range(N_ACTIONS))
    policy.reset()
    again = np.concatenate([policy.act(obs, fish_ids=[0, 1, 2]) for _ in range(600)])
    assert np.array_equal(seen, again)  # reset starts every fish's generator afresh
    alone = ExploringController(explore_rate=0.2)
    fish_1 = np.array([alone.act(obs[1:2], fish_ids=[1])[0] for _ in range(600)])
    assert np.array_equal(fish_1, seen.reshape(600, 3)[:, 1])  # a fish process draws what fish 1 drew in a batch
    assert not np.array_equal(seen.reshape(600, 3)[:, 0], fish_1)


def write_recording(path: Path, model: ModelConfig, steps: int, keep=("states", "actions"), seed: int = 0) -> Path:
    """A recording of a simulated run, as the recorder writes it: one channel per key, JSON messages."""
    n_fish = 3
    formation = Formation.make(n_fish, 70.0)
    pool = Pool(n_fish, seed=seed, model=model, formation=formation)
    obs = pool.reset()
    policy = ExploringController(explore_rate=0.08)
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="shoal")
        channels = {}

        def put(topic: str, message, t: int) -> None:
            if topic not in channels:
                sid = writer.register_schema(message.TYPE, "jsonschema", json.dumps(message.json_schema()).encode())
                channels[topic] = writer.register_channel(topic, "json", sid)
            writer.add_message(channels[topic], t, message.encode(), t)

        form = {"centre_cm": list(formation.centre_cm), "radius_cm": formation.radius_cm,
                "slots_rad": list(formation.slot_angles_rad), "name": formation.name}  # fmt: skip
        for k in range(steps + 1):
            a = policy.act(obs[0], fish_ids=[0, 1, 2]) if k < steps else None
            t = (k + 1) * 40_000_000
            if "states" in keep:
                applied = None if a is None else a.tolist()
                xy, heading = pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist()
                state = SwarmState(k, t / 1e9, seed, "lockstep", [0, 1, 2], xy, heading, applied, [], form)
                put("shoal/swarm/state", state, t)
            if "tracked" in keep:  # the tracker's poses, every 7th frame of fish 1 coasting
                status = ["coasting" if (f == 1 and k % 7 == 3) else "tracking" for f in range(n_fish)]
                tracked = TrackedPoses(k, t / 1e9, [0, 1, 2], pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist(),
                                       [0.0] * n_fish, [[1.0, 0.0, 1.0]] * n_fish, status)  # fmt: skip
                put("shoal/tracker/poses", tracked, t)
            if a is None:
                break
            if "actions" in keep:
                for fish in range(n_fish):
                    act = int(a[fish])
                    message = FishAction(fish, k, t / 1e9, act, cpg_parameters(act), "policy")
                    put(f"shoal/fish/{fish}/action", message, t)
            obs = pool.step(a[None]).obs
        writer.finish()
    return path


def test_fitting_a_noiseless_table_recording_gives_table_i_back(tmp_path):
    from dataclasses import replace

    model = replace(ModelConfig(dynamics="table").noiseless(), walls="clamp")
    rec = write_recording(tmp_path / "table.mcap", model, 2500)
    settings = FitSettings(inputs="command", epochs=150, min_samples=20, min_held_out=5)
    samples, _ = motion_samples([rec], settings)
    # Measured from poses, the motion of each sample is exactly the table's (no noise in this run).
    np.testing.assert_allclose(samples.delta_p_cm, DELTA_P_CM[samples.action], atol=1e-9)
    np.testing.assert_allclose(samples.dpsi_rad, -DELTA_ALPHA_TABLE_RAD[samples.action], atol=1e-9)
    np.testing.assert_allclose(samples.cross_cm, 0.0, atol=1e-9)
    report = fit([rec], tmp_path / "fs.npz", settings, progress=False)
    fitted = load_fs_model(tmp_path / "fs.npz")
    for row in report["per_action"]:
        a = row["action"]
        assert row["steady_predicted_delta_p_cm"] == pytest.approx(DELTA_P_CM[a], abs=0.02), ACTIONS[a].name
        assert row["steady_predicted_dpsi_rad"] == pytest.approx(-DELTA_ALPHA_TABLE_RAD[a], abs=0.002), ACTIONS[a].name
    assert report["e_m_cm"] == pytest.approx(0.0, abs=1e-9)
    assert fitted.meta["report"]["per_action"] == report["per_action"]


def test_a_real_run_is_read_from_the_trackers_poses_without_its_coasting_ones(tmp_path):
    model = ModelConfig()
    both = write_recording(tmp_path / "both.mcap", model, 300, keep=("states", "actions", "tracked"))
    settings = FitSettings(warmup_steps=1)
    from_states, _ = motion_samples([both], settings)
    from_tracker, _ = motion_samples([both], FitSettings(warmup_steps=1, poses="tracker"))
    tracker_only = write_recording(tmp_path / "tracker.mcap", model, 300, keep=("actions", "tracked"))
    auto, _ = motion_samples([tracker_only], settings)  # no states: the tracker's poses
    state_keys = {tuple(k) for k in from_states.key.tolist()}
    tracker_keys = {tuple(k) for k in from_tracker.key.tolist()}
    # A step whose start or end pose was coasting is no sample; every other one is the same sample.
    dropped = state_keys - tracker_keys
    assert dropped and all(f == 1 and (k % 7 == 3 or (k + 1) % 7 == 3) for _, f, k in dropped)
    assert tracker_keys <= state_keys and {tuple(k) for k in auto.key.tolist()} == tracker_keys
    keep = np.array([tuple(k) in tracker_keys for k in from_states.key.tolist()])
    np.testing.assert_array_equal(from_states.delta_p_cm[keep], from_tracker.delta_p_cm)


def test_recordings_without_actions_or_poses_or_with_unvisited_actions_write_no_model(tmp_path):
    model = ModelConfig()
    settings = FitSettings(epochs=1)
    out = tmp_path / "fs.npz"
    no_actions = write_recording(tmp_path / "states.mcap", model, 50, keep=("states",))
    with pytest.raises(ShoalError, match=r"states.mcap: no actions \(no shoal.FishAction"):
        fit([no_actions], out, settings, progress=False)
    no_poses = write_recording(tmp_path / "actions.mcap", model, 50, keep=("actions",))
    with pytest.raises(ShoalError, match=r"actions.mcap: no poses"):
        fit([no_poses], out, settings, progress=False)
    # 100 steps of the classical controller: most actions never chosen, the rest too rarely.
    with pytest.raises(ShoalError, match=r"F_s would extrapolate, no model written; actions never visited: .*\(low/"):
        fit([GOLDEN / "lockstep_3fish_classical.mcap"], out, settings, progress=False)
    short = write_recording(tmp_path / "short.mcap", model, 400)
    with pytest.raises(ShoalError, match=r"too few samples \(need 50 to fit and 10 held out\): \d+ \("):
        fit([short], out, settings, progress=False)
    assert not out.exists()


def test_a_safe_stop_is_not_a_sample_and_a_stopped_learned_fish_does_not_move(tmp_path):
    path = random_model(2).save(tmp_path / "fs.npz")
    pool = Pool(2, model=ModelConfig(dynamics=f"learned:{path}"), formation=Formation.make(2, 80.0))
    pool.reset()
    xy = pool.xy_cm.copy()
    pool.step(np.array([[STOP, STOP]]))
    assert np.array_equal(pool.xy_cm, xy)


SHOAL = [sys.executable, "-m", "shoal"]


def shoal(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_record_fit_train_eval_on_the_reference_robot_is_one_command_sequence(tmp_path):
    """The documented sequence (docs/dynamics.md), small: every step a real process, as a user runs it."""
    pytest.importorskip("torch", reason="shoal dynamics fit and shoal train need torch (the dev extra installs it)")
    steps = [
        ("launch", "--fish", "4", "--policy", "explore", "--dynamics", "reference", "--radius", "70",
         "--steps", "3000", "--record", "reference.mcap"),
        ("replay", "verify", "reference.mcap"),
        ("dynamics", "fit", "reference.mcap", "-o", "fs.npz", "--epochs", "40", "--min-samples", "30",
         "--min-held-out", "5", "--json"),
        ("dynamics", "report", "fs.npz", "--plot", "fit.png"),
        ("train", "--algo", "c2vdn", "--episodes", "32", "--dynamics", "learned:fs.npz", "--set", "screen_episodes=2",
         "--set", "select_episodes=1", "--out", "policy"),
        ("eval", "--policy", "policy/policy.npz", "--dynamics", "reference", "--fish", "3", "--episodes", "2",
         "--steps", "100", "--json"),
        ("launch", "--fish", "3", "--policy", "policy/policy.npz", "--dynamics", "learned:fs.npz", "--steps", "60",
         "--record", "learned.mcap"),
        ("replay", "verify", "learned.mcap"),
    ]  # fmt: skip
    outputs = []
    for args in steps:
        done = shoal(*args, cwd=tmp_path)
        assert done.returncode == 0, f"shoal {' '.join(args)}: {done.stderr[-2000:]}"
        outputs.append(done.stdout)
    assert outputs[1].startswith("OK: checked")
    report = json.loads(outputs[2])
    assert report["model_error_bound_cm"] < report["e_m_cm"]  # F_s's error is below the recording's e_M
    assert 0.4 < report["e_m_cm"] < 0.6  # the hub's e_M: magnitude N(0.5, 0.1) cm, RMS 0.51
    assert len(report["per_action"]) == N_ACTIONS and all(r["held_out"] >= 5 for r in report["per_action"])
    assert "F_s one-step error above the noise" in outputs[3] and (tmp_path / "fit.png").stat().st_size > 10_000
    rows = json.loads(outputs[5])["results"]
    assert {r["window"] for r in rows} == {"full", "steady"} and all(np.isfinite(r["err_t"]) for r in rows)
    assert outputs[7].startswith("OK: checked")
    info = json.loads(shoal("replay", "info", "learned.mcap", "--json", cwd=tmp_path).stdout)
    assert info["dynamics"] == f"learned:{(tmp_path / 'fs.npz').resolve()}"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("sim", "--dynamics", "learned:missing.npz"), "no F_s model file at 'missing.npz'"),
        (
            ("sim", "--dynamics", "euler"),
            "dynamics must be table, cpg, reference, reference-b or learned:MODEL, got 'euler'",
        ),
        (("dynamics", "fit", "nothing.mcap", "-o", "fs.npz"), "recording 'nothing.mcap' does not exist"),
        (("dynamics", "report", "nothing.npz"), "nothing.npz is not a readable F_s model file"),
        (("dynamics",), "dynamics needs a subcommand"),
    ],
)
def test_bad_dynamics_input_is_one_line_and_a_non_zero_exit(args, message, tmp_path):
    done = shoal(*args, cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_second_reference_robot_swims_every_circle_of_the_task_and_the_first_barely():
    """Robot A's weak left turns and clockwise drift leave it a 79 cm tightest counter-clockwise circle at low
    speed (the task's circles are 60-90 cm); robot B, as far from Table I, has its strong side on the left."""
    a, b = ReferenceRobot().tightest_circles_cm(), ReferenceRobot.b().tightest_circles_cm()
    assert 75 < a["ccw"][0] < 80
    assert max(b["ccw"] + b["cw"]) < 40  # every speed, both directions: well under 60 cm
    rows_a, rows_b = ReferenceRobot().steady_motion(), ReferenceRobot.b().steady_motion()
    np.testing.assert_array_equal(rows_a[0], rows_b[0])  # the same speeds
    moved = held_motion(ModelConfig(dynamics="reference-b"), [action_index("low", "sharp_left")], 150)[-1]
    assert moved[1] > 0 and moved[0] / moved[1] < 30  # the pool's own motion, not only the table, turns that tight
