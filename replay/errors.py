"""`shoal replay errors`: a recording's errors per fish (worst d_i and when, walls, R_E, near-collisions), swarm row.

Every figure is computed from the recorded true poses (`shoal.SwarmState`) of the run's last
segment (the steps since its last membership or formation change), over the window asked for,
with the same formulas as every other command (simhub.metrics); the swarm row is their ROW.
"""

from __future__ import annotations

import numpy as np

from replay.recording import Recording, check_versions, read_recording, segment_episode, segments
from simhub.actions import STEP_HZ
from simhub.config import ModelConfig, TaskConfig
from simhub.errors import ShoalError
from simhub.geometry import signed_distance_to_circle
from simhub.metrics import WINDOWS, error_row, near_pairs, window_slice
from simhub.observation import pairwise_distances

OFF_CIRCLE_CM = 15.0
"""A fish is off the circle when its true |d_i| exceeds this (the first such step is reported)."""
WALL_MARGIN_CM = 1.0
"""A fish is on a wall when its true position is this close to the pool's edge (the walls clamp it there)."""


def recorded_states(rec: Recording) -> list[dict]:
    """The recording's swarm states; a one-line ShoalError if it has none or they are of another protocol."""
    states = rec.of_type("shoal.SwarmState")
    if not states:
        raise ShoalError(f"{rec.path} has no swarm states (shoal.SwarmState): was the hub recorded?")
    check_versions(rec.path, states, "swarm states")
    return states


def last_segment(states: list[dict], path) -> list[dict]:
    """The states since the run's last membership or formation change; ShoalError if it has under two."""
    part = segments(states)[-1]
    if len(part) < 2:
        raise ShoalError(f"{path}: the last segment has {len(part)} state(s), too few to evaluate")
    return part


def fish_rows(part: list[dict], window: str, seed: int = 0, task: TaskConfig | None = None) -> tuple[dict, list[dict]]:
    """The swarm ROW and one row per fish of a segment of states, over `window` ('full' or 'steady')."""
    if window not in WINDOWS:
        raise ShoalError(f"window must be one of {', '.join(WINDOWS)}, got {window!r}")
    task = task or TaskConfig()
    model = ModelConfig()
    episode = segment_episode(part, seed, task)
    swarm = next(r for r in episode.rows() if r["window"] == window)
    n_steps = len(episode.actions)
    s = window_slice(window, n_steps)
    steps = np.array([st["step"] for st in part[1:]])[s]
    xy = episode.poses[1:, :, :2][s]
    centre = np.asarray(episode.formation.centre_cm)
    d = signed_distance_to_circle(xy, centre, episode.formation.radius_cm)
    tracking = episode.tracking_sq_cm2[1:][s]
    formation = episode.formation_sq_cm2[1:][s]
    x, y = xy[..., 0], xy[..., 1]
    edge = np.minimum.reduce([x, y, model.pool_width_cm - x, model.pool_height_cm - y])
    onsets = _near_onsets_per_fish(episode.poses[..., :2], task.body_width_cm)[1:][s]
    rows = []
    for i, fish in enumerate(part[0]["fish"]):
        worst = int(np.argmax(np.abs(d[:, i])))
        off = np.flatnonzero(np.abs(d[:, i]) > OFF_CIRCLE_CM)
        own = error_row(1, window, tracking[:, i : i + 1], formation[:, i : i + 1], 0)  # this fish's ROW
        rows.append(
            {
                "id": int(fish),
                **{k: own[k] for k in ("window", "err_t", "err_f", "err_t_rms", "err_f_rms")},
                "worst_d_cm": float(d[worst, i]),
                "worst_step": int(steps[worst]),
                "worst_t_s": float(steps[worst] / STEP_HZ),
                "first_off_step": int(steps[off[0]]) if len(off) else None,
                "wall_steps": int((edge[:, i] <= WALL_MARGIN_CM).sum()),
                "beyond_r_e_steps": int((np.abs(d[:, i]) > task.perceptual_radius_cm).sum()),
                "near_collisions": int(onsets[:, i].sum()),
            }
        )
    return swarm, rows


def _near_onsets_per_fish(xy_cm: np.ndarray, body_width_cm: float) -> np.ndarray:
    """(T+1, N): for each step, how many pairs with this fish came closer than a body width at that step."""
    n = xy_cm.shape[1]
    near = near_pairs(pairwise_distances(xy_cm), body_width_cm)
    onset = np.zeros_like(near)
    onset[1:] = near[1:] & ~near[:-1]
    i, j = np.triu_indices(n, k=1)
    out = np.zeros((len(xy_cm), n), dtype=np.int64)
    np.add.at(out, (slice(None), i), onset.astype(np.int64))
    np.add.at(out, (slice(None), j), onset.astype(np.int64))
    return out


def errors(path, window: str = "steady", recording: Recording | None = None) -> dict:
    """{"file", "from_step", "steps", "window", "window_steps", "swarm": ROW, "fish": [row per fish]} of a recording."""
    rec = recording or read_recording(path)
    part = last_segment(recorded_states(rec), rec.path)
    swarm, rows = fish_rows(part, window, int(rec.run_info().get("seed") or 0))
    in_window = part[1:][window_slice(window, len(part) - 1)]
    return {
        "file": str(rec.path),
        "from_step": part[0]["step"],
        "steps": len(part) - 1,
        "window": window,
        "window_steps": [in_window[0]["step"], in_window[-1]["step"]],
        "swarm": swarm,
        "fish": rows,
    }


FISH_COLUMNS = (
    ("id", "fish", 5, "d"),
    ("err_t_rms", "err_t_rms", 10, ".2f"),
    ("err_f_rms", "err_f_rms", 10, ".2f"),
    ("worst_d_cm", "worst d_i", 10, ".1f"),
    ("worst_t_s", "at (s)", 8, ".1f"),
    ("first_off_step", "off >15cm", 10, "d"),
    ("wall_steps", "on wall", 8, "d"),
    ("beyond_r_e_steps", "beyond R_E", 11, "d"),
    ("near_collisions", "near", 6, "d"),
)
"""(key, title, width, format) of the per-fish table; a None value prints as '-'."""


def format_fish_table(rows: list[dict], columns=FISH_COLUMNS) -> list[str]:
    """Rows as text lines: a header, then one line per row."""
    lines = ["".join(f"{title:>{width}}" for _, title, width, _ in columns)]
    for r in rows:
        lines.append(
            "".join(
                f"{'-':>{width}}" if r[key] is None else f"{r[key]:>{width}{spec}}" for key, _, width, spec in columns
            )
        )
    return lines


def format_errors(summary: dict, per_fish: bool = True) -> str:
    """The errors summary as text: the swarm row, then (per_fish) one line per fish."""
    sw = summary["swarm"]
    lines = [
        f"{summary['file']}: {summary['window']} window, steps "
        f"{summary['window_steps'][0]}-{summary['window_steps'][1]} "
        f"of the segment from step {summary['from_step']} (err_t, err_f cm^2; *_rms and d_i cm, d_i > 0 inside)",
        f"swarm  {sw['fish']} fish  err_t {sw['err_t']:.3f}  err_f {sw['err_f']:.3f}  err_t_rms {sw['err_t_rms']:.3f}  "
        f"err_f_rms {sw['err_f_rms']:.3f}  collisions {sw['collisions']}",
    ]
    if per_fish:
        lines += format_fish_table(summary["fish"])
    return "\n".join(lines)
