"""`shoal replay`: inspect, debug (errors per fish, one fish step by step, what-if, compare), play back, verify,
plot or recover a recording."""

from __future__ import annotations

import argparse
import json

from shoal.cli import Parser
from shoal.commands.runtime import connect_options
from simhub.errors import ShoalError


def add_parsers(sub) -> None:
    """The replay subcommands."""
    rp = sub.add_parser("replay", help="inspect, play back, verify, plot or recover a recording")
    rsub = rp.add_subparsers(dest="replay_command", metavar="SUBCOMMAND", parser_class=Parser)
    r_info = rsub.add_parser("info", help="duration, channels, fish, seed, mode, formations, error ROWs")
    r_info.add_argument("file")
    r_info.add_argument("--json", action="store_true", help="print one JSON object")
    r_info.add_argument(
        "--no-reference", action="store_true", help="no classical re-run of a lockstep recording for the reference"
    )
    r_errors = rsub.add_parser("errors", help="errors per fish: worst distance and when, walls, R_E, near-collisions")
    r_errors.add_argument("file")
    r_errors.add_argument("--per-fish", action="store_true", help="one row per fish beside the swarm row")
    r_errors.add_argument("--window", choices=("full", "steady"), default="steady", help="steps evaluated")
    r_errors.add_argument("--json", action="store_true", help="print one JSON object")
    r_show = rsub.add_parser("show", help="one fish step by step: pose, d_i, observations, action and its source")
    r_show.add_argument("file")
    r_show.add_argument("--fish", type=int, required=True, help="the fish id")
    r_show.add_argument("--from", dest="from_s", type=float, help="from S seconds into the run (step / 25 Hz)")
    r_show.add_argument("--to", dest="to_s", type=float, help="to S seconds into the run")
    r_show.add_argument("--every", type=int, default=1, help="every K-th step (default 1)")
    r_show.add_argument("--json", action="store_true", help="print one JSON object")
    r_whatif = rsub.add_parser("whatif", help="re-run a lockstep recording with some fish on another controller")
    r_whatif.add_argument("file")
    r_whatif.add_argument("--fish", type=int, action="append", required=True, help="a fish id (repeat with --policy)")
    r_whatif.add_argument(
        "--policy", action="append", required=True, help="its controller (classical, default, a file)"
    )
    r_whatif.add_argument("--base", help="the other fish's controller (default: the recorded policy)")
    r_whatif.add_argument("--window", choices=("full", "steady"), default="steady", help="steps evaluated")
    r_whatif.add_argument("--plot", help="also write both runs' trails and distances to this PNG")
    r_whatif.add_argument("--json", action="store_true", help="print one JSON object")
    r_compare = rsub.add_parser("compare", help="how often another controller picks the recorded actions")
    r_compare.add_argument("file")
    r_compare.add_argument("--policy", required=True, help="the other controller: classical, default or a file")
    r_compare.add_argument("--json", action="store_true", help="print one JSON object")
    r_play = rsub.add_parser("play", help="republish into Zenoh with the original timing")
    r_play.add_argument("file")
    r_play.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    r_play.add_argument("--fast", action="store_true", help="as fast as possible")
    r_play.add_argument("--loop", action="store_true", help="start again at the end until stopped")
    r_play.add_argument("--keys", nargs="+", help="only keys matching these expressions")
    r_play.add_argument("--start", type=float, default=0.0, help="skip the first S seconds")
    r_play.add_argument("--end", type=float, help="stop S seconds into the recording")
    connect_options(r_play)
    r_verify = rsub.add_parser(
        "verify",
        help="re-run controllers, link and simulator; report the first divergence",
        description="Exit 0: ok (every check ran, none diverged); 1: diverged; 3: partial (a check was skipped, "
        "listed with why); 2: bad input. The verdict is also stored beside the file as FILE.verify.json.",
    )
    r_verify.add_argument("file")
    r_verify.add_argument("--policy", help="policy to check the actions with (default: the recorded one)")
    r_verify.add_argument("--json", action="store_true", help='print {"verdict", "ok", "checked", "skipped", ...}')
    r_plot = rsub.add_parser("plot", help="which fish, when: trails, circle, slots, errors over time, changes")
    r_plot.add_argument("file")
    r_plot.add_argument("-o", "--output", required=True,
                        help="the figure to write, only it; its suffix says .png, .svg, .pdf, ...")  # fmt: skip
    r_plot.add_argument("--gif", help="also write an animation with fish ids and headings to this .gif")
    r_plot.add_argument("--per-fish", action="store_true", help="one tracking-error line per fish, and the RMS")
    r_plot.add_argument("--at", dest="at_s", type=float, metavar="T",
                        help="draw the pool at the state nearest T seconds (step / 25 Hz), not the last")  # fmt: skip
    r_recover = rsub.add_parser("recover", help="keep every complete chunk of a damaged recording")
    r_recover.add_argument("file")
    r_recover.add_argument("-o", "--output", required=True, help="MCAP file to write")
    rp.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    """The replay subcommands: info, play, verify, plot, recover."""
    commands = {
        "info": _info, "errors": _errors, "show": _show, "whatif": _whatif, "compare": _compare,
        "verify": _verify, "plot": _plot, "recover": _recover, "play": _play,
    }  # fmt: skip
    command = commands.get(args.replay_command)
    if command is None:
        raise ShoalError(f"replay needs a subcommand: {', '.join(commands)}")
    return command(args)


