"""What C2VDN, VDN and DQN share: per-agent Q values, double-Q targets, a Huber TD loss, soft target updates.

Each subclass says how its Q values are made (`q_values`) and whether the TD error is taken
on the team's sum (C2VDN, VDN: Q_tot = sum_i Q_i against sum_i r_i) or per agent (DQN).
VDN and DQN are siblings on `IndependentQ` (one Q network per agent); C2VDN's dueling streams
share a value network.
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from agents.classical import ClassicalController
from agents.features import observation_of
from agents.learn.common import Algorithm, BaseConfig, Batch, EnsembleMLP, soft_update
from agents.learn.settings import TEACHER_CLOSE_TEACHES, TEACHER_IN_FORMATION, TEACHER_MARGIN_RULES
from agents.policy_file import PolicyWeights
from simhub.actions import N_ACTIONS, SPEED_LEVELS, TURNS
from simhub.errors import ShoalError, require_choice

GAP_FEATURE_CM = 10.0
"""Features 3 and 4 are the gap errors in units of 10 cm (agents.features)."""
_TEACHER = ClassicalController()
"""The demonstrator of `ValueConfig.teacher_weight` (R_E 40 cm, the task's default)."""


@dataclass(frozen=True)
class ValueConfig(BaseConfig):
    """Value-based settings on top of BaseConfig."""

    double_q: bool = True
    """Choose the next action with the online network and value it with the target network."""
    huber_delta: float = 1.0
    """TD errors beyond this (in scaled reward units) are penalised linearly, not squared."""
    teacher_weight: float = 0.0
    """lambda of a large-margin term toward the classical controller's action on each replayed observation (as in
    DQfD, with the hand-written law as the demonstrator): loss += lambda mean_i [max_a (Q_i(a) + m [a != a_T])
    - Q_i(a_T)]. 0: off (the paper)."""
    teacher_margin: float = 1.0
    """m of that term, in scaled reward units (Q_i runs about -50 to -170 there; TD errors about 10)."""
    teacher_margin_rule: str = "flat"
    """How the margin grows with how far an action is from the teacher's: 'flat', m for every other action (DQfD),
    or 'ordinal', m times the number of speed levels between them (at least m for another turn at the same level).
    Past the gate the law picks the low or the high level, so under 'flat' the middle level is the nearest miss on
    either side and the one pushed down (docs/learning.md, "The teacher's margin and the middle level")."""
    teacher_gate_cm: float = 0.0
    """The term counts only for agents whose observed gap error |d_ij - d_hat_ij| or |d_ik - d_hat_ik| exceeds this
    (cm): the learner alone in formation, taught out of it (swapped, crowded, spread). 0: every agent."""
    teacher_close_cm: float = 0.0
    """Under a gate, the term also counts for agents that observe a neighbour closer than this (cm): a crowded ring,
    where near-collisions start, whatever the gap error (30 fish on R_C = 90 are 18.8 cm apart). 0: off."""
    teacher_close_teaches: str = "action"
    """What a crowded agent (taught by teacher_close_cm alone) is taught: the classical controller's 'action', or
    its 'speed' only (a margin toward the best action at the law's speed level; the learner keeps its own turn)."""

    teacher_in_formation: str = "nothing"
    """Under a gate, what an agent in formation (neither past the gate nor crowded) is taught: 'nothing' (the
    learner alone), or the classical controller's 'speed' level (the margin of teacher_close_teaches 'speed'):
    the learned policies pick the high speed where the spacing error is within a centimetre and the law keeps the
    middle one (docs/learning.md, "The speed in formation")."""

    def __post_init__(self) -> None:
        require_choice("teacher_close_teaches", self.teacher_close_teaches, TEACHER_CLOSE_TEACHES)
        require_choice("teacher_in_formation", self.teacher_in_formation, TEACHER_IN_FORMATION)
        require_choice("teacher_margin_rule", self.teacher_margin_rule, TEACHER_MARGIN_RULES)


def level_margins(level: torch.Tensor, margin: float, rule: str) -> torch.Tensor:
    """(..., 3) the margin of each speed level against the teacher's `level` (...): 0 at it; m at the others
    ('flat'), or m per level between ('ordinal')."""
    apart = (torch.arange(len(SPEED_LEVELS)) - level[..., None]).abs()
    return margin * (apart.clamp(max=1) if rule == "flat" else apart).to(torch.get_default_dtype())


def teacher_margins(taught: torch.Tensor, margin: float, rule: str) -> torch.Tensor:
    """(..., 15) margins l(a_T, a) of the large-margin term for the teacher's actions a_T (...): 0 at a_T; m elsewhere
    ('flat'), or m times the speed levels between a and a_T and at least m ('ordinal')."""
    by_level = level_margins(taught // len(TURNS), margin, rule)
    margins = by_level.repeat_interleave(len(TURNS), dim=-1).clamp(min=margin)
    return margins.scatter_(-1, taught[..., None], 0.0)


class ValueBased(Algorithm):
    """An algorithm whose policy is argmax_a Q_i(o_i, a)."""

    config: ValueConfig

    def __init__(self, n_agents: int, n_features: int, config: ValueConfig, seed: int = 0) -> None:
        super().__init__(n_agents, n_features, config, seed)
        torch.manual_seed(seed)
        self.online = self.build()
        self.target = copy.deepcopy(self.online)
        self.optimiser = torch.optim.Adam(self.online.parameters(), lr=config.lr, fused=True)

    @abstractmethod
    def build(self) -> nn.ModuleDict:
        """The online networks."""

    @abstractmethod
    def q_values(self, nets: nn.ModuleDict, features: torch.Tensor) -> torch.Tensor:
        """(B, N, 15) Q values of each agent."""

    def greedy_scores(self, features: torch.Tensor) -> torch.Tensor:
        return self.q_values(self.online, features)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        q_all = self.q_values(self.online, batch.features)
        q = q_all.gather(-1, batch.actions[..., None]).squeeze(-1)
        teacher = self._teacher_loss(q_all, batch) if cfg.teacher_weight > 0 else None
        # Double Q: the online networks choose the next action outside the graph, so backward runs over this batch
        # alone (it ran over both halves when one pass took them; the gradients are the same, bit for bit).
        with torch.no_grad():
            next_target = self.q_values(self.target, batch.next_features)
            chooser = self.q_values(self.online, batch.next_features) if cfg.double_q else next_target
            next_q = next_target.gather(-1, chooser.argmax(dim=-1, keepdim=True)).squeeze(-1)
            reward = batch.rewards * cfg.reward_scale
        if self.team_reward:
            q, next_q, reward = q.sum(-1), next_q.sum(-1), reward.sum(-1)
        td_target = reward + cfg.gamma**cfg.n_step * next_q
        td_loss = F.huber_loss(q, td_target, delta=cfg.huber_delta)
        loss = td_loss if teacher is None else td_loss + cfg.teacher_weight * teacher
        self._step(self.optimiser, loss, self.online.parameters())
        soft_update(self.target, self.online, cfg.tau)
        losses = {"td_loss": td_loss.item(), "q_mean": q.mean().item()}
        if teacher is not None:
            losses["teacher_loss"] = teacher.item()
        return losses

    def _teacher_loss(self, q_all: torch.Tensor, batch: Batch) -> torch.Tensor:
        """The large-margin term: how far the classical controller's action falls short of the best by margin."""
        obs = observation_of(batch.features.numpy())
        taught = torch.from_numpy(_TEACHER.act(obs))
        margins = teacher_margins(taught, self.config.teacher_margin, self.config.teacher_margin_rule).to(q_all.dtype)
        shortfall = (q_all + margins).amax(dim=-1) - q_all.gather(-1, taught[..., None]).squeeze(-1)
        if self.config.teacher_gate_cm <= 0:
            return shortfall.mean()
        gap_error_cm = batch.features[..., 3:5].abs().amax(dim=-1) * GAP_FEATURE_CM  # (B, N)
        gapped = gap_error_cm > self.config.teacher_gate_cm
        # d_ij, d_ik as observed: exact unless the gap error was clipped (beyond 100 cm), past any gate anyway
        crowded = torch.from_numpy(obs[..., 3:5].min(axis=-1) < self.config.teacher_close_cm)
        close_speed = self.config.teacher_close_teaches == "speed"
        formation_speed = self.config.teacher_in_formation == "speed"
        whole_action = gapped if close_speed else gapped | crowded
        loss = shortfall * whole_action
        if close_speed or formation_speed:  # the others, crowded or (formation_speed) all, are taught the speed alone
            speed_only = ~whole_action if formation_speed else crowded & ~gapped
            loss = loss + self._speed_shortfall(q_all, taught) * speed_only
        return loss.sum() / shortfall.numel()

    def _speed_shortfall(self, q_all: torch.Tensor, taught: torch.Tensor) -> torch.Tensor:
        """How far the best action at the teacher's speed level falls short of the best at another level by its
        margin (teacher_margin_rule: the same m for both others, or m per level between)."""
        by_level = q_all.unflatten(-1, (len(SPEED_LEVELS), len(TURNS))).amax(dim=-1)  # (B, N, 3)
        level = taught // len(TURNS)
        margins = level_margins(level, self.config.teacher_margin, self.config.teacher_margin_rule).to(q_all.dtype)
        return (by_level + margins).amax(dim=-1) - by_level.gather(-1, level[..., None]).squeeze(-1)

    def modules(self) -> dict:
        return {"online": self.online, "target": self.target, "optimiser": self.optimiser}

    def load_weights(self, weights: PolicyWeights) -> None:
        """Online and target networks from a policy file's (the optimiser starts afresh)."""
        head = self.export().head
        if weights.head != head:
            raise ShoalError(f"{self.name} needs a policy file with a {head!r} network, got {weights.head!r}")
        if weights.n_streams != self.n_agents:
            raise ShoalError(
                f"the policy file has {weights.n_streams} streams, this run trains {self.n_agents} agents "
                "(an ensemble's merged file cannot be fine-tuned: start from one of its members)"
            )
        self._load_online(weights)
        self.target.load_state_dict(self.online.state_dict())

    @abstractmethod
    def _load_online(self, weights: PolicyWeights) -> None:
        """Set the online networks from checked weights."""


class IndependentQ(ValueBased):
    """Each agent's own Q network, Q_i(o_i, a) (one stream per agent); VDN and DQN differ only in the TD error."""

    def build(self) -> nn.ModuleDict:
        return nn.ModuleDict({"q": EnsembleMLP(self.n_agents, self.n_features, self.config.hidden, N_ACTIONS)})

    def q_values(self, nets: nn.ModuleDict, features: torch.Tensor) -> torch.Tensor:
        return nets["q"](features)

    def export(self) -> PolicyWeights:
        return PolicyWeights("q", self.online["q"].export())

    def _load_online(self, weights: PolicyWeights) -> None:
        self.online["q"].load(weights.streams)
