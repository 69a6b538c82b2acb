"""The greedy evaluation during training: the policy as exported, on seeds of its own, in the evaluation's shapes.

Every `select_every` rounds the trainer exports the greedy policy and runs it (numpy, as a robot
would) on `SELECTION_CASES` from `select_seed` on: seeds kept apart from every seed a result is
reported on. Its steady-window err_t and err_f go into train.csv and curve.png, and the lowest
score picks the checkpoint that is exported. The score is the sum over cases of mean steady err_t
+ err_f (cm^2) plus LOST_PENALTY_CM2 for every episode with a lost fish (a fish whose steady mean
squared distance to the circle exceeds simhub.metrics.LOST_CM2) plus `collision_cm2` (TrainSettings.
select_collision_cm2) for each steady near-collision onset per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.evaluate import PROTOCOL_CASES, evaluate
from agents.policy_file import NumpyPolicy, PolicyWeights
from simhub.config import ModelConfig
from simhub.episode import Policy

SELECTION_CASES = tuple((n_fish, radius_cm, slots) for _, n_fish, radius_cm, slots in PROTOCOL_CASES)
"""(fish, R_C cm, slots) of the evaluation during training: the evaluation protocol's shapes, on seeds of their own."""
SELECTION_EPISODES = 6
SELECTION_STEPS = 1000
LOST_PENALTY_CM2 = 100.0


@dataclass(frozen=True)
class GreedyEvaluation:
    """One evaluation: per case (mean steady err_t, mean steady err_f, episodes with a lost fish, steady
    near-collision onsets), and its score."""

    cases: dict[str, tuple[float, float, int, int]]
    score: float

    @property
    def err_t(self) -> float:
        """Mean over cases of the steady err_t (cm^2)."""
        return float(np.mean([c[0] for c in self.cases.values()]))

    @property
    def err_f(self) -> float:
        """Mean over cases of the steady err_f (cm^2)."""
        return float(np.mean([c[1] for c in self.cases.values()]))

    @property
    def lost(self) -> int:
        """Episodes with a lost fish, over all cases."""
        return sum(c[2] for c in self.cases.values())

    @property
    def collisions(self) -> int:
        """Steady near-collision onsets, over all cases."""
        return sum(c[3] for c in self.cases.values())

    def row(self) -> dict:
        """Its columns in train.csv."""
        out = {"eval_score": round(self.score, 3), "eval_err_t": round(self.err_t, 4),
               "eval_err_f": round(self.err_f, 4), "eval_lost": self.lost,
               "eval_collisions": self.collisions}  # fmt: skip
        for name, (t, f, lost, collisions) in self.cases.items():
            out.update({f"eval_{name}_err_t": round(t, 4), f"eval_{name}_err_f": round(f, 4),
                        f"eval_{name}_lost": lost, f"eval_{name}_collisions": collisions})  # fmt: skip
        return out


def evaluate_policy(
    policy: Policy,
    seed: int,
    model: ModelConfig | None = None,
    episodes: int = SELECTION_EPISODES,
    steps: int = SELECTION_STEPS,
    collision_cm2: float = 0.0,
    fish_episodes: int = 0,
) -> GreedyEvaluation:
    """`policy` on the selection cases, episodes seeded seed, seed + 1, ...: a case of n fish runs
    max(episodes, ceil(fish_episodes / n)) of them."""
    cases, score = {}, 0.0
    for n_fish, radius_cm, slots in SELECTION_CASES:
        n_episodes = case_episodes(n_fish, episodes, fish_episodes)
        steady = evaluate(policy, "", [n_fish], radius_cm, n_episodes, seed, steps, model=model, slots=slots)[1]
        err_t, err_f, lost = steady["err_t"], steady["err_f"], steady["lost_fish_episodes"]
        collisions = steady["collisions"]
        cases[f"{n_fish}f" if slots == "equal" else f"{n_fish}f_{slots}"] = (err_t, err_f, lost, collisions)
        score += err_t + err_f + LOST_PENALTY_CM2 * lost + collision_cm2 * collisions / n_episodes
    return GreedyEvaluation(cases, score)


def case_episodes(n_fish: int, episodes: int, fish_episodes: int) -> int:
    """Episodes of a selection case of `n_fish` fish: `episodes`, or more until it has `fish_episodes` fish-episodes."""
    return max(episodes, -(-fish_episodes // n_fish))


def evaluate_weights(weights: PolicyWeights, settings, model: ModelConfig | None = None) -> GreedyEvaluation:
    """An exported network, run with numpy as the robot runs it, on the selection cases of TrainSettings `settings`."""
    meta = {"stream_rule": settings.stream_rule, **settings.runtime_meta()}
    policy = NumpyPolicy(weights, meta)
    return evaluate_policy(
        policy, settings.select_seed, model, settings.select_episodes, settings.select_steps,
        settings.select_collision_cm2, settings.select_fish_episodes,
    )  # fmt: skip
