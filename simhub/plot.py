"""The episode figure: trajectories on the pool with the circle and slots, and the errors over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simhub.actions import STEP_HZ
from simhub.config import ModelConfig
from simhub.episode import EpisodeResult


def plot_episode(result: EpisodeResult, path: str | Path, model: ModelConfig | None = None, title: str = "") -> Path:
    """Write a PNG of `result` to `path` and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = model or ModelConfig()
    formation = result.formation
    poses = result.poses
    n_steps = len(result.actions)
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
    ax_err.axvspan(t[1 + n_steps // 2], t[-1], color="0.9", label="steady window")
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("error (cm)")
    ax_err.set_yscale("symlog", linthresh=1.0)
    ax_err.legend(fontsize=8)
    ax_err.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
