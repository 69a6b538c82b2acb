"""`shoal replay`: inspect, play back, verify, plot or recover a recording."""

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
    r_play = rsub.add_parser("play", help="republish into Zenoh with the original timing")
    r_play.add_argument("file")
    r_play.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    r_play.add_argument("--fast", action="store_true", help="as fast as possible")
    r_play.add_argument("--loop", action="store_true", help="start again at the end until stopped")
    r_play.add_argument("--keys", nargs="+", help="only keys matching these expressions")
    r_play.add_argument("--start", type=float, default=0.0, help="skip the first S seconds")
    r_play.add_argument("--end", type=float, help="stop S seconds into the recording")
    connect_options(r_play)
    r_verify = rsub.add_parser("verify", help="re-run controllers and simulator; report the first divergence")
    r_verify.add_argument("file")
    r_verify.add_argument("--policy", help="policy to check the actions with (default: the recorded one)")
    r_verify.add_argument("--json", action="store_true", help='print {"ok", "checked", "first_divergence"}')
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
    command = {"info": _info, "verify": _verify, "plot": _plot, "recover": _recover, "play": _play}.get(
        args.replay_command
    )
    if command is None:
        raise ShoalError("replay needs a subcommand: info, play, verify, plot or recover")
    return command(args)


def _info(args: argparse.Namespace) -> int:
    from replay.info import format_info, info

    summary = info(args.file)
    print(json.dumps(summary) if args.json else format_info(summary))
    return 0


def _verify(args: argparse.Namespace) -> int:
    from replay.verify import verify

    verdict = verify(args.file, args.policy)
    print(json.dumps(verdict.to_dict()) if args.json else verdict.format())
    return 0 if verdict.ok else 1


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
