"""`shoal replay plot`: a recording's trajectories, circles and slots, and its formation errors over time (PNG, GIF)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.recording import Recording, read_recording, segment_episode, segments
from simhub.actions import STEP_HZ
from simhub.config import ModelConfig
from simhub.errors import ShoalError

GIF_FRAMES = 120


def _pool(ax, model: ModelConfig) -> None:
    import matplotlib.pyplot as plt

    ax.add_patch(plt.Rectangle((0, 0), model.pool_width_cm, model.pool_height_cm, fill=False, lw=1.5, color="k"))
    ax.set_xlim(-5, model.pool_width_cm + 5)
    ax.set_ylim(-5, model.pool_height_cm + 5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


def _circle(ax, formation: dict, style: str, label: str | None) -> None:
    angle = np.linspace(0, 2 * np.pi, 241)
    cx, cy = formation["centre_cm"]
    r = formation["radius_cm"]
    ax.plot(cx + r * np.cos(angle), cy + r * np.sin(angle), style, lw=1, label=label)


def plot_recording(path, out: str | Path, gif: str | Path | None = None, recording: Recording | None = None) -> dict:
    """Write the PNG (and the GIF); returns {"png", "gif", "states", "segments"}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = recording or read_recording(path)
    states = rec.of_type("shoal.SwarmState")
    if len(states) < 2:
        raise ShoalError(f"{rec.path} has {len(states)} swarm states: nothing to plot (was the hub recorded?)")
    model = ModelConfig()
    seed = int(rec.run_info().get("seed") or 0)
    parts = segments(states)
    ids = sorted({f for s in states for f in s["fish"]})
    colour = {f: plt.cm.tab10(i % 10) for i, f in enumerate(ids)}

    fig, (ax_pool, ax_err) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1.25, 1]})
    _pool(ax_pool, model)
    seen_formations: list[dict] = []
    for part in parts:
        f = part[0]["formation"]
        if f not in seen_formations:
            seen_formations.append(f)
    for f in seen_formations[:-1]:
        _circle(ax_pool, f, "0.6", None)
    last = seen_formations[-1]
    _circle(ax_pool, last, "k--", f"target circle R_C = {last['radius_cm']:.1f} cm")
    tracks: dict[int, list] = {f: [] for f in ids}
    for s in states:
        for f, xy in zip(s["fish"], s["xy_cm"], strict=True):
            tracks[f].append(xy)
    for f, xy in tracks.items():
        xy = np.asarray(xy)
        ax_pool.plot(xy[:, 0], xy[:, 1], color=colour[f], lw=0.8, alpha=0.8)
    end = states[-1]
    for f, (x, y), h in zip(end["fish"], end["xy_cm"], end["heading_rad"], strict=True):
        ax_pool.annotate("", xy=(x + 14 * np.cos(h), y + 14 * np.sin(h)), xytext=(x, y),
                         arrowprops={"arrowstyle": "-|>", "color": colour[f], "lw": 2})  # fmt: skip
        ax_pool.text(x, y, f" {f}", color=colour[f], fontsize=9)
    cx, cy = last["centre_cm"]
    slots = np.asarray(last["slots_rad"])
    rel = np.asarray(end["xy_cm"][0]) - np.array([cx, cy])
    turn = np.arctan2(rel[1], rel[0]) - slots[0]
    slot_x = cx + last["radius_cm"] * np.cos(slots + turn)
    slot_y = cy + last["radius_cm"] * np.sin(slots + turn)
    edges = [colour[f] for f in end["fish"]]
    ax_pool.scatter(slot_x, slot_y, s=90, facecolors="none", edgecolors=edges, lw=1.5, label="slots")
    ax_pool.legend(loc="upper right", fontsize=8)
    info = rec.run_info()
    ax_pool.set_title(f"{rec.path.name}: {len(ids)} fish, {info.get('mode')}, seed {info.get('seed')}")

    for i, part in enumerate(parts):
        if len(part) < 2:
            continue
        episode = segment_episode(part, seed)
        t = np.array([s["step"] for s in part]) / STEP_HZ
        ax_err.plot(t, np.sqrt(episode.tracking_sq_cm2.mean(axis=1)), color="C0",
                    label="tracking |d_i0 - R_C| (RMS over fish)" if i == 0 else None)  # fmt: skip
        ax_err.plot(t, np.sqrt(episode.formation_sq_cm2.mean(axis=1) / 2), color="C1",
                    label="formation |d_ij - d_hat_ij| (RMS)" if i == 0 else None)  # fmt: skip
        if i > 0:
            ax_err.axvline(t[0], color="0.5", lw=0.8, ls=":")
    ax_err.set_xlabel("time (s); dotted: membership or formation changed")
    ax_err.set_ylabel("error (cm)")
    ax_err.set_yscale("symlog", linthresh=1.0)
    ax_err.legend(fontsize=8)
    ax_err.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    if gif:
        _gif(states, gif, model, colour)
    return {"png": str(out), "gif": str(gif) if gif else None, "states": len(states), "segments": len(parts)}


def _gif(states: list[dict], path, model: ModelConfig, colour: dict) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    frames = np.unique(np.linspace(0, len(states) - 1, min(GIF_FRAMES, len(states))).astype(int))
    fig, ax = plt.subplots(figsize=(6, 4.2))
    _pool(ax, model)
    circle = ax.plot([], [], "k--", lw=1)[0]
    dots = ax.scatter([], [], s=40)
    stamp = ax.set_title("")

    def draw(frame: int):
        s = states[frame]
        f = s["formation"]
        angle = np.linspace(0, 2 * np.pi, 121)
        circle.set_data(
            f["centre_cm"][0] + f["radius_cm"] * np.cos(angle), f["centre_cm"][1] + f["radius_cm"] * np.sin(angle)
        )
        dots.set_offsets(np.asarray(s["xy_cm"]))
        dots.set_color([colour[i] for i in s["fish"]])
        stamp.set_text(f"step {s['step']} ({s['step'] / STEP_HZ:.1f} s)")
        return circle, dots, stamp

    FuncAnimation(fig, draw, frames=frames, blit=False).save(str(path), writer=PillowWriter(fps=12))
    plt.close(fig)
