"""`shoal replay info`: what a recording holds: duration, channels, fish, seed, mode, formations, error ROWs."""

from __future__ import annotations

import re

from replay.recording import Recording, read_recording, segment_episode, segments

_FISH_TOPIC = re.compile(r"/fish/(\d+)/")


def info(path, recording: Recording | None = None) -> dict:
    """The summary of a recording as a JSON-ready dict."""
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
    }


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
    return "\n".join(lines)
