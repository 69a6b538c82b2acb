"""How a policy's speed level follows the spacing error in formation, and what the classical law's speed would buy it.

    python benchmarks/speed_in_formation.py --policy classical default --fish 10 --episodes 10 --seed 20000
    python benchmarks/speed_in_formation.py --policy runs/c2vdn/policy.npz --override-gate 8 --episodes 30
    python benchmarks/speed_in_formation.py --policy classical --band-level high --episodes 30

Each episode runs --fish fish on R_C = --radius for 1500 steps. Over the steady window (the second half) every
fish's spacing error e_i (the classical controller's: sum_j w_ij (d_ij - d_hat_ij), w_ij = +1 for a neighbour ahead,
-1 behind; agents.classical) is binned, and the table gives the share of the low, middle and high speed levels the
policy picks in each bin. The classical law keeps the middle level for |e_i| <= 3 cm. `--override-gate G` also runs
each learned policy with its speed level replaced by the classical controller's for fish whose observed gap error is
at most G cm (its own best turn at that level), and reports both steady errors: what the speed choice in formation
costs the spacing (docs/learning.md, "The speed in formation"). For a learned policy each bin also gives the
median of how far the middle level's best Q value falls below the best action's, beside the median span between the
three levels' best values (policy units: scaled reward): whether the middle level is a near miss or a low one; and
for a file whose fish act on the mean of its streams, each stream alone over the steps with |e_i| under 1 cm.
`--band-level L` runs the classical controller as a further policy with L in place of the middle level inside its
band (its turn rule unchanged): what the middle level buys the hand-written law, on the circle and in the spacing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents import load_policy
from agents.classical import ClassicalController
from agents.evaluate import evaluate
from agents.policy_file import NumpyPolicy
from simhub.actions import SPEED_LEVELS, TURNS
from simhub.episode import run_episodes

STEPS = 1500
BINS_CM = (-np.inf, -9.0, -6.0, -3.0, -1.0, 1.0, 3.0, 6.0, 9.0, np.inf)
"""Edges of the spacing-error bins, cm."""
CLASSICAL = ClassicalController()


class ClassicalSpeedInFormation:
    """A learned policy whose fish within the gate take the classical controller's speed level and their own best
    turn at it; the others act as the policy does."""

    takes_fish_ids = False

    def __init__(self, policy, gate_cm: float) -> None:
        self.policy, self.gate_cm = policy, gate_cm
        self.name = f"{policy.name} + classical speed within {gate_cm:g} cm"

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        q = self.policy.q_values(obs)
        speed = CLASSICAL.act(obs) // len(TURNS)
        by_level = q.reshape(*q.shape[:-1], len(SPEED_LEVELS), len(TURNS))
        at_level = np.take_along_axis(by_level, speed[..., None, None], axis=-2)[..., 0, :]
        classical_speed = speed * len(TURNS) + at_level.argmax(axis=-1)
        gap_error_cm = np.maximum(np.abs(obs[..., 3] - obs[..., 9]), np.abs(obs[..., 4] - obs[..., 10]))
        return np.where(gap_error_cm <= self.gate_cm, classical_speed, q.argmax(axis=-1))


class Recorded:
    """A policy that keeps every observation it is given and every action it gives."""

    takes_fish_ids = False

    def __init__(self, policy) -> None:
        self.policy, self.meta, self.obs, self.actions = policy, getattr(policy, "meta", {}), [], []

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        action = np.asarray(self.policy.act(obs))
        self.obs.append(np.array(obs, dtype=float))
        self.actions.append(action.copy())
        return action


def best_per_level(q: np.ndarray) -> np.ndarray:
    """(M, 3): each speed level's best value among Q values (M, 15)."""
    return q.reshape(len(q), len(SPEED_LEVELS), len(TURNS)).max(axis=-1)


