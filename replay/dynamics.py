"""`shoal dynamics fit`: F_s of Eq. (2) learned from recordings — motion samples, the fit, its held-out report.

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

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from replay.recording import read_recording
from simhub.actions import ACTIONS, N_ACTIONS, STEP_HZ
from simhub.cpg import ZETA_R_PER_S, ZETA_X_PER_S
from simhub.dynamics import CPG_INPUT_NAMES, FS_INPUTS, CPGLag, FsModel, cpg_command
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
    pool_cm: tuple[float, float] = (300.0, 200.0)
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
    rows: list[tuple] = []
    counts = {"steps": 0, "no_next_pose": 0, "safe_stop": 0, "warmup": 0, "near_wall": 0, "samples": 0}
    cpg_table = np.full((N_ACTIONS, len(CPG_INPUT_NAMES)), np.nan)
    width, height = settings.pool_cm
    margin = settings.wall_margin_cm
    lag = CPGLag(settings.zeta_per_s, 1.0 / STEP_HZ)
    if not paths:
        raise ShoalError("no recordings given: pass one or more MCAP files")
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
            steps = sorted(s for f, s in actions if f == fish and s >= 0)
            state = np.zeros(6)
            run = 0  # consecutive known actions so far
            held = 0
            previous_step, previous_action = None, None
            for k in steps:
                a = actions[(fish, k)]
                if previous_step is None or k != previous_step + 1:
                    run, held, state = 0, 0, np.zeros(6)
                held = held + 1 if a == previous_action else 1
                previous_step, previous_action = k, a
                x, state = lag.step(cpg_command(np.array(a), commands), state, settings.inputs)
                run += 1
                counts["steps"] += 1
                if a < 0:
                    counts["safe_stop"] += 1
                    continue
                if run <= settings.warmup_steps:
                    counts["warmup"] += 1
                    continue
                here, there = poses.get((fish, k)), poses.get((fish, k + 1))
                if here is None or there is None:
                    counts["no_next_pose"] += 1
                    continue
                if (
                    min(here[0], there[0], here[1], there[1]) < margin
                    or max(here[0], there[0]) > width - margin
                    or (max(here[1], there[1]) > height - margin)
                ):
                    counts["near_wall"] += 1
                    continue
                dpsi = float(wrap_angle(there[2] - here[2]))
                course = here[2] + 0.5 * dpsi
                dx, dy = there[0] - here[0], there[1] - here[1]
                along = dx * np.cos(course) + dy * np.sin(course)
                cross = -dx * np.sin(course) + dy * np.cos(course)
                held_out = (k // settings.block_steps) % HELD_OUT_EVERY == HELD_OUT_EVERY - 1
                rows.append((a, x, along, dpsi, cross, held, held_out, (r, fish, k)))
    counts["samples"] = len(rows)
    counts["poses"] = "+".join(sorted(sources))
    if not rows:
        raise ShoalError(f"no usable motion samples in {len(paths)} recording(s): {counts}")
    a, x, along, dpsi, cross, held, held_out, key = (np.array(c) for c in zip(*rows, strict=True))
    samples = Samples(a.astype(np.int64), np.stack(x), along, dpsi, cross, held, held_out.astype(bool), key, counts)
    return samples, cpg_table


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


def fit(paths, out: str | Path, settings: FitSettings = FitSettings(), progress: bool = True) -> dict:
    """Fit F_s on the recordings and write the model file; returns the held-out report."""
    import torch
    from tqdm import tqdm

    samples, cpg_table = motion_samples(paths, settings)
    check_coverage(samples, settings)
    train = ~samples.held_out
    x = samples.inputs
    y = np.stack([samples.delta_p_cm, samples.dpsi_rad], axis=1)
    in_mean, in_scale = x[train].mean(axis=0), np.maximum(x[train].std(axis=0), 1e-6)
    out_mean, out_scale = y[train].mean(axis=0), np.maximum(y[train].std(axis=0), 1e-9)
    torch.manual_seed(settings.seed)
    torch.set_num_threads(1)
    h = settings.hidden
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], h), torch.nn.Tanh(), torch.nn.Linear(h, h), torch.nn.Tanh(), torch.nn.Linear(h, 2)
    ).double()
    xt = torch.from_numpy((x[train] - in_mean) / in_scale)
    yt = torch.from_numpy((y[train] - out_mean) / out_scale)
    optimiser = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, settings.epochs)
    generator = torch.Generator().manual_seed(settings.seed)
    bar = tqdm(range(settings.epochs), desc="fit F_s", unit="epoch", disable=None if progress else True, leave=False)
    for _ in bar:
        order = torch.randperm(len(xt), generator=generator)
        for start in range(0, len(xt), settings.batch_size):
            batch = order[start : start + settings.batch_size]
            loss = torch.mean((net(xt[batch]) - yt[batch]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        schedule.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    layers = [m for m in net if isinstance(m, torch.nn.Linear)]
    model = FsModel(
        weights=[(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in layers],
        input_mean=in_mean,
        input_scale=in_scale,
        input_low=x[train].min(axis=0),
        input_high=x[train].max(axis=0),
        output_mean=out_mean,
        output_scale=out_scale,
        action_cpg=cpg_table,
        meta={"inputs": settings.inputs, "zeta_per_s": list(settings.zeta_per_s)},
    )
    report = held_out_report(model, samples)
    report.update(
        recordings=[str(Path(p)) for p in paths], counts=samples.counts, settings=asdict(settings),
        final_train_loss=float(loss.item()),
    )  # fmt: skip
    model.meta["report"] = report
    model.save(out)
    return report


def held_out_report(model: FsModel, samples: Samples) -> dict:
    """F_s against the held-out samples: per action and overall, with the noise floor they carry."""
    test = samples.held_out
    predicted = model.predict(samples.inputs[test])
    along = samples.delta_p_cm[test] - predicted[:, 0]
    heading = samples.dpsi_rad[test] - predicted[:, 1]
    cross = samples.cross_cm[test]
    action = samples.action[test]
    along_ms, cross_ms = float(np.mean(along**2)), float(np.mean(cross**2))
    # Standard error of ms(along) - ms(cross), from the spread of the per-sample differences.
    difference_se = float(np.std(along**2 - cross**2) / np.sqrt(len(along)))
    per_action = []
    for i in range(N_ACTIONS):
        m = action == i
        steady = m & (samples.held_steps[test] >= 10)
        steady_predicted = model.predict(model.action_cpg[i][None])[0]
        per_action.append({
            "action": i,
            "name": ACTIONS[i].name,
            "train": int(np.sum(samples.action[~test] == i)),
            "held_out": int(m.sum()),
            "measured_delta_p_cm": float(samples.delta_p_cm[test][m].mean()),
            "predicted_delta_p_cm": float(predicted[m, 0].mean()),
            "measured_dpsi_rad": float(samples.dpsi_rad[test][m].mean()),
            "predicted_dpsi_rad": float(predicted[m, 1].mean()),
            "steady_measured_delta_p_cm": float(samples.delta_p_cm[test][steady].mean()) if steady.any() else None,
            "steady_measured_dpsi_rad": float(samples.dpsi_rad[test][steady].mean()) if steady.any() else None,
            "steady_predicted_delta_p_cm": float(steady_predicted[0]),
            "steady_predicted_dpsi_rad": float(steady_predicted[1]),
            "rms_delta_p_cm": float(np.sqrt(np.mean(along[m] ** 2))),
            "rms_dpsi_rad": float(np.sqrt(np.mean(heading[m] ** 2))),
            "model_error_cm": float(np.sqrt(max(0.0, np.mean(along[m] ** 2) - np.mean(cross[m] ** 2)))),
        })  # fmt: skip
    return {
        "held_out_samples": int(test.sum()),
        "train_samples": int((~test).sum()),
        "rms_along_cm": float(np.sqrt(along_ms)),
        "rms_cross_cm": float(np.sqrt(cross_ms)),
        "rms_dpsi_rad": float(np.sqrt(np.mean(heading**2))),
        "model_error_cm": float(np.sqrt(max(0.0, along_ms - cross_ms))),
        "model_error_bound_cm": float(np.sqrt(max(0.0, along_ms - cross_ms + 2.0 * difference_se))),
        "e_m_cm": float(np.sqrt(2.0 * cross_ms)),
        "per_action": per_action,
    }


def format_report(report: dict) -> str:
    """The report as a table and a verdict line."""
    lines = [
        f"{'action':<22} {'train':>6} {'held':>5} {'dp meas':>8} {'dp F_s':>8} {'dpsi meas':>10} {'dpsi F_s':>10} "
        f"{'rms dp':>7} {'rms dpsi':>9} {'err cm':>7}"
    ]
    for row in report["per_action"]:
        lines.append(
            f"{row['action']:>2} {row['name']:<19} {row['train']:>6} {row['held_out']:>5} "
            f"{row['measured_delta_p_cm']:>8.3f} {row['predicted_delta_p_cm']:>8.3f} "
            f"{row['measured_dpsi_rad']:>10.4f} {row['predicted_dpsi_rad']:>10.4f} "
            f"{row['rms_delta_p_cm']:>7.3f} {row['rms_dpsi_rad']:>9.4f} {row['model_error_cm']:>7.3f}"
        )
    below = report["model_error_bound_cm"] < report["e_m_cm"]
    lines.append(
        f"held out {report['held_out_samples']} samples (trained on {report['train_samples']}): one-step residual "
        f"along {report['rms_along_cm']:.3f} cm, across {report['rms_cross_cm']:.3f} cm, heading "
        f"{report['rms_dpsi_rad']:.4f} rad"
    )
    if "tracker" in report.get("counts", {}).get("poses", ""):
        lines.append(
            "poses from the tracker: filtered, so their errors are not independent per step and the estimate "
            "below is pessimistic (docs/dynamics.md)"
        )
    lines.append(
        f"F_s one-step error above the noise {report['model_error_cm']:.3f} cm (95% bound "
        f"{report['model_error_bound_cm']:.3f}) {'<' if below else '>='} e_M {report['e_m_cm']:.3f} cm "
        "(RMS, estimated from the cross-track scatter)"
    )
    return "\n".join(lines)


def plot_report(model: FsModel, out: str | Path) -> Path:
    """Predicted against measured motion for all 15 actions (PNG): delta_p and dpsi per action."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from simhub.actions import DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, heading_change_rad

    rows = model.meta["report"]["per_action"]
    index = np.arange(N_ACTIONS)
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for ax, key, table, unit in (
        (axes[0], "delta_p_cm", DELTA_P_CM, "delta_p per step (cm)"),
        (axes[1], "dpsi_rad", heading_change_rad(DELTA_ALPHA_TABLE_RAD), "heading change per step (rad, CCW)"),
    ):
        ax.bar(index - 0.2, [r[f"measured_{key}"] for r in rows], 0.4, label="measured (held out, mean)", color="C0")
        ax.bar(index + 0.2, [r[f"predicted_{key}"] for r in rows], 0.4, label="F_s (same samples, mean)", color="C1")
        steady = [r[f"steady_measured_{key}"] for r in rows]
        ax.plot(index, [np.nan if v is None else v for v in steady], "kx", label="measured, held >= 10 steps")
        ax.plot(index, [r[f"steady_predicted_{key}"] for r in rows], "k_", ms=14, mew=2, label="F_s, steady command")
        ax.plot(index, table, "o", mfc="none", color="C3", label="Table I")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[1].set_xticks(index, [r["name"].replace("/", "\n").replace("_", " ") for r in rows], fontsize=7)
    axes[0].legend(fontsize=8, ncol=3)
    report = model.meta["report"]
    fig.suptitle(
        f"F_s ({model.inputs} inputs): one-step error above the noise <= {report['model_error_bound_cm']:.3f} cm, "
        f"e_M {report['e_m_cm']:.3f} cm; {report['held_out_samples']} held-out samples"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)
