"""The episode figure: trajectories on the pool with the circle and slots, and the errors over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simhub.actions import STEP_HZ
from simhub.config import ModelConfig
from simhub.episode import EpisodeResult
from simhub.errors import ShoalError
from simhub.metrics import window_slice

PLOT_FORMATS = ("png", "svg", "pdf", "jpg", "jpeg", "webp", "tif", "tiff", "eps", "ps")
"""What a figure can be written as; the file's suffix names which."""


def figure_format(path: str | Path) -> str:
    """The format a figure written to `path` takes, from its suffix; ShoalError if it names none of PLOT_FORMATS."""
    suffix = Path(path).suffix.lower().removeprefix(".")
    if suffix not in PLOT_FORMATS:
        what = f"suffix {Path(path).suffix!r}" if suffix else "no suffix"
        raise ShoalError(
            f"cannot write a figure to {str(path)!r} ({what}): name a file ending in "
            + ", ".join(f".{f}" for f in PLOT_FORMATS)
        )
    return suffix


def save_figure(fig, path: str | Path) -> Path:
    """Write `fig` to exactly `path`, in the format its suffix names (nothing else is written)."""
    path = Path(path)
    # an explicit format: matplotlib would otherwise append ".png" to a name it does not recognise
    fig.savefig(path, format=figure_format(path), dpi=110, bbox_inches="tight")
    return path


def shade_steady_window(ax, t_s: np.ndarray) -> None:
    """Shade the steady window (metrics.window_slice) of an episode whose T + 1 states are at times `t_s`."""
    n_steps = len(t_s) - 1
    if n_steps < 1:
        return
    steady = window_slice("steady", n_steps)
    # rows() evaluate the states the actions led to (1..T): the window's first state is 1 + its first step
    ax.axvspan(t_s[1 + steady.start], t_s[-1], color="0.9", zorder=0, label="steady window")


def plot_episode(result: EpisodeResult, path: str | Path, model: ModelConfig | None = None, title: str = "") -> Path:
    """Write the figure of `result` to exactly `path` (its suffix names the format) and return the path."""
    figure_format(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = model or ModelConfig()
    formation = result.formation
    poses = result.poses
    fig, (ax_pool, ax_err) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1.25, 1]})

    ax_pool.add_patch(plt.Rectangle((0, 0), model.pool_width_cm, model.pool_height_cm, fill=False, lw=1.5, color="k"))
    centre = np.asarray(formation.centre_cm)
    angle = np.linspace(0, 2 * np.pi, 361)
    ax_pool.plot(
        centre[0] + formation.radius_cm * np.cos(angle),
        centre[1] + formation.radius_cm * np.sin(angle),
        "k--",
        lw=1,
        label=f"target circle R_C = {formation.radius_cm:.1f} cm",
    )
    colours = plt.cm.tab10(np.arange(result.n_fish) % 10)
    for i in range(result.n_fish):
        ax_pool.plot(poses[:, i, 0], poses[:, i, 1], color=colours[i], lw=0.8, alpha=0.8)
        x, y, h = poses[-1, i]
        ax_pool.annotate(
            "",
            xy=(x + 14 * np.cos(h), y + 14 * np.sin(h)),
            xytext=(x, y),
            arrowprops={"arrowstyle": "-|>", "color": colours[i], "lw": 2},
        )
        ax_pool.text(x, y, f" {i}", color=colours[i], fontsize=9)
    # Slots drawn where the formation would put them, turned to fish 0's final angular position.
    rel0 = poses[-1, 0, :2] - centre
    rotation = np.arctan2(rel0[1], rel0[0]) - formation.slot_angles_rad[0]
    slot_xy = formation.slot_positions_cm(rotation)
    ax_pool.scatter(slot_xy[:, 0], slot_xy[:, 1], s=90, facecolors="none", edgecolors=colours, lw=1.5, label="slots")
    ax_pool.set_xlim(-5, model.pool_width_cm + 5)
    ax_pool.set_ylim(-5, model.pool_height_cm + 5)
    ax_pool.set_aspect("equal")
    ax_pool.set_xlabel("x (cm)")
    ax_pool.set_ylabel("y (cm)")
    ax_pool.legend(loc="upper right", fontsize=8)
    ax_pool.set_title(title or f"{result.n_fish} fish, seed {result.seed}")

    t = np.arange(len(poses)) / STEP_HZ
    ax_err.plot(t, np.sqrt(result.tracking_sq_cm2.mean(axis=1)), label="tracking |d_i0 - R_C| (RMS over fish)")
    ax_err.plot(t, np.sqrt(result.formation_sq_cm2.mean(axis=1) / 2), label="formation |d_ij - d_hat_ij| (RMS)")
    shade_steady_window(ax_err, t)
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("error (cm)")
    ax_err.set_yscale("symlog", linthresh=1.0)
    ax_err.legend(fontsize=8)
    ax_err.grid(alpha=0.3)
    fig.tight_layout()
    path = save_figure(fig, path)
    plt.close(fig)
    return path
