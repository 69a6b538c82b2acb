"""DQN: independent learners, each agent's own Q network trained on its own reward r_i."""

from __future__ import annotations

from dataclasses import dataclass

from agents.learn.value_based import IndependentQ, ValueConfig


@dataclass(frozen=True)
class DQNConfig(ValueConfig):
    """DQN uses the shared value-based settings unchanged."""


class DQN(IndependentQ):
    """Per-agent Q networks without the sum: the TD error is taken per agent against r_i."""

    name = "dqn"
    config_class = DQNConfig
    team_reward = False
