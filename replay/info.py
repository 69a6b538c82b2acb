"""`shoal replay info`: what a recording holds (duration, channels, fish, seed, mode, formations, error ROWs) and
what in it is abnormal (the worst fish, errors against the classical controller on the same seed, late steps,
watchdog stops, refused messages), with the policy stream each fish used."""

from __future__ import annotations

import json
import re

from replay.recording import Recording, read_recording, segment_episode, segments
from simhub.errors import ShoalError
from simhub.metrics import LOST_CM2

_FISH_TOPIC = re.compile(r"/fish/(\d+)/")
SCENE_TYPE = "foxglove.SceneUpdate"
"""The schema name of the scene channel Foxglove draws."""
REFERENCE_FACTOR = 1.5
"""A steady error above this multiple of the classical controller's on the same run is called abnormal."""


def info(path, recording: Recording | None = None, reference: bool = True) -> dict:
    """The summary of a recording as a JSON-ready dict; `reference`: re-run a lockstep run with the classical
    controller on every fish for the reference figure."""
    rec = recording or read_recording(path)
    entries = rec.entries
    counts = rec.channel_counts()
    run = rec.run_info()
    states = rec.of_type("shoal.SwarmState")
    formations: list[dict] = []
    for state in states:
        f = state["formation"]
        if not formations or formations[-1]["formation"] != f:
            formations.append({"from_step": state["step"], "formation": f})
    results: list[dict] = []
    parts = segments(states)
    if parts and len(parts[-1]) >= 2:
        results = segment_episode(parts[-1], int(run.get("seed") or 0)).rows()
    fish = sorted({int(m.group(1)) for topic, _ in counts for m in [_FISH_TOPIC.search(topic)] if m})
    return {
        "file": str(rec.path),
        "duration_s": (entries[-1].log_time_ns - entries[0].log_time_ns) / 1e9 if entries else 0.0,
        "messages": len(entries),
        "channels": [{"topic": t, "schema": s, "messages": n} for (t, s), n in sorted(counts.items(), key=str)],
        "skipped_unknown_schema": sum(n for (_, s), n in counts.items() if s is None),
        "fish": fish,
        "seed": run.get("seed"),
        "mode": run.get("mode"),
        "policy": run.get("policy"),
        "dynamics": run.get("dynamics"),
        "steps": states[-1]["step"] if states else 0,
        "formations": formations,
        "results": results,
        "results_from_step": parts[-1][0]["step"] if results else None,
        "scene": next(({"topic": t, "messages": n} for (t, k), n in counts.items() if k == SCENE_TYPE), None),
        "verify": _last_verify(rec.path),
        **health(rec, states, run, reference and bool(results)),
    }


def _last_verify(path) -> dict | None:
    """The verdict `shoal replay verify` stored beside the file, if any: verdict, when, checks, unchanged since."""
    from replay.verify import stored_verdict

    stored = stored_verdict(path)
    if stored is None:
        return None
    keys = ("verdict", "verified_at", "checked", "skipped", "first_divergence", "current")
    return {k: stored.get(k) for k in keys}


