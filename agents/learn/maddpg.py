"""MADDPG: DDPG with a centralised critic per agent that sees every agent's features and action.

Critic i takes (o_1..o_N, a_1..a_N); in agent i's actor update only a_i carries a gradient
(the others are the current actors' relaxed actions, detached), so each actor climbs its own
critic. Execution is decentralised: the exported actors need only their own observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.learn.ddpg import DDPG, DDPGConfig
from simhub.actions import N_ACTIONS


@dataclass(frozen=True)
class MADDPGConfig(DDPGConfig):
    """MADDPG uses DDPG's settings unchanged."""


class MADDPG(DDPG):
    """Decentralised actors, centralised critics."""

    name = "maddpg"
    config_class = MADDPGConfig

    def critic_inputs(self) -> int:
        """Every agent's features and one-hot action."""
        return self.n_agents * (self.n_features + N_ACTIONS)

    def critic_input(
        self, features: torch.Tensor, own_actions: torch.Tensor, all_actions: torch.Tensor
    ) -> torch.Tensor:
        batch, n = features.shape[:2]
        own = torch.eye(n, dtype=features.dtype)[None, :, :, None]  # stream i, agent j: 1 where i == j
        joint_actions = all_actions[:, None] + own * (own_actions - all_actions)[:, None]
        joint_features = features.reshape(batch, 1, -1).expand(batch, n, -1)
        return torch.cat([joint_features, joint_actions.reshape(batch, n, -1)], dim=-1)
