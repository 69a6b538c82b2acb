"""Camera figures: detection accuracy and time on 1280 x 720 synthetic frames of 10 fish, and the full loop.

    python benchmarks/bench_camera.py            # about 10 min on 2 shared cores
    python benchmarks/bench_camera.py --quick

(1) Detection, in one process pinned to one core with OpenCV single-threaded: 10 fish swim
    (shipped C2VDN policy, direct observations) and the synthetic camera (simhub.render,
    default settings: perspective, lighting gradient, vignette, blur, noise, occluders) draws
    every step; each frame goes through JPEG (quality 90, as on the wire) and is decoded, then
    detected (tracker.camera). Against the true poses: position and heading error of each
    matched fish, misses of fish the camera could see whole (not under an occluder, not within
    another fish's body, inside the image), false detections; time per frame of the
    detection, with the JPEG decode of the same frame as the baseline measured beside it.
(2) The loop: the same simulated pool stepped in one process with the agents' own controller
    (agents.controller.FishController, one per fish), observations either direct (the hub's,
    with e_O) or from frames -> detector -> tracker (tracker.node.TrackerNode, its observation dither on as
    by default); for reference
    also the hub's simulated detections -> tracker (docs/tracker.md's Table III path). The
    steady-window err_t and err_f, mean over seeds; ratios to direct.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from agents.controller import FishController  # noqa: E402
from agents.registry import load_policy  # noqa: E402
from simhub.actions import STOP  # noqa: E402
from simhub.observation import OBS_LAYOUT_VERSION  # noqa: E402
from simhub.render import SyntheticCamera, VideoSettings, pool_corners_px  # noqa: E402
from simhub.swarm import SwarmSettings, SwarmSim  # noqa: E402
from simhub.wire.messages import CameraFrame, FishObservation  # noqa: E402
from tracker.camera.calibration import fit_calibration  # noqa: E402
from tracker.camera.detect import Detector  # noqa: E402
from tracker.camera.node import CameraNode, decode_image  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.node import TrackerNode  # noqa: E402

SOURCES = ("direct", "true", "detections", "camera")
"""Observations: the hub's (with e_O), perfect ones, the simulated detections' through the tracker, the frames'.
'camera_eo' (a diagnostic, 3 fish only): the frames' detections with the paper's e_O added to each.
'camera_nodither' (a diagnostic, 3 fish only): the frames' loop with the tracker's observation dither off."""
MATCH_CM = 10.0
"""A detection within this distance of a true fish is that fish's (Hungarian matching)."""


def angle_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


class Loop:
    """One run of the simulated pool with the agents' controllers; observations from `source`."""

    def __init__(self, source: str, n: int, seed: int, radius_cm: float, slots: str, policy: str) -> None:
        self.source, self.seed = source, seed
        self.sim = SwarmSim(SwarmSettings(seed=seed, radius_cm=radius_cm, slots=slots, keep_poses=False))
        self.sim.set_members(list(range(n)))
        self.controllers = {f: FishController(f, load_policy(policy)) for f in range(n)}
        if source != "direct":
            dither = {"observation_dither_cm": 0.0} if source == "camera_nodither" else {}
            self.tracker = TrackerNode(TrackerConfig(**dither))
            self.tracker.formation = self.sim.formation_spec
            self.tracker.start(self.sim.start_poses(0.0))
        if source.startswith("camera"):
            s = VideoSettings()
            self.camera = SyntheticCamera(s, seed)
            self.detector = CameraNode(Detector(fit_calibration(pool_corners_px(s), (300.0, 200.0), s.resolution)))

    def observations(self, stamp: float):
        sim = self.sim
        if self.source == "direct":
            return sim.observations(stamp)
        if self.source == "true":  # what the policy does with perfect observations (no e_O, true headings)
            values = sim.pool.true_observation()[0].tolist()
            neighbours = sim.pool.neighbours[0].tolist()
            return [FishObservation(f, sim.step, stamp, OBS_LAYOUT_VERSION, values[i], [sim.members[j] for j in
                                    neighbours[i]]) for i, f in enumerate(sim.members)]  # fmt: skip
        if self.source == "detections":
            frame, _ = sim.camera(stamp)
        else:
            put = self.camera.frame(sim.step, sim.true_poses(), stamp)
            frame = self.detector.on_image(sim.step, decode_image(put["payload"]), stamp)
            if self.source == "camera_eo":
                frame = with_e_o(frame, self.seed, sim.step)
        return self.tracker.on_frame(frame)[1]

    def run(self, steps: int) -> dict:
        for k in range(steps):
            actions = {o.fish: self.controllers[o.fish].on_observation(o).action for o in self.observations(k / 25)}
            self.sim.advance({f: actions.get(f, STOP) for f in self.sim.members})
        return next(r for r in self.sim.rows() if r["window"] == "steady")


