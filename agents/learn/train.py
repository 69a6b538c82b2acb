"""Training: vectorised rollouts over the batched pool, a replay buffer, logs, checkpoints, the exported policy.

`train(settings, out_dir)` writes into out_dir:
    train.csv       one row per episode: reward (cm, unscaled), losses, epsilon, env steps, wall time; and at
                    each greedy evaluation (agents.learn.greedy_eval) its steady err_t, err_f, lost fish, score
    curve.png       reward and the greedy evaluation against wall time, with the classical controller's
                    errors on the same seeds (agents.learn.plots)
    checkpoint.pt   networks, optimisers, counters, the log and the best evaluated policy; `resume=True` continues
    policy.npz      the greedy policy with the lowest evaluation score (the last one without evaluations),
                    for numpy alone (agents.load_policy reads it)
    evaluated/      each evaluated greedy policy, episode_NNNNNN.npz (its score in train.csv), to choose again on
                    seeds of one's own
    settings.json   what was run, and the classical controller's evaluation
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
from agents.learn.greedy_eval import GreedyEvaluation, evaluate_policy, evaluate_weights
from agents.learn.plots import plot_training
from agents.learn.settings import TrainSettings
from agents.obs_filter import ObservationFilter
from agents.policy_file import PolicyWeights, save_policy
from agents.registry import SHIPPED_POLICY_FILES, load_policy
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
    exported_episodes: int = 0
    """The episode count at which the exported policy was taken (the best greedy evaluation)."""
    evaluations: int = 0
    """Greedy evaluations run during training."""
    members: list[dict] | None = None
    """An ensemble's members (seed, trained and exported episodes, wall time, policy file); None for one run."""


def _epsilon(config, env_steps: int, total_env_steps: int) -> float:
    decay = max(1.0, config.epsilon_decay_fraction * total_env_steps)
    fraction = min(1.0, env_steps / decay)
    return config.epsilon_start + fraction * (config.epsilon_end - config.epsilon_start)


RESUME_KEYS = (
    "algo", "n_fish", "mixed_fish", "seed", "n_envs", "slot_sampling", "dynamics", "reward_from", "obs_smoothing",
    "action_repeat", "tracking_weight", "proximity_weight", "proximity_cm", "effort_weight", "gap_huber_cm",
    "gap_dead_band_cm", "stream_rule", "episode_steps", "neighbours", "reward_neighbours",
)  # fmt: skip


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
        was = saved.get(key, getattr(TrainSettings, key))  # a setting newer than the file: it ran with the default
        if was != getattr(settings, key):
            raise ShoalError(f"checkpoint {path} is for {key}={was!r}, not {getattr(settings, key)!r}")
    return state


