"""`shoal replay show`: one fish step by step: true pose and d_i, its 11 observations by name, the action and why."""

from __future__ import annotations

import numpy as np

from replay.errors import recorded_states
from replay.recording import Recording, read_recording
from simhub.actions import STEP_HZ, STOP, action_name
from simhub.errors import ShoalError
from simhub.geometry import signed_distance_to_circle
from simhub.observation import OBS_FIELDS


def _name(index: int | None) -> str | None:
    """The action's name (simhub.actions.action_name), None for no action."""
    return None if index is None else action_name(index)


def show(
    path,
    fish: int,
    from_s: float | None = None,
    to_s: float | None = None,
    every: int = 1,
    recording: Recording | None = None,
) -> dict:
    """{"file", "fish", "hz", "rows": [one per shown step]} for fish `fish` between from_s and to_s (seconds)."""
    if isinstance(every, bool) or int(every) != every or every < 1:
        raise ShoalError(f"--every must be an integer >= 1, got {every!r}")
    rec = recording or read_recording(path)
    states = recorded_states(rec)
    hz = float(rec.run_info().get("hz") or STEP_HZ)
    present = sorted({f for s in states for f in s["fish"]})
    if fish not in present:
        raise ShoalError(f"fish {fish!r} is not in {rec.path}: its fish are {present}")
    observed: dict[int, dict] = {}
    for o in rec.of_type("shoal.FishObservation"):
        if o.get("fish") == fish:
            observed.setdefault(o["step"], o)
    published: dict[int, dict] = {}
    for a in rec.of_type("shoal.FishAction"):
        if a.get("fish") == fish:
            published.setdefault(a["step"], a)
    rows = []
    shown = [s for s in states if fish in s["fish"] and _within(s["step"] / hz, from_s, to_s)]
    for state in shown[::every]:
        rows.append(_row(state, fish, hz, observed.get(state["step"]), published.get(state["step"])))
    if not rows:
        raise ShoalError(
            f"fish {fish} has no recorded state between {from_s if from_s is not None else 'the start'} and "
            f"{to_s if to_s is not None else 'the end'} s of {rec.path} ({states[0]['step'] / hz:.2f}-"
            f"{states[-1]['step'] / hz:.2f} s recorded)"
        )
    return {"file": str(rec.path), "fish": fish, "hz": hz, "rows": rows}


def _within(t_s: float, from_s: float | None, to_s: float | None) -> bool:
    return (from_s is None or t_s >= from_s - 1e-9) and (to_s is None or t_s <= to_s + 1e-9)


def _row(state: dict, fish: int, hz: float, obs: dict | None, published: dict | None) -> dict:
    """One step of one fish: pose, d_i, observations, the applied action, where it came from, late or not."""
    i = state["fish"].index(fish)
    f = state["formation"]
    xy = state["xy_cm"][i]
    d = float(signed_distance_to_circle(np.asarray(xy), np.asarray(f["centre_cm"]), f["radius_cm"]))
    applied = None if state["action"] is None else state["action"][i]
    late = fish in state.get("late", [])
    if applied is None:
        source = None  # the run's last state: no action followed it
    elif late:
        source = "safe stop (late)"
    elif published is not None and published.get("action") == applied:
        source = published.get("source", "policy")
    elif applied == STOP:
        source = "safe stop"
    else:
        source = "other"  # applied, but not what this fish published for the step (see `replay verify`)
    return {
        "step": state["step"],
        "t_s": state["step"] / hz,
        "x_cm": xy[0],
        "y_cm": xy[1],
        "heading_rad": state["heading_rad"][i],
        "d_i_cm": d,
        "obs": None if obs is None else dict(zip(OBS_FIELDS, obs["values"], strict=True)),
        "neighbours": None if obs is None else obs["neighbours"],
        "action": applied,
        "action_name": _name(applied),
        "source": source,
        "late": late,
    }


def format_show(summary: dict) -> str:
    """The rows as a text table: one line per step, observations by name."""
    obs_head = "".join(f"{name:>9}" for name in OBS_FIELDS)
    lines = [
        f"{summary['file']}: fish {summary['fish']} (cm, rad; d > 0 inside the circle; observations as it saw them)",
        f"{'step':>6}{'t (s)':>8}{'x':>8}{'y':>8}{'head':>7}{'d_true':>7} {obs_head}  {'nbrs':<8}{'action':<21}source",
    ]
    for r in summary["rows"]:
        obs = r["obs"]
        width = 9 * len(OBS_FIELDS)
        cells = "".join(f"{obs[name]:>9.2f}" for name in OBS_FIELDS) if obs else f"{'(no observation)':>{width}}"
        nbrs = ",".join(str(n) for n in r["neighbours"]) if r["neighbours"] is not None else "-"
        lines.append(
            f"{r['step']:>6}{r['t_s']:>8.2f}{r['x_cm']:>8.1f}{r['y_cm']:>8.1f}{r['heading_rad']:>7.2f}"
            f"{r['d_i_cm']:>7.1f} "
            f"{cells}  {nbrs:<8}{r['action_name'] or '-':<21}{r['source'] or '-'}{' LATE' if r['late'] else ''}"
        )
    return "\n".join(lines)
