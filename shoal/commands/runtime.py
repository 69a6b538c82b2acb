"""The runtime subcommands: router, hub, agent, launch, formation, tracker, record, keys, schema."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
from pathlib import Path

from shoal import __version__
from shoal.cli import DYNAMICS_HELP, POLICY_HELP, default_of, dynamics_arg, log_setup, slots_arg
from simhub.errors import ShoalError


def connect_options(p: argparse.ArgumentParser) -> None:
    """--connect, --config and --namespace, as every Zenoh client takes them."""
    from simhub.wire.keys import DEFAULT_NAMESPACE
    from simhub.wire.session import DEFAULT_ENDPOINT

    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--config", help="Zenoh json5 config for this session, e.g. a credential from `shoal keys`")
    p.add_argument(
        "--namespace", default=DEFAULT_NAMESPACE, help=f"key prefix of the swarm (default {DEFAULT_NAMESPACE})"
    )


def _record_options(p: argparse.ArgumentParser) -> None:
    """What to record and how: --keys, --meta, --flush-s, --scene-hz (`shoal record`, `shoal router --record`)."""
    p.add_argument("--keys", nargs="+", help="key expressions to record (default: NAMESPACE/**)")
    p.add_argument("--meta", action="append", metavar="KEY=VALUE", help="run metadata, e.g. policy=default")
    p.add_argument("--flush-s", type=float, help="close a chunk at least this often, s: at most this much is "
                   "lost if the recorder is killed; each chunk keeps a ~0.5 KB index in memory until the file "
                   "ends (default: replay.recorder.FLUSH_S, 1 s)")  # fmt: skip
    p.add_argument("--scene-hz", type=float, help="draw swarm states as the Foxglove scene at most this often "
                   "per second of log time; every state is recorded raw either way (default: "
                   "replay.recorder.SCENE_HZ, 30; 0: every state)")  # fmt: skip


def _camera_options(p: argparse.ArgumentParser, prefix: str) -> None:
    from simhub.camera import CameraConfig

    c = CameraConfig()
    p.add_argument("--miss-rate", type=float, default=c.miss_rate, help=f"{prefix}missed detections")
    p.add_argument("--false-positive-rate", type=float, default=c.false_positive_rate, help=f"{prefix}clutter per fish")
    p.add_argument("--heading-noise", type=float, default=c.heading_noise_std_rad, help=f"{prefix}heading error, rad")


def add_parsers(sub) -> None:
    """The runtime subcommands."""
    from agents.controller import WATCHDOG_S
    from replay.view import ViewSettings
    from shoal.launch import RECORD_IN, LaunchSettings
    from simhub.camera import CameraConfig
    from simhub.formation import POOL_CENTRE_CM
    from simhub.hub import ON_LEAVE, OUTPUTS, HubSettings
    from simhub.render import VideoSettings
    from simhub.swarm import SwarmSettings
    from simhub.wire.keys import DEFAULT_NAMESPACE
    from simhub.wire.messages import MODES
    from simhub.wire.session import DEFAULT_ENDPOINT, DEFAULT_TLS_ENDPOINT
    from tracker.config import TrackerConfig

    router = sub.add_parser("router", help="the embedded Zenoh router every process connects to")
    router.add_argument("--listen", action="append", help=f"endpoint, repeatable (default {DEFAULT_ENDPOINT})")
    router.add_argument("--config", help="a Zenoh json5 config file")
    router.add_argument("--multicast", action="store_true", help="turn multicast scouting on (off by default)")
    router.add_argument(
        "--record",
        metavar="FILE",
        help="also record every message of the swarm to this MCAP file, "
        "on the router's own session: no extra hop or process (as `shoal record` does otherwise)",
    )
    router.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="with --record: the swarm's key prefix")
    _record_options(router)
    router.set_defaults(func=cmd_router)

    h, s = HubSettings(), SwarmSettings()
    hub = sub.add_parser("hub", help="the simulated pool over Zenoh, lockstep or realtime")
    hub.add_argument("--mode", choices=MODES, default=h.mode, help=f"default {h.mode}")
    hub.add_argument("--hz", type=float, default=h.hz, help=f"realtime step rate (default {h.hz:g})")
    hub.add_argument("--seed", type=int, default=s.seed, help=f"seed of start poses and noise (default {s.seed})")
    hub.add_argument("--steps", type=int, help="stop after this many steps")
    hub.add_argument("--duration", type=float, help="stop after this many seconds of running")
    hub.add_argument("--min-fish", type=int, default=h.min_fish, help=f"fish to wait for first (default {h.min_fish})")
    hub.add_argument("--start-timeout", type=float, help="give up if they are not there after this many seconds")
    hub.add_argument("--deadline", type=float, default=h.deadline_s, help="lockstep: seconds to wait for actions")
    hub.add_argument("--stale-steps", type=int, default=h.stale_steps, help="realtime: oldest usable action, in steps")
    hub.add_argument("--radius", type=float, default=s.radius_cm, help=f"R_C in cm (default {s.radius_cm:g})")
    hub.add_argument("--slots", type=slots_arg, default=s.slots, help="starting formation, as for `shoal sim`")
    hub.add_argument("--dynamics", type=dynamics_arg, default=s.model.dynamics, help=DYNAMICS_HELP)
    hub.add_argument("--output", choices=OUTPUTS, default=h.output,
                     help="publish each fish's observation (default), or camera frames for a tracker")  # fmt: skip
    hub.add_argument("--on-leave", choices=ON_LEAVE, default=h.on_leave,
                     help="a fish whose controller goes: remove it (default) or stop it until it returns")  # fmt: skip
    _camera_options(hub, "camera: ")
    hub.add_argument("--heading-missing-rate", type=float, default=default_of(CameraConfig, "heading_missing_rate"),
                     help="camera: detections without heading")  # fmt: skip
    hub.add_argument("--resolution", default="x".join(map(str, default_of(VideoSettings, "resolution"))),
                     help="--output video: image size WIDTHxHEIGHT (default %(default)s)")  # fmt: skip
    hub.add_argument("--video-file", help="--output video: also write the frames to this .mp4 or .avi file")
    hub.add_argument("--occlusion-rate", type=float, default=default_of(VideoSettings, "occlusion_rate"),
                     help="--output video: chance of an occluder in each 4 s (default %(default)g)")  # fmt: skip
    hub.add_argument("--summary", help="write the run summary (JSON) to this file")
    hub.add_argument("--plot", help="PNG of the run since the last membership or formation change")
    hub.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    connect_options(hub)
    hub.set_defaults(func=cmd_hub)

    agent = sub.add_parser("agent", help="one fish's controller process (numpy + zenoh, no torch)")
    agent.add_argument("--id", type=int, required=True, help="fish id, unique in the swarm")
    agent.add_argument("--policy", default="default", help=POLICY_HELP)
    agent.add_argument(
        "--watchdog", type=float, default=WATCHDOG_S, help="seconds without observation before safe stop"
    )
    agent.add_argument("--nice", type=int, default=0,
                       help="CPU priority below the hub's and router's, 0..19 (os.nice; default 0)")  # fmt: skip
    connect_options(agent)
    agent.set_defaults(func=cmd_agent)

    ls = {name: default_of(LaunchSettings, name) for name in ("fish", "policy", "mode", "seed", "radius_cm", "hz")}
    launch = sub.add_parser("launch", help="router, hub and N agent processes; a summary at the end")
    launch.add_argument("--fish", type=int, default=ls["fish"], help=f"agent processes (default {ls['fish']})")
    launch.add_argument("--policy", default=ls["policy"], help=POLICY_HELP)
    launch.add_argument("--mode", choices=MODES, default=ls["mode"], help=f"default {ls['mode']}")
    launch.add_argument("--steps", type=int, help="steps to run")
    launch.add_argument("--duration", type=float, help="seconds to run")
    launch.add_argument("--seed", type=int, default=ls["seed"], help=f"seed (default {ls['seed']})")
    launch.add_argument("--listen", help="router endpoint (default: a free loopback port)")
    launch.add_argument("--record", help="record every message to this MCAP file")
    launch.add_argument("--record-in", choices=RECORD_IN, default=default_of(LaunchSettings, "record_in"),
                        help="where: on the router's own session (default; no extra hop or process) or in a "
                        "`shoal record` process")  # fmt: skip
    launch.add_argument("--view", type=int, nargs="?", const=default_of(ViewSettings, "port"), metavar="PORT",
                        help="serve the run live to Foxglove (`shoal view`), on PORT (default %(const)s)")  # fmt: skip
    launch.add_argument(
        "--radius", type=float, default=ls["radius_cm"], help=f"R_C in cm (default {ls['radius_cm']:g})"
    )
    launch.add_argument("--slots", default=default_of(LaunchSettings, "slots"), help="starting formation preset")
    launch.add_argument("--hz", type=float, default=ls["hz"], help=f"realtime step rate (default {ls['hz']:g})")
    launch.add_argument("--deadline", type=float, default=default_of(LaunchSettings, "deadline_s"),
                        help="lockstep action deadline in s")  # fmt: skip
    launch.add_argument("--watchdog", type=float, default=default_of(LaunchSettings, "watchdog_s"),
                        help="agent watchdog in s")  # fmt: skip
    launch.add_argument("--agent-nice", type=int, default=default_of(LaunchSettings, "agent_nice"),
                        help="the agents' CPU priority below the hub's and router's, 0..19: on one host the "
                        "simulated pool must not wait for its controllers (default %(default)s)")  # fmt: skip
    launch.add_argument("--plot", help="PNG of the run")
    launch.add_argument("--dynamics", type=dynamics_arg, default=s.model.dynamics, help=DYNAMICS_HELP)
    launch.add_argument("--source", choices=("hub", "tracker", "camera"), default=default_of(LaunchSettings, "source"),
                        help="observations from the hub (default), from a tracker fed by simulated detections, or "
                        "from a tracker fed by `shoal camera` reading the synthetic camera's images")  # fmt: skip
    _camera_options(launch, "with --source tracker: ")
    launch.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    launch.add_argument("--secure", action="store_true", help="per-fish credentials and access control (shoal keys)")
    launch.add_argument("--respawn", action="store_true",
                        help="restart agents that die (back-off 0.5 s, doubling to 8 s)")  # fmt: skip
    launch.set_defaults(func=cmd_launch)

    formation = sub.add_parser("formation", help="change the formation of a running swarm")
    formation.add_argument("--radius", type=float, required=True, help="R_C in cm")
    formation.add_argument("--slots", type=slots_arg, default="equal", help="preset or slot angles in degrees")
    formation.add_argument("--centre", type=float, nargs=2, default=POOL_CENTRE_CM, metavar=("X", "Y"), help="cm")
    formation.add_argument("--wait", type=float, default=3.0, help="seconds to wait for the hub to apply it")
    connect_options(formation)
    formation.set_defaults(func=cmd_formation)

    t = TrackerConfig()
    trk = sub.add_parser("tracker", help="Kalman-filtered tracker: camera detections to each fish's observations")
    trk.add_argument("--fish", help="only these fish ids, comma-separated (default: every fish with a start pose)")
    trk.add_argument("--fish-from", choices=("liveliness",), help="only fish whose controller is alive")
    trk.add_argument("--start", help="start poses, JSON {fish, xy_cm, heading_rad} (default: from the hub)")
    trk.add_argument("--coast-limit", type=int, default=t.coast_limit, help="frames without detection before lost")
    trk.add_argument("--heading-noise", type=float, default=t.heading_noise_rad, help="std of a detected heading, rad")
    trk.add_argument("--dither", type=float, default=t.observation_dither_cm,
                     help="mean dither added to each position before the observation, cm (e_O's; 0: none)")  # fmt: skip
    trk.add_argument("--detections", help="track a file of frames (JSON lines or CSV) instead of the camera")
    trk.add_argument("-o", "--output", help="with --detections: write the poses here (JSON lines)")
    trk.add_argument("--score", action="store_true",
                     help="simulated pool: score the tracking against the hub's true poses (swarm/state)")  # fmt: skip
    trk.add_argument("--summary", help="write the stop summary (JSON) to this file")
    connect_options(trk)
    trk.set_defaults(func=cmd_tracker)

    record = sub.add_parser("record", help="record every message of the swarm to an MCAP file")
    record.add_argument("-o", "--output", required=True, help="MCAP file to write")
    _record_options(record)
    connect_options(record)
    record.set_defaults(func=cmd_record)

    keys = sub.add_parser("keys", help="per-fish credentials, certificates and the router's access control")
    keys.add_argument("--fish", type=int, required=True, help="fish ids 0..N-1 get a credential each")
    keys.add_argument("-o", "--output", required=True, help="folder to write them to")
    keys.add_argument(
        "--listen", help=f"the router's endpoint (default {DEFAULT_ENDPOINT}, --tls: {DEFAULT_TLS_ENDPOINT})"
    )
    keys.add_argument("--tls", action="store_true",
                      help="also a CA and a certificate per process; the router takes only mutual TLS")  # fmt: skip
    keys.add_argument("--router-name", action="append", default=[], metavar="HOST",
                      help="--tls: a further address or DNS name clients reach the router by, repeatable")  # fmt: skip
    keys.add_argument("--namespace", default=h.namespace, help=f"key prefix of the swarm (default {h.namespace})")
    keys.set_defaults(func=cmd_keys)

    schema = sub.add_parser("schema", help="the JSON Schema of every message type")
    schema.add_argument("--out", help="write one FILE.schema.json per type into this folder")
    schema.set_defaults(func=cmd_schema)


def cmd_router(args: argparse.Namespace) -> int:
    """Run the embedded Zenoh router (and, with --record, the recorder on its own session)."""
    from shoal.process import stop_event
    from simhub.wire.router import router_session, run_router

    log_setup()
    given = [f"--{name.replace('_', '-')}" for name in ("keys", "meta", "flush_s", "scene_hz") if getattr(args, name)]
    if given and not args.record:
        raise ShoalError(f"{', '.join(given)} only go with --record FILE: the router records nothing without it")
    stop = stop_event()
    if not args.record:
        run_router(args.listen, args.config, args.multicast, stop)
        return 0
    from replay.recorder import limit_malloc_arenas, run_recorder

    flush_s, scene_hz = _recording_rates(args)
    limit_malloc_arenas()  # before the session's threads start
    meta = {"recorded_by": "shoal router", **_meta(args.meta)}
    with router_session(args.listen, args.config, args.multicast) as session:
        summary = run_recorder(session, args.record, args.namespace, args.keys, meta, stop, flush_s, scene_hz,
                               ready_line="router and recorder ready")  # fmt: skip
        print(_recorded_line(summary, args.record), flush=True)
    return 0


def _recording_rates(args: argparse.Namespace) -> tuple[float, float]:
    """--flush-s and --scene-hz, checked, or their defaults."""
    from replay.recorder import FLUSH_S, SCENE_HZ, check_flush_s, check_scene_hz

    flush_s = check_flush_s(FLUSH_S if args.flush_s is None else args.flush_s)
    return flush_s, check_scene_hz(SCENE_HZ if args.scene_hz is None else args.scene_hz)


def _recorded_line(summary: dict, path: str) -> str:
    return (
        f"recorded {summary['messages']} messages ({summary['received']} received, {summary['drawn']} drawn for "
        f"Foxglove) on {summary['channels']} channels to {path}"
    )


def cmd_hub(args: argparse.Namespace) -> int:
    """Run the simulated pool over Zenoh."""
    from shoal.process import stop_event
    from simhub import ModelConfig
    from simhub.camera import CameraConfig
    from simhub.hub import HubSettings, run_hub
    from simhub.render import VideoSettings, resolution_arg
    from simhub.swarm import SwarmSettings
    from simhub.wire.session import client_session

    log_setup()
    stop = stop_event()
    camera = CameraConfig(
        heading_noise_std_rad=args.heading_noise, heading_missing_rate=args.heading_missing_rate,
        miss_rate=args.miss_rate, false_positive_rate=args.false_positive_rate,
    )  # fmt: skip
    swarm = SwarmSettings(
        seed=args.seed,
        radius_cm=args.radius,
        slots=args.slots,
        model=ModelConfig(dynamics=args.dynamics),
        camera=camera,
        keep_poses=bool(args.plot),  # without a plot the hub keeps 24 bytes a step, not every pose
    )
    settings = HubSettings(
        swarm=swarm, mode=args.mode, hz=args.hz, steps=args.steps, duration_s=args.duration, min_fish=args.min_fish,
        start_timeout_s=args.start_timeout, deadline_s=args.deadline, stale_steps=args.stale_steps,
        namespace=args.namespace, output=args.output, on_leave=args.on_leave,
        video=VideoSettings(resolution_arg(args.resolution), occlusion_rate=args.occlusion_rate,
                            video_file=args.video_file),
    )  # fmt: skip
    with client_session(args.connect, "shoal hub", args.config) as session:
        print("hub ready", flush=True)
        summary, episode = run_hub(session, settings, stop, version=__version__)
    if args.plot and episode is not None:
        from simhub.plot import plot_episode

        title = f"{episode.n_fish} fish over Zenoh, {settings.mode}, seed {swarm.seed}, {summary['steps']} steps"
        plot_episode(episode, args.plot, model=swarm.model, title=title)
        summary["plot"] = args.plot
    text = json.dumps(summary)
    if args.summary:
        Path(args.summary).write_text(text + "\n")
    print(text if args.json else f"hub summary: {text}", flush=True)
    return 0


def cmd_agent(args: argparse.Namespace) -> int:
    """One fish's controller process."""
    from agents.controller import run_agent
    from agents.registry import load_policy
    from shoal.process import stop_event
    from simhub.wire.session import client_session, use_one_link_runtime

    log_setup()
    use_one_link_runtime()
    if not 0 <= args.nice <= 19:
        raise ShoalError(f"--nice must be 0..19, got {args.nice!r}")
    os.nice(args.nice)  # before Zenoh's threads start: they inherit it
    stop = stop_event()
    policy = load_policy(args.policy)
    with client_session(args.connect, f"shoal agent {args.id}", args.config) as session:
        counts = run_agent(session, args.id, policy, args.namespace, args.watchdog, stop)
    counts["nice"] = os.nice(0)
    print(f"agent {args.id} stopped: {json.dumps(counts)}", flush=True)
    return 0