def with_e_o(frame: CameraFrame, seed: int, step: int) -> CameraFrame:
    """The frame with the paper's e_O (magnitude N(4, 0.5) cm, uniform direction) added to each detection."""
    rng = np.random.default_rng([seed, step, 77])
    out = []
    for d in frame.detections:
        r, a = rng.normal(4.0, 0.5), rng.uniform(0, 2 * np.pi)
        out.append({**d, "x_cm": d["x_cm"] + r * np.cos(a), "y_cm": d["y_cm"] + r * np.sin(a)})
    return CameraFrame(frame.frame, frame.stamp, out)


def physical_seeds(count: int, n: int, radius_cm: float, slots: str) -> tuple[list[int], list[int]]:
    """The first `count` seeds whose start has no two bodies overlapping (a real pool cannot start otherwise),
    and the seeds skipped on the way."""
    camera, kept, skipped = SyntheticCamera(VideoSettings(occlusion_rate=0.0)), [], []
    seed = 0
    while len(kept) < count:
        sim = SwarmSim(SwarmSettings(seed=seed, radius_cm=radius_cm, slots=slots, keep_poses=False))
        sim.set_members(list(range(n)))
        poses = sim.true_poses()
        xy, heading = np.array([p[0] for p in poses.values()]), np.array([p[1] for p in poses.values()])
        (skipped if camera.hidden(0, xy, heading, margin_cm=0.0).any() else kept).append(seed)
        seed += 1
    return kept, skipped


def detection(frames: int, n: int = 10, seed: int = 0) -> dict:
    """Detection accuracy and time on `frames` frames of n fish (see the module docstring, (1))."""
    s = VideoSettings()
    camera = SyntheticCamera(s, seed)
    detector = Detector(fit_calibration(pool_corners_px(s), (300.0, 200.0), s.resolution))
    loop = Loop("direct", n, seed, 80.0, "equal", "default")
    pos, head, no_heading = [], [], 0
    visible = missed = hidden_seen = hidden_total = false = 0
    detect_s, decode_s, render_s = [], [], []
    for k in tqdm(range(frames), desc="detection", leave=False):
        poses = loop.sim.true_poses()
        xy = np.array([p[0] for p in poses.values()])
        heading = np.array([p[1] for p in poses.values()])
        t0 = time.perf_counter()
        jpeg = camera.jpeg(camera.render(k, xy, heading))
        t1 = time.perf_counter()
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        t2 = time.perf_counter()
        blobs = detector.detect(image)
        t3 = time.perf_counter()
        render_s.append(t1 - t0)
        decode_s.append(t2 - t1)
        detect_s.append(t3 - t2)
        hidden = camera.hidden(k, xy, heading, margin_cm=0.0)
        found = np.array([[b.x_cm, b.y_cm] for b in blobs]).reshape(-1, 2)
        d = np.linalg.norm(xy[:, None] - found[None], axis=-1)
        rows, cols = linear_sum_assignment(np.minimum(d, 1e6)) if len(blobs) else ([], [])
        matched = {int(r): int(c) for r, c in zip(rows, cols, strict=True) if d[r, c] < MATCH_CM}
        false += len(blobs) - len(matched)
        for i in range(n):
            if hidden[i]:
                hidden_total += 1
                hidden_seen += i in matched
                continue
            visible += 1
            if i not in matched:
                missed += 1
                continue
            b = blobs[matched[i]]
            pos.append(d[i, matched[i]])
            if b.heading_rad is None:
                no_heading += 1
            else:
                head.append(float(angle_error(np.array(b.heading_rad), np.array(heading[i]))))
        loop.sim.advance({o.fish: loop.controllers[o.fish].on_observation(o).action for o in loop.observations(k / 25)})
    ms = {name: np.asarray(v) * 1e3 for name, v in (("detect", detect_s), ("decode", decode_s), ("render", render_s))}
    return {
        "fish": n, "frames": frames, "resolution": list(s.resolution), "px_per_cm": detector.calibration.px_per_cm,
        "position_error_cm": {"median": float(np.median(pos)), "p95": float(np.percentile(pos, 95)),
                              "max": float(np.max(pos))},
        "heading_error_rad": {"median": float(np.median(head)), "p95": float(np.percentile(head, 95)),
                              "max": float(np.max(head))},
        "visible_fish_frames": visible, "missed_visible": missed, "missed_visible_fraction": missed / max(visible, 1),
        "no_heading": no_heading, "false_detections": false,
        "hidden_fish_frames": hidden_total, "hidden_but_found": hidden_seen,
        "detect_ms": {"median": float(np.median(ms["detect"])), "p99": float(np.percentile(ms["detect"], 99))},
        "decode_ms_median": float(np.median(ms["decode"])),
        "render_and_encode_ms_median": float(np.median(ms["render"])),
        "detect_over_decode": float(np.median(ms["detect"]) / np.median(ms["decode"])),
        "blobs_rejected": dict(detector.rejected),
    }  # fmt: skip


