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
DEMO_RECORDING = "shoal-demo.mcap"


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


def _dynamics(text: str) -> str:
    """A --dynamics value: table, cpg, reference or learned:MODEL (an existing F_s model file)."""
    from simhub.dynamics import parse_dynamics

    try:
        kind, path = parse_dynamics(text)
    except ShoalError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text if path is None else f"learned:{path.resolve()}"  # child processes and recordings get a full path


POLICY_HELP = "default (shipped C2VDN), classical, explore (for recording motion data) or a policy file"
DYNAMICS_HELP = (
    "fish model: table (Table I, default), cpg (CPG transients), reference (the reference robot) "
    "or learned:MODEL (a fitted F_s)"
)


def _add_sim_arguments(p: argparse.ArgumentParser, fish: int, steps: int, radius: float | None) -> None:
    from simhub.config import DIRECTIONS, NEIGHBOURS

    p.add_argument("--fish", type=int, default=fish, help=f"number of fish, >= 2 (default {fish})")
    p.add_argument(
        "--policy", default="classical", help="classical (default), default (shipped C2VDN), explore or a policy file"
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
    p.add_argument("--dynamics", type=_dynamics, default="table", help=DYNAMICS_HELP)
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


def _log_setup(verbose: bool = False) -> None:
    import logging

    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stdout,
    )


def _stop_event():
    """An Event set by SIGINT/SIGTERM, and the parent-death request of a launched child."""
    import threading

    from shoal.launch import die_with_parent
    from simhub.hub import install_stop_signals

    stop = threading.Event()
    install_stop_signals(stop)
    die_with_parent()
    return stop


def cmd_router(args: argparse.Namespace) -> int:
    """Run the embedded Zenoh router."""
    from simhub.router import run_router

    _log_setup()
    run_router(args.listen, args.config, args.multicast, _stop_event())
    return 0


def cmd_hub(args: argparse.Namespace) -> int:
    """Run the simulated pool over Zenoh."""
    from simhub import ModelConfig
    from simhub.camera import CameraConfig
    from simhub.hub import HubSettings, run_hub
    from simhub.transport import client_session

    _log_setup()
    stop = _stop_event()
    settings = HubSettings(
        mode=args.mode,
        hz=args.hz,
        seed=args.seed,
        steps=args.steps,
        duration_s=args.duration,
        min_fish=args.min_fish,
        start_timeout_s=args.start_timeout,
        deadline_s=args.deadline,
        stale_steps=args.stale_steps,
        radius_cm=args.radius,
        slots=args.slots,
        model=ModelConfig(dynamics=args.dynamics),
        namespace=args.namespace,
        output=args.output,
        on_leave=args.on_leave,
        camera=CameraConfig(
            heading_noise_std_rad=args.heading_noise,
            heading_missing_rate=args.heading_missing_rate,
            miss_rate=args.miss_rate,
            false_positive_rate=args.false_positive_rate,
        ),
    )
    with client_session(args.connect, "shoal hub", args.config) as session:
        print("hub ready", flush=True)
        summary, episode = run_hub(session, settings, stop, version=__version__)
    if args.plot and episode is not None:
        from simhub.plot import plot_episode

        title = f"{episode.n_fish} fish over Zenoh, {settings.mode}, seed {settings.seed}, {summary['steps']} steps"
        plot_episode(episode, args.plot, model=settings.model, title=title)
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
    from simhub.transport import client_session

    _log_setup()
    stop = _stop_event()
    policy = load_policy(args.policy)
    with client_session(args.connect, f"shoal agent {args.id}", args.config) as session:
        counts = run_agent(session, args.id, policy, args.namespace, args.watchdog, stop)
    print(f"agent {args.id} stopped: {json.dumps(counts)}", flush=True)
    return 0


