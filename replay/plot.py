"""`shoal replay plot`: which fish, when: a recording's trails, circles and slots, its errors over time (the swarm's
RMS or one line per fish) with the steady window and every change marked, the pool at one time, an animation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.recording import Recording, read_recording, segment_episode, segments
from simhub.actions import STEP_HZ
from simhub.config import BODY_LENGTH_CM, ModelConfig, TaskConfig
from simhub.errors import ShoalError
from simhub.plot import figure_format, save_figure, shade_steady_window

GIF_FRAMES = 120
"""Most frames an animation gets, evenly spaced over the recording."""
GIF_FPS = 12
BODY_WIDTH_CM = TaskConfig().body_width_cm
"""A body width (cm): the width of each fish as drawn."""
CHANGE_LABEL = "membership or formation changed"


def _pool(ax, model: ModelConfig) -> None:
    import matplotlib.pyplot as plt

    ax.add_patch(plt.Rectangle((0, 0), model.pool_width_cm, model.pool_height_cm, fill=False, lw=1.5, color="k"))
    ax.set_xlim(-5, model.pool_width_cm + 5)
    ax.set_ylim(-5, model.pool_height_cm + 5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


def _circle_xy(formation: dict, points: int = 241) -> tuple[np.ndarray, np.ndarray]:
    angle = np.linspace(0, 2 * np.pi, points)
    cx, cy = formation["centre_cm"]
    r = formation["radius_cm"]
    return cx + r * np.cos(angle), cy + r * np.sin(angle)


def fish_colours(states: list[dict]) -> dict:
    """One colour per fish id (tab10 by rank of the id), the same for its trail, arrow and error line."""
    import matplotlib.pyplot as plt

    ids = sorted({f for s in states for f in s["fish"]})
    return {f: plt.cm.tab10(i % 10) for i, f in enumerate(ids)}


def draw_fish(ax, state: dict, colour: dict) -> list:
    """Every fish of `state` at body size (BODY_LENGTH_CM x a body width) along its heading, a heading arrow past its
    nose and its id, as the Foxglove scene draws it; returns the artists."""
    import matplotlib.pyplot as plt

    artists = []
    half_l, half_w = BODY_LENGTH_CM / 2, BODY_WIDTH_CM / 2
    corners = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, -half_w], [-half_l, half_w]])
    for f, (x, y), h in zip(state["fish"], state["xy_cm"], state["heading_rad"], strict=True):
        c, s = np.cos(h), np.sin(h)
        body = corners @ np.array([[c, s], [-s, c]]) + (x, y)
        artists.append(ax.add_patch(plt.Polygon(body, closed=True, color=colour[f], alpha=0.8, zorder=5)))
        artists.append(
            ax.arrow(x, y, 0.85 * BODY_LENGTH_CM * c, 0.85 * BODY_LENGTH_CM * s, width=0.8, head_width=5.0,
                     head_length=5.0, length_includes_head=True, color="k", zorder=6)
        )  # fmt: skip
        artists.append(
            ax.annotate(str(f), (x, y), xytext=(6, 6), textcoords="offset points", color=colour[f], fontsize=9,
                        fontweight="bold", zorder=7)
        )  # fmt: skip
    return artists


def _links(ax, rec: Recording, state: dict) -> None:
    """Each fish joined to the two neighbours it observed at `state`'s step (the scene's links), if recorded."""
    where = {f: xy for f, xy in zip(state["fish"], state["xy_cm"], strict=True)}
    drawn = False
    for o in rec.of_type("shoal.FishObservation"):
        if o.get("step") != state["step"] or o.get("fish") not in where:
            continue
        for j in o.get("neighbours", []):
            if j in where:
                (x0, y0), (x1, y1) = where[o["fish"]], where[j]
                ax.plot([x0, x1], [y0, y1], color="tab:blue", lw=0.8, alpha=0.6, zorder=4,
                        label=None if drawn else "observed neighbours")  # fmt: skip
                drawn = True


def _slots(ax, state: dict, colour: dict) -> None:
    """The slots of the formation in force at `state`, turned to its first fish's angular position."""
    f = state["formation"]
    cx, cy = f["centre_cm"]
    slots = np.asarray(f["slots_rad"])
    rel = np.asarray(state["xy_cm"][0]) - np.array([cx, cy])
    turn = np.arctan2(rel[1], rel[0]) - slots[0]
    x = cx + f["radius_cm"] * np.cos(slots + turn)
    y = cy + f["radius_cm"] * np.sin(slots + turn)
    edges = [colour[i] for i in state["fish"]]
    ax.scatter(x, y, s=90, facecolors="none", edgecolors=edges, lw=1.5, label="slots")


