"""Motion samples for F_s from recordings: what a fish ran and how it moved, step by step, and their coverage.

A sample is one fish's step k -> k+1: the CPG parameters it ran (from its recorded
`shoal.FishAction`s) and the motion measured from its poses (true poses in `shoal.SwarmState`
from a simulated run, or the tracker's `shoal.TrackedPoses` from a real one):

    dpsi    = wrap(heading(k+1) - heading(k))                         rad, CCW
    course  = heading(k) + dpsi / 2
    delta_p = (p(k+1) - p(k)) . [cos, sin](course)                     cm, along the course
    cross   = (p(k+1) - p(k)) . [-sin, cos](course)                    cm, across it

F_s predicts (delta_p, dpsi); it has no cross-track term, so with an isotropic motion error e_M
the cross-track scatter is the noise alone, and sqrt(ms(along residual) - ms(cross)) is F_s's
own one-step error, the part above the noise. Samples are dropped near a wall (the motion is
not the robot's there), under the safe stop, and for `warmup_steps` after a fish's action
history starts (its CPG state is unknown before). Steps k with (k // block_steps) % 5 == 4 are
held out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from replay.recording import read_recording
from simhub.actions import ACTIONS, N_ACTIONS, STEP_HZ
from simhub.config import ModelConfig
from simhub.cpg import ZETA_R_PER_S, ZETA_X_PER_S
from simhub.dynamics import CPG_INPUT_NAMES, FS_INPUTS, CPGLag, cpg_command
from simhub.errors import ShoalError, require_choice
from simhub.geometry import wrap_angle

POSE_SOURCES = ("auto", "states", "tracker")
HELD_OUT_EVERY = 5


@dataclass(frozen=True)
class FitSettings:
    """How samples are built and F_s is fitted."""

    inputs: str = "cpg-state"
    """F_s's input: 'cpg-state' (Eq. (1)'s R(k), X(k) reached, and f) or 'command' (the commanded R, X, f)."""
    zeta_per_s: tuple[float, float] = (ZETA_R_PER_S, ZETA_X_PER_S)
    """(zeta_r, zeta_x) of the firmware's CPG, to turn commands into 'cpg-state' inputs."""
    poses: str = "auto"
    """'states' (true poses), 'tracker' (filtered poses) or 'auto' (states if recorded, else tracker)."""
    pool_cm: tuple[float, float] = (ModelConfig.pool_width_cm, ModelConfig.pool_height_cm)
    """Pool width and height, for the wall margin."""
    wall_margin_cm: float = 5.0
    """A step that starts or ends closer than this to a wall is not a sample."""
    warmup_steps: int = 10
    """Steps of known actions before a fish's first sample (its CPG state settles in 0.4 s)."""
    block_steps: int = 100
    """Held-out split: every fifth block of this many steps."""
    min_samples: int = 50
    """Fewest training samples an action may have."""
    min_held_out: int = 10
    """Fewest held-out samples an action may have."""
    hidden: int = 128
    """Units in each of the two hidden layers (the paper: 128)."""
    epochs: int = 300
    """Passes over the training samples."""
    batch_size: int = 256
    learning_rate: float = 2e-3
    seed: int = 0

    def __post_init__(self) -> None:
        require_choice("inputs", self.inputs, FS_INPUTS)
        require_choice("poses", self.poses, POSE_SOURCES)
        for name in ("warmup_steps", "block_steps", "min_samples", "min_held_out", "hidden", "epochs", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ShoalError(f"{name} must be an integer >= 1, got {value!r}")


@dataclass
class Samples:
    """Motion samples, one row per (recording, fish, step)."""

    action: np.ndarray
    inputs: np.ndarray
    """(n, 7) F_s inputs [R_1..3, X_1..3, f]."""
    delta_p_cm: np.ndarray
    dpsi_rad: np.ndarray
    cross_cm: np.ndarray
    held_steps: np.ndarray
    """How many steps the action had been held when the sample was taken (1 = just switched)."""
    held_out: np.ndarray
    key: np.ndarray
    """(n, 3) integers (recording index, fish id, step k) of each sample."""
    counts: dict = field(default_factory=dict)
    """What was read and what was dropped, by reason."""


def _poses(rec, source: str) -> tuple[str, dict, dict]:
    """({(fish, step): (x, y, heading)}, {(fish, step): applied action}) from states or tracked poses."""
    states = rec.of_type("shoal.SwarmState")
    tracked = rec.of_type("shoal.TrackedPoses")
    if source == "auto":
        source = "states" if states else "tracker"
    poses: dict = {}
    applied: dict = {}
    if source == "states":
        if not states:
            raise ShoalError(f"{rec.path}: no poses (no shoal.SwarmState on swarm/state): was the hub recorded?")
        for s in states:
            for i, fish in enumerate(s["fish"]):
                poses[(fish, s["step"])] = (*s["xy_cm"][i], s["heading_rad"][i])
                if s["action"] is not None:
                    applied[(fish, s["step"])] = s["action"][i]
    else:
        if not tracked:
            raise ShoalError(
                f"{rec.path}: no poses (neither shoal.SwarmState on swarm/state nor shoal.TrackedPoses on "
                "tracker/poses): record the hub or the tracker with the controllers"
            )
        for t in tracked:
            for i, fish in enumerate(t["fish"]):
                if t["status"][i] == "tracking":  # a coasting or lost fish's pose is a prediction, not a measurement
                    poses[(fish, t["frame"])] = (*t["xy_cm"][i], t["heading_rad"][i])
    return source, poses, applied


def _sent_actions(rec, cpg: np.ndarray) -> dict:
    """{(fish, step): action sent} from the fish's action messages; each action's CPG parameters go into
    `cpg` (15, 7), NaN where not seen yet, and must match what earlier messages and recordings sent."""
    messages = rec.of_type("shoal.FishAction")
    if not messages:
        raise ShoalError(
            f"{rec.path}: no actions (no shoal.FishAction on fish/*/action): record with the controllers running"
        )
    sent: dict = {}
    for m in messages:
        sent[(m["fish"], m["step"])] = m["action"]
        if m["action"] >= 0:
            c = m["cpg"]
            row = np.array([*c["amplitude_rad"], *c["offset_rad"], c["frequency_hz"]], dtype=float)
            known = cpg[m["action"]]
            if np.isnan(known).all():
                cpg[m["action"]] = row
            elif not np.array_equal(known, row):
                raise ShoalError(
                    f"{rec.path}: action {m['action']} was sent with two different CPG parameter sets "
                    f"({known.tolist()} and {row.tolist()}): one action index must mean one command"
                )
    return sent


def motion_samples(paths, settings: FitSettings = FitSettings()) -> tuple[Samples, np.ndarray]:
    """Every usable motion sample of the recordings, and the (15, 7) CPG parameters of each action seen."""
    if not paths:
        raise ShoalError("no recordings given: pass one or more MCAP files")
    rows: list[tuple] = []
    counts = {"steps": 0, "no_next_pose": 0, "safe_stop": 0, "warmup": 0, "near_wall": 0, "samples": 0}
    cpg_table = np.full((N_ACTIONS, len(CPG_INPUT_NAMES)), np.nan)
    lag = CPGLag(settings.zeta_per_s, 1.0 / STEP_HZ)
    sources: set[str] = set()
    for r, path in enumerate(paths):
        rec = read_recording(path)
        sent = _sent_actions(rec, cpg_table)
        source, poses, applied = _poses(rec, settings.poses)
        sources.add(source)
        if not poses:
            raise ShoalError(f"{rec.path}: no poses of a tracked fish in it")
        commands = np.nan_to_num(cpg_table)  # an action not seen yet is never looked up
        actions = {**sent, **applied}  # what the hub applied (a late action became the safe stop) wins
        for fish in sorted({f for f, _ in actions}):
            history = {k: a for (f, k), a in actions.items() if f == fish and k >= 0}
            for sample in _fish_samples(history, poses, fish, commands, lag, settings, counts):
                rows.append((*sample, (r, fish, sample[-1])))
    counts["samples"] = len(rows)
    counts["poses"] = "+".join(sorted(sources))
    if not rows:
        raise ShoalError(f"no usable motion samples in {len(paths)} recording(s): {counts}")
    a, x, along, dpsi, cross, held, held_out, _, key = (np.array(c) for c in zip(*rows, strict=True))
    samples = Samples(a.astype(np.int64), np.stack(x), along, dpsi, cross, held, held_out.astype(bool), key, counts)
    return samples, cpg_table


def _fish_samples(history: dict, poses: dict, fish: int, commands: np.ndarray, lag: CPGLag, settings, counts):
    """One fish's samples (action, F_s input, along, dpsi, cross, held, held out, step) from its action history.

    The CPG state is run through every known action in order and restarts where the history has a gap.
    """
    state, run, held = np.zeros(6), 0, 0
    previous_step, previous_action = None, None
    for k in sorted(history):
        a = history[k]
        if previous_step is None or k != previous_step + 1:
            run, held, state = 0, 0, np.zeros(6)
        held = held + 1 if a == previous_action else 1
        previous_step, previous_action = k, a
        x, state = lag.step(cpg_command(np.array(a), commands), state, settings.inputs)
        run += 1
        counts["steps"] += 1
        here, there = poses.get((fish, k)), poses.get((fish, k + 1))
        reason = _skip_reason(a, run, here, there, settings)
        if reason is not None:
            counts[reason] += 1
            continue
        along, dpsi, cross = _motion(here, there)
        held_out = (k // settings.block_steps) % HELD_OUT_EVERY == HELD_OUT_EVERY - 1
        yield a, x, along, dpsi, cross, held, held_out, k


def _skip_reason(action: int, run: int, here, there, settings: FitSettings) -> str | None:
    """Why step k is not a sample (a counted reason), or None."""
    if action < 0:
        return "safe_stop"
    if run <= settings.warmup_steps:
        return "warmup"
    if here is None or there is None:
        return "no_next_pose"
    width, height = settings.pool_cm
    margin = settings.wall_margin_cm
    xs, ys = (here[0], there[0]), (here[1], there[1])
    if min(*xs, *ys) < margin or max(xs) > width - margin or max(ys) > height - margin:
        return "near_wall"
    return None


def _motion(here, there) -> tuple[float, float, float]:
    """(delta_p along the course cm, dpsi rad, cross-track cm) of one step between two poses (x, y, heading)."""
    dpsi = float(wrap_angle(there[2] - here[2]))
    course = here[2] + 0.5 * dpsi
    dx, dy = there[0] - here[0], there[1] - here[1]
    return dx * np.cos(course) + dy * np.sin(course), dpsi, -dx * np.sin(course) + dy * np.cos(course)


def check_coverage(samples: Samples, settings: FitSettings) -> None:
    """ShoalError naming every action never visited or with too few samples: F_s would extrapolate there."""
    train = np.bincount(samples.action[~samples.held_out], minlength=N_ACTIONS)
    test = np.bincount(samples.action[samples.held_out], minlength=N_ACTIONS)
    never = [i for i in range(N_ACTIONS) if train[i] + test[i] == 0]
    few = [i for i in range(N_ACTIONS) if i not in never and (train[i] < settings.min_samples or
                                                               test[i] < settings.min_held_out)]  # fmt: skip
    problems = []
    if never:
        problems.append("never visited: " + ", ".join(f"{i} ({ACTIONS[i].name})" for i in never))
    if few:
        problems.append(
            f"too few samples (need {settings.min_samples} to fit and {settings.min_held_out} held out): "
            + ", ".join(f"{i} ({ACTIONS[i].name}: {train[i]}+{test[i]})" for i in few)
        )
    if problems:
        raise ShoalError(
            "F_s would extrapolate, no model written; actions "
            + "; ".join(problems)
            + ". Record longer, or with `--policy explore`, so every action is held"
        )