def cmd_tracker(args: argparse.Namespace) -> int:
    """The tracker: camera detections to each fish's observations (live over Zenoh, or from a file)."""
    from tracker.node import TrackerNode, read_detections, read_start_file, run_tracker
    from tracker.tracker import TrackerConfig

    _log_setup()
    only = None
    if args.fish:
        try:
            only = {int(v) for v in args.fish.split(",")}
        except ValueError:
            raise ShoalError(f"--fish expects comma-separated fish ids, got {args.fish!r}") from None
    node = TrackerNode(TrackerConfig(coast_limit=args.coast_limit, heading_noise_rad=args.heading_noise), only=only)
    if args.detections:
        if not args.start:
            raise ShoalError("tracking a detections file needs the start poses: --start FILE (docs/tracker.md)")
        node.start(read_start_file(args.start))
        out = open(args.output, "w") if args.output else sys.stdout  # noqa: SIM115
        for frame in read_detections(args.detections):
            tracked, _ = node.on_frame(frame)
            out.write(tracked.encode().decode() + "\n")
        if args.output:
            out.close()
            print(f"{len(node.frame_s)} frames tracked; poses written to {args.output}", file=sys.stderr)
        return 0
    stop = _stop_event()
    from simhub.transport import client_session

    with client_session(args.connect, "shoal tracker", args.config) as session:
        counts = run_tracker(session, node, args.namespace, args.fish_from == "liveliness", args.start, stop)
    print(f"tracker stopped: {json.dumps(counts)}", flush=True)
    return 0


def cmd_launch(args: argparse.Namespace) -> int:
    """Router, hub and one agent process per fish; a summary at the end."""
    from shoal.launch import LaunchSettings, launch

    settings = LaunchSettings(
        fish=args.fish,
        policy=args.policy,
        mode=args.mode,
        steps=args.steps,
        duration_s=args.duration,
        seed=args.seed,
        listen=args.listen,
        record=args.record,
        radius_cm=args.radius,
        slots=args.slots,
        hz=args.hz,
        deadline_s=args.deadline,
        watchdog_s=args.watchdog,
        plot=args.plot,
        source=args.source,
        secure=args.secure,
        respawn=args.respawn,
        hub_args=["--dynamics", args.dynamics] + ([
            "--miss-rate", str(args.miss_rate), "--false-positive-rate", str(args.false_positive_rate),
            "--heading-noise", str(args.heading_noise),
        ] if args.source == "tracker" else []),
        tracker_args=["--heading-noise", str(args.heading_noise)] if args.source == "tracker" else [],
    )  # fmt: skip
    summary = launch(settings)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_launch_summary(summary)
    return 130 if summary["interrupted"] else 0


def _print_launch_summary(summary: dict) -> None:
    print(f"{summary['steps']} steps, {summary['mode']}, seed {summary['seed']}, fish {summary['fish']}")
    if summary["results"]:
        _print_rows(summary["results"], summary["radius_cm"])
    step = summary["step_ms"]
    if step["median"] is not None:
        print(
            f"step time: median {step['median']:.2f} ms, p99 {step['p99']:.2f} ms; late steps {summary['late_steps']}"
        )
    if summary["rejected"]:
        print(f"messages refused by the hub: {summary['rejected']}")
    print(f"{'agent':>5} {'pid':>8} {'peak RSS MB':>12}")
    for a in summary["agents"]:
        rss = "?" if a["rss_mb"] is None else f"{a['rss_mb']:.1f}"
        print(f"{a['id']:>5} {a['pid']:>8} {rss:>12}")


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: `shoal launch` with 4 fish, the shipped policy and a plot."""
    print(
        f"shoal demo: router, hub and {args.fish} agent processes (policy {args.policy!r}) over Zenoh on loopback, "
        f"{args.steps} lockstep steps; same as\n"
        f"  shoal launch --fish {args.fish} --policy {args.policy} --steps {args.steps} --seed {args.seed} "
        f"--radius {args.radius} --plot {args.plot} --record {args.record}",
        flush=True,
    )
    if Path(args.record).exists():
        Path(args.record).unlink()  # the demo's own output from a previous run
    launch_args = build_parser().parse_args(
        ["launch", "--fish", str(args.fish), "--policy", args.policy, "--steps", str(args.steps), "--seed",
         str(args.seed), "--radius", str(args.radius), "--plot", args.plot, "--record", args.record]
    )  # fmt: skip
    cmd_launch(launch_args)
    print(f"plot written to {Path(args.plot).resolve()}")
    print(
        f"recording written to {Path(args.record).resolve()}: `shoal replay info {args.record}`, "
        f"`shoal replay verify {args.record}`, or open it in Foxglove (README: Looking at a run in Foxglove)"
    )
    return 0


def cmd_formation(args: argparse.Namespace) -> int:
    """Publish a new formation and wait until the hub's state shows it."""
    from simhub.hub import publish_formation
    from simhub.transport import client_session

    with client_session(args.connect, "shoal formation", args.config) as session:
        step = publish_formation(session, args.radius, args.slots, tuple(args.centre), args.namespace, args.wait)
    print(f"formation in force from step {step}" if step is not None else "formation published (no hub seen)")
    return 0