def _change(before: dict, after: dict) -> str:
    """What changed between two consecutive states of different segments, in a few characters ('+3', 'R_C 65')."""
    joined = sorted(set(after["fish"]) - set(before["fish"]))
    left = sorted(set(before["fish"]) - set(after["fish"]))
    words = [f"+{f}" for f in joined] + [f"-{f}" for f in left]
    fa, fb = after["formation"], before["formation"]
    if (fa["centre_cm"], fa["radius_cm"], fa["name"]) != (fb["centre_cm"], fb["radius_cm"], fb["name"]):
        words.append(f"{fa['name']} R_C {fa['radius_cm']:g}")
    elif not words:
        words.append("slots")
    return " ".join(words)


def frame_index(states: list[dict], at_s: float | None) -> int:
    """The index of the state nearest `at_s` seconds into the run (step / 25 Hz), or of the last one if None."""
    if at_s is None:
        return len(states) - 1
    t = np.array([s["step"] for s in states]) / STEP_HZ
    half_step = 0.5 / STEP_HZ
    if not t[0] - half_step <= at_s <= t[-1] + half_step:
        raise ShoalError(f"--at {at_s:g} s is outside the recording: its states run from {t[0]:g} to {t[-1]:g} s")
    return int(np.argmin(np.abs(t - at_s)))


def _trails(ax, states: list[dict], colour: dict, shown: int) -> None:
    """Each fish's trail up to the state shown (after it, faint); a gap where the fish was not in the pool."""
    ids = list(colour)
    column = {f: i for i, f in enumerate(ids)}
    xy = np.full((len(states), len(ids), 2), np.nan)
    for n, s in enumerate(states):
        xy[n, [column[f] for f in s["fish"]]] = s["xy_cm"]
    for f, i in column.items():
        ax.plot(xy[: shown + 1, i, 0], xy[: shown + 1, i, 1], color=colour[f], lw=0.8, alpha=0.8)
        if shown < len(states) - 1:
            ax.plot(xy[shown:, i, 0], xy[shown:, i, 1], color=colour[f], lw=0.6, alpha=0.15)


def _errors(ax, parts: list[list[dict]], seed: int, colour: dict, per_fish: bool) -> None:
    """Errors over time segment by segment, each change a dotted line, the last segment's steady window shaded."""
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for i, part in enumerate(parts):
        t = np.array([s["step"] for s in part]) / STEP_HZ
        if i > 0:
            ax.axvline(t[0], color="0.3", lw=1.0, ls=":", label=once(CHANGE_LABEL))
            ax.text(t[0], 0.98, _change(parts[i - 1][-1], part[0]) + " ", transform=ax.get_xaxis_transform(),
                    rotation=90, ha="right", va="top", fontsize=7, color="0.3")  # fmt: skip
        if len(part) < 2:
            continue
        episode = segment_episode(part, seed)
        tracking_cm = np.sqrt(episode.tracking_sq_cm2)
        if per_fish:
            for j, f in enumerate(part[0]["fish"]):
                ax.plot(t, tracking_cm[:, j], color=colour[f], lw=1.0, label=once(f"fish {f}"))
        ax.plot(t, np.sqrt(episode.tracking_sq_cm2.mean(axis=1)), color="k" if per_fish else "C0",
                lw=1.4 if per_fish else 1.5, label=once("tracking |d_i0 - R_C| (RMS over fish)"))  # fmt: skip
        ax.plot(t, np.sqrt(episode.formation_sq_cm2.mean(axis=1) / 2), color="0.5" if per_fish else "C1",
                ls="--" if per_fish else "-", label=once("formation |d_ij - d_hat_ij| (RMS)"))  # fmt: skip
    last = parts[-1]
    shade_steady_window(ax, np.array([s["step"] for s in last]) / STEP_HZ)


def _states(rec: Recording) -> list[dict]:
    states = rec.of_type("shoal.SwarmState")
    if len(states) < 2:
        raise ShoalError(f"{rec.path} has {len(states)} swarm states: nothing to plot (was the hub recorded?)")
    return states