def cmd_launch(args: argparse.Namespace) -> int:
    """Router, hub and one agent process per fish; a summary at the end."""
    from shoal.launch import LaunchSettings, format_summary, launch

    tracker = args.source in ("tracker", "camera")
    camera = ["--miss-rate", str(args.miss_rate), "--false-positive-rate", str(args.false_positive_rate)]
    heading = ["--heading-noise", str(args.heading_noise)]
    settings = LaunchSettings(
        fish=args.fish, policy=args.policy, mode=args.mode, steps=args.steps, duration_s=args.duration, seed=args.seed,
        listen=args.listen, record=args.record, record_in=args.record_in, radius_cm=args.radius, slots=args.slots,
        hz=args.hz,
        deadline_s=args.deadline, watchdog_s=args.watchdog, agent_nice=args.agent_nice,
        plot=args.plot, source=args.source, secure=args.secure,
        respawn=args.respawn,
        hub_args=["--dynamics", args.dynamics] + (camera + heading if args.source == "tracker" else []),
        tracker_args=heading if tracker else [], view_port=args.view,
    )  # fmt: skip
    summary = launch(settings)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 130 if summary["interrupted"] else 0


def cmd_formation(args: argparse.Namespace) -> int:
    """Publish a new formation and wait until the hub's state shows it."""
    from simhub.hub import publish_formation
    from simhub.wire.session import client_session

    with client_session(args.connect, "shoal formation", args.config) as session:
        step = publish_formation(session, args.radius, args.slots, tuple(args.centre), args.namespace, args.wait)
    print(f"formation in force from step {step}" if step is not None else "formation published (no hub seen)")
    return 0


