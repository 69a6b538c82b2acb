"""VDN: each agent's own Q network, summed into Q_tot and trained on the team reward's TD error."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from agents.common import EnsembleMLP
from agents.policy_file import PolicyWeights
from agents.value_based import ValueBased, ValueConfig
from simhub.actions import N_ACTIONS


@dataclass(frozen=True)
class VDNConfig(ValueConfig):
    """VDN uses the shared value-based settings unchanged."""


class VDN(ValueBased):
    """Q_tot = sum_i Q_i(o_i, a_i) with independent per-agent networks."""

    name = "vdn"
    config_class = VDNConfig
    team_reward = True

    def build(self) -> nn.ModuleDict:
        return nn.ModuleDict({"q": EnsembleMLP(self.n_agents, self.n_features, self.config.hidden, N_ACTIONS)})

    def q_values(self, nets: nn.ModuleDict, features: torch.Tensor) -> torch.Tensor:
        return nets["q"](features)

    def export(self) -> PolicyWeights:
        return PolicyWeights("q", self.online["q"].export())
