"""Why a fish leaves: one episode of a policy, its paths, its fish's distance to the circle and its commanded turns.

    python benchmarks/lost_fish.py --policy docs/runtime/default-8000ep-2026-12-13.npz --seed 10002 \
        --compare default --out docs/lost_fish.png

The first policy is drawn on the left, `--compare` (if given) on the right, on the same episode (4 fish,
R_C = 80 unless --fish/--radius). A fish is lost when its steady-window mean squared distance to the
circle exceeds 25 cm^2 (simhub.metrics.LOST_CM2); those are drawn in red. The commanded curvature is the
chosen action's Table-I heading change per cm, times R_C: 1 holds a fish on the circle, above 1 turns it in.
The last panel is each fish's angle around the circle ahead of fish 0 against its slot's (dashed): two lines
that cross are two fish that swapped places, which a formation of distances cannot swim out of unless one passes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents import load_policy
from simhub import run_episode
from simhub.actions import DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, STEP_HZ, heading_change_rad
from simhub.formation import POOL_CENTRE_CM
from simhub.metrics import LOST_CM2


def column(axes, result, name: str, radius_cm: float) -> None:
    """Three panels of one episode: paths, d_i over time, commanded curvature."""
    xy, n = result.poses[..., :2], result.n_fish
    d = radius_cm - np.hypot(xy[..., 0] - POOL_CENTRE_CM[0], xy[..., 1] - POOL_CENTRE_CM[1])
    steps = len(result.actions)
    lost = set(np.flatnonzero((d[1:][steps // 2 :] ** 2).mean(axis=0) > LOST_CM2).tolist())
    t = np.arange(len(d)) / STEP_HZ
    ax = axes[0]
    ax.add_patch(__import__("matplotlib").patches.Rectangle((0, 0), 300, 200, fill=False, lw=2))
    a = np.linspace(0, 2 * np.pi, 300)
    ax.plot(POOL_CENTRE_CM[0] + radius_cm * np.cos(a), POOL_CENTRE_CM[1] + radius_cm * np.sin(a), "k--", lw=1)
    for i in range(n):
        ax.plot(xy[:, i, 0], xy[:, i, 1], color="C3" if i in lost else f"C{i % 3}", lw=0.8,
                label=f"fish {i}, steady mean d {d[steps // 2 :, i].mean():+.0f} cm")  # fmt: skip
    ax.set_aspect("equal")
    ax.set_xlim(-5, 305)
    ax.set_ylim(-5, 205)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{name}: {len(lost)} of {n} fish lost", fontsize=10)
    ax = axes[1]
    for i in range(n):
        ax.plot(t, d[:, i], color="C3" if i in lost else "0.6", lw=0.7)
    ax.axhline(40, color="k", ls=":", lw=0.8, label="|d_i| = R_E (40 cm): out of the traction circle's reach")
    ax.axhline(-40, color="k", ls=":", lw=0.8)
    ax.axhline(radius_cm - 100, color="b", ls="--", lw=0.8, label="the pool's wall (y)")
    ax.set_ylabel("d_i (cm, > 0 inside)")
    ax.legend(fontsize=7)
    ax = axes[2]
    curvature = heading_change_rad(DELTA_ALPHA_TABLE_RAD)[result.actions] / DELTA_P_CM[result.actions] * radius_cm
    for i in range(n):
        ax.plot(t[1:], np.convolve(curvature[:, i], np.ones(25) / 25, mode="same"), lw=0.7,
                color="C3" if i in lost else "0.6")  # fmt: skip
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="the target circle's curvature")
    ax.set_ylabel("commanded curvature x R_C (1 s mean)")
    ax.legend(fontsize=7)
    ax = axes[3]
    centre = np.asarray(result.formation.centre_cm)
    angle = np.arctan2(xy[..., 1] - centre[1], xy[..., 0] - centre[0])
    ahead_deg = np.degrees(np.mod(angle - angle[:, :1], 2 * np.pi))
    slots_deg = np.degrees(np.mod(np.asarray(result.formation.slot_angles_rad) - result.formation.slot_angles_rad[0],
                                  2 * np.pi))  # fmt: skip
    for i in range(1, n):
        ax.plot(t, ahead_deg[:, i], color=f"C{i % 10}", lw=0.8, label=f"fish {i}")
        ax.axhline(slots_deg[i], color=f"C{i % 10}", ls="--", lw=0.6)
    ax.set_ylabel("angle ahead of fish 0 (deg; dashed: its slot)")
    ax.set_ylim(0, 360)
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="upper right")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--compare")
    parser.add_argument("--fish", type=int, default=4)
    parser.add_argument("--radius", type=float, default=80.0)
    parser.add_argument("--seed", type=int, default=10002)
    parser.add_argument("--out", default="lost_fish.png")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [args.policy] + ([args.compare] if args.compare else [])
    fig, axes = plt.subplots(4, len(names), figsize=(7 * len(names), 16), squeeze=False)
    for k, name in enumerate(names):
        result = run_episode(load_policy(name), args.fish, 1500, seed=args.seed, radius_cm=args.radius)
        label = Path(name).stem if name.endswith(".npz") else name
        column(axes[:, k], result, f"{label}, {args.fish} fish, R_C {args.radius:g}, seed {args.seed}", args.radius)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"figure written to {args.out}")


if __name__ == "__main__":
    main()
