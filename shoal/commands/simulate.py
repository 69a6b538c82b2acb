"""`shoal sim`, `shoal demo` and `shoal eval`: episodes in the simulated pool, and the main job."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from shoal.cli import DYNAMICS_HELP, POLICY_HELP, SLOTS_HELP, default_of, dynamics_arg, slots_arg

DEMO_PLOT = "shoal-demo.png"
DEMO_RECORDING = "shoal-demo.mcap"
DEMO_FISH = 4
DEMO_STEPS = 1500
SIM_FISH = 3
"""`shoal sim` runs the paper's training team by default."""


def add_parsers(sub) -> None:
    """The sim, demo and eval subcommands."""
    from agents.evaluate import EvalSettings
    from simhub.config import DIRECTIONS, NEIGHBOURS, TaskConfig
    from simhub.formation import DEFAULT_RADIUS_CM

    sim = sub.add_parser("sim", help="run one episode in the simulated pool and report err_t / err_f")
    steps = default_of(TaskConfig, "episode_steps")
    sim.add_argument("--fish", type=int, default=SIM_FISH, help=f"number of fish, >= 2 (default {SIM_FISH})")
    sim.add_argument("--policy", default="classical", help="classical (default), default (shipped C2VDN), "
                     "explore or a policy file")  # fmt: skip
    sim.add_argument("--steps", type=int, default=steps, help=f"steps of 1/25 s (default {steps})")
    sim.add_argument("--seed", type=int, default=0, help="seed of the episode start and the noise (default 0)")
    sim.add_argument("--radius", type=float, help="target radius R_C in cm (default: R_C ~ U(60, 90) as in the paper)")
    sim.add_argument("--slots", type=slots_arg, default="equal", help=SLOTS_HELP)
    sim.add_argument("--direction", choices=DIRECTIONS, default=default_of(TaskConfig, "direction"),
                     help="travel direction (default ccw)")  # fmt: skip
    sim.add_argument("--dynamics", type=dynamics_arg, default="table", help=DYNAMICS_HELP)
    sim.add_argument("--neighbours", choices=NEIGHBOURS, default=default_of(TaskConfig, "neighbours"),
                     help="two nearest (paper) or ring order")  # fmt: skip
    sim.add_argument("--json", action="store_true", help='print {"results": [ROW, ROW]}')
    sim.add_argument("--plot", metavar="PNG", help="write trajectories and errors over time to this PNG")
    sim.set_defaults(func=cmd_sim)

    demo = sub.add_parser("demo", help="the main job: launch 4 agent processes on R_C = 80 cm for 1500 steps")
    demo.add_argument("--fish", type=int, default=DEMO_FISH, help=f"number of fish (default {DEMO_FISH})")
    demo.add_argument("--policy", default="default", help=POLICY_HELP)
    demo.add_argument("--steps", type=int, default=DEMO_STEPS, help=f"lockstep steps of 1/25 s (default {DEMO_STEPS})")
    demo.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    demo.add_argument(
        "--radius", type=float, default=DEFAULT_RADIUS_CM, help=f"R_C in cm (default {DEFAULT_RADIUS_CM:g})"
    )
    demo.add_argument("--plot", default=DEMO_PLOT, help=f"PNG of the run (default {DEMO_PLOT})")
    demo.add_argument("--record", default=DEMO_RECORDING, help=f"MCAP recording (default {DEMO_RECORDING})")
    demo.set_defaults(func=cmd_demo)

    ev = sub.add_parser("eval", help="the paper's scalability experiment: K episodes on 4 and 10 fish")
    e = EvalSettings()
    ev.add_argument("--policy", default="default", help=POLICY_HELP)
    ev.add_argument("--fish", type=int, action="append", help="fish count, repeatable (default 4 and 10)")
    ev.add_argument("--radius", type=float, default=e.radius_cm, help=f"R_C in cm (default {e.radius_cm:g})")
    ev.add_argument("--episodes", type=int, default=e.episodes, help=f"episodes per fish count (default {e.episodes})")
    ev.add_argument("--steps", type=int, default=e.steps, help=f"steps per episode (default {e.steps} = 60 s)")
    ev.add_argument("--seed", type=int, default=e.seed, help=f"seed of the first episode (default {e.seed})")
    ev.add_argument("--slots", type=slots_arg, default=e.slots, help=SLOTS_HELP)
    ev.add_argument("--dynamics", type=dynamics_arg, default="table", help=DYNAMICS_HELP)
    ev.add_argument("--neighbours", choices=NEIGHBOURS, default=default_of(TaskConfig, "neighbours"),
                    help="neighbour rule")  # fmt: skip
    ev.add_argument("--protocol", action="store_true",
                    help="the six cases of docs/learning.md (4, 10 fish R_C 80; 3 triangles R_C 70; 30 fish R_C 90), "
                         "steady window")  # fmt: skip
    ev.add_argument("--json", action="store_true", help='print {"results": [ROW, ...]}')
    ev.set_defaults(func=cmd_eval)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run one episode in the simulated pool and report its error ROWs."""
    from agents import load_policy
    from simhub import ModelConfig, TaskConfig, run_episode
    from simhub.metrics import format_rows

    model = ModelConfig(dynamics=args.dynamics)
    task = TaskConfig(direction=args.direction, neighbours=args.neighbours)
    policy = load_policy(args.policy, perceptual_radius_cm=task.perceptual_radius_cm)
    result = run_episode(
        policy, args.fish, args.steps, seed=args.seed, radius_cm=args.radius, slots=args.slots, model=model,
        task=task, progress=not args.json,
    )  # fmt: skip
    if args.plot:
        from simhub.plot import plot_episode

        title = f"{args.fish} fish, {args.policy}, seed {args.seed}, {args.steps} steps"
        plot_episode(result, args.plot, model=model, title=title)
    if args.json:
        print(json.dumps({"results": result.rows()}))
        return 0
    print(format_rows(result.rows(), result.formation.radius_cm))
    if args.plot:
        print(f"plot written to {args.plot}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: `shoal launch` with 4 fish, the shipped policy, a plot and a recording."""
    from shoal.launch import LaunchSettings, format_summary, launch

    print(
        f"shoal demo: router, hub and {args.fish} agent processes (policy {args.policy!r}) over Zenoh on loopback, "
        f"{args.steps} lockstep steps; same as\n"
        f"  shoal launch --fish {args.fish} --policy {args.policy} --steps {args.steps} --seed {args.seed} "
        f"--radius {args.radius} --plot {args.plot} --record {args.record}",
        flush=True,
    )
    if Path(args.record).exists():
        Path(args.record).unlink()  # the demo's own output from a previous run
    settings = LaunchSettings(
        fish=args.fish, policy=args.policy, steps=args.steps, seed=args.seed, radius_cm=args.radius, plot=args.plot,
        record=args.record,
    )  # fmt: skip
    print(format_summary(launch(settings)))
    print(f"plot written to {Path(args.plot).resolve()}")
    print(
        f"recording written to {Path(args.record).resolve()}: `shoal replay info {args.record}`, "
        f"`shoal replay verify {args.record}`, or open it in Foxglove (README: Looking at a run in Foxglove)"
    )
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    """The paper's scalability experiment for one policy."""
    from agents import load_policy
    from agents.evaluate import EvalSettings, evaluate, evaluate_protocol, format_rows
    from agents.registry import POLICY_NAMES
    from simhub import ModelConfig, TaskConfig

    task = TaskConfig(neighbours=args.neighbours)
    policy = load_policy(args.policy, perceptual_radius_cm=task.perceptual_radius_cm)
    name = args.policy if args.policy in POLICY_NAMES else policy.name
    if args.protocol:
        rows = evaluate_protocol(policy, name, args.episodes, args.seed, args.steps,
                                 model=ModelConfig(dynamics=args.dynamics), progress=not args.json)  # fmt: skip
        print(json.dumps({"results": rows}) if args.json else format_rows(rows))
        return 0
    settings = EvalSettings(
        fish_counts=tuple(args.fish or default_of(EvalSettings, "fish_counts")), radius_cm=args.radius,
        episodes=args.episodes, steps=args.steps, seed=args.seed, slots=args.slots,
    )  # fmt: skip
    rows = evaluate(
        policy, name, list(settings.fish_counts), settings.radius_cm, settings.episodes, settings.seed, settings.steps,
        model=ModelConfig(dynamics=args.dynamics), task=task, progress=not args.json, slots=settings.slots,
    )  # fmt: skip
    print(json.dumps({"results": rows}) if args.json else format_rows(rows))
    return 0
