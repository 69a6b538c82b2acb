"""simhub: the fish model and the circle-formation task, the batched simulated pool, and the hub that serves it.

Three layers, each importing only the ones before it (docs/architecture.md):
- the model, this folder's modules: actions, CPG, dynamics, noise, formation, the one
  observation code, reward, metrics, the batched `Pool`, episodes, the PettingZoo env;
- `simhub.wire`: the wire contract (keys, typed messages, schemas) and Zenoh sessions, router, credentials;
- the nodes: `simhub.swarm` (the simulator of one run, network-free) and `simhub.hub` (it, on Zenoh).
"""

from simhub import determinism  # noqa: F401 - first: numpy's AVX-512 kernels off before numpy is imported

# isort: split

from simhub.actions import ACTIONS, N_ACTIONS, STEP_HZ, Action, action, action_index
from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool, StepResult
from simhub.episode import EpisodeResult, Policy, run_episode, run_episodes
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, OBS_SIZE, observe, reward


def parallel_env(n_fish: int = 3, seed: int | None = None, **options):
    """A PettingZoo ParallelEnv of the circle-formation task (see simhub.pz_env)."""
    from simhub.pz_env import CircleFormationEnv

    return CircleFormationEnv(n_fish=n_fish, seed=seed, **options)


__all__ = [
    "ACTIONS",
    "N_ACTIONS",
    "OBS_FIELDS",
    "OBS_LAYOUT_VERSION",
    "OBS_SIZE",
    "STEP_HZ",
    "Action",
    "EpisodeResult",
    "Formation",
    "ModelConfig",
    "Policy",
    "Pool",
    "ShoalError",
    "StepResult",
    "TaskConfig",
    "action",
    "action_index",
    "observe",
    "parallel_env",
    "reward",
    "run_episode",
    "run_episodes",
]
