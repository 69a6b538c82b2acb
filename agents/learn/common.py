"""The small interface every learning algorithm meets, and the torch parts they share.

An algorithm owns its networks and optimisers and implements `act` (exploring or greedy
actions for (B, N, F) features), `update` (one gradient step on a replay batch, returning its
losses), `export` (the greedy network as numpy arrays) and `state_dict`/`load_state_dict`.
Per-agent networks are batched ensembles (weights (S, in, out)), so S agents cost one matmul.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from agents.policy_file import PolicyWeights
from simhub.actions import N_ACTIONS
from simhub.errors import ShoalError


@dataclass(frozen=True)
class BaseConfig:
    """Hyperparameters shared by every algorithm; each algorithm's config extends this."""

    hidden: int = 64
    """Units in each of the two hidden layers (the paper: 64)."""
    lr: float = 1e-3
    """Adam learning rate (the paper: 0.0003; at batch 1024 1e-3 learns faster per minute: docs/learning.md)."""
    gamma: float = 0.98
    """Discount per 1/25 s step: a horizon of about 2 s, the time to close a 20 cm offset."""
    batch_size: int = 1024
    """Transitions per gradient step (a step's cost is mostly fixed: 1024 samples cost 3x what 256 do)."""
    buffer_size: int = 200_000
    """Replay buffer capacity, in joint transitions."""
    warmup: int = 5_000
    """Joint transitions collected before the first gradient step."""
    updates_every: int = 1
    """Gradient steps are taken once every this many vector steps."""
    n_step: int = 5
    """Rewards summed over this many steps before bootstrapping (target r_k + ... + gamma^n Q); 5 beat 1 and 10."""
    tau: float = 0.01
    """Soft target-network update rate per gradient step."""
    reward_scale: float = 0.01
    """Rewards (cm) are multiplied by this before learning; reported rewards are unscaled."""
    grad_clip: float = 10.0
    """Global gradient-norm clip."""
    epsilon_start: float = 1.0
    """Exploration rate at the start."""
    epsilon_end: float = 0.05
    """Exploration rate after the decay."""
    epsilon_decay_fraction: float = 1 / 6
    """Fraction of the episode budget (TrainSettings.episodes) over which exploration decays linearly (2,816 of
    the recipe's 16,896 episodes)."""


