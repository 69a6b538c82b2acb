"""Scoring a tracker against the truth of the simulated pool: position and heading errors, ID switches, NEES.

Only a simulated pool knows the truth. `TrackingScore` takes one frame's tracked poses and the
true poses of that frame; `TruthMatcher` pairs them live: the tracker's poses of frame k wait
until the hub's swarm state of step k (its true poses; the simulated camera's frame index is
the step) arrives. The camera's own error (before any tracker) is the hub's: simhub.camera.CameraError.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from simhub.formation import DEFAULT_RADIUS_CM
from simhub.geometry import wrap_angle
from simhub.wire.messages import SwarmState, TrackedPoses

MATCH_CM = 20.0
"""A track is matched to a true fish (for counting ID switches) only within this distance."""
PENDING_FRAMES = 50
"""Tracked frames kept waiting for their truth; older ones are dropped."""


class TrackingScore:
    """Accumulates a tracker's errors against the truth: position and heading RMSE, ID switches, NEES, lost frames."""

    def __init__(self) -> None:
        self.position_sq: list[float] = []
        self.heading_sq: list[float] = []
        self.nees: list[float] = []
        self.id_switches = 0
        self.lost_frames = 0
        self.frames = 0
        self._wrong: dict[int, bool] = {}

    def add_poses(self, poses: TrackedPoses, true_xy: dict[int, np.ndarray], true_heading: dict[int, float]) -> None:
        """One frame's tracked poses against the true poses of that frame."""
        self.frames += 1
        ids = [f for f in true_xy]
        truth_xy = np.array([true_xy[f] for f in ids])
        for f, xy, h, cov, status in zip(
            poses.fish, poses.xy_cm, poses.heading_rad, poses.covariance_xy_cm2, poses.status,
            strict=True,
        ):  # fmt: skip
            if f not in true_xy:
                continue
            if status == "lost":
                self.lost_frames += 1
                continue
            err = np.asarray(xy) - true_xy[f]
            self.position_sq.append(float(err @ err))
            self.heading_sq.append(float(wrap_angle(np.array(h - true_heading[f])) ** 2))
            p = np.array([[cov[0], cov[1]], [cov[1], cov[2]]])
            try:
                self.nees.append(float(err @ np.linalg.solve(p, err)))
            except np.linalg.LinAlgError:
                pass
        self._count_switches(poses, ids, truth_xy)

    def _count_switches(self, poses: TrackedPoses, ids: list[int], truth_xy: np.ndarray) -> None:
        """An ID switch: the true fish a track is matched to (globally, within MATCH_CM) changes away from its own."""
        tracks = [(f, xy) for f, xy, status in zip(poses.fish, poses.xy_cm, poses.status, strict=True)
                  if status != "lost"]  # fmt: skip
        if not tracks:
            return
        d = np.linalg.norm(np.array([xy for _, xy in tracks])[:, None, :] - truth_xy[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(d)
        for r, c in zip(rows, cols, strict=True):
            if d[r, c] > MATCH_CM:
                continue
            f, matched = tracks[r][0], ids[c]
            if matched != f and not self._wrong.get(f, False):
                self.id_switches += 1  # the track of f now follows another fish
            self._wrong[f] = matched != f

    def summary(self) -> dict:
        """{"rmse_cm", "heading_rmse_rad", "id_switches", "nees", "frames", "lost_frames"}."""

        def rms(values: list[float]) -> float | None:
            return float(np.sqrt(np.mean(values))) if values else None

        return {
            "rmse_cm": rms(self.position_sq),
            "heading_rmse_rad": rms(self.heading_sq),
            "id_switches": self.id_switches,
            "nees": float(np.mean(self.nees)) if self.nees else None,
            "frames": self.frames,
            "lost_frames": self.lost_frames,
        }


class TruthMatcher:
    """Scores the tracker's poses of each frame when the simulated pool's true state of that step arrives."""

    def __init__(self, score: TrackingScore | None = None) -> None:
        self.score = score or TrackingScore()
        self.pending: dict[int, TrackedPoses] = {}

    def on_poses(self, poses: TrackedPoses) -> None:
        """The tracker's poses of a frame: kept until the truth of its step arrives."""
        self.pending[poses.frame] = poses
        for old in [k for k in self.pending if k < poses.frame - PENDING_FRAMES]:
            del self.pending[old]

    def on_state(self, state: SwarmState) -> None:
        """The hub's true poses of a step: score the frame of that step if it was tracked."""
        poses = self.pending.pop(state.step, None)
        if poses is None:
            return
        true_xy = {f: np.asarray(xy) for f, xy in zip(state.fish, state.xy_cm, strict=True)}
        true_heading = dict(zip(state.fish, state.heading_rad, strict=True))
        self.score.add_poses(poses, true_xy, true_heading)


def rehearse(policy, n_fish: int, frames: int, camera, seed: int = 0, radius_cm: float = DEFAULT_RADIUS_CM):
    """Offline, in the simulated pool: `policy` swims `n_fish` on true observations, the simulated camera sees
    them, a tracker follows from the start poses. Returns ({score and camera error}, the tracker)."""
    from simhub import ModelConfig, Pool
    from simhub.camera import CameraError, camera_frame
    from simhub.formation import Formation
    from tracker.tracker import Tracker, tracked_poses_message

    pool = Pool(n_fish, formation=Formation.make(n_fish, radius_cm), seed=seed)
    obs = pool.reset()
    ids = np.arange(n_fish)
    tracker, score, raw, model = Tracker(), TrackingScore(), CameraError(), ModelConfig()
    for i in ids:
        tracker.start(i, pool.xy_cm[0, i], pool.heading_rad[0, i])
    for k in range(frames):
        detections, truth = camera_frame(seed, 0, k, ids, pool.xy_cm[0], pool.heading_rad[0], camera, model)
        tracker.step(detections)
        true_xy = {i: pool.xy_cm[0, i] for i in ids}
        raw.add(detections, truth, true_xy)
        score.add_poses(tracked_poses_message(tracker.poses(), k, 0.0), true_xy, dict(enumerate(pool.heading_rad[0])))
        obs = pool.step(policy.act(obs)).obs
    return {**score.summary(), **raw.summary()}, tracker
