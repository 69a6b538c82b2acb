"""The outside reference: Stable-Baselines3 PPO, one policy shared by every fish, trained over the batched pool.

As measured in ../shared/anchors/learning.md (a script outside the project), now from the project:
16 pools x 3 fish = 48 envs (`agents.learn.vec_env.PoolVecEnv`), the paper's task, start, noise and
per-fish reward, R_C ~ U(60, 90), random slot arcs, 300-step episodes with truncation bootstrapped;
inputs `agents.features` ("feat", what generalised best there), rewards normalised by VecNormalize;
n_steps 256, batch 2048, 10 epochs, gamma 0.99, GAE 0.95, lr 3e-4, entropy 0.005, clip 0.2, separate
2 x 64 tanh policy and value networks, torch on one thread, 3,010,560 agent-steps. Needs the sb3 extra.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from agents.features import N_FEATURES, features
from simhub.config import ModelConfig, TaskConfig
from simhub.errors import ShoalError


@dataclass(frozen=True)
class PPOSettings:
    """The reference's training run."""

    seed: int = 0
    agent_steps: int = 3_010_560
    """Fish-steps of experience (245 rollouts of 256 steps x 48 envs)."""
    n_pools: int = 16
    n_fish: int = 3
    n_steps: int = 256
    batch_size: int = 2048
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 3e-4
    ent_coef: float = 0.005
    clip_range: float = 0.2
    hidden: int = 64
    motion_noise_direction: str = "uniform"
    """e_M's reading (simhub.ModelConfig): 'uniform' or 'along_heading'."""


class PPOPolicy:
    """A trained PPO model behind the Policy interface: greedy actions from agents.features of each fish."""

    takes_fish_ids: ClassVar[bool] = False

    def __init__(self, path: str | Path, name: str = "ppo") -> None:
        from stable_baselines3 import PPO

        self.model = PPO.load(str(path), device="cpu")
        self.name = name

    def reset(self) -> None:
        """Memoryless: nothing to forget."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy action of each fish, (..., N, 11) -> (..., N)."""
        obs = np.asarray(obs)
        x = features(obs).reshape(-1, N_FEATURES)
        actions, _ = self.model.predict(x, deterministic=True)
        return np.asarray(actions).reshape(obs.shape[:-1])


def train_ppo(settings: PPOSettings, out_dir: str | Path, progress: bool = False) -> dict:
    """Train the reference and save it to OUT/ppo.zip; returns {"path", "wall_s", "settings"}. Resumes nothing:
    a finished run (ppo.zip present) is returned as it is."""
    out = Path(out_dir)
    path = out / "ppo.zip"
    if path.exists():
        return {"path": str(path), "wall_s": None, "settings": asdict(settings)}
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize
    except ModuleNotFoundError as e:
        raise ShoalError(
            f"the PPO reference needs stable-baselines3: python -m pip install -e '.[sb3]' ({e})"
        ) from None
    from agents.learn.vec_env import PoolVecEnv

    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    s = settings
    task = TaskConfig(slot_sampling="random_arcs")
    model = ModelConfig(motion_noise_direction=s.motion_noise_direction)
    env = PoolVecEnv(s.n_pools, s.n_fish, seed=s.seed * 1_000_003, model=model, task=task, inputs="features")
    env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=s.gamma)
    policy_kwargs = {
        "net_arch": {"pi": [s.hidden, s.hidden], "vf": [s.hidden, s.hidden]},
        "activation_fn": torch.nn.Tanh,
    }
    agent = PPO(
        "MlpPolicy", env, n_steps=s.n_steps, batch_size=s.batch_size, n_epochs=s.n_epochs, gamma=s.gamma,
        gae_lambda=s.gae_lambda, learning_rate=s.learning_rate, ent_coef=s.ent_coef, clip_range=s.clip_range,
        policy_kwargs=policy_kwargs, seed=s.seed, device="cpu", verbose=0,
    )  # fmt: skip
    started = time.perf_counter()
    agent.learn(total_timesteps=s.agent_steps, progress_bar=progress)
    wall = time.perf_counter() - started
    agent.save(str(path))
    return {"path": str(path), "wall_s": wall, "settings": asdict(settings)}
