"""Record a reference robot, fit F_s, train C2VDN on Table I and on F_s (and the robot), evaluate all on the robot.

    python benchmarks/bench_dynamics.py --out runs/dynamics-b --robot reference-b --tag -b

Every stage is the documented command sequence (docs/dynamics.md), run as real processes:
  1. shoal launch --policy explore --dynamics ROBOT --record OUT/reference.mcap
  2. shoal dynamics fit OUT/reference.mcap -o OUT/fs.npz;  shoal dynamics report OUT/fs.npz --plot
  3. F_s's one-step error against the robot's noise-free motion on the held-out steps (this script)
  4. shoal train --algo c2vdn --dynamics {table | learned:OUT/fs.npz | ROBOT}, per seed (the recipe's budget
     unless --episodes)
  5. shoal eval --dynamics ROBOT for each policy, and for the classical controller
A stage whose output exists is not run again (an interrupted run continues; a Table-I run of the same recipe and
seed copied into OUT/c2vdn-table-sS is reused). Results go to docs/runtime/dynamics{TAG}.json, the plot to
docs/transfer{TAG}.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ERROR_KEYS = ("err_t", "err_f", "err_t_rms", "err_f_rms")
ARMS = {"table": "table", "fitted": None, "reference": None}
"""Training model per arm: (a) Table I, (b) the fitted F_s, (c) the robot itself (b, c filled in at run time)."""
ROBOT = "reference"
"""The robot evaluated on (--robot)."""


def shoal(*args: str, capture: bool = True) -> str:
    """Run one shoal command; its stdout (the JSON it prints)."""
    out = subprocess.run([sys.executable, "-m", "shoal", *args], check=True, text=True,
                         stdout=subprocess.PIPE if capture else None)  # fmt: skip
    return out.stdout if capture else ""


def true_one_step_error(recording: Path, model_path: Path) -> dict:
    """F_s against the reference robot's noise-free motion on the fit's own held-out samples."""
    from replay.fs_samples import FitSettings, motion_samples
    from replay.recording import read_recording
    from simhub.config import ModelConfig
    from simhub.dynamics import fs_model, make_dynamics

    model = fs_model(model_path)
    samples, _ = motion_samples([recording], FitSettings(inputs=model.inputs))
    robot = make_dynamics(ModelConfig(dynamics=ROBOT))
    states = read_recording(recording).of_type("shoal.SwarmState")
    truth: dict = {}
    for fish in sorted({f for s in states for f in s["fish"]}):
        state = robot.initial_state((1, 1))
        for s in states:
            if fish in s["fish"] and s["action"] is not None:
                a = np.array([[s["action"][s["fish"].index(fish)]]])
                delta_p, dpsi, state = robot.motion(a, state)
                truth[(fish, s["step"])] = (float(delta_p[0, 0]), float(dpsi[0, 0]))
    test = samples.held_out
    predicted = model.predict(samples.inputs[test])
    true = np.array([truth[(int(f), int(k))] for _, f, k in samples.key[test]])
    dp_err = predicted[:, 0] - true[:, 0]
    dpsi_err = predicted[:, 1] - true[:, 1]
    # One-step position error from the same pose: the two chords along their own mean headings.
    chord = lambda d, h: d[:, None] * np.stack([np.cos(h / 2), np.sin(h / 2)], axis=1)  # noqa: E731
    pos_err = np.linalg.norm(chord(predicted[:, 0], predicted[:, 1]) - chord(true[:, 0], true[:, 1]), axis=1)
    cfg = ModelConfig()
    return {
        "held_out_samples": int(test.sum()),
        "rms_delta_p_error_cm": float(np.sqrt(np.mean(dp_err**2))),
        "rms_dpsi_error_rad": float(np.sqrt(np.mean(dpsi_err**2))),
        "rms_position_error_cm": float(np.sqrt(np.mean(pos_err**2))),
        "p99_position_error_cm": float(np.percentile(pos_err, 99)),
        "e_m_mean_cm": cfg.motion_noise_mean_cm,
        "e_m_rms_cm": float(np.sqrt(cfg.motion_noise_mean_cm**2 + cfg.motion_noise_std_cm**2)),
        "e_m_heading_std_rad": cfg.motion_heading_noise_std_rad,
    }


def closed_loop_error(model_path: Path, policy: str) -> dict:
    """F_s against the robot's noise-free motion on the actions `policy` takes on the robot (4 fish, 1500 steps)."""
    from agents.registry import load_policy
    from simhub import ModelConfig, run_episodes
    from simhub.dynamics import make_dynamics

    robot_model = ModelConfig(dynamics=ROBOT)
    actions = run_episodes(load_policy(policy), 4, 1500, seed=0, radius_cm=80.0, model=robot_model)[0].actions
    robot = make_dynamics(ModelConfig(dynamics=ROBOT))
    fitted = make_dynamics(ModelConfig(dynamics=f"learned:{model_path.resolve()}"))
    s_robot, s_fitted = robot.initial_state((1, 4)), fitted.initial_state((1, 4))
    errors = []
    for k, a in enumerate(actions):
        p_robot, h_robot, s_robot = robot.motion(a[None], s_robot)
        p_fitted, h_fitted, s_fitted = fitted.motion(a[None], s_fitted)
        if k >= 10:  # after the CPG state's start from rest
            errors.append(np.stack([(p_fitted - p_robot)[0], (h_fitted - h_robot)[0]], axis=-1))
    e = np.concatenate(errors)
    return {
        "policy": policy,
        "switch_rate": float(np.mean(actions[1:] != actions[:-1])),
        "rms_delta_p_error_cm": float(np.sqrt(np.mean(e[:, 0] ** 2))),
        "rms_dpsi_error_rad": float(np.sqrt(np.mean(e[:, 1] ** 2))),
        "mean_dpsi_error_rad": float(np.mean(e[:, 1])),
    }


