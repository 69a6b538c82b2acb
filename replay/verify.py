"""Deterministic replay of a recording: the controllers and the simulator re-run offline, compared bit for bit.

(a) Controllers: each fish's recorded observations go, in recorded order, through a fresh
    `FishController` with the run's policy; every action it answered must be the recorded one.
(b) Link: the action the hub applied to each fish (`SwarmState.action`) must be the one the fish
    published. Lockstep: the fish's action for that step, or the safe stop with the fish listed
    late. Realtime: one of the fish's actions for a step no more than `stale_steps` before it
    (the newest usable one, as far as receive order in the file can tell), or the safe stop
    when it had none (listed late) or its watchdog stopped it.
(c) Simulator: the hub's own `simhub.swarm.SwarmSim` is driven with the recorded seed, membership,
    formations and applied actions; every recorded state (poses) and every recorded
    observation (values and neighbours) must be reproduced exactly (lockstep runs only).

The first divergence is reported as {check, step, fish, field, recorded, replayed}. The verdict is
'ok' only if every check ran and none diverged; 'partial' if none diverged but a check could not
run (each skipped check is listed with why); 'diverged' otherwise. Exit codes: 0 ok, 1 diverged,
3 partial (2 is bad input, as for every command).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from replay.recording import Recording, check_versions, read_recording
from simhub import determinism
from simhub.actions import STOP
from simhub.errors import ShoalError
from simhub.observation import OBS_LAYOUT_VERSION

CHECKS = ("controllers", "link", "simulator")
"""Every check a full verify runs, in order."""
EXIT_CODES = {"ok": 0, "diverged": 1, "partial": 3}
"""`shoal replay verify`'s exit code per verdict (2 is bad input)."""