def cmd_tracker(args: argparse.Namespace) -> int:
    """The tracker: camera detections to each fish's observations (live over Zenoh, or from a file)."""
    from tracker.config import TrackerConfig
    from tracker.files import read_start_file, track_file
    from tracker.node import TrackerNode, run_tracker

    log_setup()
    only = None
    if args.fish:
        try:
            only = {int(v) for v in args.fish.split(",")}
        except ValueError:
            raise ShoalError(f"--fish expects comma-separated fish ids, got {args.fish!r}") from None
    node = TrackerNode(
        TrackerConfig(
            coast_limit=args.coast_limit, heading_noise_rad=args.heading_noise, observation_dither_cm=args.dither
        ),
        only=only,
    )
    if args.detections:
        if not args.start:
            raise ShoalError("tracking a detections file needs the start poses: --start FILE (docs/tracker.md)")
        out = open(args.output, "w") if args.output else sys.stdout  # noqa: SIM115
        for tracked in track_file(node, args.detections, args.start):
            out.write(tracked.encode().decode() + "\n")
        if args.output:
            out.close()
            print(f"{len(node.frame_s)} frames tracked; poses written to {args.output}", file=sys.stderr)
        return 0
    from shoal.process import stop_event
    from simhub.wire.session import client_session

    stop = stop_event()
    start = read_start_file(args.start) if args.start else None
    with client_session(args.connect, "shoal tracker", args.config) as session:
        counts = run_tracker(session, node, args.namespace, args.fish_from == "liveliness", start, stop, args.score)
    if args.summary:
        Path(args.summary).write_text(json.dumps(counts) + "\n")
    print(f"tracker stopped: {json.dumps(counts)}", flush=True)
    return 0