def _info(args: argparse.Namespace) -> int:
    from replay.info import format_info, info

    summary = info(args.file, reference=not args.no_reference)
    print(json.dumps(summary) if args.json else format_info(summary))
    return 0


def _errors(args: argparse.Namespace) -> int:
    from replay.errors import errors, format_errors

    summary = errors(args.file, args.window)
    if not args.per_fish:
        summary = {k: v for k, v in summary.items() if k != "fish"}
    print(json.dumps(summary) if args.json else format_errors(summary, args.per_fish))
    return 0


def _show(args: argparse.Namespace) -> int:
    from replay.show import format_show, show

    summary = show(args.file, args.fish, args.from_s, args.to_s, args.every)
    print(json.dumps(summary) if args.json else format_show(summary))
    return 0


def _whatif(args: argparse.Namespace) -> int:
    from replay.whatif import format_whatif, plot_whatif, whatif

    if len(args.fish) != len(args.policy):
        raise ShoalError(
            f"whatif takes one --policy per --fish, got {len(args.fish)} --fish and {len(args.policy)} --policy"
        )
    if len(set(args.fish)) != len(args.fish):
        raise ShoalError(f"whatif names each fish once, got --fish {args.fish}")
    summary = whatif(args.file, dict(zip(args.fish, args.policy, strict=True)), args.base, args.window)
    if args.plot:
        plot_whatif(summary, args.plot)
    states = summary.pop("states")
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_whatif(summary))
        if args.plot:
            print(f"plot written to {args.plot} ({len(states['whatif'])} re-run states)")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from replay.whatif import compare, format_compare

    summary = compare(args.file, args.policy)
    print(json.dumps(summary) if args.json else format_compare(summary))
    return 0


def _verify(args: argparse.Namespace) -> int:
    from replay.verify import store_verdict, verify

    verdict = verify(args.file, args.policy)
    store_verdict(args.file, verdict)
    print(json.dumps(verdict.to_dict()) if args.json else verdict.format())
    return verdict.exit_code


def _plot(args: argparse.Namespace) -> int:
    from replay.plot import plot_recording

    out = plot_recording(args.file, args.output, args.gif, per_fish=args.per_fish, at_s=args.at_s)
    animation = f", animation to {out['gif']}" if out["gif"] else ""
    print(f"plot of step {out['step']} written to {out['plot']}{animation}")
    return 0


def _recover(args: argparse.Namespace) -> int:
    from replay.recover import format_recovered, recover

    print(format_recovered(recover(args.file, args.output)))
    return 0


def _play(args: argparse.Namespace) -> int:
    from replay.play import play
    from shoal.process import stop_event
    from simhub.wire.session import client_session

    stop = stop_event()
    with client_session(args.connect, "shoal replay play", args.config) as session:
        out = play(session, args.file, args.rate, args.fast, args.loop, args.keys, args.start, args.end, stop)
    print(f"published {out['published']} messages in {out['wall_s']:.2f} s ({out['loops']} pass(es))")
    return 0
