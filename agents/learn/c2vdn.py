"""C2VDN: VDN whose per-agent dueling Q networks share one state-value stream ("cognitive consistency").

    Q_i(o_i, a) = V(o_i) + A_i(o_i, a) - mean_a' A_i(o_i, a'),   Q_tot = sum_i Q_i

V is a single network applied to every agent's observation; each agent has its own advantage
stream A_i. Q_tot is trained on the TD error against the team reward sum_i r_i (paper, Eqs. 3-5).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from agents.learn.common import EnsembleMLP, export_mlp, load_mlp, mlp
from agents.learn.value_based import ValueBased, ValueConfig
from agents.policy_file import PolicyWeights
from simhub.actions import N_ACTIONS


@dataclass(frozen=True)
class C2VDNConfig(ValueConfig):
    """C2VDN uses the shared value-based settings unchanged."""


class C2VDN(ValueBased):
    """Dueling per-agent advantages, one shared state value, summed into Q_tot."""

    name = "c2vdn"
    config_class = C2VDNConfig
    team_reward = True

    def build(self) -> nn.ModuleDict:
        h = self.config.hidden
        return nn.ModuleDict(
            {
                "advantage": EnsembleMLP(self.n_agents, self.n_features, h, N_ACTIONS),
                "value": mlp(self.n_features, h, 1),
            }
        )

    def q_values(self, nets: nn.ModuleDict, features: torch.Tensor) -> torch.Tensor:
        advantage = nets["advantage"](features)
        return nets["value"](features) + advantage - advantage.mean(dim=-1, keepdim=True)

    def export(self) -> PolicyWeights:
        return PolicyWeights("dueling", self.online["advantage"].export(), export_mlp(self.online["value"]))

    def _load_online(self, weights: PolicyWeights) -> None:
        self.online["advantage"].load(weights.streams)
        load_mlp(self.online["value"], weights.value)
