"""`shoal view`: a running swarm served live to Foxglove (replay.view), beside `shoal record`."""

from __future__ import annotations

import argparse

from shoal.cli import default_of, log_setup


def add_parsers(sub) -> None:
    """The view subcommand."""
    from replay.view import ViewSettings
    from shoal.commands.runtime import connect_options

    port, host = default_of(ViewSettings, "port"), default_of(ViewSettings, "host")
    view = sub.add_parser("view", help=f"serve a running swarm live to Foxglove (WebSocket, port {port})")
    view.add_argument("--port", type=int, default=port, help=f"WebSocket port (default {port}; 0 picks a free one)")
    view.add_argument("--host", default=host, help=f"address to serve on (default {host}; 0.0.0.0 for any machine)")
    view.add_argument("--scene-hz", type=float, default=default_of(ViewSettings, "scene_max_hz"),
                      help="most scenes drawn a second (default %(default)g)")  # fmt: skip
    view.add_argument("--nice", type=int, default=default_of(ViewSettings, "nice"),
                      help="CPU priority below the run's, 0..19 (default %(default)s)")  # fmt: skip
    connect_options(view)
    view.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    """Serve the swarm to Foxglove until stopped."""
    import os

    from replay.view import ViewSettings, run_view
    from shoal.process import stop_event
    from simhub.wire.session import client_session

    log_setup()
    settings = ViewSettings(port=args.port, host=args.host, scene_max_hz=args.scene_hz, nice=args.nice)
    os.nice(settings.nice)  # before Zenoh's and the server's threads start: they inherit it
    stop = stop_event()
    with client_session(args.connect, "shoal view", args.config) as session:
        summary = run_view(session, settings, args.namespace, stop)
    print(f"view stopped: {sum(summary['logged'].values())} messages served; refused {summary['refused']}", flush=True)
    return 0
