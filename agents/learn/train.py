"""Training: vectorised rollouts over the batched pool, a replay buffer, logs, checkpoints, the exported policy.

`train(settings, out_dir)` writes into out_dir:
    train.csv       one row per episode: reward (cm, unscaled), losses, epsilon, env steps, wall time
    curve.png       episode reward over training
    checkpoint.pt   networks, optimisers, counters and the log; `resume=True` continues from it
    policy.npz      the greedy policy for numpy alone (agents.load_policy reads it)
    settings.json   what was run
The replay buffer is not checkpointed: a resumed run refills it (one warm-up) before learning on.
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents.features import N_FEATURES, features
from agents.learn.algorithms import algorithm_class
from agents.learn.common import Algorithm, NStepWindow, ReplayBuffer
from agents.learn.settings import TrainSettings
from agents.obs_filter import ObservationFilter
from agents.policy_file import save_policy
from simhub.config import ModelConfig, TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError

CHECKPOINT_FORMAT = "shoal-checkpoint"
CHECKPOINT_VERSION = 1


@dataclass
class TrainResult:
    """Where the run's files are and what it measured."""

    out_dir: Path
    policy_path: Path
    episodes: int
    wall_s: float
    final_reward: float
    """Mean episode reward over the last 10% of episodes (cm, unscaled)."""


def _epsilon(config, env_steps: int, total_env_steps: int) -> float:
    decay = max(1.0, config.epsilon_decay_fraction * total_env_steps)
    fraction = min(1.0, env_steps / decay)
    return config.epsilon_start + fraction * (config.epsilon_end - config.epsilon_start)


RESUME_KEYS = ("algo", "n_fish", "seed", "n_envs", "slot_sampling", "dynamics", "reward_from", "obs_smoothing")


