"""`shoal replay plot` answers which fish, when: per-fish errors, the steady window, every change drawn as the legend
says, the pool at one time with ids and headings, GIF frames with both, and exactly the files asked for."""

import subprocess
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from msgspec.structs import replace
from procs import SHOAL

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from PIL import Image  # noqa: E402

import replay.plot  # noqa: E402
from agents.classical import ClassicalController  # noqa: E402
from replay.plot import CHANGE_LABEL, plot_figure, plot_recording, write_gif  # noqa: E402
from replay.recording import Entry, Recording, read_recording, segment_episode  # noqa: E402
from simhub.actions import STEP_HZ  # noqa: E402
from simhub.config import (
    BODY_LENGTH_CM,  # noqa: E402
    ModelConfig,  # noqa: E402
)
from simhub.errors import ShoalError  # noqa: E402
from simhub.metrics import window_slice  # noqa: E402
from simhub.swarm import SwarmSettings, SwarmSim  # noqa: E402
from simhub.wire.messages import FormationMessage  # noqa: E402

DEFAULT = Path(__file__).parent / "golden" / "lockstep_4fish_default.mcap"


@pytest.fixture(scope="module")
def golden() -> Recording:
    return read_recording(DEFAULT)


def changing_recording(steps: int = 90) -> Recording:
    """A lockstep run made offline as the hub makes it: fish 3 joins at step 30, R_C is 60 cm from 55, 0 goes at 70."""
    sim = SwarmSim(SwarmSettings(seed=2, radius_cm=70.0))
    sim.set_members([0, 1, 2])
    law, entries = ClassicalController(), []
    for k in range(steps):
        if k == 30:
            sim.set_members([0, 1, 2, 3])
        if k == 55:
            sim.set_formation(FormationMessage(0.0, [150.0, 100.0], 60.0, None, "equal"))
        if k == 70:
            sim.set_members([1, 2, 3])
        observations = sim.observations(0.0)
        actions = law.act(np.array([o.values for o in observations])).tolist()
        state = sim.state(0.0, None, [])
        applied, late = sim.advance({o.fish: a for o, a in zip(observations, actions, strict=True)})
        entries.append(Entry("shoal/swarm/state", "shoal.SwarmState", k, k, replace(state, action=applied).encode()))
    entries.append(Entry("shoal/swarm/state", "shoal.SwarmState", steps, steps, sim.state(0.0, None, []).encode()))
    return Recording(Path("changes.mcap"), entries, {"shoal.hub": {"seed": "2", "mode": '"lockstep"'}})


def x_extent(span) -> tuple[float, float]:
    """Where an axvspan starts and ends on the time axis."""
    return span.get_x(), span.get_x() + span.get_width()


def labelled(ax) -> dict:
    handles, labels = ax.get_legend_handles_labels()
    return dict(zip(labels, handles, strict=True))


