"""`shoal replay whatif` and `compare`: a recorded lockstep run again with some fish on another controller, and
how often another controller would have picked the recorded actions.

whatif re-runs the hub's own simulator (`simhub.swarm.SwarmSim`) from the recording's seed, dynamics,
membership and formation changes, step by step: every fish answers the re-run's observations through
a `FishController`, with the named fish on their new policy and every other fish on the recorded one;
a safe stop the hub applied in the recording (a late fish) is applied again at the same step. With no
fish swapped the re-run is the recording, bit for bit (`replay verify` checks the same chain).
"""

from __future__ import annotations

import numpy as np

from replay.errors import fish_rows, format_fish_table, last_segment, recorded_states
from replay.recording import Recording, read_recording
from simhub.actions import STOP, TURNS
from simhub.errors import ShoalError
from simhub.geometry import signed_distance_to_circle

REGIONS = ("on_circle", "off_circle", "beyond_r_e")
"""Where the fish truly was: |d_i| <= 15 cm, 15 cm < |d_i| <= R_E, |d_i| > R_E."""


def _lockstep_states(rec: Recording, what: str) -> list[dict]:
    states = recorded_states(rec)
    mode = states[0].get("mode")
    if mode != "lockstep":
        raise ShoalError(
            f"{rec.path} is a {mode} run: its actions depended on timing, so {what} cannot re-run it "
            "(record a lockstep run: shoal launch without --realtime)"
        )
    return states


def rerun(rec: Recording, policies: dict[int, str], base: str | None = None) -> list[dict]:
    """The recorded lockstep run again, fish f on `policies[f]` and the others on `base` (default the recorded
    policy); its swarm states as dicts of the recorded shape."""
    from agents.controller import FishController
    from agents.registry import load_policy
    from simhub.config import ModelConfig
    from simhub.swarm import SwarmSettings, SwarmSim
    from simhub.wire.messages import FormationMessage

    states = _lockstep_states(rec, "whatif")
    info = rec.run_info()
    base = base or info.get("policy")
    present = {f for s in states for f in s["fish"]}
    unknown = sorted(set(policies) - present)
    if unknown:
        raise ShoalError(f"fish {unknown} are not in {rec.path}: its fish are {sorted(present)}")
    if base is None and present - set(policies):
        raise ShoalError(
            f"{rec.path} names no policy for the fish not swapped ({sorted(present - set(policies))}): "
            "give it with --base NAME"
        )
    first = states[0]["formation"]
    model = ModelConfig(dynamics=info.get("dynamics") or "table")
    sim = SwarmSim(
        SwarmSettings(
            seed=int(states[0]["seed"]), radius_cm=first["radius_cm"], centre_cm=tuple(first["centre_cm"]), model=model
        )
    )
    controllers: dict[int, FishController] = {}
    out: list[dict] = []
    for state in states:
        f = state["formation"]
        sim.seek(
            state["step"],
            state["fish"],
            FormationMessage(0.0, list(f["centre_cm"]), f["radius_cm"], list(f["slots_rad"]), f["name"]),
        )
        if state["action"] is None:
            out.append(sim.state(0.0, None, []).to_dict())
            break
        observations = {o.fish: o for o in sim.observations(0.0)}
        actions = {}
        for fish, recorded in zip(state["fish"], state["action"], strict=True):
            if recorded == STOP:
                continue  # the hub applied the safe stop here (late fish): the re-run keeps the fault
            if fish not in controllers:
                controllers[fish] = FishController(fish, load_policy(policies.get(fish, base)))
            actions[fish] = controllers[fish].on_observation(observations[fish]).action
        applied = [actions.get(fish, STOP) for fish in sim.members]
        out.append(sim.state(0.0, applied, list(state.get("late", []))).to_dict())
        sim.advance(actions)
    return out


def whatif(
    path, policies: dict[int, str], base: str | None = None, window: str = "steady", recording: Recording | None = None
) -> dict:
    """The per-fish rows of the recorded run and of the re-run with `policies`, side by side."""
    rec = recording or read_recording(path)
    seed = int(rec.run_info().get("seed") or 0)
    recorded = last_segment(recorded_states(rec), rec.path)
    replayed_states = rerun(rec, policies, base)
    replayed = last_segment(replayed_states, rec.path)
    rec_swarm, rec_rows = fish_rows(recorded, window, seed)
    new_swarm, new_rows = fish_rows(replayed, window, seed)
    return {
        "file": str(rec.path),
        "window": window,
        "recorded_policy": rec.run_info().get("policy"),
        "policies": {str(f): p for f, p in sorted(policies.items())},
        "recorded": {"swarm": rec_swarm, "fish": rec_rows},
        "whatif": {"swarm": new_swarm, "fish": new_rows},
        "states": {"recorded": recorded, "whatif": replayed},
    }