def full_loop(seeds: list[int], steps: int, n: int, radius_cm: float, slots: str, policy: str, extra=()) -> dict:
    """Steady err_t / err_f (cm^2, mean over seeds) per observation source, and the ratios to direct."""
    out: dict = {"fish": n, "radius_cm": radius_cm, "slots": slots, "steps": steps, "seeds": seeds, "policy": policy}
    sources = (*SOURCES, *extra)
    for source in sources:
        rows = [Loop(source, n, seed, radius_cm, slots, policy).run(steps)
                for seed in tqdm(seeds, desc=f"{n} fish, {source}", leave=False)]  # fmt: skip
        out[source] = {k: float(np.mean([r[k] for r in rows])) for k in ("err_t", "err_f", "err_t_rms", "err_f_rms")}
        out[source]["per_seed"] = [{"err_t": r["err_t"], "err_f": r["err_f"]} for r in rows]
    for source in sources[1:]:
        out[f"{source}_ratio_err_t"] = out[source]["err_t"] / out["direct"]["err_t"]
        out[f"{source}_ratio_err_f"] = out[source]["err_f"] / out["direct"]["err_f"]
    return out


def machine() -> dict:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor())  # fmt: skip
    when = subprocess.run(["date"], capture_output=True, text=True).stdout.strip()
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average": os.getloadavg(), "python": platform.python_version(),
            "opencv": cv2.__version__, "date": when}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--policy", default="default")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_camera.json"))
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    results = {"date": date.today().isoformat(), "machine": machine()}
    results["detection"] = detection(300 if args.quick else 1500)
    tqdm.write(json.dumps(results["detection"]))
    seeds, steps = ([0, 1], 300) if args.quick else ([0, 1, 2, 3, 4], 1500)
    diagnostics = ("camera_eo", "camera_nodither")
    results["loop_3_fish"] = full_loop(seeds, steps, 3, 70.0, "equilateral", args.policy, diagnostics)
    tqdm.write(json.dumps(results["loop_3_fish"]))
    results["loop_3_fish_classical"] = full_loop(seeds, steps, 3, 70.0, "equilateral", "classical")
    tqdm.write(json.dumps(results["loop_3_fish_classical"]))
    results["loop_10_fish"] = full_loop(seeds[:3], steps, 10, 80.0, "equal", args.policy)
    tqdm.write(json.dumps(results["loop_10_fish"]))
    kept, skipped = physical_seeds(3, 10, 80.0, "equal")
    results["loop_10_fish_apart"] = {
        **full_loop(kept, steps, 10, 80.0, "equal", args.policy),
        "seeds_with_overlapping_starts_skipped": len(skipped),
    }
    results["machine"]["load_average_end"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