def plot_figure(rec: Recording, per_fish: bool = False, at_s: float | None = None, states: list[dict] | None = None):
    """A recording's figure (the pool at its last state or nearest `at_s`, errors over time) and the step shown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = states or _states(rec)
    model = ModelConfig()
    info = rec.run_info()
    seed = int(info.get("seed") or 0)
    parts = segments(states)
    colour = fish_colours(states)
    k = frame_index(states, at_s)
    shown = states[k]
    t_shown = shown["step"] / STEP_HZ

    fig, (ax_pool, ax_err) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1.25, 1]})
    _pool(ax_pool, model)
    earlier, first = [], 0
    for part in parts:  # the formations in force before the state shown, each once
        f = part[0]["formation"]
        if first <= k and f != shown["formation"] and f not in earlier:
            earlier.append(f)
        first += len(part)
    for f in earlier:
        ax_pool.plot(*_circle_xy(f), color="0.6", lw=1)
    here = shown["formation"]
    ax_pool.plot(*_circle_xy(here), "k--", lw=1, label=f"target circle R_C = {here['radius_cm']:.1f} cm")
    _trails(ax_pool, states, colour, k)
    draw_fish(ax_pool, shown, colour)
    _links(ax_pool, rec, shown)
    _slots(ax_pool, shown, colour)
    ax_pool.legend(loc="upper right", fontsize=8)
    which = "the last state" if at_s is None else f"nearest {at_s:g} s"
    ax_pool.set_title(
        f"{rec.path.name}: {len(colour)} fish, {info.get('mode')}, seed {info.get('seed')}\n"
        f"step {shown['step']} ({t_shown:.2f} s, {which}): fish {shown['fish']}"
    )

    _errors(ax_err, parts, seed, colour, per_fish)
    if at_s is not None:
        ax_err.axvline(t_shown, color="k", lw=1.0, label=f"shown: step {shown['step']}")
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("tracking error per fish (cm)" if per_fish else "error (cm)")
    ax_err.set_yscale("symlog", linthresh=1.0)
    ax_err.set_ylim(bottom=0.0)  # distances: symlog would otherwise pad below zero
    ax_err.legend(fontsize=8, ncol=2 if len(ax_err.get_legend_handles_labels()[1]) > 7 else 1)
    ax_err.grid(alpha=0.3)
    fig.tight_layout()
    return fig, shown["step"]


def plot_recording(
    path,
    out: str | Path,
    gif: str | Path | None = None,
    recording: Recording | None = None,
    per_fish: bool = False,
    at_s: float | None = None,
    gif_frames: int = GIF_FRAMES,
) -> dict:
    """Write the figure to exactly `out` (its suffix names the format) and the animation to `gif`; what was written.

    Returns {"plot", "gif", "states", "segments", "step"}: the files, the counts, the step the pool shows.
    """
    import matplotlib.pyplot as plt

    figure_format(out)  # refuse a bad name before the work
    if gif is not None and Path(gif).suffix.lower() != ".gif":
        raise ShoalError(f"cannot write an animation to {str(gif)!r}: name a file ending in .gif")
    rec = recording or read_recording(path)
    states = _states(rec)
    fig, step = plot_figure(rec, per_fish, at_s, states)
    save_figure(fig, out)
    plt.close(fig)
    if gif is not None:
        write_gif(states, gif, ModelConfig(), fish_colours(states), gif_frames)
    return {
        "plot": str(out),
        "gif": str(gif) if gif is not None else None,
        "states": len(states),
        "segments": len(segments(states)),
        "step": step,
    }


def write_gif(states: list[dict], path, model: ModelConfig, colour: dict, frames: int = GIF_FRAMES) -> int:
    """An animation of the pool: circle, every fish's arrow and id each frame; returns the number of frames."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    index = np.unique(np.linspace(0, len(states) - 1, min(frames, len(states))).astype(int))
    fig, ax = plt.subplots(figsize=(6, 4.2))
    _pool(ax, model)
    circle = ax.plot([], [], "k--", lw=1)[0]
    stamp = ax.set_title("")
    fish: list = []

    def draw(frame: int):
        for artist in fish:
            artist.remove()
        s = states[frame]
        circle.set_data(*_circle_xy(s["formation"], 121))
        fish[:] = draw_fish(ax, s, colour)
        stamp.set_text(f"step {s['step']} ({s['step'] / STEP_HZ:.2f} s), fish {s['fish']}")
        return [circle, stamp, *fish]

    FuncAnimation(fig, draw, frames=index, init_func=lambda: [], blit=False).save(
        str(path), writer=PillowWriter(fps=GIF_FPS)
    )
    plt.close(fig)
    return len(index)