def health(rec: Recording, states: list[dict], run: dict, reference: bool) -> dict:
    """{"worst_fish", "reference", "late", "watchdog_stops", "rejected", "streams", "abnormal": [sentences]}."""
    from replay.errors import fish_rows, last_segment

    out: dict = {"worst_fish": None, "reference": None, "abnormal": []}
    late = [(s["step"], f) for s in states for f in s.get("late", [])]
    actions = rec.of_type("shoal.FishAction")
    watchdog = sum(1 for a in actions if a.get("source") == "watchdog")
    statuses = rec.of_type("shoal.HubStatus")
    rejected = statuses[-1].get("rejected", {}) if statuses else {}
    if not rejected and "rejected" in rec.metadata.get("shoal.hub", {}):
        rejected = json.loads(rec.metadata["shoal.hub"]["rejected"])
    fish = sorted({f for s in states for f in s["fish"]})
    out.update(
        late={"fish_steps": len(late), "steps": len({k for k, _ in late}), "first": list(late[0]) if late else None},
        watchdog_stops=watchdog,
        rejected=rejected,
        streams=policy_streams(run.get("policy"), fish),
    )
    notes = out["abnormal"]
    try:
        part = last_segment(states, rec.path) if states else None
    except ShoalError:
        part = None
    if part is not None:
        seed = int(run.get("seed") or 0)
        swarm, rows = fish_rows(part, "steady", seed)
        worst = max(rows, key=lambda r: r["err_t"])
        out["worst_fish"] = {k: worst[k] for k in ("id", "err_t_rms", "err_f_rms", "worst_d_cm", "worst_t_s")}
        ref, ref_rows = None, {}
        if reference and states[0].get("mode") == "lockstep":
            ref, ref_rows = _reference(rec, seed)
            out["reference"] = ref
        off = [r for r in rows if r["err_t"] > LOST_CM2]
        if off:
            notes.append(_off_circle_note(off, rows, {} if run.get("policy") == "classical" else ref_rows))
        if ref is not None:
            for name in ("err_t", "err_f"):
                if swarm[name] > REFERENCE_FACTOR * ref[name] and swarm[name] > 1.0:
                    notes.append(
                        f"steady {name} {swarm[name]:.2f} cm^2 is {swarm[name] / ref[name]:.1f}x the classical "
                        f"controller's {ref[name]:.2f} on the same seed and membership"
                    )
            if swarm["collisions"] > ref["collisions"]:
                notes.append(
                    f"{swarm['collisions']} near-collisions in the steady window, the classical controller "
                    f"{ref['collisions']}"
                )
    if late:
        notes.append(f"{len(late)} late (step, fish) pairs: the safe stop applied instead, first at step {late[0][0]}")
    if watchdog:
        notes.append(f"{watchdog} watchdog stops (a controller saw no observation for its watchdog period)")
    if rejected:
        notes.append("refused messages: " + ", ".join(f"{n} {why}" for why, n in sorted(rejected.items())))
    return out


def _off_circle_note(off: list[dict], rows: list[dict], ref_rows: dict[int, dict]) -> str:
    """One sentence on the fish whose steady err_t is above LOST_CM2: which, how far, which side, the reference's."""
    ids = ", ".join(str(r["id"]) for r in off)
    rms = [r["err_t_rms"] for r in off]
    side = (
        "outside"
        if all(r["worst_d_cm"] < 0 for r in off)
        else "inside"
        if all(r["worst_d_cm"] > 0 for r in off)
        else ""
    )
    spread = f"{min(rms):.1f}" if len(off) == 1 else f"{min(rms):.1f}-{max(rms):.1f}"
    verb = "is" if len(off) == 1 else "are"
    text = f"fish {ids} {verb} off the circle in the steady window: err_t_rms {spread} cm"
    text += f" (threshold {LOST_CM2**0.5:.0f} cm)"
    if side:
        text += f", {side}"
    if len(off) < len(rows):
        text += f"; the others at most {max(r['err_t_rms'] for r in rows if r not in off):.1f} cm"
    if ref_rows:
        text += (
            "; the classical controller on the same run: "
            + ", ".join(f"{ref_rows[r['id']]['err_t_rms']:.1f}" for r in off)
            + " cm"
        )
    return text


def _reference(rec: Recording, seed: int) -> tuple[dict, dict[int, dict]]:
    """The steady ROW of the run re-run with the classical controller on every fish, and its rows by fish id."""
    from replay.errors import fish_rows, last_segment
    from replay.whatif import rerun

    states = rerun(rec, {}, base="classical")
    row, rows = fish_rows(last_segment(states, rec.path), "steady", seed)
    keys = ("err_t", "err_f", "err_t_rms", "err_f_rms", "collisions")
    return {"policy": "classical", **{k: row[k] for k in keys}}, {r["id"]: r for r in rows}


