"""The learning subcommands: train, ensemble, reproduce (the Table II analogue), and dynamics (F_s fit and report)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from shoal.cli import DYNAMICS_HELP, Parser, default_of, dynamics_arg
from simhub.errors import ShoalError


def torch_module(name: str, command: str):
    """Import a module that needs torch, or say in one line how to get it."""
    import importlib

    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == "torch":
            raise ShoalError(f"shoal {command} needs torch: python -m pip install -e '.[train]'") from None
        raise


def add_parsers(sub) -> None:
    """The train, reproduce and dynamics subcommands (parsing them needs no torch)."""
    from agents.learn import ALGORITHM_NAMES
    from agents.learn.settings import BUDGETS, ReproduceSettings, TrainSettings
    from replay.fs_samples import FitSettings
    from simhub.config import MOTION_NOISE_DIRECTIONS, SLOT_SAMPLING

    t = TrainSettings()
    train = sub.add_parser("train", help="train C2VDN or a baseline in the batched pool; export a numpy policy")
    train.add_argument("--algo", choices=ALGORITHM_NAMES, required=True, help="algorithm")
    train.add_argument("--fish", type=int, default=t.n_fish, help=f"agents trained together (default {t.n_fish})")
    train.add_argument(
        "--episodes", type=int, default=t.episodes, help=f"at most this many episodes (default {t.episodes})"
    )
    train.add_argument("--time-budget", type=float, default=t.time_budget_s,
                       help=f"stop after this many seconds, 0: none (default {t.time_budget_s:g})")  # fmt: skip
    train.add_argument("--seed", type=int, default=t.seed, help=f"seed (default {t.seed})")
    train.add_argument("--out", required=True, help="output folder")
    train.add_argument("--resume", action="store_true", help="continue the run in OUT from its checkpoints")
    train.add_argument("--envs", type=int, default=t.n_envs, help=f"episodes rolled out at once (default {t.n_envs})")
    train.add_argument("--formations", choices=SLOT_SAMPLING, default=t.slot_sampling,
                       help=f"slot arcs per episode (default {t.slot_sampling})")  # fmt: skip
    train.add_argument("--dynamics", type=dynamics_arg, default=t.dynamics, help=DYNAMICS_HELP)
    train.add_argument("--init", help="start from another run's checkpoint.pt or a policy file (a path, default or "
                       "mixed): fine-tuning, same algo and fish")  # fmt: skip
    train.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a training setting or hyperparameter, e.g. gamma=0.99 (JSON values)")  # fmt: skip
    train.set_defaults(func=cmd_train)

    r = ReproduceSettings()
    rep = sub.add_parser("reproduce", help="train all five algorithms over seeds; write the Table II analogue")
    rep.add_argument("--seeds", type=int, default=r.seeds, help=f"seeds per algorithm (default {r.seeds})")
    rep.add_argument("--out", required=True, help="output folder (an interrupted run continues there)")
    rep.add_argument("--budget", choices=BUDGETS, default=r.budget,
                     help="paper: 1500 training episodes; recipe: its time budget (default paper)")  # fmt: skip
    rep.add_argument(
        "--episodes", type=int, help="instead of the budget: this many episodes, no evaluations (a quick look)"
    )
    rep.add_argument("--ppo-seeds", type=int, default=r.ppo_seeds, help="also the PPO reference on this many seeds")
    rep.add_argument("--noise-direction", choices=MOTION_NOISE_DIRECTIONS, default=r.motion_noise_direction,
                     help="e_M's reading for training and evaluation (default uniform)")  # fmt: skip
    rep.add_argument("--eval-episodes", type=int, default=r.eval_episodes, help="evaluation episodes per fish count")
    rep.add_argument("--workers", type=int, default=r.workers, help=f"training processes at once (default {r.workers})")
    rep.add_argument("--algo", action="append", choices=ALGORITHM_NAMES, help="only these algorithms (default all)")
    rep.add_argument("--table-only", action="store_true",
                     help="train nothing: tabulate the runs finished in OUT (a look at a run still going)")  # fmt: skip
    rep.set_defaults(func=cmd_reproduce)

    ens = sub.add_parser("ensemble", help="merge policy files into one whose fish average all their streams")
    ens.add_argument("members", nargs="+", help="policy files of one algorithm, head and stream rule 'mean'")
    ens.add_argument("-o", "--output", required=True, help="policy file to write (.npz)")
    ens.set_defaults(func=cmd_ensemble)

    f = FitSettings()
    dyn = sub.add_parser("dynamics", help="F_s: fit the fish's motion model from recordings; report it")
    dsub = dyn.add_subparsers(dest="dynamics_command", metavar="SUBCOMMAND", parser_class=Parser)
    d_fit = dsub.add_parser("fit", help="fit F_s (2 x 128, torch) from MCAP recordings; write a numpy model file")
    d_fit.add_argument("recordings", nargs="+", help="MCAP recordings with the fish's actions and poses")
    d_fit.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    d_fit.add_argument("--inputs", choices=("cpg-state", "command"), default=f.inputs,
                       help="F_s input: the CPG's R, X reached in the step (default) or the commanded")  # fmt: skip
    d_fit.add_argument("--poses", choices=("auto", "states", "tracker"), default=f.poses,
                       help="true poses (swarm states) or the tracker's; auto: states if recorded")  # fmt: skip
    d_fit.add_argument("--pool", type=float, nargs=2, default=f.pool_cm, metavar=("W", "H"), help="pool, cm")
    d_fit.add_argument(
        "--wall-margin", type=float, default=f.wall_margin_cm, help="drop steps this close to a wall, cm"
    )
    d_fit.add_argument("--min-samples", type=int, default=f.min_samples, help="fewest training samples per action")
    d_fit.add_argument("--min-held-out", type=int, default=f.min_held_out, help="fewest held-out samples per action")
    d_fit.add_argument("--epochs", type=int, default=f.epochs, help=f"passes over the samples (default {f.epochs})")
    d_fit.add_argument("--seed", type=int, default=default_of(FitSettings, "seed"), help="seed of the fit")
    d_fit.add_argument("--json", action="store_true", help="print the report as one JSON object")
    d_report = dsub.add_parser("report", help="print and plot predicted against measured motion for the 15 actions")
    d_report.add_argument("model", help="an F_s model file")
    d_report.add_argument("--plot", help="PNG to write (default: the model's path with .png)")
    d_report.add_argument("--json", action="store_true", help="print the report as one JSON object")
    dyn.set_defaults(func=cmd_dynamics)


def _overrides(items: list[str] | None) -> dict:
    overrides = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ShoalError(f"--set expects KEY=JSON_VALUE, got {item!r}")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise ShoalError(f"--set expects KEY=JSON_VALUE, got {item!r}") from None
    return overrides


def cmd_train(args: argparse.Namespace) -> int:
    """Train one algorithm in the batched pool and export its numpy policy."""
    from agents.learn.settings import TrainSettings

    training = torch_module("agents.learn.train", "train")
    settings = TrainSettings(
        algo=args.algo, n_fish=args.fish, episodes=args.episodes, time_budget_s=args.time_budget, seed=args.seed,
        n_envs=args.envs, slot_sampling=args.formations, dynamics=args.dynamics, init_from=args.init,
    )  # fmt: skip
    settings, hyperparameters = training.apply_overrides(settings, _overrides(args.set))
    result = training.train(settings, args.out, resume=args.resume, config_overrides=hyperparameters)
    chosen = (
        f"exported the policy of episode {result.exported_episodes}, best of {result.evaluations} greedy evaluations"
        if result.evaluations
        else "exported the last policy (no greedy evaluation ran)"
    )
    if result.members:
        chosen = "merged " + ", ".join(
            f"member {m['member']} (seed {m['seed']}: {m['trained_episodes']} episodes, exported at episode "
            f"{m['exported_episodes']})" for m in result.members
        )  # fmt: skip
    print(
        f"trained {args.algo}: {result.episodes} episodes in {result.wall_s:.1f} s; {chosen}; "
        f"last-10% mean episode reward {result.final_reward:.1f}\n"
        f"policy {result.policy_path}; log {result.out_dir / 'train.csv'}; curve {result.out_dir / 'curve.png'}"
    )
    summary = result.out_dir / "ensemble.json"
    screen = json.loads(summary.read_text()).get("screen") if result.members and summary.exists() else None
    for line in screen_lines(screen or {}):
        print(line)
    reached = [m["trained_episodes"] for m in result.members] if result.members else [result.episodes]
    if min(reached) < settings.episodes:
        print(
            f"note: the time budget ({settings.time_budget_s:g} s) ended training at {min(reached)} of "
            f"{settings.episodes} episodes; a slower host trains fewer in the same time (docs/learning.md): "
            f"--resume with a larger --time-budget continues it"
        )
    return 0


def cmd_ensemble(args: argparse.Namespace) -> int:
    """Merge policy files into one ensemble policy file (numpy only)."""
    from agents.policy_file import save_ensemble

    path = save_ensemble(args.output, args.members)
    print(f"ensemble of {len(args.members)} policies ({', '.join(args.members)}) written to {path}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Train all five algorithms over seeds and write the Table II analogue."""
    from agents.learn.settings import ReproduceSettings

    torch_module("torch", "reproduce")  # the training runs in worker processes: check before starting them
    repro = torch_module("agents.learn.reproduce", "reproduce")
    if args.table_only and not Path(args.out).is_dir():
        raise ShoalError(f"--table-only: {args.out} is not a folder of reproduce runs")
    settings = ReproduceSettings(
        seeds=args.seeds, budget=args.budget, episodes=args.episodes, eval_episodes=args.eval_episodes,
        workers=args.workers, ppo_seeds=args.ppo_seeds, motion_noise_direction=args.noise_direction,
    )  # fmt: skip
    algorithms = tuple(args.algo) if args.algo else repro.ALGORITHM_ORDER
    summary = repro.reproduce(settings, args.out, algorithms, train=not args.table_only)
    print(Path(summary["markdown"]).read_text())
    total = sum(i["wall_s"] for i in summary["invocations"])
    ledger = f" ({total / 60:.1f} over every invocation)" if summary["invocations"] else ""
    print(f"wall time {summary['wall_s'] / 60:.1f} min{ledger}; files in {args.out}")
    return 0


