"""The settings of a training run and of the Table II analogue: plain dataclasses, no torch (the CLI reads them)."""

from __future__ import annotations

from dataclasses import dataclass

from agents.learn import ALGORITHM_NAMES
from agents.obs_filter import ObservationFilter
from simhub.config import ModelConfig, TaskConfig
from simhub.errors import ShoalError, require_choice
from simhub.formation import DEFAULT_RADIUS_CM, validate_n_fish


@dataclass(frozen=True)
class TrainSettings:
    """One training run."""

    algo: str = "c2vdn"
    """Algorithm name (agents.learn.ALGORITHM_NAMES)."""
    n_fish: int = 3
    """Agents trained together (the paper: 3)."""
    episodes: int = 1500
    """Training episodes of 300 steps (the paper: 1500)."""
    seed: int = 0
    """Seed of the pool, the networks and exploration."""
    n_envs: int = 16
    """Episodes rolled out at once in the batched pool."""
    slot_sampling: str = "random_arcs"
    """Formation drawn per episode: 'random_arcs' (so a 3-fish policy meets the spacings of 4 and 10) or 'fixed'."""
    dynamics: str = "table"
    """Fish model dynamics: 'table', 'cpg', 'reference' or 'learned:MODEL' (simhub.dynamics)."""
    reward_from: str = "observed"
    """Reward from the fish's observation ('observed', the paper) or from true poses ('true')."""
    obs_smoothing: float = 1.0
    """On-board filter (agents.obs_filter): 1.0 = raw observations; below 1, exponential smoothing."""
    checkpoint_every: int = 10
    """Rounds of n_envs episodes between checkpoints."""
    init_from: str | None = None
    """Start the networks and optimisers from another run's checkpoint.pt (same algo and fish), e.g. to
    fine-tune a Table-I policy in a fitted F_s; episodes, exploration and the log start afresh."""

    def __post_init__(self) -> None:
        require_choice("algo", self.algo, ALGORITHM_NAMES)
        validate_n_fish(self.n_fish)
        for name in ("episodes", "n_envs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ShoalError(f"{name} must be an integer >= 1, got {value!r}")
        TaskConfig(slot_sampling=self.slot_sampling, reward_from=self.reward_from)
        ObservationFilter(self.obs_smoothing)
        ModelConfig(dynamics=self.dynamics)


@dataclass(frozen=True)
class ReproduceSettings:
    """What `shoal reproduce` runs."""

    seeds: int = 5
    """Training seeds per algorithm (the paper: five trainings)."""
    episodes: int = 1500
    """Training episodes per run (the paper: 1500)."""
    eval_episodes: int = 10
    """Evaluation episodes per fish count."""
    eval_steps: int = 1500
    """Steps per evaluation episode (60 s)."""
    eval_seed: int = 10_000
    """Seed of the evaluation episodes, the same for every policy."""
    radius_cm: float = DEFAULT_RADIUS_CM
    """Evaluation radius (the paper: 80 cm)."""
    workers: int = 2
    """Training processes at once."""