def machine() -> str:
    """CPU model and core count, from /proc/cpuinfo where there is one."""
    import os

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def robot_circles(robot: str) -> dict:
    """The robot's tightest steady circles (cm) at each speed, both ways."""
    from simhub.dynamics import ReferenceRobot

    return (ReferenceRobot.b() if robot == "reference-b" else ReferenceRobot()).tightest_circles_cm()


def steady(rows: list[dict]) -> dict:
    """The 4-fish steady-window row of an eval's JSON."""
    return next(r for r in rows if r["window"] == "steady")


def plot(results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = {"table": "(a) Table I", "fitted": "(b) fitted F_s", "reference": "(c) the robot itself"}
    labels = {arm: names[arm] for arm in results["arms"]}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, unit in ((axes[0], "err_t", "err_t (cm^2)"), (axes[1], "err_f", "err_f (cm^2)")):
        for i, arm in enumerate(labels):
            values = [s[key] for s in results["arms"][arm]["seeds"]]
            ax.bar(i, np.mean(values), 0.6, color=f"C{i}", alpha=0.6)
            ax.plot([i] * len(values), values, "ko", ms=4)
        ax.axhline(results["classical"][key], color="k", ls="--", lw=1, label="classical controller")
        ax.set_xticks(range(len(labels)), list(labels.values()), fontsize=9)
        ax.set_ylabel(unit + f", steady, on {results['robot']}")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    budget = results["episodes"]
    budget = f"{budget} training episodes" if isinstance(budget, int) else f"training: {budget}"
    fig.suptitle(
        f"C2VDN {'fine-tuned' if results['init'] else 'trained'} on {len(results['arms'])} models, evaluated on "
        f"{results.get('robot', 'reference')}\n({budget}; bars: mean over seeds, dots: seeds)"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/dynamics", help="working folder (default runs/dynamics)")
    parser.add_argument("--record-steps", type=int, default=6000, help="steps of the reference recording")
    parser.add_argument("--robot", default="reference", choices=("reference", "reference-b"), help="the robot")
    parser.add_argument("--arms", nargs="+", default=["table", "fitted"], choices=list(ARMS), help="training models")
    parser.add_argument("--episodes", type=int, help="training episodes per policy (default: the recipe's budget)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    parser.add_argument("--workers", type=int, default=2, help="trainings at once (default 2)")
    parser.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes (default 10)")
    parser.add_argument("--init", help="fine-tune every arm from this checkpoint.pt instead of training from scratch")
    parser.add_argument("--set", action="append", default=[], help="training hyperparameter, e.g. epsilon_start=0.2")
    parser.add_argument("--tag", default="", help="suffix of the result files (docs/runtime/dynamics{TAG}.json)")
    args = parser.parse_args()
    global ROBOT
    ROBOT = ARMS["reference"] = args.robot
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    recording = out / "reference.mcap"
    if not recording.exists():
        shoal("launch", "--fish", "3", "--policy", "explore", "--dynamics", ROBOT, "--radius", "70",
              "--steps", str(args.record_steps), "--record", str(recording), "--json")  # fmt: skip
    model = out / "fs.npz"
    if not model.exists():
        shoal("dynamics", "fit", str(recording), "-o", str(model), "--json")
    fit_plot = str(ROOT / f"docs/dynamics_fit{args.tag}.png")
    fit_report = json.loads(shoal("dynamics", "report", str(model), "--json", "--plot", fit_plot))
    truth = true_one_step_error(recording, model)
    print(f"F_s held out: estimated error above noise {fit_report['model_error_cm']:.3f} cm "
          f"(bound {fit_report['model_error_bound_cm']:.3f}), e_M {fit_report['e_m_cm']:.3f}; "
          f"true one-step position error {truth['rms_position_error_cm']:.3f} cm RMS", flush=True)  # fmt: skip

    closed_loop = [closed_loop_error(model, p) for p in ("default", "classical")]
    for c in closed_loop:
        print(f"closed loop, {c['policy']} on the robot: F_s delta_p error {c['rms_delta_p_error_cm']:.3f} cm RMS, "
              f"dpsi {c['rms_dpsi_error_rad']:.5f} rad RMS, bias {c['mean_dpsi_error_rad']:+.5f}",
              flush=True)  # fmt: skip
    ARMS["fitted"] = f"learned:{model.resolve()}"
    runs = [(arm, seed) for arm in args.arms for seed in args.seeds]
    budget = ["--episodes", str(args.episodes)] if args.episodes else []

    def train(run: tuple[str, int]) -> dict:
        arm, seed = run
        folder = out / f"c2vdn-{arm}-s{seed}"
        if not (folder / "policy.npz").exists():
            extra = (["--init", args.init] if args.init else []) + [x for kv in args.set for x in ("--set", kv)]
            shoal("train", "--algo", "c2vdn", *budget, "--seed", str(seed), "--dynamics", ARMS[arm],
                  "--out", str(folder), *extra, capture=False)  # fmt: skip
        evaluation = out / f"eval-{arm}-s{seed}.json"
        if not evaluation.exists():
            evaluation.write_text(shoal("eval", "--policy", str(folder / "policy.npz"), "--dynamics", ROBOT,
                                        "--fish", "4", "--episodes", str(args.eval_episodes), "--seed", "50000",
                                        "--json"))  # fmt: skip
        row = steady(json.loads(evaluation.read_text())["results"])
        with open(folder / "train.csv") as f:
            wall = float(list(csv.DictReader(f))[-1]["wall_s"])
        print(f"{arm} seed {seed}: err_t {row['err_t']:.1f} err_f {row['err_f']:.1f} cm^2 "
              f"(rms {row['err_t_rms']:.2f} / {row['err_f_rms']:.2f} cm), trained in {wall:.0f} s",
              flush=True)  # fmt: skip
        return {"arm": arm, "seed": seed, "train_wall_s": wall, **{k: row[k] for k in row if k.startswith("err_")}}

    with ThreadPoolExecutor(args.workers) as pool:
        rows = list(pool.map(train, runs))
    classical = steady(
        json.loads(
            shoal(
                "eval",
                "--policy",
                "classical",
                "--dynamics",
                ROBOT,
                "--fish",
                "4",
                "--episodes",
                str(args.eval_episodes),
                "--seed",
                "50000",
                "--json",
            )
        )["results"]
    )
    arms = {}
    for arm in args.arms:
        seeds = [r for r in rows if r["arm"] == arm]
        arms[arm] = {
            "dynamics": ARMS[arm],
            "seeds": seeds,
            **{f"mean_{k}": float(np.mean([s[k] for s in seeds])) for k in ERROR_KEYS},
        }
    ratio = (
        {k: arms["fitted"][f"mean_{k}"] / arms["reference"][f"mean_{k}"] for k in ("err_t", "err_f")}
        if "reference" in arms
        else None
    )
    results = {
        "date": date.today().isoformat(),
        "machine": machine(),
        "robot": ROBOT,
        "tightest_circles_cm": robot_circles(ROBOT),
        "classical": {k: classical[k] for k in classical if k.startswith("err_")},
        "episodes": args.episodes or "the recipe's time budget",
        "init": args.init,
        "set": args.set,
        "eval_episodes": args.eval_episodes,
        "fit": {k: v for k, v in fit_report.items() if k != "per_action"},
        "fit_per_action": fit_report["per_action"],
        "true_one_step": truth,
        "closed_loop": closed_loop,
        "arms": arms,
        "fitted_over_reference": ratio,
        "fitted_better_than_table": {
            k: arms["fitted"][f"mean_{k}"] < arms["table"][f"mean_{k}"] for k in ("err_t", "err_f")
        }
        if {"fitted", "table"} <= set(arms)
        else None,
        "wall_s": time.perf_counter() - t0,
    }
    (ROOT / "docs/runtime").mkdir(exist_ok=True)
    (ROOT / f"docs/runtime/dynamics{args.tag}.json").write_text(json.dumps(results, indent=2))
    plot(results, ROOT / f"docs/transfer{args.tag}.png")
    for arm in arms:
        a = arms[arm]
        print(f"{arm:>9}: err_t {a['mean_err_t']:.1f}  err_f {a['mean_err_f']:.1f} cm^2  "
              f"(rms {a['mean_err_t_rms']:.2f} / {a['mean_err_f_rms']:.2f} cm)")  # fmt: skip
    print(f"classical: err_t {classical['err_t']:.1f}  err_f {classical['err_f']:.1f} cm^2")
    if ratio:
        print(f"fitted / reference: err_t {ratio['err_t']:.2f}x, err_f {ratio['err_f']:.2f}x")
    print(f"docs/runtime/dynamics{args.tag}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