@dataclass
class Verdict:
    """The outcome of a verify run."""

    checked: dict = field(default_factory=lambda: {"actions": 0, "links": 0, "states": 0, "observations": 0})
    first_divergence: dict | None = None
    notes: list[str] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    """Checks that could not run: {"check", "why"}."""
    wall_s: float = 0.0

    @property
    def verdict(self) -> str:
        """'diverged' at a divergence, else 'partial' if a check was skipped, else 'ok'."""
        if self.first_divergence is not None:
            return "diverged"
        return "partial" if self.skipped else "ok"

    @property
    def ok(self) -> bool:
        """Every check ran and none diverged."""
        return self.verdict == "ok"

    @property
    def exit_code(self) -> int:
        """0 ok, 1 diverged, 3 partial."""
        return EXIT_CODES[self.verdict]

    def skip(self, check: str, why: str) -> None:
        """Record that `check` did not run, and why."""
        self.skipped.append({"check": check, "why": why})

    def diverge(self, **where) -> None:
        """Remember a divergence if it is the first."""
        if self.first_divergence is None:
            self.first_divergence = where

    def format(self) -> str:
        """The verdict as text: OK or DIVERGED, what was checked, notes, and the first divergence."""
        checked = ", ".join(f"{n} {k}" for k, n in self.checked.items())
        lines = [f"{self.verdict.upper()}: checked {checked} in {self.wall_s:.2f} s"]
        lines += [f"skipped {s['check']}: {s['why']}" for s in self.skipped]
        lines += [f"note: {note}" for note in self.notes]
        if self.first_divergence is not None:
            lines.append(f"first divergence: {json.dumps(self.first_divergence)}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """{"verdict", "ok", "checked", "skipped", "first_divergence", "notes", "wall_s"}."""
        return {
            "verdict": self.verdict,
            "ok": self.ok,
            "checked": self.checked,
            "skipped": self.skipped,
            "first_divergence": self.first_divergence,
            "notes": self.notes,
            "wall_s": self.wall_s,
        }


def verify(path, policy: str | None = None, recording: Recording | None = None) -> Verdict:
    """Verify a recording; `policy` overrides the one named in its metadata."""
    t0 = time.perf_counter()
    rec = recording or read_recording(path)
    verdict = Verdict()
    simd = determinism.check()
    if simd:
        verdict.notes.append(f"cpu: {simd}")
    observations = rec.of_type("shoal.FishObservation")
    layouts = {o.get("layout") for o in observations}
    if layouts - {OBS_LAYOUT_VERSION}:
        raise ShoalError(
            f"{rec.path} was recorded with observation layout {sorted(layouts - {OBS_LAYOUT_VERSION})}, "
            f"this shoal computes layout {OBS_LAYOUT_VERSION}: it cannot be replayed bit for bit"
        )
    states = rec.of_type("shoal.SwarmState")
    if not states and not observations:
        raise ShoalError(
            f"{rec.path} holds no swarm states and no observations: nothing to verify "
            "(record the hub's keys: `shoal launch --record` or `shoal record` beside a running swarm)"
        )
    check_versions(rec.path, states + observations, "messages")
    info = rec.run_info()
    policy = policy or info.get("policy")
    if not observations:
        verdict.skip("controllers", "no observations recorded")
    elif policy:
        _verify_controllers(rec, observations, policy, verdict)
    else:
        verdict.skip("controllers", "no policy in the recording's metadata: name it with --policy")
    if not states:
        verdict.skip("link", "no swarm states recorded (was the hub recorded?)")
        verdict.skip("simulator", "no swarm states recorded (was the hub recorded?)")
    else:
        _verify_link(rec, states, info, verdict)
        if states[0].get("mode") != "lockstep":
            verdict.skip("simulator", "a realtime run depends on timing (record a lockstep run to check it)")
        else:
            _verify_simulator(states, observations, info, verdict)
    verdict.wall_s = time.perf_counter() - t0
    return verdict


def _verify_link(rec: Recording, states: list[dict], info: dict, verdict: Verdict) -> None:
    """Each applied action against the actions its fish published (module docstring, (b))."""
    published: dict[int, dict[int, list[int]]] = {}
    for a in rec.of_type("shoal.FishAction"):
        if a.get("source") == "watchdog":
            published.setdefault(a["fish"], {}).setdefault(a["step"], []).append(STOP)
        else:
            published.setdefault(a["fish"], {}).setdefault(a["step"], []).append(a["action"])
    if not published:
        verdict.skip("link", "no fish actions recorded")
        return
    lockstep = states[0].get("mode") == "lockstep"
    from simhub.hub import HubSettings

    stale = int(info.get("stale_steps") or HubSettings().stale_steps)  # the hub's default if not recorded
    if not lockstep and info.get("stale_steps") is None:
        verdict.notes.append(f"link: the recording does not name the hub's --stale-steps; assumed {stale}")
    for state in states:
        if state["action"] is None:
            continue
        k, late = state["step"], set(state.get("late", []))
        for fish, applied in zip(state["fish"], state["action"], strict=True):
            sent = published.get(fish, {})
            if fish in late:
                expected: set[int] = {STOP}
            elif lockstep:
                expected = set(sent.get(k, [])[:1])  # the hub files the first action for the step, refuses the rest
            else:
                expected = {a for step in range(k - stale, k + 1) for a in sent.get(step, [])}
            if applied not in expected:
                verdict.diverge(check="link", step=k, fish=fish, field="action", recorded=applied,
                                replayed=sorted(expected) if expected else "nothing published")  # fmt: skip
                return
            verdict.checked["links"] += 1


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


def verdict_path(path) -> Path:
    """Where a recording's last verdict is stored: beside it, FILE.verify.json."""
    path = Path(path)
    return path.with_name(path.name + ".verify.json")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def store_verdict(path, verdict: Verdict) -> Path | None:
    """Write the verdict beside the recording with the file's digest; None if the folder is not writable."""
    path = Path(path)
    record = {"verified_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "sha256": _digest(path), **verdict.to_dict()}
    try:
        verdict_path(path).write_text(json.dumps(record, indent=1) + "\n")
    except OSError:
        return None
    return verdict_path(path)


def stored_verdict(path) -> dict | None:
    """The stored verdict of a recording, with "current": whether the file is unchanged since; None if none."""
    stored = verdict_path(path)
    try:
        record = json.loads(stored.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or "verdict" not in record:
        return None
    return {**record, "current": record.get("sha256") == _digest(Path(path))}