def _load_checkpoint(
    path: Path, settings: TrainSettings, check: tuple[str, ...] = RESUME_KEYS, purpose: str = "cannot resume"
) -> dict:
    if not path.is_file():
        raise ShoalError(f"{purpose}: no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise ShoalError(f"checkpoint {path} is corrupt or not a shoal checkpoint: {type(exc).__name__}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ShoalError(f"checkpoint {path} is not a shoal checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise ShoalError(f"checkpoint {path} has version {state.get('version')!r}; expected {CHECKPOINT_VERSION}")
    saved = state["settings"]
    for key in check:
        if saved[key] != getattr(settings, key):
            raise ShoalError(f"checkpoint {path} is for {key}={saved[key]!r}, not {getattr(settings, key)!r}")
    return state


def _save_checkpoint(path: Path, settings: TrainSettings, algo: Algorithm, episodes_done: int, log: list) -> None:
    state = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "settings": asdict(settings),
        "config": asdict(algo.config),
        "episodes_done": episodes_done,
        "algo_state": algo.state_dict(),
        "rng": json.dumps(algo.rng.bit_generator.state),
        "log": json.dumps(log),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def _write_csv(path: Path, log: list[dict]) -> None:
    keys: list[str] = []
    for row in log:
        keys += [k for k in row if k not in keys]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(log)


def plot_curves(curves: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """Episode reward against episode for each named curve (raw faint, 50-episode mean bold)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, (label, reward) in enumerate(curves.items()):
        colour = f"C{k}"
        x = np.arange(1, len(reward) + 1)
        ax.plot(x, reward, color=colour, alpha=0.15, lw=0.6)
        window = max(1, min(50, len(reward) // 5))
        smooth = np.convolve(reward, np.ones(window) / window, mode="valid")
        ax.plot(x[window - 1 :], smooth, color=colour, lw=2, label=label)
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward (sum over 300 steps, mean over fish)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def train(
    settings: TrainSettings,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    config_overrides: dict | None = None,
) -> TrainResult:
    """Train `settings.algo` and write its files to `out_dir` (see the module docstring)."""
    out = Path(out_dir)
    checkpoint = out / "checkpoint.pt"
    cls = algorithm_class(settings.algo)
    config = cls.config_class()
    if config_overrides:
        known = {f.name for f in fields(config)}
        unknown = sorted(set(config_overrides) - known)
        if unknown:
            raise ShoalError(f"unknown {settings.algo} hyperparameter(s) {unknown}; known: {sorted(known)}")
        config = replace(config, **config_overrides)
    state = _load_checkpoint(checkpoint, settings) if resume else None
    if not resume and checkpoint.exists():
        raise ShoalError(f"{out} already holds a training run; pass --resume or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)

    algo = cls(settings.n_fish, N_FEATURES, config, seed=settings.seed)
    log: list[dict] = []
    episodes_done = 0
    if state is None and settings.init_from is not None:
        # Another run's networks to start from: the same algorithm and number of agents, any model.
        initial = _load_checkpoint(
            Path(settings.init_from), settings, ("algo", "n_fish", "obs_smoothing"), "cannot start from --init"
        )
        algo.load_state_dict(initial["algo_state"])
    if state is not None:
        algo.load_state_dict(state["algo_state"])
        algo.rng.bit_generator.state = json.loads(state["rng"])
        log = json.loads(state["log"])
        episodes_done = int(state["episodes_done"])
    (out / "settings.json").write_text(json.dumps({"settings": asdict(settings), "config": asdict(config)}, indent=2))

    buffer = ReplayBuffer(config.buffer_size, settings.n_fish, N_FEATURES, seed=settings.seed + episodes_done)
    task = TaskConfig(slot_sampling=settings.slot_sampling, reward_from=settings.reward_from)
    model = ModelConfig(dynamics=settings.dynamics)
    steps_per_episode = task.episode_steps
    total_env_steps = settings.episodes * steps_per_episode
    env_steps = episodes_done * steps_per_episode
    start = time.perf_counter() - (log[-1]["wall_s"] if log else 0.0)
    bar = tqdm(
        total=settings.episodes,
        initial=episodes_done,
        desc=f"train {settings.algo}",
        unit="ep",
        disable=not progress,
    )
    vector_steps = 0
    window = NStepWindow(config.n_step, config.gamma)
    while episodes_done < settings.episodes:
        n_envs = min(settings.n_envs, settings.episodes - episodes_done)
        round_index = episodes_done // settings.n_envs
        pool = Pool(settings.n_fish, n_envs=n_envs, seed=settings.seed * 1_000_003, model=model, task=task)
        obs_filter = ObservationFilter(settings.obs_smoothing) if settings.obs_smoothing < 1.0 else np.asarray
        obs = pool.reset(episode=round_index)
        feats = features(obs_filter(obs))
        episode_reward = np.zeros(n_envs)
        losses: dict[str, list[float]] = {}
        for _ in range(steps_per_episode):
            eps = _epsilon(config, env_steps, total_env_steps)
            actions = algo.act(feats, eps)
            result = pool.step(actions)
            next_feats = features(obs_filter(result.obs))
            transition = window.push(feats, actions, result.reward, next_feats)
            if transition is not None:
                buffer.add(*transition)
            episode_reward += result.reward.mean(axis=-1)
            feats = next_feats
            env_steps += n_envs
            vector_steps += 1
            if buffer.size >= config.warmup and vector_steps % config.updates_every == 0:
                for k, v in algo.update(buffer.sample(config.batch_size)).items():
                    losses.setdefault(k, []).append(v)
        window.clear()
        wall = time.perf_counter() - start
        for e in range(n_envs):
            row = {"episode": episodes_done + e + 1, "reward": float(episode_reward[e])}
            row.update({k: float(np.mean(v)) for k, v in losses.items()})
            row.update({"epsilon": eps, "env_steps": env_steps, "wall_s": round(wall, 3)})
            log.append(row)
        episodes_done += n_envs
        bar.update(n_envs)
        bar.set_postfix(reward=f"{episode_reward.mean():.0f}", eps=f"{eps:.2f}")
        if (round_index + 1) % settings.checkpoint_every == 0 or episodes_done >= settings.episodes:
            _save_checkpoint(checkpoint, settings, algo, episodes_done, log)
    bar.close()
    wall = time.perf_counter() - start

    _write_csv(out / "train.csv", log)
    rewards = np.array([row["reward"] for row in log])
    plot_curves(
        {settings.algo: rewards}, out / "curve.png", f"{settings.algo}, {settings.n_fish} fish, seed {settings.seed}"
    )
    policy_path = save_policy(
        out / "policy.npz",
        algo.export(),
        settings.algo,
        extra={
            "name": f"{settings.algo}-seed{settings.seed}",
            "training": asdict(settings),
            "episodes": episodes_done,
            "obs_smoothing": settings.obs_smoothing,
        },
    )
    tail = rewards[-max(1, len(rewards) // 10) :]
    return TrainResult(out, policy_path, episodes_done, wall, float(tail.mean()))
