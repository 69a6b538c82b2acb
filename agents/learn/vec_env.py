"""A Stable-Baselines3 VecEnv over the batched pool: one fish is one env, B pools of N fish are B x N envs.

Any SB3 algorithm then trains one policy shared by all fish at the batched core's speed, with
no Python loop over environments. Needs `stable-baselines3` (the `sb3` extra).

    from agents.learn.vec_env import PoolVecEnv
    from stable_baselines3 import PPO
    env = PoolVecEnv(n_pools=16, n_fish=3, seed=0)                # 48 envs, the paper's training task
    PPO("MlpPolicy", env).learn(1_000_000)

Observations are the 11 values of the paper, or `inputs="features"` the 13 network inputs of
`agents.features` (what shoal's own policies see). Rewards are each fish's own r_i. All pools
start their episodes together, so they end together: at the task's episode length every env is
truncated (`TimeLimit.truncated`, `terminal_observation` in its info) and all pools reset at once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents.features import N_FEATURES, features
from simhub.actions import N_ACTIONS
from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError, require_choice
from simhub.formation import Formation
from simhub.pz_env import fresh_seed, observation_box

INPUTS = ("observation", "features")


class PoolVecEnv(VecEnv):
    """`n_pools` simulated pools of `n_fish` each as one VecEnv of n_pools x n_fish envs (fish-major per pool)."""

    def __init__(
        self,
        n_pools: int = 16,
        n_fish: int = 3,
        seed: int | None = None,
        model: ModelConfig | None = None,
        task: TaskConfig | None = None,
        radius_cm: float | None = None,
        slots: str | list[float] = "equal",
        inputs: str = "observation",
    ) -> None:
        """R_C ~ U(60, 90) per episode unless `radius_cm` is given; `seed=None` draws one from the OS."""
        self.inputs = require_choice("inputs", inputs, INPUTS)
        self.render_mode = None
        formation = None if radius_cm is None else Formation.make(n_fish, radius_cm, slots)
        self.pool = Pool(
            n_fish, n_envs=n_pools, seed=fresh_seed() if seed is None else seed, model=model, task=task,
            formation=formation, slots=slots,
        )  # fmt: skip
        self.n_fish = self.pool.n_fish
        box = (
            observation_box()
            if inputs == "observation"
            else spaces.Box(-10.0, 10.0, shape=(N_FEATURES,), dtype=np.float32)  # agents.features clips to +-10
        )
        super().__init__(self.pool.n_envs * self.n_fish, box, spaces.Discrete(N_ACTIONS))
        self._actions: np.ndarray | None = None
        self._started = False

    def _view(self, obs: np.ndarray) -> np.ndarray:
        x = obs if self.inputs == "observation" else features(obs)
        return np.asarray(x, dtype=np.float32).reshape(self.num_envs, -1)

    def reset(self) -> np.ndarray:
        """Start a new episode in every pool; a seed given by `seed()` reseeds pool b to seed + b."""
        seed = self._seeds[0]
        obs = self.pool.reset(seed=seed) if seed is not None else self.pool.reset()
        self._reset_seeds()
        self._started = True
        return self._view(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions (one per fish, (n_pools x n_fish,))."""
        actions = np.asarray(actions).reshape(-1)
        if actions.shape != (self.num_envs,):
            raise ShoalError(f"actions must have one entry per env ({self.num_envs}), got shape {actions.shape}")
        self._actions = actions.reshape(self.pool.n_envs, self.n_fish)

    def step_wait(self):
        """Step every pool; at the episode's end, report the last observations and start the next episode."""
        if self._actions is None or not self._started:
            raise ShoalError("step before reset: call reset() first")
        result = self.pool.step(self._actions)
        obs = self._view(result.obs)
        rewards = result.reward.reshape(-1).astype(np.float32)
        done = bool(result.truncated.all())
        dones = np.full(self.num_envs, done)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done:
            for i, info in enumerate(infos):
                info["terminal_observation"] = obs[i]
                info["TimeLimit.truncated"] = True
            obs = self._view(self.pool.reset())
        self._actions = None
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of this (one) environment, once per index."""
        return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute (shared by every index: the pools are one object)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a method once and return its result for each index."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        """No env is wrapped by a gymnasium wrapper."""
        return [False] * len(list(self._get_indices(indices)))
