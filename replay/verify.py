"""Deterministic replay of a recording: the controllers and the simulator re-run offline, compared bit for bit.

(a) Controllers: each fish's recorded observations go, in recorded order, through a fresh
    `FishController` with the run's policy; every action it answered must be the recorded one.
(b) Simulator: the hub's own `simhub.swarm.SwarmSim` is driven with the recorded seed, membership,
    formations and applied actions; every recorded state (poses) and every recorded
    observation (values and neighbours) must be reproduced exactly.

The first divergence is reported as {check, step, fish, field, recorded, replayed}.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

from replay.recording import Recording, read_recording
from simhub.errors import ShoalError
from simhub.observation import OBS_LAYOUT_VERSION


@dataclass
class Verdict:
    """The outcome of a verify run."""

    checked: dict = field(default_factory=lambda: {"actions": 0, "states": 0, "observations": 0})
    first_divergence: dict | None = None
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        """No divergence found."""
        return self.first_divergence is None

    def diverge(self, **where) -> None:
        """Remember a divergence if it is the first."""
        if self.first_divergence is None:
            self.first_divergence = where

    def format(self) -> str:
        """The verdict as text: OK or DIVERGED, what was checked, notes, and the first divergence."""
        checked = ", ".join(f"{n} {k}" for k, n in self.checked.items())
        lines = [f"{'OK' if self.ok else 'DIVERGED'}: checked {checked} in {self.wall_s:.2f} s"]
        lines += [f"note: {note}" for note in self.notes]
        if not self.ok:
            lines.append(f"first divergence: {json.dumps(self.first_divergence)}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """{"ok", "checked", "first_divergence", "notes", "wall_s"}."""
        return {
            "ok": self.ok,
            "checked": self.checked,
            "first_divergence": self.first_divergence,
            "notes": self.notes,
            "wall_s": self.wall_s,
        }


def verify(path, policy: str | None = None, recording: Recording | None = None) -> Verdict:
    """Verify a recording; `policy` overrides the one named in its metadata."""
    t0 = time.perf_counter()
    rec = recording or read_recording(path)
    verdict = Verdict()
    observations = rec.of_type("shoal.FishObservation")
    layouts = {o.get("layout") for o in observations}
    if layouts - {OBS_LAYOUT_VERSION}:
        raise ShoalError(
            f"{rec.path} was recorded with observation layout {sorted(layouts - {OBS_LAYOUT_VERSION})}, "
            f"this shoal computes layout {OBS_LAYOUT_VERSION}: it cannot be replayed bit for bit"
        )
    info = rec.run_info()
    policy = policy or info.get("policy")
    if policy:
        _verify_controllers(rec, observations, policy, verdict)
    else:
        verdict.notes.append("no policy in the recording's metadata and none given (--policy): controllers not checked")
    states = rec.of_type("shoal.SwarmState")
    if not states:
        verdict.notes.append("no swarm states recorded: simulator not checked")
    elif states[0].get("mode") != "lockstep":
        verdict.notes.append("a realtime run depends on timing: simulator not checked (record a lockstep run)")
    else:
        _verify_simulator(states, observations, info, verdict)
    verdict.wall_s = time.perf_counter() - t0
    return verdict


def _verify_controllers(rec: Recording, observations: list[dict], policy_name: str, verdict: Verdict) -> None:
    from agents.controller import FishController
    from agents.registry import load_policy
    from simhub.wire.messages import FishObservation
    from simhub.wire.schema import MessageError

    answered: dict[tuple[int, int], dict] = {}
    for a in rec.of_type("shoal.FishAction"):
        if a.get("source") == "policy":
            answered.setdefault((a["fish"], a["step"]), a)
    controllers: dict[int, FishController] = {}
    for raw in observations:
        fish, step = raw["fish"], raw["step"]
        recorded = answered.get((fish, step))
        if recorded is None:
            continue  # superseded or lost before the controller saw it: the controller did not answer it
        controller = controllers.get(fish)
        if controller is None:
            controller = controllers[fish] = FishController(fish, load_policy(policy_name))
        try:
            replayed = controller.on_observation(FishObservation.from_dict(raw))
        except MessageError as e:
            verdict.diverge(check="controller", step=step, fish=fish, field="observation", recorded="answered",
                            replayed=f"refused: {e}")  # fmt: skip
            return
        verdict.checked["actions"] += 1
        for name in ("action", "cpg"):
            if getattr(replayed, name) != recorded[name]:
                verdict.diverge(check="controller", step=step, fish=fish, field=name, recorded=recorded[name],
                                replayed=getattr(replayed, name))  # fmt: skip
                return


def _verify_simulator(states: list[dict], observations: list[dict], info: dict, verdict: Verdict) -> None:
    from simhub.actions import STOP
    from simhub.config import ModelConfig
    from simhub.swarm import SwarmSettings, SwarmSim
    from simhub.wire.messages import FormationMessage

    seed = int(states[0]["seed"])
    model = ModelConfig(dynamics=info.get("dynamics") or "table")
    first = states[0]["formation"]
    sim = SwarmSim(
        SwarmSettings(seed=seed, radius_cm=first["radius_cm"], centre_cm=tuple(first["centre_cm"]), model=model)
    )
    obs_by_step: dict[int, dict[int, dict]] = {}
    for o in observations:
        obs_by_step.setdefault(o["step"], {}).setdefault(o["fish"], o)
    expected_step = states[0]["step"]
    for state in states:
        k = state["step"]
        if k != expected_step:
            verdict.diverge(check="simulator", step=k, fish=None, field="step", recorded=k, replayed=expected_step)
            return
        f = state["formation"]
        sim.seek(
            k,
            state["fish"],
            FormationMessage(0.0, list(f["centre_cm"]), f["radius_cm"], list(f["slots_rad"]), f["name"]),
        )
        if not _states_agree(sim, state, verdict) or not _observations_agree(sim, obs_by_step.get(k, {}), verdict):
            return
        if state["action"] is None:
            break
        sim.advance({fish: a for fish, a in zip(state["fish"], state["action"], strict=True) if a != STOP})
        expected_step = k + 1


def _states_agree(sim, state: dict, verdict: Verdict) -> bool:
    """Every recorded pose of a state against the replayed one; False at the first divergence."""
    replayed = sim.state(0.0, None, [])
    for name in ("xy_cm", "heading_rad"):
        for i, fish in enumerate(state["fish"]):
            if getattr(replayed, name)[i] != state[name][i]:
                verdict.diverge(check="simulator", step=state["step"], fish=fish, field=name,
                                recorded=state[name][i], replayed=getattr(replayed, name)[i])  # fmt: skip
                return False
    verdict.checked["states"] += 1
    return True


def _observations_agree(sim, recorded_obs: dict[int, dict], verdict: Verdict) -> bool:
    """Every recorded observation of a step against the replayed one; False at the first divergence."""
    for msg in sim.observations(0.0):
        raw = recorded_obs.get(msg.fish)
        if raw is None:
            continue
        for name in ("values", "neighbours"):
            mine, theirs = getattr(msg, name), raw[name]
            if mine != theirs:
                index = next(i for i, (a, b) in enumerate(zip(mine, theirs, strict=True)) if a != b)
                verdict.diverge(check="simulator", step=msg.step, fish=msg.fish, field=f"{name}[{index}]",
                                recorded=theirs[index], replayed=mine[index])  # fmt: skip
                return False
        verdict.checked["observations"] += 1
    return True
