"""The `shoal` command: the parser. Each subcommand turns its arguments into a package's settings and calls it.

Subcommands live in `shoal.commands` by area (simulate, learn, runtime, replay); every default
an option shows is read from the settings dataclass the option fills (`default_of`), so it is
written once, in the package that owns it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Sequence

from shoal import __version__
from simhub.errors import ShoalError


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def default_of(settings_class: type, name: str):
    """The default of field `name` of a settings dataclass (the one place it is written)."""
    f = {f.name: f for f in dataclasses.fields(settings_class)}[name]
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise KeyError(f"{settings_class.__name__}.{name} has no default")


def slots_arg(text: str) -> str | list[float]:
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


def dynamics_arg(text: str) -> str:
    """A --dynamics value: table, cpg, reference, reference-b or learned:MODEL (an existing F_s model file)."""
    from simhub.dynamics import parse_dynamics

    try:
        kind, path = parse_dynamics(text)
    except ShoalError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text if path is None else f"learned:{path.resolve()}"  # child processes and recordings get a full path


POLICY_HELP = (
    "default (shipped C2VDN), mixed (the first C2VDN run on 3- and 5-fish rounds, kept for its figures), classical, "
    "explore (for recording motion data) or a policy file"
)
SLOTS_HELP = "formation: equal (default), equilateral, isosceles_right, right_30_60, or slot angles in degrees"
DYNAMICS_HELP = (
    "fish model: table (Table I, default), cpg (CPG transients), reference or reference-b (the two reference "
    "robots, docs/dynamics.md) or learned:MODEL (a fitted F_s)"
)


def log_setup(verbose: bool = False) -> None:
    """Log lines `LEVEL name: message` on stdout (a launcher prefixes them with the process name)."""
    import logging

    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stdout,
    )


def build_parser() -> argparse.ArgumentParser:
    """The `shoal` parser with one subparser per subcommand."""
    from shoal.commands import camera, learn, replay, robot, runtime, simulate, view

    parser = Parser(prog="shoal", description="Circle formation of fish-like robots: simulate, control, record.")
    parser.add_argument("--version", action="version", version=f"shoal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    simulate.add_parsers(sub)
    runtime.add_parsers(sub)
    learn.add_parsers(sub)
    replay.add_parsers(sub)
    view.add_parsers(sub)
    camera.add_parsers(sub)
    robot.add_parsers(sub)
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
    except BrokenPipeError:  # the reader went away (`| head`): stop quietly, as other command-line tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
