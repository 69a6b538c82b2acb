"""Where a crowded ring's near-collisions come from: holes in the ring, per policy, and a figure of the worst episode.

    python benchmarks/crowded_ring.py --policy classical default --episodes 30 --seed 20000 --plot docs/crowded_ring.png

Each episode runs --fish fish on R_C = --radius for 1500 steps. In its steady window (simhub.metrics) the arcs
between fish that follow each other around the circle are measured every step: the episode has a hole when the
mean over the window of its largest arc exceeds --hole-factor times the equal spacing (2 pi R_C / N); a hole
lets the rest close up. Near-collisions are the protocol's (onsets of two centres closer than a body width, 10 cm).
`--plot` draws, for the worst episode of each policy (most near-collisions), every arc against time. Each row also
gives how often the fish swim at each of the three speed levels in the window; `--hold K` holds every action K steps
(a training decision's action_repeat), to show what deciding only every K-th step costs a crowded ring.
Heavy tails: one ring with a hole can carry most of a policy's count, so compare policies on 300 episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents import load_policy
from simhub.actions import SPEED_LEVELS, TURNS
from simhub.episode import EpisodeResult, run_episodes
from simhub.metrics import window_slice

STEPS = 1500


def arcs_cm(result: EpisodeResult, radius_cm: float) -> np.ndarray:
    """(T + 1, N) arcs along the circle between fish that follow each other (sorted by polar angle), cm."""
    rel = result.poses[..., :2] - np.asarray(result.formation.centre_cm)
    angles = np.sort(np.mod(np.arctan2(rel[..., 1], rel[..., 0]), 2 * np.pi), axis=-1)
    return np.diff(np.concatenate([angles, angles[:, :1] + 2 * np.pi], axis=-1), axis=-1) * radius_cm


class Held:
    """A policy whose action is chosen every `hold` steps and held in between (as a training decision holds it)."""

    def __init__(self, policy, hold: int) -> None:
        self.policy, self.hold, self.meta = policy, hold, getattr(policy, "meta", {})
        self.steps, self.action = 0, None

    def reset(self) -> None:
        self.steps = 0
        self.policy.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.steps % self.hold == 0:
            self.action = np.asarray(self.policy.act(obs))
        self.steps += 1
        return self.action


def count(policy: str, n_fish: int, radius_cm: float, episodes: int, seed: int, hole_factor: float,
          hold: int = 1) -> dict:  # fmt: skip
    """Near-collisions of `episodes` from `seed`, how many fall in episodes with a hole, the arcs' medians and the
    speed levels' shares."""
    controller = load_policy(policy) if hold == 1 else Held(load_policy(policy), hold)
    results = run_episodes(controller, n_fish, STEPS, episodes=episodes, seed=seed, radius_cm=radius_cm)
    steady = window_slice("steady", STEPS)
    spacing_cm = 2 * np.pi * radius_cm / n_fish
    rows = []
    for r in results:
        arcs = arcs_cm(r, radius_cm)[1:][steady]
        rows.append((r.collisions("steady"), arcs.max(axis=-1).mean(), arcs.min(axis=-1).mean()))
    collisions, largest, smallest = (np.array(c) for c in zip(*rows, strict=True))
    holed = largest > hole_factor * spacing_cm
    worst = int(np.argmax(collisions))
    speed_level = np.stack([r.actions[steady] for r in results]) // len(TURNS)  # (episodes, steps, fish)
    return {
        "policy": policy,
        "hold_steps": hold,
        "speed_level_shares": [float((speed_level == k).mean()) for k in range(len(SPEED_LEVELS))],
        "episodes": episodes,
        "near_collisions": int(collisions.sum()),
        "episodes_with_near_collisions": int((collisions > 0).sum()),
        "episodes_with_a_hole": int(holed.sum()),
        "near_collisions_in_holed_episodes": int(collisions[holed].sum()),
        "median_largest_arc_cm": float(np.median(largest)),
        "median_smallest_arc_cm": float(np.median(smallest)),
        "worst_seed": results[worst].seed,
        "worst_near_collisions": int(collisions[worst]),
        "_worst": results[worst],
    }