def speed_shares(policy, n_fish: int, radius_cm: float, episodes: int, seed: int) -> dict:
    """Per spacing-error bin: its share of the steady steps and the low / middle / high shares picked there."""
    recorded = Recorded(policy)
    run_episodes(recorded, n_fish, STEPS, episodes=episodes, seed=seed, radius_cm=radius_cm)
    steady = slice(STEPS // 2, STEPS)
    obs = np.stack(recorded.obs[steady]).reshape(-1, 11)
    error = CLASSICAL.spacing_error_cm(obs)
    level = (np.stack(recorded.actions[steady]) // len(TURNS)).ravel()
    shortfall = None
    if hasattr(policy, "q_values"):  # how far the middle level's best value falls short of the best action's
        best = best_per_level(policy.q_values(obs))
        shortfall = best.max(axis=-1) - best[:, 1]
        spread = best.max(axis=-1) - best.min(axis=-1)
    which = np.digitize(error, BINS_CM[1:-1])
    rows = []
    for b in range(len(BINS_CM) - 1):
        inside = which == b
        shares = [float(np.mean(level[inside] == k)) if inside.any() else 0.0 for k in range(len(SPEED_LEVELS))]
        rows.append({"from_cm": BINS_CM[b], "to_cm": BINS_CM[b + 1], "share": float(inside.mean()), "levels": shares})
        if shortfall is not None and inside.any():
            rows[-1]["middle_shortfall_median"] = float(np.median(shortfall[inside]))
            rows[-1]["level_spread_median"] = float(np.median(spread[inside]))
    out = {"mean_level": float(level.mean()), "bins": rows}
    if isinstance(policy, NumpyPolicy) and policy.stream_rule == "mean":
        out["streams_in_formation"] = streams_in_formation(policy, obs[np.abs(error) < 1.0])
    return out


def streams_in_formation(policy: NumpyPolicy, obs: np.ndarray) -> list[dict]:
    """Each stream of a 'mean'-rule file on its own, over observations (M, 11): the levels its best action takes and
    the median shortfall of its middle level (the file's fish act on the streams' mean)."""
    one_stream = NumpyPolicy(policy.weights, {**policy.meta, "stream_rule": "mod"})
    rows = []
    for j in range(policy.weights.n_streams):
        best = best_per_level(one_stream.q_values(obs[:, None, :], fish_ids=[j])[:, 0])
        picked = best.argmax(axis=-1)
        rows.append({
            "stream": j,
            "levels": [float(np.mean(picked == k)) for k in range(len(SPEED_LEVELS))],
            "middle_shortfall_median": float(np.median(best.max(axis=-1) - best[:, 1])),
        })  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", nargs="+", default=["classical", "default"])
    parser.add_argument("--fish", type=int, default=10)
    parser.add_argument("--radius", type=float, default=80.0)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=20000, help="first episode's seed (selection seeds by default)")
    parser.add_argument("--override-gate", type=float, default=None, metavar="CM")
    parser.add_argument("--band-level", choices=("low", "high"), help="the classical law with it in its band")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    policies = {name: load_policy(name) for name in args.policy}
    if args.band_level:
        level = SPEED_LEVELS.index(args.band_level)
        policies[f"classical, {args.band_level} in its band"] = ClassicalController(band_speed_level=level)
    out = {"fish": args.fish, "radius_cm": args.radius, "episodes": args.episodes, "seed": args.seed, "policies": {}}
    for name, policy in tqdm(policies.items(), desc="policies"):
        row = speed_shares(policy, args.fish, args.radius, args.episodes, args.seed)
        tqdm.write(f"== {name}: mean speed level {row['mean_level']:.3f} (0 low, 1 middle, 2 high)")
        for b in row["bins"]:
            low, mid, high = b["levels"]
            values = ""
            if "middle_shortfall_median" in b:
                values = (f"; the middle level's best value {b['middle_shortfall_median']:.3f} under the best "
                          f"action's (levels span {b['level_spread_median']:.3f})")  # fmt: skip
            tqdm.write(f"  e_i in [{b['from_cm']:5.0f}, {b['to_cm']:4.0f}) cm: {b['share']:5.1%} of steps, "
                       f"low / middle / high {low:.2f} / {mid:.2f} / {high:.2f}{values}")  # fmt: skip
        for r in row.get("streams_in_formation", []):
            low, mid, high = r["levels"]
            tqdm.write(f"  stream {r['stream']} alone, |e_i| < 1 cm: low / middle / high {low:.2f} / {mid:.2f} / "
                       f"{high:.2f}; its middle level {r['middle_shortfall_median']:.3f} under its best")  # fmt: skip
        if isinstance(policy, ClassicalController):
            steady = evaluate(policy, name, [args.fish], args.radius, args.episodes, args.seed, STEPS)[1]
            row["err_t"], row["err_f"] = steady["err_t"], steady["err_f"]
            tqdm.write(f"  steady err_t {steady['err_t']:.2f}  err_f {steady['err_f']:.2f} cm^2")
        if args.override_gate is not None and hasattr(policy, "q_values"):
            for label, p in (
                ("own", policy),
                ("classical_speed", ClassicalSpeedInFormation(policy, args.override_gate)),
            ):
                steady = evaluate(p, label, [args.fish], args.radius, args.episodes, args.seed, STEPS)[1]
                row[f"{label}_err_t"], row[f"{label}_err_f"] = steady["err_t"], steady["err_f"]
                tqdm.write(f"  {label:15s} steady err_t {steady['err_t']:.2f}  err_f {steady['err_f']:.2f} cm^2")
        out["policies"][name] = row
    if args.out:
        args.out.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
