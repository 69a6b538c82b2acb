"""The `shoal` command: argument parsing only; every subcommand calls into the packages."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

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
    p.add_argument("--policy", default="classical", help="controller: classical (default)")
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
