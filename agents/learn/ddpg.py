"""DDPG over the 15 discrete actions: independent actor-critics, actions relaxed with straight-through Gumbel-softmax.

Each agent's actor gives logits; its critic Q_i(o_i, onehot a_i) is trained on its own reward
r_i against the target actor's greedy action. The actor maximises Q_i(o_i, g) where g is a
hard Gumbel-softmax sample whose gradient is the soft sample's (straight-through), plus a
small penalty on the logits' size. Exploring actions are Gumbel samples, epsilon-mixed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

from agents.learn.common import Algorithm, BaseConfig, Batch, EnsembleMLP, soft_update
from agents.policy_file import PolicyWeights
from simhub.actions import N_ACTIONS


@dataclass(frozen=True)
class DDPGConfig(BaseConfig):
    """Actor-critic settings on top of BaseConfig."""

    critic_lr: float = 3e-4
    """Critic learning rate (the paper's 0.0003 for every network)."""
    gumbel_temperature: float = 1.0
    """Temperature of the Gumbel-softmax relaxation in the actor update."""
    logit_penalty: float = 1e-3
    """Weight of the mean squared logits in the actor loss, keeping the softmax from saturating."""


class DDPG(Algorithm):
    """Independent discrete DDPG per agent."""

    name = "ddpg"
    config_class = DDPGConfig
    team_reward = False
    config: DDPGConfig

    def __init__(self, n_agents: int, n_features: int, config: DDPGConfig, seed: int = 0) -> None:
        super().__init__(n_agents, n_features, config, seed)
        torch.manual_seed(seed)
        h = config.hidden
        self.actor = EnsembleMLP(n_agents, n_features, h, N_ACTIONS)
        self.critic = EnsembleMLP(n_agents, self.critic_inputs(), h, 1)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_optimiser = torch.optim.Adam(self.actor.parameters(), lr=config.lr, foreach=True)
        self.critic_optimiser = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr, foreach=True)

    def critic_inputs(self) -> int:
        """Width of one agent's critic input: its own features and its own one-hot action."""
        return self.n_features + N_ACTIONS

    def critic_input(
        self, features: torch.Tensor, own_actions: torch.Tensor, all_actions: torch.Tensor
    ) -> torch.Tensor:
        """(B, N, in) critic inputs; `own_actions` may carry gradients, `all_actions` does not."""
        return torch.cat([features, own_actions], dim=-1)

    def greedy_scores(self, features: torch.Tensor) -> torch.Tensor:
        return self.actor(features)

    def act(self, features: np.ndarray, epsilon: float) -> np.ndarray:
        with torch.no_grad():
            logits = self.actor(torch.from_numpy(features)).numpy()
        gumbel = -np.log(-np.log(self.rng.uniform(1e-12, 1.0, logits.shape)))
        sampled = np.argmax(logits + gumbel, axis=-1)
        explore = self.rng.random(sampled.shape) < epsilon
        return np.where(explore, self.rng.integers(0, N_ACTIONS, sampled.shape), sampled)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        actions = F.one_hot(batch.actions, N_ACTIONS).float()
        with torch.no_grad():
            next_actions = F.one_hot(self.actor_target(batch.next_features).argmax(-1), N_ACTIONS).float()
            next_q = self.critic_target(self.critic_input(batch.next_features, next_actions, next_actions)).squeeze(-1)
            td_target = batch.rewards * cfg.reward_scale + cfg.gamma**cfg.n_step * next_q
        q = self.critic(self.critic_input(batch.features, actions, actions)).squeeze(-1)
        critic_loss = F.mse_loss(q, td_target)
        self._step(self.critic_optimiser, critic_loss, self.critic.parameters())

        logits = self.actor(batch.features)
        relaxed = F.gumbel_softmax(logits, tau=cfg.gumbel_temperature, hard=True)
        actor_q = self.critic(self.critic_input(batch.features, relaxed, relaxed.detach())).squeeze(-1)
        actor_loss = -actor_q.mean() + cfg.logit_penalty * (logits**2).mean()
        self._step(self.actor_optimiser, actor_loss, self.actor.parameters())
        soft_update(self.actor_target, self.actor, cfg.tau)
        soft_update(self.critic_target, self.critic, cfg.tau)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "q_mean": q.mean().item()}

    def export(self) -> PolicyWeights:
        return PolicyWeights("actor", self.actor.export())

    def modules(self) -> dict:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
            "actor_optimiser": self.actor_optimiser,
            "critic_optimiser": self.critic_optimiser,
        }