def test_o_writes_exactly_the_file_named_in_the_format_of_its_suffix(tmp_path):
    out = subprocess.run([*SHOAL, "replay", "plot", str(DEFAULT), "-o", str(tmp_path / "p.svg"), "--per-fish",
                          "--at", "1.52"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.svg"]
    assert b"<svg" in (tmp_path / "p.svg").read_bytes()[:500] and "step 38" in out.stdout
    written = plot_recording(DEFAULT, tmp_path / "q.png")
    assert written["plot"] == str(tmp_path / "q.png") and written["gif"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.svg", "q.png"]
    assert (tmp_path / "q.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_unsupported_or_missing_suffix_is_refused_in_one_line_and_nothing_is_written(tmp_path):
    out = subprocess.run([*SHOAL, "replay", "plot", str(DEFAULT), "-o", str(tmp_path / "p.foo")],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "p.foo" in out.stderr and ".png" in out.stderr and ".svg" in out.stderr and "Traceback" not in out.stderr
    with pytest.raises(ShoalError, match="no suffix"):
        plot_recording(DEFAULT, tmp_path / "plot")
    with pytest.raises(ShoalError, match=r"\.gif"):
        plot_recording(DEFAULT, tmp_path / "p.png", gif=tmp_path / "p.png.mp4")
    assert list(tmp_path.iterdir()) == []


def test_per_fish_draws_one_labelled_tracking_line_per_fish_in_its_trail_colour(golden):
    fig, _ = plot_figure(golden, per_fish=True)
    ax_pool, ax_err = fig.axes
    lines = {line.get_label(): line for line in ax_err.get_lines() if line.get_label().startswith("fish ")}
    assert sorted(lines) == ["fish 0", "fish 1", "fish 2", "fish 3"]
    states = golden.of_type("shoal.SwarmState")
    expected = np.sqrt(segment_episode(states, 1).tracking_sq_cm2)  # |d_i0 - R_C| of each fish, cm
    trail_colours = [line.get_color() for line in ax_pool.get_lines()[1:5]]  # after the target circle
    for i in range(4):
        assert np.allclose(lines[f"fish {i}"].get_ydata(), expected[:, i])
        assert np.allclose(lines[f"fish {i}"].get_color(), trail_colours[i])
    plt.close(fig)


@pytest.mark.parametrize("per_fish", [False, True])
def test_the_steady_window_of_the_last_segment_is_shaded(per_fish, golden):
    fig, _ = plot_figure(golden, per_fish=per_fish)
    span = labelled(fig.axes[1])["steady window"]
    steady = window_slice("steady", 100)  # 101 states, 100 actions
    assert x_extent(span) == pytest.approx(((1 + steady.start) / STEP_HZ, 100 / STEP_HZ))
    plt.close(fig)


def test_every_membership_and_formation_change_is_a_dotted_line_the_legend_names():
    rec = changing_recording()
    fig, _ = plot_figure(rec, per_fish=True)
    ax_err = fig.axes[1]
    dotted = [line for line in ax_err.get_lines() if line.get_linestyle() == ":"]
    assert [line.get_xdata()[0] for line in dotted] == pytest.approx([30 / STEP_HZ, 55 / STEP_HZ, 70 / STEP_HZ])
    assert CHANGE_LABEL in labelled(ax_err)
    assert [t.get_text().strip() for t in ax_err.texts] == ["+3", "equal R_C 60", "-0"]
    assert sorted(k for k in labelled(ax_err) if k.startswith("fish ")) == ["fish 0", "fish 1", "fish 2", "fish 3"]
    span = labelled(ax_err)["steady window"]
    assert x_extent(span) == pytest.approx(((70 + 1 + 10) / STEP_HZ, 90 / STEP_HZ))  # 20 steps from 70
    plt.close(fig)


def test_a_recording_without_changes_draws_and_names_no_change(golden):
    fig, _ = plot_figure(golden)
    ax_err = fig.axes[1]
    assert CHANGE_LABEL not in labelled(ax_err) and not ax_err.texts
    assert not [line for line in ax_err.get_lines() if line.get_linestyle() == ":"]
    plt.close(fig)


def test_at_draws_the_state_nearest_t_with_every_fish_id_and_heading(golden):
    fig, step = plot_figure(golden, at_s=1.52)
    ax_pool, ax_err = fig.axes
    assert step == 38 and "step 38 (1.52 s" in ax_pool.get_title()
    state = golden.of_type("shoal.SwarmState")[38]
    assert sorted(t.get_text() for t in ax_pool.texts) == ["0", "1", "2", "3"]
    arrows = [p for p in ax_pool.patches if type(p).__name__ == "FancyArrow"]
    bodies = [p for p in ax_pool.patches if type(p).__name__ == "Polygon"]
    assert len(arrows) == len(bodies) == 4
    for arrow, body, (x, y), h in zip(arrows, bodies, state["xy_cm"], state["heading_rad"], strict=True):
        tip = np.array([x, y]) + 0.85 * BODY_LENGTH_CM * np.array([np.cos(h), np.sin(h)])  # past the nose
        assert np.min(np.linalg.norm(arrow.get_xy() - tip, axis=1)) < 1e-6
        corners = body.get_xy()[:4]
        sides = sorted(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1))
        assert sides == pytest.approx([10.0, 10.0, BODY_LENGTH_CM, BODY_LENGTH_CM])  # the robot's size, as in Foxglove
        assert np.allclose(corners.mean(axis=0), [x, y])
    assert "shown: step 38" in labelled(ax_err)
    plt.close(fig)
    with pytest.raises(ShoalError, match="outside the recording"):
        plot_figure(golden, at_s=9.0)


def test_gif_frames_carry_every_fish_id_and_heading(tmp_path, golden, monkeypatch):
    drawn = []

    def spy(ax, state, colour):
        artists = original(ax, state, colour)
        drawn.append(sorted(a.get_text() for a in artists if hasattr(a, "get_text")))
        return artists

    original = replay.plot.draw_fish
    monkeypatch.setattr(replay.plot, "draw_fish", spy)
    states = golden.of_type("shoal.SwarmState")
    frames = write_gif(states, tmp_path / "a.gif", ModelConfig(), replay.plot.fish_colours(states), frames=8)
    with Image.open(tmp_path / "a.gif") as gif:
        assert frames == 8 and gif.n_frames == 8
    assert len(drawn) == 8 and all(ids == ["0", "1", "2", "3"] for ids in drawn)
