"""The `shoal` command: argument parsing only; every subcommand calls into the packages."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from shoal import __version__
from simhub.errors import ShoalError

DEMO_PLOT = "shoal-demo.png"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _slots(text: str) -> str | list[float]:
    """A preset name, or comma-separated slot angles in degrees."""
    from simhub.formation import PRESETS

    if text in PRESETS:
        return text
    try:
        return [math.radians(float(v)) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a preset ({', '.join(PRESETS)}) or comma-separated angles in degrees, got {text!r}"
        ) from None


def _add_sim_arguments(p: argparse.ArgumentParser, fish: int, steps: int, radius: float | None) -> None:
    from simhub.config import DIRECTIONS, DYNAMICS, NEIGHBOURS

    p.add_argument("--fish", type=int, default=fish, help=f"number of fish, >= 2 (default {fish})")
    p.add_argument(
        "--policy", default="classical", help="classical (default), default (shipped C2VDN) or a policy file"
    )
    p.add_argument("--steps", type=int, default=steps, help=f"steps of 1/25 s (default {steps})")
    p.add_argument("--seed", type=int, default=0, help="seed of the episode start and the noise (default 0)")
    p.add_argument(
        "--radius",
        type=float,
        default=radius,
        help="target radius R_C in cm (default: "
        + (f"{radius}" if radius else "R_C ~ U(60, 90) as in the paper")
        + ")",
    )
    p.add_argument(
        "--slots",
        type=_slots,
        default="equal",
        help="formation: equal (default), equilateral, "
        "isosceles_right, right_30_60, or slot angles in degrees, e.g. 0,90,180",
    )
    p.add_argument("--direction", choices=DIRECTIONS, default="ccw", help="travel direction (default ccw)")
    p.add_argument("--dynamics", choices=DYNAMICS, default="table", help="Table I at once, or via CPG transients")
    p.add_argument("--neighbours", choices=NEIGHBOURS, default="nearest", help="two nearest (paper) or ring order")
    p.add_argument("--json", action="store_true", help='print {"results": [ROW, ROW]}')
    p.add_argument("--plot", metavar="PNG", help="write trajectories and errors over time to this PNG")


def _run_sim(args: argparse.Namespace) -> dict:
    from agents import load_policy
    from simhub import ModelConfig, TaskConfig, run_episode

    model = ModelConfig(dynamics=args.dynamics)
    task = TaskConfig(direction=args.direction, neighbours=args.neighbours)
    policy = load_policy(args.policy, perceptual_radius_cm=task.perceptual_radius_cm)
    result = run_episode(
        policy,
        args.fish,
        args.steps,
        seed=args.seed,
        radius_cm=args.radius,
        slots=args.slots,
        model=model,
        task=task,
        progress=not args.json,
    )
    if args.plot:
        from simhub.plot import plot_episode

        title = f"{args.fish} fish, {args.policy}, seed {args.seed}, {args.steps} steps"
        plot_episode(result, args.plot, model=model, title=title)
    return {"results": result.rows(), "radius_cm": result.formation.radius_cm}


def _print_rows(rows: list[dict], radius_cm: float) -> None:
    print(f"R_C = {radius_cm:.2f} cm; err_t, err_f in cm^2 (the paper's formulas), *_rms in cm")
    header = f"{'fish':>4}  {'window':<7}{'err_t':>10}{'err_f':>10}{'err_t_rms':>11}{'err_f_rms':>11}{'collisions':>12}"
    print(header)
    for r in rows:
        print(
            f"{r['fish']:>4}  {r['window']:<7}{r['err_t']:>10.3f}{r['err_f']:>10.3f}"
            f"{r['err_t_rms']:>11.3f}{r['err_f_rms']:>11.3f}{r['collisions']:>12d}"
        )


def cmd_sim(args: argparse.Namespace) -> int:
    """Run one episode in the simulated pool and report its error ROWs."""
    out = _run_sim(args)
    if args.json:
        print(json.dumps({"results": out["results"]}))
    else:
        _print_rows(out["results"], out["radius_cm"])
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job; until the Zenoh runtime exists it is `shoal sim` with the demo's defaults."""
    print(
        "shoal demo: the Zenoh runtime (hub, one agent process per fish) is not built yet, so this runs\n"
        f"  shoal sim --fish {args.fish} --policy {args.policy} --steps {args.steps} --seed {args.seed} "
        f"--radius {args.radius} --plot {args.plot}"
    )
    return cmd_sim(args)


def _torch_module(name: str, command: str):
    """Import a module that needs torch, or say in one line how to get it."""
    import importlib

    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == "torch":
            raise ShoalError(f"shoal {command} needs torch: python -m pip install -e '.[train]'") from None
        raise


