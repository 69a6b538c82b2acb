"""VDN: each agent's own Q network, summed into Q_tot and trained on the team reward's TD error."""

from __future__ import annotations

from dataclasses import dataclass

from agents.learn.value_based import IndependentQ, ValueConfig


@dataclass(frozen=True)
class VDNConfig(ValueConfig):
    """VDN uses the shared value-based settings unchanged."""


class VDN(IndependentQ):
    """Q_tot = sum_i Q_i(o_i, a_i) with independent per-agent networks."""

    name = "vdn"
    config_class = VDNConfig
    team_reward = True