def policy_streams(policy: str | None, fish: list[int]) -> dict[str, str]:
    """Which stream of the policy each fish's controller used ('stream 1 of 3', 'mean of 3 streams', ...)."""
    if policy is None:
        return {str(f): "unknown (no policy recorded)" for f in fish}
    from agents.policy_file import NumpyPolicy
    from agents.registry import load_policy

    try:
        loaded = load_policy(policy)
    except ShoalError:
        return {str(f): f"unknown (policy {policy!r} is not found here)" for f in fish}
    if not isinstance(loaded, NumpyPolicy):
        return {str(f): f"{policy} (one rule, no streams)" for f in fish}
    n = loaded.weights.n_streams
    if loaded.stream_rule == "mean":
        return {str(f): f"mean of {n} streams" for f in fish}
    return {str(f): f"stream {f % n} of {n}" for f in fish}


def format_info(summary: dict) -> str:
    """The info summary as text."""
    lines = [
        f"{summary['file']}: {summary['duration_s']:.1f} s, {summary['messages']} messages, {summary['steps']} steps",
        f"mode {summary['mode']}, seed {summary['seed']}, policy {summary['policy']}, dynamics {summary['dynamics']}",
        f"fish {summary['fish']}",
        "channels:",
        *(f"  {c['topic']:<32} {c['schema'] or '(no schema)':<24} {c['messages']:>8}" for c in summary["channels"]),
    ]
    if summary["skipped_unknown_schema"]:
        lines.append(f"{summary['skipped_unknown_schema']} messages on channels with no known schema")
    for f in summary["formations"]:
        g = f["formation"]
        lines.append(
            f"formation from step {f['from_step']}: {g['name']}, R_C {g['radius_cm']:.1f} cm, "
            f"{len(g['slots_rad'])} slots"
        )
    if summary["results"]:
        lines.append(f"errors from step {summary['results_from_step']} (err_t, err_f cm^2; *_rms cm):")
        for r in summary["results"]:
            lines.append(
                f"  {r['window']:<7} err_t {r['err_t']:.3f}  err_f {r['err_f']:.3f}  "
                f"err_t_rms {r['err_t_rms']:.3f}  err_f_rms {r['err_f_rms']:.3f}  collisions {r['collisions']}"
            )
    scene = summary.get("scene")
    lines.append(
        f"Foxglove scene: {scene['topic']} ({scene['messages']} messages; open the file in Foxglove)"
        if scene
        else "Foxglove scene: none recorded"
    )
    last = summary.get("verify")
    if last:
        since = "file unchanged since" if last["current"] else "the file CHANGED since: verify again"
        lines.append(f"last verify: {last['verdict'].upper()} at {last['verified_at']} ({since})")
    else:
        lines.append("last verify: none stored beside the file (shoal replay verify FILE)")
    lines += _format_health(summary)
    return "\n".join(lines)


def _format_health(summary: dict) -> list[str]:
    lines = []
    ref = summary.get("reference")
    if ref:
        lines.append(
            f"  reference: classical on every fish, same seed, steady err_t {ref['err_t']:.3f}  "
            f"err_f {ref['err_f']:.3f}  collisions {ref['collisions']}"
        )
    worst = summary.get("worst_fish")
    if worst:
        lines.append(
            f"worst fish {worst['id']}: steady err_t_rms {worst['err_t_rms']:.2f} cm, "
            f"err_f_rms {worst['err_f_rms']:.2f} cm, "
            f"worst d_i {worst['worst_d_cm']:+.1f} cm at {worst['worst_t_s']:.1f} s"
        )
    streams = summary.get("streams") or {}
    if len(set(streams.values())) == 1:
        lines.append(f"policy streams: {next(iter(streams.values()))} for every fish")
    elif streams:
        lines.append("policy streams: " + ", ".join(f"fish {f}: {s}" for f, s in streams.items()))
    late = summary.get("late") or {}
    lines.append(
        f"late (step, fish) pairs {late.get('fish_steps', 0)}, watchdog stops {summary.get('watchdog_stops', 0)}, "
        f"refused messages {sum((summary.get('rejected') or {}).values())}"
    )
    notes = summary.get("abnormal") or []
    lines += ["abnormal:", *(f"  - {n}" for n in notes)] if notes else ["abnormal: nothing found"]
    return lines
