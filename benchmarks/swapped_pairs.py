"""How often a policy leaves two fish swapped: lost-fish and broken-formation episodes, per policy or per checkpoint.

    python benchmarks/swapped_pairs.py --policy default classical --episodes 400 --seed 21000
    python benchmarks/swapped_pairs.py --run runs/recipe3/seed0 --episodes 200 --seed 21000

An episode has a lost fish when a fish's steady mean squared distance to the circle exceeds 25 cm^2
(simhub.metrics.LOST_CM2); it is broken when its steady err_f exceeds --broken-cm2 (100: a swapped
pair at 4 fish holds 720-755); misordered when, at its end, some fish's successor around the circle is
not its slot's successor nor its predecessor's (a mirror image of the slots keeps every distance).
`--run DIR` takes each policy a training kept in DIR/evaluated/ (docs/learning.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents import load_policy
from simhub.episode import EpisodeResult, run_episodes


def misordered(result: EpisodeResult) -> bool:
    """The fish's cyclic order at the end is neither the slots' nor its mirror image."""
    rel = result.poses[-1, :, :2] - np.asarray(result.formation.centre_cm)
    order = np.argsort(np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi))
    slots = np.argsort(np.mod(np.asarray(result.formation.slot_angles_rad), 2 * np.pi))
    k = int(np.flatnonzero(order == slots[0])[0])
    rolled = np.roll(order, -k)
    mirrored = np.concatenate([rolled[:1], rolled[1:][::-1]])
    return not (np.array_equal(rolled, slots) or np.array_equal(mirrored, slots))


def count(policy: str, n_fish: int, radius_cm: float, episodes: int, seed: int, broken_cm2: float) -> dict:
    """Episodes with a lost fish, broken, misordered at the end, of `episodes` from `seed`."""
    results = run_episodes(load_policy(policy), n_fish, 1500, episodes=episodes, seed=seed, radius_cm=radius_cm)
    err_f = np.array([r.rows()[1]["err_f"] for r in results])  # the steady window's
    return {
        "policy": policy,
        "episodes": episodes,
        "lost": sum(r.lost_fish() > 0 for r in results),
        "broken": int((err_f > broken_cm2).sum()),
        "misordered": sum(misordered(r) for r in results),
        "broken_seeds": [r.seed for r, e in zip(results, err_f, strict=True) if e > broken_cm2],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="*", default=[])
    parser.add_argument("--run", help="a training run's directory: every policy in its evaluated/")
    parser.add_argument("--fish", type=int, default=4)
    parser.add_argument("--radius", type=float, default=80.0)
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--seed", type=int, default=21000)
    parser.add_argument("--broken-cm2", type=float, default=100.0)
    parser.add_argument("--out", help="write the counts here (JSON)")
    args = parser.parse_args()
    policies = list(args.policy)
    if args.run:
        policies += [str(p) for p in sorted(Path(args.run, "evaluated").glob("episode_*.npz"))]
    if not policies:
        parser.error("give --policy NAME... or --run DIR")
    rows = []
    for policy in tqdm(policies, desc="policies"):
        rows.append(count(policy, args.fish, args.radius, args.episodes, args.seed, args.broken_cm2))
        r = rows[-1]
        tqdm.write(f"{policy}: lost {r['lost']}, broken {r['broken']}, misordered {r['misordered']} of {r['episodes']}")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
