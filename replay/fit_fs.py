"""`shoal dynamics fit`: F_s of Eq. (2) fitted (torch) to the motion samples of recordings, and its held-out report.

The samples and why some steps are not samples: replay.fs_samples. The fitted model is a
numpy file that `simhub.dynamics` runs without torch (`--dynamics learned:MODEL`).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from replay.fs_samples import FitSettings, Samples, check_coverage, motion_samples
from simhub.actions import ACTIONS, N_ACTIONS
from simhub.dynamics import FsModel


def fit(paths, out: str | Path, settings: FitSettings | None = None, progress: bool = True) -> dict:
    """Fit F_s on the recordings and write the model file; returns the held-out report."""
    import torch
    from tqdm import tqdm

    settings = settings or FitSettings()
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