def label(policy: str) -> str:
    """A policy's name in a title: a shipped name, or its file's (its run's directory for a run's policy.npz)."""
    path = Path(policy)
    return policy if "/" not in policy else f"{path.parent.name}/{path.name}" if path.stem == "policy" else path.stem


def plot(counts: list[dict], radius_cm: float, n_fish: int, path: Path) -> None:
    """The arcs of each policy's worst episode against time (largest, smallest, median and 10-90% band), the
    equal spacing and a body width marked, each near-collision onset a tick, the steady window shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(counts), 1, figsize=(9, 2.6 * len(counts)), sharex=True, squeeze=False)
    for ax, c in zip(axes[:, 0], counts, strict=True):
        r = c["_worst"]
        arcs = np.sort(arcs_cm(r, radius_cm), axis=-1)
        t_s = np.arange(len(arcs)) * 0.04
        ax.axvspan(t_s[len(t_s) // 2], t_s[-1], color="0.93", label="steady window")
        ax.fill_between(t_s, *np.percentile(arcs, [10, 90], axis=-1), color="tab:blue", alpha=0.3, lw=0,
                        label="10-90% of arcs")  # fmt: skip
        ax.plot(t_s, np.median(arcs, axis=-1), color="tab:blue", lw=0.8, label="median arc")
        ax.plot(t_s, arcs[:, -1], color="tab:orange", lw=0.8, label="largest arc (a hole)")
        ax.plot(t_s, arcs[:, 0], color="tab:green", lw=0.6, label="smallest arc")
        ax.axhline(2 * np.pi * radius_cm / n_fish, color="k", lw=0.8, label="equal spacing")
        ax.axhline(10.0, color="tab:red", lw=0.8, ls="--", label="body width")
        onsets = np.flatnonzero(r.collision_onsets)
        ax.plot(t_s[onsets], np.full(len(onsets), 3.0), "|", color="tab:red", ms=8, label="near-collision onset")
        ax.set_ylim(0, max(60.0, float(arcs[len(arcs) // 10 :, -1].max()) * 1.05))
        ax.set_ylabel("arc to next fish, cm")
        ax.set_title(f"{label(c['policy'])}: seed {r.seed}, {c['worst_near_collisions']} near-collisions in the steady "
                     f"window ({c['near_collisions']} in {c['episodes']} episodes)", fontsize=9)  # fmt: skip
    axes[0, 0].legend(loc="upper right", fontsize=6, ncol=3)
    axes[-1, 0].set_xlabel("time, s (25 Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="+", required=True)
    parser.add_argument("--fish", type=int, default=30)
    parser.add_argument("--radius", type=float, default=90.0)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--hole-factor", type=float, default=1.5)
    parser.add_argument("--hold", type=int, default=1, help="hold every action this many steps (default 1: none)")
    parser.add_argument("--out", help="write the counts here (JSON)")
    parser.add_argument("--plot", help="write the worst episodes' arcs here (PNG)")
    args = parser.parse_args()
    if args.hold < 1:
        parser.error(f"--hold must be an integer >= 1, got {args.hold}")
    counts = [count(p, args.fish, args.radius, args.episodes, args.seed, args.hole_factor, args.hold)
              for p in tqdm(args.policy, desc="policies", disable=None)]  # fmt: skip
    for c in counts:
        print(f"{c['policy']}: {c['near_collisions']} near-collisions in {c['episodes_with_near_collisions']} of "
              f"{c['episodes']} episodes; {c['episodes_with_a_hole']} with a hole, holding "
              f"{c['near_collisions_in_holed_episodes']}; median largest / smallest arc "
              f"{c['median_largest_arc_cm']:.1f} / {c['median_smallest_arc_cm']:.1f} cm; worst seed {c['worst_seed']} "
              f"({c['worst_near_collisions']}); speed low / middle / high "
              f"{' / '.join(f'{share:.0%}' for share in c['speed_level_shares'])}")  # fmt: skip
    if args.plot:
        plot(counts, args.radius, args.fish, Path(args.plot))
    if args.out:
        Path(args.out).write_text(json.dumps([{k: v for k, v in c.items() if k != "_worst"} for c in counts], indent=1))


if __name__ == "__main__":
    main()