_SIDE_COLUMNS = (
    ("err_t_rms", "err_t_rms", 10, ".2f"),
    ("err_f_rms", "err_f_rms", 10, ".2f"),
    ("worst_d_cm", "worst d_i", 10, ".1f"),
    ("beyond_r_e_steps", ">R_E", 6, "d"),
    ("near_collisions", "near", 6, "d"),
)


def format_whatif(summary: dict) -> str:
    """Both runs' rows side by side, the swapped fish marked with their policy."""
    swapped = summary["policies"]
    rec, new = summary["recorded"], summary["whatif"]
    lines = [
        f"{summary['file']}: {summary['window']} window, recorded policy {summary['recorded_policy']}; "
        f"whatif: " + ", ".join(f"fish {f} on {p}" for f, p in swapped.items()),
        f"{'':<24}{'recorded':<42}whatif",
    ]
    left = format_fish_table(rec["fish"], _SIDE_COLUMNS)
    right = format_fish_table(new["fish"], _SIDE_COLUMNS)
    lines.append(f"{'fish':>5}{'controller':>19}{left[0]}  {right[0]}")
    for r, a, b in zip(rec["fish"], left[1:], right[1:], strict=True):
        controller = swapped.get(str(r["id"]), "(as recorded)")
        lines.append(f"{r['id']:>5}{controller:>19}{a}  {b}")
    for name, run in (("recorded", rec), ("whatif", new)):
        sw = run["swarm"]
        lines.append(
            f"swarm {name:<9} err_t {sw['err_t']:.3f}  err_f {sw['err_f']:.3f}  err_t_rms {sw['err_t_rms']:.3f}  "
            f"err_f_rms {sw['err_f_rms']:.3f}  collisions {sw['collisions']}"
        )
    return "\n".join(lines)


