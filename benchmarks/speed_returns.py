"""What each speed level truly returns in formation, under the training reward, against what a policy's Q values say.

    python benchmarks/speed_returns.py --policy docs/runtime/short-recipe-seed7-2026-12-24.npz --fish 10 --pools 100
    python benchmarks/speed_returns.py --policy classical default --branch-step 1000

Pools come in triplets that share a seed, so the three of a triplet swim the same episode with the same noise.
Each runs the policy greedily; at --branch-step one fish of the triplet (the one whose spacing error |e_i| is
smallest: the one most in formation) takes the low, the middle or the high speed level, its best turn at that level,
for --hold steps (one training decision), and then every fish follows the policy again. The discounted return after
the branch (the recipe's reward: circle term weighted 8, from true poses; its own and the team's) is compared
between the three branches, for a few per-step discounts (the recipe's is 0.98), beside the policy's own Q values
at the branch: how far each level's best falls below the best (policy units: scaled reward, 1 = 100 cm). A level
the Q values rank last but whose return is level with the best is a learning artifact, not the task's physics
(docs/learning.md, "The teacher's margin and the middle level").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from speed_in_formation import best_per_level
from tqdm import tqdm

from agents import load_policy
from agents.classical import ClassicalController
from agents.learn.settings import TrainSettings
from simhub.actions import SPEED_LEVELS, TURNS
from simhub.config import TaskConfig
from simhub.core import Pool
from simhub.formation import Formation

GAMMAS = (0.98, 0.99, 0.995)
"""Per-step discounts the returns are summed with (the recipe's: 0.98, about 2 s)."""
RECIPE_TRACKING_WEIGHT = TrainSettings().tracking_weight
"""The recipe's circle weight."""
CLASSICAL = ClassicalController()


def best_at_level(policy, obs: np.ndarray, level: int) -> np.ndarray:
    """(M,) the action at speed `level` with the policy's best turn there, for observations (M, 11)."""
    if hasattr(policy, "q_values"):
        q = policy.q_values(obs[:, None, :])[:, 0].reshape(len(obs), len(SPEED_LEVELS), len(TURNS))
        return level * len(TURNS) + q[:, level].argmax(axis=-1)
    return level * len(TURNS) + np.asarray(policy.act(obs[:, None, :]))[:, 0] % len(TURNS)


def speed_returns(
    policy_name: str,
    n_fish: int = 10,
    radius_cm: float = 80.0,
    pools: int = 100,
    branch_step: int = 600,
    hold: int = 4,
    horizon: int = 400,
    seed: int = 20000,
    progress: bool = False,
) -> dict:
    """The three branches' returns after `branch_step` (mean and standard error over `pools` triplets)."""
    policy = load_policy(policy_name)
    task = TaskConfig(neighbours=getattr(policy, "meta", {}).get("neighbours", "nearest"), reward_from="true",
                      tracking_weight=RECIPE_TRACKING_WEIGHT, episode_steps=branch_step + horizon)  # fmt: skip
    formation = Formation.make(n_fish, radius_cm, "equal")
    pool = Pool(n_fish, n_envs=3 * pools, seed=seed, task=task, formation=formation)
    pool.seeds = np.uint64(seed) + np.arange(3 * pools, dtype=np.uint64) // np.uint64(3)  # triplets share a seed
    obs = pool.reset()
    policy.reset()
    bar = tqdm(total=branch_step + horizon, desc=f"returns {Path(policy_name).name}", disable=not progress)
    for _ in range(branch_step):
        obs = pool.step(np.asarray(policy.act(obs), dtype=np.int64)).obs
        bar.update()
    envs = np.arange(3 * pools)
    fish = np.repeat(np.abs(CLASSICAL.spacing_error_cm(obs[::3])).argmin(axis=-1), 3)
    level = envs % 3
    out: dict = {"policy": policy_name, "fish": n_fish, "radius_cm": radius_cm, "pools": pools,
                 "branch_step": branch_step, "hold": hold, "horizon": horizon, "seed": seed,
                 "branch_fish_abs_spacing_error_median_cm": float(np.median(np.abs(
                     CLASSICAL.spacing_error_cm(obs[envs, fish][::3]))))}  # fmt: skip
    if hasattr(policy, "q_values"):
        q = best_per_level(policy.q_values(obs)[envs, fish][::3])
        below = q.max(axis=-1, keepdims=True) - q
        out["q_below_best_median"] = dict(zip(SPEED_LEVELS, np.median(below, axis=0).tolist(), strict=True))
    team = {g: np.zeros(3 * pools) for g in GAMMAS}
    own = {g: np.zeros(3 * pools) for g in GAMMAS}
    for k in range(horizon):
        actions = np.asarray(policy.act(obs), dtype=np.int64).copy()
        if k < hold:
            forced = np.empty(3 * pools, dtype=np.int64)
            for lv in range(len(SPEED_LEVELS)):
                at = level == lv
                forced[at] = best_at_level(policy, obs[envs[at], fish[at]], lv)
            actions[envs, fish] = forced
        result = pool.step(actions)
        obs = result.obs
        for g in GAMMAS:
            team[g] += g**k * result.reward.sum(axis=-1)
            own[g] += g**k * result.reward[envs, fish]
        bar.update()
    bar.close()
    for name, returns in (("own", own), ("team", team)):
        for g in GAMMAS:
            r = returns[g].reshape(pools, len(SPEED_LEVELS))
            diff = r - r[:, [SPEED_LEVELS.index("middle")]]
            out[f"{name}_minus_middle_gamma{g}_cm"] = {
                lv: [float(diff[:, k].mean()), float(diff[:, k].std(ddof=1) / np.sqrt(pools))]
                for k, lv in enumerate(SPEED_LEVELS) if lv != "middle"
            }  # fmt: skip
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", nargs="+", default=["default"])
    parser.add_argument("--fish", type=int, default=10)
    parser.add_argument("--radius", type=float, default=80.0)
    parser.add_argument("--pools", type=int, default=100, help="triplets of pools")
    parser.add_argument("--branch-step", type=int, default=600, help="in the steady window of a 1500-step episode")
    parser.add_argument("--hold", type=int, default=4, help="steps the branch's level is held (the recipe's decision)")
    parser.add_argument("--horizon", type=int, default=400, help="steps summed after the branch")
    parser.add_argument("--seed", type=int, default=20000, help="first seed (selection seeds by default)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    for name in args.policy:
        row = speed_returns(name, args.fish, args.radius, args.pools, args.branch_step, args.hold, args.horizon,
                            args.seed, progress=True)  # fmt: skip
        rows.append(row)
        tqdm.write(f"== {name}: branch at step {args.branch_step}, fish with median |e_i| "
                   f"{row['branch_fish_abs_spacing_error_median_cm']:.2f} cm")  # fmt: skip
        if "q_below_best_median" in row:
            below = row["q_below_best_median"]
            tqdm.write("  Q below the best (median): " + ", ".join(f"{k} {v:.3f}" for k, v in below.items()))
        for g in GAMMAS:
            for who in ("own", "team"):
                d = row[f"{who}_minus_middle_gamma{g}_cm"]
                tqdm.write(f"  gamma {g}, {who} return minus the middle level's: "
                           + ", ".join(f"{k} {m:+.1f} +- {se:.1f} cm" for k, (m, se) in d.items()))  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