def _save_checkpoint(
    path: Path, settings: TrainSettings, algo: Algorithm, episodes_done: int, log: list, best=None, reference=None
) -> None:
    state = {
        "best": best,
        "reference": json.dumps(reference),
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


PER_MEMBER = {"ensemble_teachers": float, "ensemble_teach_episodes": int}
"""Settings of one value per ensemble member, any count: the type of each value (an int may stand for a float)."""
RECIPE_NONE = {"ensemble": 1, "ensemble_teach_episodes": ()}
"""Settings whose default None stands for the recipe's value, with the type a value given for them must have."""
NULLABLE = ("teach_action_repeat",)
"""Settings that take JSON null (None: the run's own value)."""


def _typed(key: str, value, current, what: str):
    """`value` if it has the type of the field's current value (an int may stand for a float), else ShoalError."""
    if value is None and key in NULLABLE:
        return None
    if current is None and key in RECIPE_NONE:  # None there means the recipe's value: a value has its type
        current = RECIPE_NONE[key]
    expected = type(current)
    if current is None:
        return value
    if isinstance(current, bool) or isinstance(value, bool):
        ok = isinstance(value, bool) and isinstance(current, bool)
    elif isinstance(current, float):
        ok = isinstance(value, int | float)
        value = float(value) if ok else value
    elif key == "mixed_fish" and isinstance(value, list):  # an int field that takes a list of counts too
        ok = all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        value = tuple(value) if ok else value
    elif key in PER_MEMBER:  # one value per member, any count
        kind = PER_MEMBER[key]
        allowed = int | float if kind is float else int
        ok = isinstance(value, list | tuple) and all(isinstance(v, allowed) and not isinstance(v, bool) for v in value)
        value = tuple(kind(v) for v in value) if ok else value
    elif isinstance(current, tuple):
        ok = isinstance(value, list | tuple) and len(value) == len(current)
        value = tuple(value) if ok else value
    else:
        ok = isinstance(value, expected)
    if not ok:
        raise ShoalError(f"--set {key}: {what} {key} takes a {expected.__name__} like {current!r}, got {value!r}")
    return value


def apply_overrides(settings: TrainSettings, overrides: dict) -> tuple[TrainSettings, dict]:
    """Split `--set` overrides into training settings and algorithm hyperparameters, each checked by name and type."""
    config = algorithm_class(settings.algo).config_class()
    setting_names = {f.name for f in fields(settings)} - {"algo"}
    config_names = {f.name for f in fields(config)}
    unknown = sorted(set(overrides) - setting_names - config_names)
    if unknown:
        raise ShoalError(
            f"--set: unknown key(s) {unknown}; training settings: {sorted(setting_names)}; "
            f"{settings.algo} hyperparameters: {sorted(config_names)}"
        )
    changes = {k: _typed(k, v, getattr(settings, k), "setting") for k, v in overrides.items() if k in setting_names}
    config_overrides = {
        k: _typed(k, v, getattr(config, k), f"{settings.algo} hyperparameter")
        for k, v in overrides.items()
        if k in config_names and k not in setting_names
    }
    return replace(settings, **changes), config_overrides


def _weights_state(weights: PolicyWeights) -> dict:
    """An exported policy's arrays as tensors, so a checkpoint (weights_only) can hold it."""
    pack = lambda layers: [[torch.from_numpy(w), torch.from_numpy(b)] for w, b in layers]  # noqa: E731
    return {"head": weights.head, "streams": pack(weights.streams), "value": pack(weights.value)}


def _weights_from_state(state: dict) -> PolicyWeights:
    unpack = lambda layers: [(w.numpy(), b.numpy()) for w, b in layers]  # noqa: E731
    return PolicyWeights(state["head"], unpack(state["streams"]), unpack(state["value"]))


class Trainer:
    """One training run: rollouts in the batched pool, updates, the greedy evaluation, checkpoints, the export."""

    def __init__(
        self,
        settings: TrainSettings,
        out_dir: str | Path,
        resume: bool = False,
        progress: bool = True,
        config_overrides: dict | None = None,
        bar_position: int | None = None,
        label: str | None = None,
    ) -> None:
        self.settings, self.out, self.progress = settings, Path(out_dir), progress
        self.bar_position = bar_position
        """The tqdm bar's line (an ensemble's member k: line k), None: the next free one."""
        self.label = label
        """The tqdm bar's words (None: 'train ALGO', with the seed in an ensemble)."""
        self.checkpoint = self.out / "checkpoint.pt"
        cls = algorithm_class(settings.algo)
        config = cls.config_class()
        if config_overrides:
            _, checked = apply_overrides(settings, config_overrides)
            config = replace(config, **checked)
        state = _load_checkpoint(self.checkpoint, settings) if resume else None
        if not resume and self.checkpoint.exists():
            raise ShoalError(f"{self.out} already holds a training run; pass --resume or choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(1)
        self.config = config
        """The hyperparameters as given (gamma per 1/25 s step)."""
        repeat = settings.action_repeat
        self.algo = cls(settings.n_fish, N_FEATURES, replace(config, gamma=config.gamma**repeat), seed=settings.seed)
        """The algorithm discounts per decision: gamma^action_repeat."""
        self.log: list[dict] = []
        self.episodes_done = 0
        self.best: tuple[float, PolicyWeights, int] | None = None
        self.model = settings.model()
        self.reference: dict | None = None
        if state is None and settings.init_from is not None:
            self._start_from(settings.init_from)
        if state is not None:
            self._restore(state)
        elif settings.select_every:
            c = evaluate_policy(
                load_policy("classical"),
                settings.select_seed,
                self.model,
                settings.select_episodes,
                settings.select_steps,
                settings.select_collision_cm2,
                settings.select_fish_episodes,
            )
            self.reference = {"err_t": c.err_t, "err_f": c.err_f, "score": c.score}
        (self.out / "settings.json").write_text(
            json.dumps({"settings": asdict(settings), "config": asdict(config), "classical": self.reference}, indent=2)
        )
        self.fish_counts = (settings.n_fish, *settings.mixed_counts)
        """The fish of each round, in turn."""
        self.buffers = {
            n: ReplayBuffer(config.buffer_size, n, N_FEATURES, seed=settings.seed + self.episodes_done + k)
            for k, n in enumerate(self.fish_counts)
        }
        self.buffer = self.buffers[settings.n_fish]
        self.task = settings.task()
        self.total_env_steps = settings.episodes * self.task.episode_steps
        self.env_steps = self.episodes_done * self.task.episode_steps
        self.vector_steps = 0
        self.updates = 0
        self.window = NStepWindow(config.n_step, self.algo.config.gamma)

    def _start_from(self, init_from: str) -> None:
        """Another run's networks to start from (the same algorithm and number of agents, any model): a checkpoint.pt
        (networks and optimiser) or a policy file, by path or shipped name (networks; a fresh optimiser)."""
        if not init_from.endswith(".npz") and init_from not in SHIPPED_POLICY_FILES:
            initial = _load_checkpoint(
                Path(init_from), self.settings, ("algo", "n_fish", "obs_smoothing"), "cannot start from --init"
            )
            self.algo.load_state_dict(initial["algo_state"])
            return
        policy = load_policy(init_from)
        algorithm = policy.meta.get("algorithm")
        if algorithm != self.settings.algo:
            raise ShoalError(f"cannot start from --init {init_from}: a {algorithm} policy, not {self.settings.algo}")
        self.algo.load_weights(policy.weights)

    def _restore(self, state: dict) -> None:
        self.algo.load_state_dict(state["algo_state"])
        self.algo.rng.bit_generator.state = json.loads(state["rng"])
        self.log = json.loads(state["log"])
        self.episodes_done = int(state["episodes_done"])
        self.reference = json.loads(state.get("reference", "null"))
        if state.get("best") is not None:
            best = state["best"]
            self.best = (float(best["score"]), _weights_from_state(best["weights"]), int(best["episodes"]))

    def _save(self) -> None:
        best = None
        if self.best is not None:
            best = {"score": self.best[0], "episodes": self.best[2], "weights": _weights_state(self.best[1])}
        _save_checkpoint(self.checkpoint, self.settings, self.algo, self.episodes_done, self.log, best, self.reference)

    def run(self) -> TrainResult:
        """Train until the episodes or the time budget are used up; write the files (module docstring)."""
        s = self.settings
        start = time.perf_counter() - (self.log[-1]["wall_s"] if self.log else 0.0)
        budget = s.time_budget_s
        desc = self.label or f"train {s.algo}" + ("" if self.bar_position is None else f" seed {s.seed}")
        bar = tqdm(total=s.episodes, initial=self.episodes_done, desc=desc, unit="ep", disable=not self.progress,
                   position=self.bar_position)  # fmt: skip
        while self.episodes_done < s.episodes and not (budget and self.log and time.perf_counter() - start > budget):
            rewards, losses, eps = self._round()
            round_index = self.episodes_done // s.n_envs
            wall = time.perf_counter() - start
            for e, reward in enumerate(rewards):
                row = {"episode": self.episodes_done + e + 1, "reward": float(reward)}
                row.update({k: float(np.mean(v)) for k, v in losses.items()})
                row.update({"epsilon": eps, "env_steps": self.env_steps, "wall_s": round(wall, 3)})
                self.log.append(row)
            self.episodes_done += len(rewards)
            postfix = {"reward": f"{rewards.mean():.0f}", "eps": f"{eps:.2f}", "ep": self.episodes_done}
            if s.select_every and (round_index + 1) % s.select_every == 0 and self.buffer.size >= self.config.warmup:
                evaluation = self._evaluate()
                self.log[-1].update(evaluation.row())
                postfix.update(err_t=f"{evaluation.err_t:.1f}", err_f=f"{evaluation.err_f:.1f}", lost=evaluation.lost)
            bar.set_postfix(postfix)
            bar.update(len(rewards))
            if (round_index + 1) % s.checkpoint_every == 0:
                self._save()
        bar.close()
        self._save()
        return self._finish(time.perf_counter() - start)

    def _round(self) -> tuple[np.ndarray, dict[str, list[float]], float]:
        """One round: n_envs episodes rolled out at once, learning as they go; (episode rewards, losses, epsilon)."""
        s, cfg = self.settings, self.config
        n_envs = min(s.n_envs, s.episodes - self.episodes_done)
        round_index = self.episodes_done // s.n_envs
        n_fish = self.fish_counts[round_index % len(self.fish_counts)]
        buffer = self.buffers[n_fish]
        pool = Pool(n_fish, n_envs=n_envs, seed=s.seed * 1_000_003, model=self.model, task=self.task)
        obs_filter = ObservationFilter(s.obs_smoothing) if s.obs_smoothing < 1.0 else np.asarray
        feats = features(obs_filter(pool.reset(episode=round_index)))
        episode_reward = np.zeros(n_envs)
        losses: dict[str, list[float]] = {}
        eps = cfg.epsilon_start
        for _ in range(self.task.episode_steps // s.action_repeat):
            eps = _epsilon(cfg, self.env_steps, self.total_env_steps)
            actions = self.algo.act(feats, eps)
            decision_reward = 0.0
            for j in range(s.action_repeat):  # the decision's rewards, discounted per step
                result = pool.step(actions)
                decision_reward = decision_reward + cfg.gamma**j * result.reward
                episode_reward += result.reward.mean(axis=-1)
                if j < s.action_repeat - 1:
                    obs_filter(result.obs)  # the on-board filter sees every observation
            next_feats = features(obs_filter(result.obs))
            transition = self.window.push(feats, actions, decision_reward, next_feats)
            if transition is not None:
                buffer.add(*transition)
            feats = next_feats
            self.env_steps += n_envs * s.action_repeat
            self.vector_steps += 1
            if buffer.size >= cfg.warmup and self.vector_steps % cfg.updates_every == 0:
                for k, v in self.algo.update(buffer.sample(cfg.batch_size)).items():
                    if not np.isfinite(v):
                        raise ShoalError(
                            f"training diverged: {k} became {v} at update {self.updates + 1} (episode "
                            f"{self.episodes_done}); the last good checkpoint is kept in {self.checkpoint} "
                            f"(lower lr, or raise grad_clip / huber_delta with --set)"
                        )
                    losses.setdefault(k, []).append(v)
                self.updates += 1
        self.window.clear()
        return episode_reward, losses, eps

    def _evaluate(self) -> GreedyEvaluation:
        """The greedy evaluation of the current networks; the best so far is the one exported."""
        s = self.settings
        weights = self.algo.export()
        evaluation = evaluate_weights(weights, s, self.model)
        self._export(self.out / "evaluated" / f"episode_{self.episodes_done:06d}.npz", weights, self.episodes_done)
        if self.best is None or evaluation.score < self.best[0]:
            self.best = (evaluation.score, weights, self.episodes_done)
        return evaluation

    def _export(self, path: Path, weights: PolicyWeights, episodes: int) -> Path:
        """A greedy policy file of the networks after `episodes` episodes."""
        s = self.settings
        path.parent.mkdir(parents=True, exist_ok=True)
        extra = {"name": f"{s.algo}-seed{s.seed}", "training": asdict(s), "episodes": episodes,
                 "trained_episodes": self.episodes_done, **s.runtime_meta()}  # fmt: skip
        return save_policy(path, weights, s.algo, extra=extra, stream_rule=s.stream_rule)

    def _finish(self, wall_s: float) -> TrainResult:
        s = self.settings
        _write_csv(self.out / "train.csv", self.log)
        title = f"{s.algo}, {s.n_fish} fish, seed {s.seed}"
        plot_training(self.log, self.out / "curve.png", title, self.reference)
        weights, episodes = (self.algo.export(), self.episodes_done) if self.best is None else self.best[1:]
        policy_path = self._export(self.out / "policy.npz", weights, episodes)
        rewards = np.array([row["reward"] for row in self.log])
        tail = rewards[-max(1, len(rewards) // 10) :]
        evaluations = sum("eval_score" in row for row in self.log)
        return TrainResult(self.out, policy_path, self.episodes_done, wall_s, float(tail.mean()), episodes, evaluations)


def train(
    settings: TrainSettings,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    config_overrides: dict | None = None,
) -> TrainResult:
    """Train `settings.algo` and write its files to `out_dir` (see the module docstring); an ensemble
    (`settings.members` > 1) trains its members side by side (agents.learn.ensemble), a run with
    `teach_episodes` in two stages (agents.learn.stages)."""
    if settings.members > 1:
        from agents.learn.ensemble import train_ensemble

        return train_ensemble(settings, out_dir, resume, progress, config_overrides)
    from agents.learn.stages import train_run

    return train_run(settings, out_dir, resume, progress, config_overrides)