def plot_whatif(summary: dict, out) -> str:
    """Trails of both runs and each fish's |d_i| over time, recorded dashed, whatif solid (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from simhub.actions import STEP_HZ
    from simhub.config import ModelConfig
    from simhub.metrics import window_slice

    fig, (ax_pool, ax_d) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1.25, 1]})
    model = ModelConfig()
    ax_pool.add_patch(plt.Rectangle((0, 0), model.pool_width_cm, model.pool_height_cm, fill=False, lw=1.5, color="k"))
    ax_pool.set_aspect("equal")
    ax_pool.set_xlabel("x (cm)")
    ax_pool.set_ylabel("y (cm)")
    for style, name in (("--", "recorded"), ("-", "whatif")):
        part = summary["states"][name]
        ids = part[0]["fish"]
        xy = np.array([s["xy_cm"] for s in part])
        f = part[0]["formation"]
        d = signed_distance_to_circle(xy, np.asarray(f["centre_cm"]), f["radius_cm"])
        t = np.array([s["step"] for s in part]) / STEP_HZ
        for i, fish in enumerate(ids):
            colour = plt.cm.tab10(i % 10)
            swapped = summary["policies"].get(str(fish))
            label = f"fish {fish} {name}" + (f" ({swapped})" if swapped and name == "whatif" else "")
            ax_pool.plot(xy[:, i, 0], xy[:, i, 1], style, color=colour, lw=0.8, alpha=0.8)
            ax_d.plot(t, np.abs(d[:, i]), style, color=colour, lw=0.9, label=label)
    target = summary["states"]["recorded"][-1]["formation"]
    angle = np.linspace(0, 2 * np.pi, 241)
    ax_pool.plot(
        target["centre_cm"][0] + target["radius_cm"] * np.cos(angle),
        target["centre_cm"][1] + target["radius_cm"] * np.sin(angle),
        "k:",
        lw=1,
    )
    part = summary["states"]["recorded"]
    steady = [s["step"] / STEP_HZ for s in part[1:][window_slice("steady", len(part) - 1)]]
    ax_d.axvspan(steady[0], steady[-1], color="0.9", zorder=0, label="steady window")
    ax_pool.set_title(f"{summary['file']}: recorded (dashed) and whatif (solid)")
    ax_d.set_xlabel("time (s)")
    ax_d.set_ylabel("|d_i| true distance to the circle (cm)")
    ax_d.set_yscale("symlog", linthresh=1.0)
    ax_d.legend(fontsize=7, ncol=2)
    ax_d.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(out), dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(out)


def compare(path, policy: str, recording: Recording | None = None) -> dict:
    """Per fish and region: how often `policy` picks the recorded action on the recorded observation, and the
    mean turn and speed difference (recorded minus other, in Table I levels; turn > 0: recorded turns more right)."""
    from agents.controller import FishController
    from agents.registry import load_policy
    from simhub.wire.messages import FishObservation

    rec = recording or read_recording(path)
    states = recorded_states(rec)
    where: dict[tuple[int, int], float] = {}
    for s in states:
        f = s["formation"]
        d = signed_distance_to_circle(np.asarray(s["xy_cm"]), np.asarray(f["centre_cm"]), f["radius_cm"])
        for fish, di in zip(s["fish"], d, strict=True):
            where[(fish, s["step"])] = float(di)
    answered: dict[tuple[int, int], int] = {}
    for a in rec.of_type("shoal.FishAction"):
        if a.get("source") == "policy":
            answered.setdefault((a["fish"], a["step"]), a["action"])
    from simhub.config import TaskConfig

    r_e = TaskConfig().perceptual_radius_cm
    tallies: dict[int, dict[str, list]] = {}
    controllers: dict[int, FishController] = {}
    for raw in rec.of_type("shoal.FishObservation"):
        key = (raw["fish"], raw["step"])
        if key not in answered or key not in where:
            continue
        fish = raw["fish"]
        if fish not in controllers:
            controllers[fish] = FishController(fish, load_policy(policy))
        other = controllers[fish].on_observation(FishObservation.from_dict(raw)).action
        d = abs(where[key])
        region = REGIONS[0] if d <= 15.0 else REGIONS[1] if d <= r_e else REGIONS[2]
        tallies.setdefault(fish, {r: [] for r in REGIONS})[region].append((answered[key], other))
    if not tallies:
        raise ShoalError(f"{rec.path} has no observation answered by a policy: nothing to compare")
    rows = []
    for fish in sorted(tallies):
        row = {"id": fish}
        for region in (*REGIONS, "all"):
            pairs = [p for r in REGIONS for p in tallies[fish][r]] if region == "all" else tallies[fish][region]
            row[region] = _agreement(pairs)
        rows.append(row)
    return {"file": str(rec.path), "recorded_policy": rec.run_info().get("policy"), "policy": policy, "fish": rows}


def _agreement(pairs: list[tuple[int, int]]) -> dict:
    """{"steps", "agree", "turn_bias", "speed_bias"} of (recorded, other) action pairs."""
    if not pairs:
        return {"steps": 0, "agree": None, "turn_bias": None, "speed_bias": None}
    a = np.array(pairs)
    differ = a[:, 0] != a[:, 1]
    n_turns = len(TURNS)
    turn = (a[differ, 0] % n_turns) - (a[differ, 1] % n_turns)
    speed = (a[differ, 0] // n_turns) - (a[differ, 1] // n_turns)
    return {
        "steps": len(a),
        "agree": float(1.0 - differ.mean()),
        "turn_bias": float(turn.mean()) if differ.any() else 0.0,
        "speed_bias": float(speed.mean()) if differ.any() else 0.0,
    }


def format_compare(summary: dict) -> str:
    """The agreement table: per fish and region, the share of steps with the same action and the biases."""
    lines = [
        f"{summary['file']}: recorded policy {summary['recorded_policy']} against {summary['policy']} on the recorded "
        "observations",
        "agree: share of steps the other controller picks the recorded action; turn/speed: mean recorded minus other "
        "where they differ (Table I levels; turn > 0: the recorded action turns more right)",
        f"{'fish':>5}" + "".join(f"{r:>30}" for r in (*REGIONS, "all")),
        f"{'':>5}" + f"{'steps agree  turn speed':>30}" * (len(REGIONS) + 1),
    ]
    for row in summary["fish"]:
        cells = []
        for region in (*REGIONS, "all"):
            c = row[region]
            if c["steps"] == 0:
                cells.append(f"{'-':>30}")
            else:
                cells.append(
                    f"{c['steps']:>11d}{c['agree']:>6.0%}{c['turn_bias']:>+6.2f}{c['speed_bias']:>+6.2f}".rjust(30)
                )
        lines.append(f"{row['id']:>5}" + "".join(cells))
    return "\n".join(lines)