def cmd_train(args: argparse.Namespace) -> int:
    """Train one algorithm in the batched pool and export its numpy policy."""
    training = _torch_module("agents.train", "train")
    TrainSettings, train = training.TrainSettings, training.train  # noqa: N806
    overrides = {}
    for item in args.set or []:
        key, _, value = item.partition("=")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise ShoalError(f"--set expects KEY=JSON_VALUE, got {item!r}") from None
    settings = TrainSettings(
        algo=args.algo,
        n_fish=args.fish,
        episodes=args.episodes,
        seed=args.seed,
        n_envs=args.envs,
        slot_sampling=args.formations,
        dynamics=args.dynamics,
    )
    result = train(settings, args.out, resume=args.resume, config_overrides=overrides)
    print(
        f"trained {args.algo}: {result.episodes} episodes in {result.wall_s:.1f} s; "
        f"last-10% mean episode reward {result.final_reward:.1f}\n"
        f"policy {result.policy_path}; log {result.out_dir / 'train.csv'}; curve {result.out_dir / 'curve.png'}"
    )
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    """The paper's scalability experiment for one policy."""
    from agents import load_policy
    from agents.evaluate import evaluate, format_rows
    from simhub import ModelConfig, TaskConfig

    task = TaskConfig(neighbours=args.neighbours)
    policy = load_policy(args.policy, perceptual_radius_cm=task.perceptual_radius_cm)
    name = args.policy if args.policy in ("classical", "default") else getattr(policy, "name", args.policy)
    rows = evaluate(
        policy,
        name,
        args.fish or [4, 10],
        args.radius,
        args.episodes,
        args.seed,
        args.steps,
        model=ModelConfig(dynamics=args.dynamics),
        task=task,
        progress=not args.json,
    )
    print(json.dumps({"results": rows}) if args.json else format_rows(rows))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Train all five algorithms over seeds and write the Table II analogue."""
    _torch_module("torch", "reproduce")  # the training runs in worker processes: check before starting them
    repro = _torch_module("agents.reproduce", "reproduce")
    ALGORITHM_ORDER, ReproduceSettings, reproduce = repro.ALGORITHM_ORDER, repro.ReproduceSettings, repro.reproduce  # noqa: N806
    settings = ReproduceSettings(
        seeds=args.seeds, episodes=args.episodes, eval_episodes=args.eval_episodes, workers=args.workers
    )
    summary = reproduce(settings, args.out, tuple(args.algo) if args.algo else ALGORITHM_ORDER)
    print((Path(args.out) / "table2.md").read_text())
    print(f"wall time {summary['wall_s'] / 60:.1f} min; files in {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The `shoal` parser with one subparser per subcommand."""
    parser = _Parser(prog="shoal", description="Circle formation of fish-like robots: simulate, control, record.")
    parser.add_argument("--version", action="version", version=f"shoal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sim = sub.add_parser("sim", help="run one episode in the simulated pool and report err_t / err_f")
    _add_sim_arguments(sim, fish=3, steps=300, radius=None)
    sim.set_defaults(func=cmd_sim)
    demo = sub.add_parser("demo", help="the main job: 4 fish on R_C = 80 cm for 1500 steps, with a plot")
    _add_sim_arguments(demo, fish=4, steps=1500, radius=80.0)
    demo.set_defaults(func=cmd_demo, plot=DEMO_PLOT)

    algos = ("c2vdn", "vdn", "dqn", "ddpg", "maddpg")
    train = sub.add_parser("train", help="train C2VDN or a baseline in the batched pool; export a numpy policy")
    train.add_argument("--algo", choices=algos, required=True, help="algorithm")
    train.add_argument("--fish", type=int, default=3, help="agents trained together (default 3)")
    train.add_argument("--episodes", type=int, default=1500, help="episodes of 300 steps (default 1500)")
    train.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    train.add_argument("--out", required=True, help="output folder")
    train.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    train.add_argument("--envs", type=int, default=16, help="episodes rolled out at once (default 16)")
    train.add_argument(
        "--formations",
        choices=("random_arcs", "fixed"),
        default="random_arcs",
        help="random slot arcs per episode (default) or equal spacing",
    )
    train.add_argument("--dynamics", choices=("table", "cpg"), default="table", help="fish model dynamics")
    train.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a hyperparameter, e.g. gamma=0.99")
    train.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="the paper's scalability experiment: K episodes on 4 and 10 fish")
    ev.add_argument("--policy", default="default", help="default (shipped C2VDN), classical or a policy file")
    ev.add_argument("--fish", type=int, action="append", help="fish count, repeatable (default 4 and 10)")
    ev.add_argument("--radius", type=float, default=80.0, help="R_C in cm (default 80)")
    ev.add_argument("--episodes", type=int, default=10, help="episodes per fish count (default 10)")
    ev.add_argument("--steps", type=int, default=1500, help="steps per episode (default 1500 = 60 s)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    ev.add_argument("--dynamics", choices=("table", "cpg"), default="table", help="fish model dynamics")
    ev.add_argument("--neighbours", choices=("nearest", "ring"), default="nearest", help="neighbour rule")
    ev.add_argument("--json", action="store_true", help='print {"results": [ROW, ...]}')
    ev.set_defaults(func=cmd_eval)

    rep = sub.add_parser("reproduce", help="train all five algorithms over seeds; write the Table II analogue")
    rep.add_argument("--seeds", type=int, default=5, help="seeds per algorithm (default 5)")
    rep.add_argument("--out", required=True, help="output folder (an interrupted run continues there)")
    rep.add_argument("--episodes", type=int, default=1500, help="training episodes per run (default 1500)")
    rep.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes per fish count")
    rep.add_argument("--workers", type=int, default=2, help="training processes at once (default 2)")
    rep.add_argument("--algo", action="append", choices=algos, help="only these algorithms (default all five)")
    rep.set_defaults(func=cmd_reproduce)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `shoal` console command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except ShoalError as exc:
        print(f"shoal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shoal {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