class EnsembleLinear(nn.Module):
    """S independent dense layers: (S, B, in) -> (S, B, out) in one batched matmul."""

    def __init__(self, n_streams: int, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(n_streams, n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_streams, n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias[:, None, :], x, self.weight)


class EnsembleMLP(nn.Module):
    """One MLP per stream (agent): in -> hidden -> hidden -> out, ReLU between; maps (B, S, in) to (B, S, out)."""

    def __init__(self, n_streams: int, n_in: int, hidden: int, n_out: int) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            [
                EnsembleLinear(n_streams, n_in, hidden),
                EnsembleLinear(n_streams, hidden, hidden),
                EnsembleLinear(n_streams, hidden, n_out),
            ]
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, S, in) -> (B, S, out), stream s on agent s; (B, N, in) with N != S: every agent through every
        stream, the streams' outputs averaged (the 'mean' stream rule, as a policy file applies it to N fish)."""
        n_streams = self.layers[0].weight.shape[0]
        b, n, f = x.shape
        every_stream = n != n_streams
        h = x.reshape(1, b * n, f).expand(n_streams, b * n, f) if every_stream else x.transpose(0, 1)
        for k, layer in enumerate(self.layers):
            h = layer(h)
            if k < len(self.layers) - 1:
                h = h.relu_()  # in place on the layer's fresh output: the same values, one tensor fewer
        return h.mean(dim=0).reshape(b, n, -1) if every_stream else h.transpose(0, 1)

    def export(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The layers as numpy arrays, weights (S, in, out)."""
        return [
            (lay.weight.detach().cpu().numpy().copy(), lay.bias.detach().cpu().numpy().copy()) for lay in self.layers
        ]

    def load(self, layers: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Set the layers from `export`'s arrays (the same shapes, or one line naming the first that differs)."""
        _load_layers([(lay.weight, lay.bias) for lay in self.layers], layers, transpose=False)


def mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    """A shared MLP: in -> hidden -> hidden -> out, ReLU between."""
    return nn.Sequential(
        nn.Linear(n_in, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, n_out),
    )


def export_mlp(net: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
    """A shared MLP's dense layers as numpy arrays, weights (in, out)."""
    return [
        (m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy())
        for m in net
        if isinstance(m, nn.Linear)
    ]


def load_mlp(net: nn.Sequential, layers: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Set a shared MLP's dense layers from `export_mlp`'s arrays."""
    _load_layers([(m.weight, m.bias) for m in net if isinstance(m, nn.Linear)], layers, transpose=True)


def _load_layers(params: list, layers: list[tuple[np.ndarray, np.ndarray]], transpose: bool) -> None:
    if len(layers) != len(params):
        raise ShoalError(f"the policy file has {len(layers)} layers where the network has {len(params)}")
    with torch.no_grad():
        for k, ((weight, bias), (w, b)) in enumerate(zip(params, layers, strict=True)):
            w = np.asarray(w, dtype=np.float32)
            w = w.T if transpose else w
            if w.shape != tuple(weight.shape) or np.shape(b) != tuple(bias.shape):
                raise ShoalError(
                    f"layer {k} of the policy file is {w.shape}, {np.shape(b)}; the network's is "
                    f"{tuple(weight.shape)}, {tuple(bias.shape)}"
                )
            weight.copy_(torch.from_numpy(np.ascontiguousarray(w)))
            bias.copy_(torch.from_numpy(np.asarray(b, dtype=np.float32)))


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau online."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)


@dataclass
class Batch:
    """A replay batch of joint transitions: features (B, N, F), actions (B, N), rewards (B, N), next features."""

    features: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_features: torch.Tensor


class ReplayBuffer:
    """A ring buffer of joint transitions in numpy; sampling is uniform, from its own seeded generator."""

    def __init__(self, capacity: int, n_agents: int, n_features: int, seed: int = 0) -> None:
        self.capacity = capacity
        self.features = np.zeros((capacity, n_agents, n_features), dtype=np.float32)
        self.next_features = np.zeros_like(self.features)
        self.actions = np.zeros((capacity, n_agents), dtype=np.int64)
        self.rewards = np.zeros((capacity, n_agents), dtype=np.float32)
        self.size = 0
        self.cursor = 0
        self.rng = np.random.default_rng(seed)

    def add(self, features: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_features: np.ndarray) -> None:
        """Store B joint transitions at once."""
        n = len(features)
        index = (self.cursor + np.arange(n)) % self.capacity
        self.features[index], self.actions[index] = features, actions
        self.rewards[index], self.next_features[index] = rewards, next_features
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """A uniform batch as torch tensors."""
        index = self.rng.integers(0, self.size, batch_size)
        return Batch(
            torch.from_numpy(self.features[index]),
            torch.from_numpy(self.actions[index]),
            torch.from_numpy(self.rewards[index]),
            torch.from_numpy(self.next_features[index]),
        )


class NStepWindow:
    """Turns a stream of vector steps into n-step transitions (f_k, a_k, sum_m gamma^m r_{k+m}, f_{k+n})."""

    def __init__(self, n_step: int, gamma: float) -> None:
        self.n_step = n_step
        self.discounts = gamma ** np.arange(n_step, dtype=np.float32)
        self.items: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def push(
        self, features: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_features: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Add one vector step; return the transition that is now complete, if any."""
        self.items.append((features, actions, rewards))
        if len(self.items) < self.n_step:
            return None
        first_features, first_actions, _ = self.items[0]
        returns = sum(d * r for d, (_, _, r) in zip(self.discounts, self.items, strict=True))
        self.items.pop(0)
        return first_features, first_actions, returns.astype(np.float32), next_features

    def clear(self) -> None:
        """Forget the partial window at an episode's end (its last n - 1 steps are not stored)."""
        self.items.clear()


class Algorithm(ABC):
    """What the training loop needs of an algorithm."""

    name: ClassVar[str]
    config_class: ClassVar[type[BaseConfig]]
    team_reward: ClassVar[bool]
    """True when the algorithm learns from the team reward sum_i r_i, False for each agent's own r_i."""

    def __init__(self, n_agents: int, n_features: int, config: BaseConfig, seed: int = 0) -> None:
        self.n_agents = n_agents
        self.n_features = n_features
        self.n_actions = N_ACTIONS
        self.config = config
        self.rng = np.random.default_rng(seed + 1)

    @abstractmethod
    def greedy_scores(self, features: torch.Tensor) -> torch.Tensor:
        """(B, N, 15) scores whose argmax is each agent's greedy action."""

    def act(self, features: np.ndarray, epsilon: float) -> np.ndarray:
        """Epsilon-greedy actions (B, N) for features (B, N, F)."""
        with torch.no_grad():
            greedy = self.greedy_scores(torch.from_numpy(features)).argmax(dim=-1).numpy()
        explore = self.rng.random(greedy.shape) < epsilon
        return np.where(explore, self.rng.integers(0, self.n_actions, greedy.shape), greedy)

    @abstractmethod
    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step; returns named losses."""

    @abstractmethod
    def export(self) -> PolicyWeights:
        """The greedy policy's networks as numpy arrays."""

    @abstractmethod
    def modules(self) -> dict[str, nn.Module | torch.optim.Optimizer]:
        """Everything a checkpoint must hold, by name."""

    def load_weights(self, weights: PolicyWeights) -> None:
        """Start from a policy file's networks (fine-tuning); only algorithms whose file holds every network can."""
        raise ShoalError(
            f"{self.name} cannot start from a policy file (its critic is not in the file); pass a checkpoint.pt"
        )

    def state_dict(self) -> dict:
        """Networks and optimisers, for a checkpoint."""
        return {k: m.state_dict() for k, m in self.modules().items()}

    def load_state_dict(self, state: dict) -> None:
        """Restore from `state_dict()`: networks and optimiser moments; the learning rates stay this run's own
        (torch's `Optimizer.load_state_dict` would put back the saved ones, and `--set lr=...` would do nothing)."""
        for k, m in self.modules().items():
            if not isinstance(m, torch.optim.Optimizer):
                m.load_state_dict(state[k])
                continue
            rates = [group["lr"] for group in m.param_groups]
            m.load_state_dict(state[k])
            for group, lr in zip(m.param_groups, rates, strict=True):
                group["lr"] = lr

    def _step(self, optimiser: torch.optim.Optimizer, loss: torch.Tensor, params) -> None:
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(params, self.config.grad_clip, foreach=True)
        optimiser.step()