def _meta(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ShoalError(f"--meta expects KEY=VALUE, got {item!r}")
        out[key] = value
    return out


def cmd_record(args: argparse.Namespace) -> int:
    """Record every message of the swarm to MCAP until stopped."""
    from replay.recorder import run_recorder
    from simhub.transport import client_session

    _log_setup()
    stop = _stop_event()
    meta = _meta(args.meta)
    with client_session(args.connect, "shoal record", args.config) as session:
        summary = run_recorder(session, args.output, args.namespace, args.keys, meta, stop)
    print(f"recorded {summary['messages']} messages on {summary['channels']} channels to {args.output}", flush=True)
    return 0


def cmd_dynamics(args: argparse.Namespace) -> int:
    """F_s: fit it from recordings, or report a fitted model."""
    if args.dynamics_command is None:
        raise ShoalError("dynamics needs a subcommand: fit RECORDINGS -o MODEL, or report MODEL")
    if args.dynamics_command == "fit":
        _torch_module("torch", "dynamics fit")
        from replay.dynamics import FitSettings, fit, format_report

        settings = FitSettings(
            inputs=args.inputs, poses=args.poses, pool_cm=tuple(args.pool), wall_margin_cm=args.wall_margin,
            min_samples=args.min_samples, min_held_out=args.min_held_out, epochs=args.epochs, seed=args.seed,
        )  # fmt: skip
        report = fit(args.recordings, args.output, settings, progress=not args.json)
        print(json.dumps(report) if args.json else format_report(report))
        if not args.json:
            print(f"model {args.output}; use it with --dynamics learned:{args.output}")
        return 0
    from replay.dynamics import format_report, plot_report
    from simhub.dynamics import load_fs_model

    model = load_fs_model(args.model)
    if not {"per_action", "model_error_bound_cm", "e_m_cm"} <= set(model.meta.get("report", {})):
        raise ShoalError(f"{args.model} carries no fit report of `shoal dynamics fit`: fit it again to report it")
    if args.json:
        print(json.dumps(model.meta["report"]))
    else:
        print(format_report(model.meta["report"]))
    plot = args.plot or str(Path(args.model).with_suffix(".png"))
    plot_report(model, plot)
    if not args.json:
        print(f"plot {plot}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """The replay subcommands: info, play, verify, plot, recover."""
    if args.replay_command == "info":
        from replay.info import format_info, info

        summary = info(args.file)
        print(json.dumps(summary) if args.json else format_info(summary))
        return 0
    if args.replay_command == "verify":
        from replay.verify import verify

        verdict = verify(args.file, args.policy)
        if args.json:
            print(json.dumps(verdict.to_dict()))
        else:
            checked = ", ".join(f"{n} {k}" for k, n in verdict.checked.items())
            print(f"{'OK' if verdict.ok else 'DIVERGED'}: checked {checked} in {verdict.wall_s:.2f} s")
            for note in verdict.notes:
                print(f"note: {note}")
            if not verdict.ok:
                print(f"first divergence: {json.dumps(verdict.first_divergence)}")
        return 0 if verdict.ok else 1
    if args.replay_command == "plot":
        from replay.plot import plot_recording

        out = plot_recording(args.file, args.output, args.gif)
        print(f"plot written to {out['png']}" + (f", animation to {out['gif']}" if out["gif"] else ""))
        return 0
    if args.replay_command == "recover":
        from replay.recover import recover

        kept = recover(args.file, args.output)
        state = "it was complete" if kept["complete"] else f"stopped at the damage ({kept['stopped_at']})"
        print(
            f"kept {kept['messages']} messages on {kept['channels']} channels, {kept['span_s']:.2f} s of recording, "
            f"in {kept['file']}; {state}"
        )
        return 0
    if args.replay_command == "play":
        from replay.play import play
        from simhub.transport import client_session

        stop = _stop_event()
        with client_session(args.connect, "shoal replay play", args.config) as session:
            out = play(session, args.file, args.rate, args.fast, args.loop, args.keys, args.start, args.end, stop)
        print(f"published {out['published']} messages in {out['wall_s']:.2f} s ({out['loops']} pass(es))")
        return 0
    raise ShoalError("replay needs a subcommand: info, play, verify, plot or recover")


def cmd_keys(args: argparse.Namespace) -> int:
    """Per-fish credentials and the router's access-control config."""
    from simhub.security import make_keys

    files = make_keys(args.output, args.fish, args.listen, args.namespace)
    print(f"wrote credentials and configs for {args.fish} fish to {args.output}:")
    print(f"  shoal router --config {files['router']}")
    print(f"  shoal hub --config {files['hub']} ...;  shoal agent --id I --config {args.output}/fish-I.json5 ...")
    print(f"  recorder, tracker, shoal formation: --config {files['operator']}")
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    """Print or write the JSON Schema of every message type."""
    from simhub.protocol import all_schemas

    schemas = all_schemas()
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, schema in schemas.items():
            (out / f"{name}.schema.json").write_text(json.dumps(schema, indent=2) + "\n")
        print(f"{len(schemas)} schemas written to {out}")
    else:
        print(json.dumps(schemas, indent=2))
    return 0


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
        init_from=args.init,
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
    from agents.registry import POLICY_NAMES
    from simhub import ModelConfig, TaskConfig

    task = TaskConfig(neighbours=args.neighbours)
    policy = load_policy(args.policy, perceptual_radius_cm=task.perceptual_radius_cm)
    name = args.policy if args.policy in POLICY_NAMES else getattr(policy, "name", args.policy)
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


def _add_runtime_parsers(sub) -> None:
    from simhub.protocol import DEFAULT_NAMESPACE
    from simhub.transport import DEFAULT_ENDPOINT

    def connect_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
        p.add_argument("--config", help="Zenoh json5 config for this session, e.g. a credential from `shoal keys`")
        p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix of the swarm (default shoal)")

    router = sub.add_parser("router", help="the embedded Zenoh router every process connects to")
    router.add_argument("--listen", action="append", help=f"endpoint, repeatable (default {DEFAULT_ENDPOINT})")
    router.add_argument("--config", help="a Zenoh json5 config file")
    router.add_argument("--multicast", action="store_true", help="turn multicast scouting on (off by default)")
    router.set_defaults(func=cmd_router)

    hub = sub.add_parser("hub", help="the simulated pool over Zenoh, lockstep or realtime")
    hub.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep", help="default lockstep")
    hub.add_argument("--hz", type=float, default=25.0, help="realtime step rate (default 25)")
    hub.add_argument("--seed", type=int, default=0, help="seed of start poses and noise (default 0)")
    hub.add_argument("--steps", type=int, help="stop after this many steps")
    hub.add_argument("--duration", type=float, help="stop after this many seconds of running")
    hub.add_argument("--min-fish", type=int, default=2, help="fish to wait for before the first step (default 2)")
    hub.add_argument("--start-timeout", type=float, help="give up if they are not there after this many seconds")
    hub.add_argument("--deadline", type=float, default=1.0, help="lockstep: seconds to wait for a step's actions")
    hub.add_argument("--stale-steps", type=int, default=5, help="realtime: oldest usable action, in steps")
    hub.add_argument("--radius", type=float, default=80.0, help="R_C in cm (default 80)")
    hub.add_argument("--slots", type=_slots, default="equal", help="starting formation, as for `shoal sim`")
    hub.add_argument("--dynamics", type=_dynamics, default="table", help=DYNAMICS_HELP)
    hub.add_argument("--output", choices=("observations", "detections"), default="observations",
                     help="publish each fish's observation (default), or camera frames for a tracker")  # fmt: skip
    hub.add_argument("--on-leave", choices=("remove", "stop"), default="remove",
                     help="a fish whose controller goes: remove it (default) or stop it until it returns")  # fmt: skip
    hub.add_argument("--miss-rate", type=float, default=0.05, help="camera: probability a fish is not detected")
    hub.add_argument("--false-positive-rate", type=float, default=0.01, help="camera: clutter per fish per frame")
    hub.add_argument("--heading-noise", type=float, default=0.1, help="camera: heading error std, rad")
    hub.add_argument("--heading-missing-rate", type=float, default=0.0, help="camera: detections without heading")
    hub.add_argument("--summary", help="write the run summary (JSON) to this file")
    hub.add_argument("--plot", help="PNG of the run since the last membership or formation change")
    hub.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    connect_options(hub)
    hub.set_defaults(func=cmd_hub)

    agent = sub.add_parser("agent", help="one fish's controller process (numpy + zenoh, no torch)")
    agent.add_argument("--id", type=int, required=True, help="fish id, unique in the swarm")
    agent.add_argument("--policy", default="default", help=POLICY_HELP)
    agent.add_argument("--watchdog", type=float, default=1.0, help="seconds without observation before safe stop")
    connect_options(agent)
    agent.set_defaults(func=cmd_agent)

    launch = sub.add_parser("launch", help="router, hub and N agent processes; a summary at the end")
    launch.add_argument("--fish", type=int, default=3, help="agent processes (default 3)")
    launch.add_argument("--policy", default="default", help=POLICY_HELP)
    launch.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep", help="default lockstep")
    launch.add_argument("--steps", type=int, help="steps to run")
    launch.add_argument("--duration", type=float, help="seconds to run")
    launch.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    launch.add_argument("--listen", help="router endpoint (default: a free loopback port)")
    launch.add_argument("--record", help="record every message to this MCAP file")
    launch.add_argument("--radius", type=float, default=80.0, help="R_C in cm (default 80)")
    launch.add_argument("--slots", default="equal", help="starting formation preset (default equal)")
    launch.add_argument("--hz", type=float, default=25.0, help="realtime step rate (default 25)")
    launch.add_argument("--deadline", type=float, default=1.0, help="lockstep action deadline in s (default 1)")
    launch.add_argument("--watchdog", type=float, default=1.0, help="agent watchdog in s (default 1)")
    launch.add_argument("--plot", help="PNG of the run")
    launch.add_argument("--dynamics", type=_dynamics, default="table", help=DYNAMICS_HELP)
    launch.add_argument("--source", choices=("hub", "tracker"), default="hub",
                        help="observations from the hub (default) or from a tracker fed by the camera")  # fmt: skip
    launch.add_argument("--miss-rate", type=float, default=0.05, help="with --source tracker: missed detections")
    launch.add_argument("--false-positive-rate", type=float, default=0.01, help="with --source tracker: clutter")
    launch.add_argument("--heading-noise", type=float, default=0.1, help="with --source tracker: heading error, rad")
    launch.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    launch.add_argument("--secure", action="store_true", help="per-fish credentials and access control (shoal keys)")
    launch.add_argument("--respawn", action="store_true",
                        help="restart agents that die (back-off 0.5 s, doubling to 8 s)")  # fmt: skip
    launch.set_defaults(func=cmd_launch)

    formation = sub.add_parser("formation", help="change the formation of a running swarm")
    formation.add_argument("--radius", type=float, required=True, help="R_C in cm")
    formation.add_argument("--slots", type=_slots, default="equal", help="preset or slot angles in degrees")
    formation.add_argument("--centre", type=float, nargs=2, default=(150.0, 100.0), metavar=("X", "Y"), help="cm")
    formation.add_argument("--wait", type=float, default=3.0, help="seconds to wait for the hub to apply it")
    connect_options(formation)
    formation.set_defaults(func=cmd_formation)

    trk = sub.add_parser("tracker", help="Kalman-filtered tracker: camera detections to each fish's observations")
    trk.add_argument("--fish", help="only these fish ids, comma-separated (default: every fish with a start pose)")
    trk.add_argument("--fish-from", choices=("liveliness",), help="only fish whose controller is alive")
    trk.add_argument("--start", help="start poses, JSON {fish, xy_cm, heading_rad} (default: from the hub)")
    trk.add_argument("--coast-limit", type=int, default=25, help="frames without detection before lost (default 25)")
    trk.add_argument("--heading-noise", type=float, default=0.1, help="std of a detected heading, rad (default 0.1)")
    trk.add_argument("--detections", help="track a file of frames (JSON lines or CSV) instead of the camera")
    trk.add_argument("-o", "--output", help="with --detections: write the poses here (JSON lines)")
    connect_options(trk)
    trk.set_defaults(func=cmd_tracker)

    record = sub.add_parser("record", help="record every message of the swarm to an MCAP file")
    record.add_argument("-o", "--output", required=True, help="MCAP file to write")
    record.add_argument("--keys", nargs="+", help="key expressions to record (default: NAMESPACE/**)")
    record.add_argument("--meta", action="append", metavar="KEY=VALUE", help="run metadata, e.g. policy=default")
    connect_options(record)
    record.set_defaults(func=cmd_record)

    rp = sub.add_parser("replay", help="inspect, play back, verify, plot or recover a recording")
    rsub = rp.add_subparsers(dest="replay_command", metavar="SUBCOMMAND", parser_class=_Parser)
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
    r_plot = rsub.add_parser("plot", help="trajectories, circle, slots and errors over time")
    r_plot.add_argument("file")
    r_plot.add_argument("-o", "--output", required=True, help="PNG to write")
    r_plot.add_argument("--gif", help="also write an animation to this GIF")
    r_recover = rsub.add_parser("recover", help="keep every complete chunk of a damaged recording")
    r_recover.add_argument("file")
    r_recover.add_argument("-o", "--output", required=True, help="MCAP file to write")
    rp.set_defaults(func=cmd_replay)

    dyn = sub.add_parser("dynamics", help="F_s: fit the fish's motion model from recordings; report it")
    dsub = dyn.add_subparsers(dest="dynamics_command", metavar="SUBCOMMAND", parser_class=_Parser)
    d_fit = dsub.add_parser("fit", help="fit F_s (2 x 128, torch) from MCAP recordings; write a numpy model file")
    d_fit.add_argument("recordings", nargs="+", help="MCAP recordings with the fish's actions and poses")
    d_fit.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    d_fit.add_argument(
        "--inputs",
        choices=("cpg-state", "command"),
        default="cpg-state",
        help="F_s input: the CPG's R, X reached in the step (default) or the commanded ones",
    )
    d_fit.add_argument(
        "--poses",
        choices=("auto", "states", "tracker"),
        default="auto",
        help="true poses (swarm states) or the tracker's; auto: states if recorded",
    )
    d_fit.add_argument("--pool", type=float, nargs=2, default=(300.0, 200.0), metavar=("W", "H"), help="pool, cm")
    d_fit.add_argument("--wall-margin", type=float, default=5.0, help="drop steps this close to a wall, cm")
    d_fit.add_argument("--min-samples", type=int, default=50, help="fewest training samples per action (50)")
    d_fit.add_argument("--min-held-out", type=int, default=10, help="fewest held-out samples per action (10)")
    d_fit.add_argument("--epochs", type=int, default=300, help="passes over the samples (default 300)")
    d_fit.add_argument("--seed", type=int, default=0, help="seed of the fit (default 0)")
    d_fit.add_argument("--json", action="store_true", help="print the report as one JSON object")
    d_report = dsub.add_parser("report", help="print and plot predicted against measured motion for the 15 actions")
    d_report.add_argument("model", help="an F_s model file")
    d_report.add_argument("--plot", help="PNG to write (default: the model's path with .png)")
    d_report.add_argument("--json", action="store_true", help="print the report as one JSON object")
    dyn.set_defaults(func=cmd_dynamics)

    keys = sub.add_parser("keys", help="per-fish credentials and the router's access control (for --secure)")
    keys.add_argument("--fish", type=int, required=True, help="fish ids 0..N-1 get a credential each")
    keys.add_argument("-o", "--output", required=True, help="folder to write them to")
    keys.add_argument("--listen", default=DEFAULT_ENDPOINT, help=f"the router's endpoint (default {DEFAULT_ENDPOINT})")
    keys.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix of the swarm (default shoal)")
    keys.set_defaults(func=cmd_keys)

    schema = sub.add_parser("schema", help="the JSON Schema of every message type")
    schema.add_argument("--out", help="write one FILE.schema.json per type into this folder")
    schema.set_defaults(func=cmd_schema)


def build_parser() -> argparse.ArgumentParser:
    """The `shoal` parser with one subparser per subcommand."""
    parser = _Parser(prog="shoal", description="Circle formation of fish-like robots: simulate, control, record.")
    parser.add_argument("--version", action="version", version=f"shoal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sim = sub.add_parser("sim", help="run one episode in the simulated pool and report err_t / err_f")
    _add_sim_arguments(sim, fish=3, steps=300, radius=None)
    sim.set_defaults(func=cmd_sim)
    demo = sub.add_parser("demo", help="the main job: launch 4 agent processes on R_C = 80 cm for 1500 steps")
    demo.add_argument("--fish", type=int, default=4, help="number of fish (default 4)")
    demo.add_argument("--policy", default="default", help=POLICY_HELP)
    demo.add_argument("--steps", type=int, default=1500, help="lockstep steps of 1/25 s (default 1500)")
    demo.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    demo.add_argument("--radius", type=float, default=80.0, help="R_C in cm (default 80)")
    demo.add_argument("--plot", default=DEMO_PLOT, help=f"PNG of the run (default {DEMO_PLOT})")
    demo.add_argument("--record", default=DEMO_RECORDING, help=f"MCAP recording (default {DEMO_RECORDING})")
    demo.set_defaults(func=cmd_demo)
    _add_runtime_parsers(sub)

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
    train.add_argument("--dynamics", type=_dynamics, default="table", help=DYNAMICS_HELP)
    train.add_argument("--init", help="start from another run's checkpoint.pt (fine-tuning), same algo and fish")
    train.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a hyperparameter, e.g. gamma=0.99")
    train.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="the paper's scalability experiment: K episodes on 4 and 10 fish")
    ev.add_argument("--policy", default="default", help=POLICY_HELP)
    ev.add_argument("--fish", type=int, action="append", help="fish count, repeatable (default 4 and 10)")
    ev.add_argument("--radius", type=float, default=80.0, help="R_C in cm (default 80)")
    ev.add_argument("--episodes", type=int, default=10, help="episodes per fish count (default 10)")
    ev.add_argument("--steps", type=int, default=1500, help="steps per episode (default 1500 = 60 s)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    ev.add_argument("--dynamics", type=_dynamics, default="table", help=DYNAMICS_HELP)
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
