"""Training figures: the reward and the greedy evaluation against wall time (curve.png), and reward curves of runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(values)))
    return np.convolve(values, np.ones(window) / window, mode="valid")


def plot_training(
    log: list[dict], path: Path, title: str, reference: dict | None = None, exported_episode: int | None = None
) -> Path:
    """Episode reward, and the greedy evaluation's steady err_t and err_f, against wall time.

    `reference`: {"err_t", "err_f"} of the classical controller on the same evaluation seeds, drawn as lines,
    so the figure says when the policy is good, not only that reward rose. `exported_episode`: the evaluation
    exported, when it is not the lowest score (a taught stage's policy is chosen among its own evaluations).
    """
    plt = _pyplot()
    fig, (ax_r, ax_e) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    wall = np.array([row["wall_s"] for row in log]) / 60.0
    reward = np.array([row["reward"] for row in log])
    ax_r.plot(wall, reward, color="C0", alpha=0.15, lw=0.6)
    smooth = _smooth(reward, 200)
    ax_r.plot(wall[len(wall) - len(smooth) :], smooth, color="C0", lw=2, label="episode reward (200-episode mean)")
    taught = [row["wall_s"] for row in log if str(row.get("stage", 1)) == "2"]
    if taught:  # a run in two stages (agents.learn.stages)
        for ax in (ax_r, ax_e):
            ax.axvline(taught[0] / 60.0, color="C4", ls="-.", lw=1, label="the taught stage starts")
    ax_r.set_ylabel("reward (cm, sum over the episode)")
    ax_r.legend(fontsize=8)
    ax_r.grid(alpha=0.3)
    ax_r.set_title(title)
    evals = [row for row in log if "eval_err_t" in row]
    if evals:
        t = np.array([row["wall_s"] for row in evals]) / 60.0
        for key, colour, label in (("eval_err_t", "C1", "err_t"), ("eval_err_f", "C2", "err_f")):
            ax_e.plot(t, [row[key] for row in evals], "o-", color=colour, ms=3, label=f"greedy {label} (mean of cases)")
            if reference:
                ax_e.axhline(reference[label], color=colour, ls="--", lw=1, label=f"classical {label}, same seeds")
        lost = [(x, row["eval_score"]) for x, row in zip(t, evals, strict=True) if row["eval_lost"]]
        if lost:
            ax_e.plot([x for x, _ in lost], [min(row["eval_err_t"] for row in evals)] * len(lost), "x", color="C3",
                      label="an evaluation with a lost fish")  # fmt: skip
        best = min(evals, key=lambda row: row["eval_score"])
        label = "exported (lowest score)"
        if exported_episode is not None:
            best = next((row for row in evals if row["episode"] == exported_episode), best)
            label = "exported (the taught stage's lowest score)"
        ax_e.axvline(best["wall_s"] / 60.0, color="0.5", ls=":", lw=1, label=label)
        ax_e.set_yscale("log")
        ax_e.legend(fontsize=7, ncol=2)
    ax_e.set_ylabel("steady error (cm^2), selection seeds")
    ax_e.set_xlabel("wall time (min)")
    ax_e.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_curves(curves: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """Episode reward against episode for each named curve (raw faint, 50-episode mean bold)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, (label, reward) in enumerate(curves.items()):
        colour = f"C{k}"
        x = np.arange(1, len(reward) + 1)
        ax.plot(x, reward, color=colour, alpha=0.15, lw=0.6)
        smooth = _smooth(reward, 50)
        ax.plot(x[len(x) - len(smooth) :], smooth, color=colour, lw=2, label=label)
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward (sum over the episode, mean over fish)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_ensemble_training(
    logs: list[list[dict]], path: Path, title: str, reference: dict | None, merged: dict | None, wall_s: float
) -> Path:
    """An ensemble's members' reward and greedy evaluations against wall time (they train side by side), the
    classical controller's errors on the same seeds, and the merged policy's evaluation at the end (`wall_s`)."""
    plt = _pyplot()
    fig, (ax_r, ax_e) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for k, log in enumerate(logs):
        wall = np.array([float(row["wall_s"]) for row in log]) / 60.0
        smooth = _smooth(np.array([float(row["reward"]) for row in log]), 200)
        ax_r.plot(wall[len(wall) - len(smooth) :], smooth, color=f"C{k}", lw=2, label=f"member {k} (200-episode mean)")
        evals = [row for row in log if "eval_err_t" in row]
        t = [float(row["wall_s"]) / 60.0 for row in evals]
        ax_e.plot(t, [float(row["eval_err_t"]) for row in evals], "o-", color=f"C{k}", ms=3, label=f"member {k} err_t")
        ax_e.plot(t, [float(row["eval_err_f"]) for row in evals], "s--", color=f"C{k}", ms=3, label=f"member {k} err_f")
        taught = [float(row["wall_s"]) / 60.0 for row in log if str(row.get("stage", 1)) == "2"]
        if taught:  # a member in two stages (agents.learn.stages)
            for ax in (ax_r, ax_e):
                ax.axvline(taught[0], color=f"C{k}", ls="-.", lw=1, label=f"member {k}: the taught stage starts")
    if reference:
        for key, ls in (("err_t", "-"), ("err_f", "--")):
            ax_e.axhline(reference[key], color="0.4", ls=ls, lw=1, label=f"classical {key}, same seeds")
    if merged:
        ax_e.plot([wall_s / 60.0], [merged["eval_err_t"]], "*", color="k", ms=12, label="merged policy err_t")
        ax_e.plot([wall_s / 60.0], [merged["eval_err_f"]], "P", color="k", ms=10, label="merged policy err_f")
    ax_r.set_ylabel("reward (cm, sum over the episode)")
    ax_r.set_title(title)
    ax_r.legend(fontsize=8)
    ax_r.grid(alpha=0.3)
    ax_e.set_yscale("log")
    ax_e.set_ylabel("steady error (cm^2), selection seeds")
    ax_e.set_xlabel("wall time (min)")
    ax_e.legend(fontsize=7, ncol=2)
    ax_e.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
