"""The real pool's robot end: `shoal bridge` (actions to a robot's serial radio) and `shoal firmware` (its emulator)."""

from __future__ import annotations

import argparse
import json

from shoal.cli import default_of, log_setup


def add_parsers(sub) -> None:
    """The robot subcommands: bridge and firmware."""
    from agents.radio.bridge import BridgeSettings
    from agents.radio.firmware import FirmwareSettings
    from shoal.commands.runtime import connect_options

    b = {name: default_of(BridgeSettings, name) for name in ("baud", "watchdog_s", "reconnect_s")}
    bridge = sub.add_parser("bridge", help="fish I's actions to its robot's serial radio, its replies as telemetry")
    bridge.add_argument("--id", type=int, required=True, help="fish id")
    bridge.add_argument(
        "--serial",
        required=True,
        metavar="PORT",
        help="the radio's serial device, e.g. /dev/ttyUSB0 (or the path `shoal firmware` prints)",
    )
    bridge.add_argument("--baud", type=int, default=b["baud"], help=f"line speed (default {b['baud']})")
    bridge.add_argument(
        "--watchdog",
        type=float,
        default=b["watchdog_s"],
        help=f"seconds without an action before the safe stop (default {b['watchdog_s']:g})",
    )
    bridge.add_argument(
        "--reconnect",
        type=float,
        default=b["reconnect_s"],
        help=f"seconds to keep reopening a port that vanished (default {b['reconnect_s']:g}; 0: exit)",
    )
    connect_options(bridge)
    bridge.set_defaults(func=cmd_bridge)

    f = FirmwareSettings()
    fw = sub.add_parser("firmware", help="a fish robot's firmware emulated on a pseudo-terminal, for `shoal bridge`")
    fw.add_argument("--id", type=int, default=f.fish_id, help=f"the robot's fish id (default {f.fish_id})")
    fw.add_argument("--link", help="also make this symlink to the pty (a stable --serial path across restarts)")
    fw.add_argument("--control-hz", type=float, default=f.control_hz, help=f"CPG rate (default {f.control_hz:g})")
    fw.add_argument(
        "--telemetry-period",
        type=float,
        default=f.telemetry_period_s,
        help=f"longest seconds between replies (default {f.telemetry_period_s:g})",
    )
    fw.add_argument(
        "--watchdog",
        type=float,
        default=f.watchdog_s,
        help=f"seconds without a valid command before the robot stops itself (default {f.watchdog_s:g})",
    )
    fw.add_argument(
        "--battery", type=float, default=f.battery_full_v, help=f"battery at boot, V (default {f.battery_full_v:g})"
    )
    fw.set_defaults(func=cmd_firmware)


def cmd_bridge(args: argparse.Namespace) -> int:
    """Bridge one fish between the swarm and its robot's serial radio."""
    from agents.radio.bridge import BridgeSettings, SerialLink, run_bridge
    from shoal.process import stop_event
    from simhub.wire.session import client_session

    log_setup()
    stop = stop_event()
    settings = BridgeSettings(
        fish_id=args.id,
        port=args.serial,
        baud=args.baud,
        namespace=args.namespace,
        watchdog_s=args.watchdog,
        reconnect_s=args.reconnect,
    )
    link = SerialLink(settings.port, settings.baud, settings.write_timeout_s)
    link.open()  # a port that is not there is an error before any network
    try:
        with client_session(args.connect, f"shoal bridge {args.id}", args.config) as session:
            counts = run_bridge(session, settings, stop, link)
    finally:
        link.close()
    print(f"bridge {args.id} stopped: {json.dumps(counts)}", flush=True)
    return 0


def cmd_firmware(args: argparse.Namespace) -> int:
    """Emulate one robot's firmware on a pseudo-terminal until stopped."""
    from agents.radio.firmware import FirmwareSettings, run_firmware
    from shoal.process import stop_event

    log_setup()
    stop = stop_event()
    settings = FirmwareSettings(
        fish_id=args.id,
        control_hz=args.control_hz,
        telemetry_period_s=args.telemetry_period,
        watchdog_s=args.watchdog,
        battery_full_v=args.battery,
    )
    counts = run_firmware(settings, stop, args.link)
    print(f"firmware {args.id} stopped: {json.dumps(counts)}", flush=True)
    return 0