def cmd_dynamics(args: argparse.Namespace) -> int:
    """F_s: fit it from recordings, or report a fitted model."""
    if args.dynamics_command is None:
        raise ShoalError("dynamics needs a subcommand: fit RECORDINGS -o MODEL, or report MODEL")
    if args.dynamics_command == "fit":
        from replay.fs_samples import FitSettings

        fitting = torch_module("replay.fit_fs", "dynamics fit")
        settings = FitSettings(
            inputs=args.inputs, poses=args.poses, pool_cm=tuple(args.pool), wall_margin_cm=args.wall_margin,
            min_samples=args.min_samples, min_held_out=args.min_held_out, epochs=args.epochs, seed=args.seed,
        )  # fmt: skip
        report = fitting.fit(args.recordings, args.output, settings, progress=not args.json)
        print(json.dumps(report) if args.json else fitting.format_report(report))
        if not args.json:
            print(f"model {args.output}; use it with --dynamics learned:{args.output}")
        return 0
    from replay.fit_fs import format_report, plot_report
    from simhub.dynamics import load_fs_model

    model = load_fs_model(args.model)
    if not {"per_action", "model_error_bound_cm", "e_m_cm"} <= set(model.meta.get("report", {})):
        raise ShoalError(f"{args.model} carries no fit report of `shoal dynamics fit`: fit it again to report it")
    print(json.dumps(model.meta["report"]) if args.json else format_report(model.meta["report"]))
    plot = args.plot or str(Path(args.model).with_suffix(".png"))
    plot_report(model, plot)
    if not args.json:
        print(f"plot {plot}")
    return 0


def screen_lines(screen: dict) -> list[str]:
    """What the merge's screens found (OUT/ensemble.json's "screen"), a line a screen, then what was merged."""
    lines = []
    if "whole" in screen:
        whole = screen["whole"]
        lines.append(f"screen of the whole merge ({whole['policy']}): {whole['lost']} lost-fish episodes, "
                     f"{whole['near_collisions']} near-collisions against the classical controller's "
                     f"{whole['classical_near_collisions']}: {'kept' if whole['passed'] else 'not kept'}")  # fmt: skip
    if "lost" in screen:
        lost = ", ".join(f"{name} {n}" for name, n in screen["lost"].items())
        lines.append(f"lost-fish screen ({screen['episodes']} episodes, {screen['case']}, from seed {screen['seed']}): "
                     f"{lost}")  # fmt: skip
    if "crowd" in screen:
        crowd = screen["crowd"]
        near = ", ".join(f"{name} {n}" for name, n in crowd["near_collisions"].items())
        lines.append(f"near-collision screen of the first stages ({crowd['episodes']} episodes, {crowd['case']}, "
                     f"from seed {crowd['seed']}): {near}")  # fmt: skip
    if "merged" in screen:
        lines.append(f"merged {', '.join(screen['merged'])}")
    return lines
