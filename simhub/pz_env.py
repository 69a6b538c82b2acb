"""The circle-formation task as a PettingZoo ParallelEnv over one environment of the batched pool.

As PettingZoo intends, `seed=None` means unseeded: each env draws its own seed from the OS
until `reset(seed=...)` fixes one. It has no live rendering (`render_mode` None; `shoal sim --plot`
draws an episode). For training at the batched core's speed, `agents.learn.vec_env.PoolVecEnv`
is a Stable-Baselines3 VecEnv over many pools at once.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from simhub.actions import N_ACTIONS
from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.observation import OBS_FIELDS, OBS_SIZE

_ANGLE_FIELDS = {"alpha_i", "beta_i", "alpha_ij", "alpha_ik", "phi_ij", "phi_ik"}
_NON_NEGATIVE_FIELDS = {"d_ij", "d_ik", "d_hat_ij", "d_hat_ik"}


def fresh_seed() -> int:
    """A seed drawn from the OS's entropy (what `seed=None` means)."""
    return int(np.random.SeedSequence().generate_state(1, dtype=np.uint32)[0])


def observation_box() -> spaces.Box:
    """Box(11) with angles in [-pi, pi], distances >= 0 and d_i unbounded (float32)."""
    low = np.array(
        [-np.pi if f in _ANGLE_FIELDS else (0.0 if f in _NON_NEGATIVE_FIELDS else -np.inf) for f in OBS_FIELDS]
    )
    high = np.array([np.pi if f in _ANGLE_FIELDS else np.inf for f in OBS_FIELDS])
    return spaces.Box(low=low.astype(np.float32), high=high.astype(np.float32), shape=(OBS_SIZE,), dtype=np.float32)


class CircleFormationEnv(ParallelEnv):
    """N fish ('fish_0', ...) each observing 11 values and choosing one of 15 actions; truncated after the episode."""

    metadata = {"name": "shoal_circle_formation_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        n_fish: int = 3,
        seed: int | None = None,
        radius_cm: float | None = None,
        slots: str | list[float] = "equal",
        model: ModelConfig | None = None,
        task: TaskConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        """R_C ~ U(60, 90) at each reset unless `radius_cm` is given; other options as simhub.Pool.

        `seed=None`: a seed of its own from the OS, so two unseeded envs run different episodes.
        """
        if render_mode is not None:
            raise ShoalError(
                f"render_mode must be None (no live rendering; use `shoal sim --plot`), got {render_mode!r}"
            )
        self.render_mode = render_mode
        formation = None if radius_cm is None else Formation.make(n_fish, radius_cm, slots)
        self._seed = fresh_seed() if seed is None else int(seed)
        self.pool = Pool(n_fish, n_envs=1, seed=self._seed, model=model, task=task, formation=formation, slots=slots)
        self.possible_agents = [f"fish_{i}" for i in range(n_fish)]
        self.agents: list[str] = []
        self.max_cycles = self.pool.task.episode_steps
        self._box = observation_box()
        self._discrete = spaces.Discrete(N_ACTIONS)

    @functools.cache  # noqa: B019 - one cached space per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Box:
        """The 11-value observation space (the same object on every call)."""
        return self._box

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        """Discrete(15): the actions of Table I."""
        return self._discrete

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[0, i].astype(np.float32) for i, a in enumerate(self.possible_agents) if a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; returns ({agent: obs}, {agent: info})."""
        obs = self.pool.reset(seed=seed)
        self.agents = list(self.possible_agents)
        infos = {a: {"neighbours": self.pool.neighbours[0, i].tolist()} for i, a in enumerate(self.agents)}
        return self._obs_dict(obs), infos

    def step(self, actions: dict[str, int]):
        """Apply each live agent's action; returns obs, rewards, terminations, truncations, infos."""
        if not self.agents:
            raise ShoalError("step() on a finished episode: call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ShoalError(f"every live fish needs an action, missing {missing}")
        joint = np.array([[int(actions[a]) for a in self.possible_agents]])
        result = self.pool.step(joint)
        done = bool(result.truncated[0]) or int(self.pool.step_count[0]) >= self.max_cycles
        obs = self._obs_dict(result.obs)
        rewards = {a: float(result.reward[0, i]) for i, a in enumerate(self.possible_agents)}
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        infos = {a: {"neighbours": self.pool.neighbours[0, i].tolist()} for i, a in enumerate(self.possible_agents)}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The true poses (N, 3): x cm, y cm, heading rad."""
        return np.concatenate([self.pool.xy_cm[0], self.pool.heading_rad[0][:, None]], axis=-1)

    def render(self) -> None:
        """No live rendering; use `shoal sim --plot` for a figure."""
        return None

    def close(self) -> None:
        """Nothing to release."""
        return None