def _meta(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ShoalError(f"--meta expects KEY=VALUE, got {item!r}")
        out[key] = value
    return out


SESSION_CLOSE_S = 0.8
"""What `shoal record` gives the Zenoh session to close once the file is finished (within recorder.SHUTDOWN_S)."""


def cmd_record(args: argparse.Namespace) -> int:
    """Record every message of the swarm to MCAP until stopped."""
    from replay.recorder import limit_malloc_arenas, run_recorder
    from shoal.process import stop_event
    from simhub.wire.session import client_session

    flush_s, scene_hz = _recording_rates(args)
    log_setup()
    limit_malloc_arenas()  # before the session's threads start
    stop = stop_event()
    meta = _meta(args.meta)
    session = client_session(args.connect, "shoal record", args.config)
    try:
        summary = run_recorder(session, args.output, args.namespace, args.keys, meta, stop, flush_s, scene_hz)
    finally:
        closed = threading.Thread(target=session.close, daemon=True)
        closed.start()
        closed.join(timeout=SESSION_CLOSE_S)  # the file is finished: a session close that hangs cannot keep it
    print(_recorded_line(summary, args.output), flush=True)
    if closed.is_alive():
        logging.getLogger("shoal.record").warning("the Zenoh session did not close in %.1f s: exiting", SESSION_CLOSE_S)
        os._exit(0)
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    """Per-fish credentials and the router's access-control config."""
    from simhub.wire.security import endpoint_host, make_keys
    from simhub.wire.session import DEFAULT_ENDPOINT, DEFAULT_TLS_ENDPOINT

    if args.router_name and not args.tls:
        raise ShoalError(f"--router-name {args.router_name[0]!r} names the router in its certificate: it needs --tls")
    listen = args.listen or (DEFAULT_TLS_ENDPOINT if args.tls else DEFAULT_ENDPOINT)
    files = make_keys(args.output, args.fish, listen, args.namespace, tls=args.tls, router_names=args.router_name)
    if args.tls and endpoint_host(listen) in ("0.0.0.0", "::") and args.router_name:
        listen = f"tls/{args.router_name[0]}:{listen.rpartition(':')[2]}"  # what a client connects to
    what = "credentials, certificates" if args.tls else "credentials"
    print(f"wrote {what} and configs for {args.fish} fish to {args.output}; the router is reached at {listen}:")
    print(f"  shoal router --config {files['router']}")
    print(f"  shoal hub --connect {listen} --config {files['hub']} ...")
    print(f"  shoal agent --id I --connect {listen} --config {args.output}/fish-I.json5 ...")
    print(f"  shoal bridge --id I --serial PORT --connect {listen} --config {args.output}/bridge-I.json5")
    print(f"  recorder, tracker, shoal formation: --connect {listen} --config {files['operator']}")
    if args.tls:
        print(f"  keep {Path(args.output) / 'ca.key'} away from the robots: it signs new certificates")
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    """Print or write the JSON Schema of every message type."""
    from simhub.wire.messages import all_schemas, write_schemas

    if args.out:
        written = write_schemas(args.out)
        print(f"{len(written)} schemas written to {args.out}")
    else:
        print(json.dumps(all_schemas(), indent=2))
    return 0
