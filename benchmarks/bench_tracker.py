"""Tracker figures: accuracy and identity over 5 minutes of 10 fish, time per frame, and the Table III analogue.

    python benchmarks/bench_tracker.py          # about 4 min
    python benchmarks/bench_tracker.py --quick

(1) Offline, in one process: the classical controller swims 10 fish, the simulated camera
    sees them (10% missed, 2% false positives per fish per frame), the tracker follows.
(2) Table III analogue: real launches (router, hub, agents; plus tracker) of 3 fish on the
    paper's real-pool circle (R_C = 70 cm), shipped C2VDN policy, same seeds with direct
    observations and with the tracker in the loop.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.classical import ClassicalController  # noqa: E402
from shoal.launch import LaunchSettings, launch  # noqa: E402
from simhub import ModelConfig, Pool  # noqa: E402
from simhub.camera import CameraConfig, camera_frame  # noqa: E402
from simhub.formation import DEFAULT_RADIUS_CM, Formation  # noqa: E402
from simhub.wire.messages import CameraFrame, StartPoses  # noqa: E402
from tracker.node import TrackerNode  # noqa: E402
from tracker.score import rehearse  # noqa: E402


def offline(n: int, frames: int, camera: CameraConfig, seed: int = 0) -> dict:
    """Track n fish for `frames` frames; the tracking figures and the time per frame."""
    out, _ = rehearse(ClassicalController(), n, frames, camera, seed)
    # Time of the tracker's step alone, and of the whole frame (tracking + poses + observations) as the tracker
    # process does it, each on its own tracker over the same frames of a fresh run.
    pool = Pool(n, formation=Formation.make(n, DEFAULT_RADIUS_CM), seed=seed)
    pool.reset()
    ids, model = np.arange(n), ModelConfig()
    start = StartPoses(0, 0.0, ids.tolist(), pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist())
    bare, node = TrackerNode(), TrackerNode()
    bare.start(start)
    node.start(start)
    step_s, frame_s = [], []
    for k in range(min(frames, 2000)):
        detections, _ = camera_frame(seed, 0, k, ids, pool.xy_cm[0], pool.heading_rad[0], camera, model)
        t0 = time.perf_counter()
        bare.tracker.step(detections)
        t1 = time.perf_counter()
        node.on_frame(CameraFrame(k, 0.0, detections))
        step_s.append(t1 - t0)
        frame_s.append(time.perf_counter() - t1)
    out.update(
        fish=n,
        frames=frames,
        minutes=frames / 25 / 60,
        ratio=out["rmse_cm"] / out["raw_rmse_cm"],
        tracker_step_ms_median=float(np.median(step_s) * 1e3),
        frame_ms_median=float(np.median(frame_s) * 1e3),
        frame_ms_p99=float(np.percentile(frame_s, 99) * 1e3),
    )
    return out


def table3(seeds: list[int], steps: int, policy: str, heading_noise_rad: float = 0.1) -> dict:
    """Steady err_t / err_f (cm^2, mean over seeds) with direct observations and with the tracker in the loop."""
    rows: dict[str, list] = {"hub": [], "tracker": []}
    camera = ["--miss-rate", "0.05", "--false-positive-rate", "0.01", "--heading-noise", str(heading_noise_rad)]
    tracking = []
    for seed in tqdm(seeds, desc="table III"):
        for source in ("hub", "tracker"):
            settings = LaunchSettings(
                fish=3, policy=policy, steps=steps, seed=seed, radius_cm=70.0, slots="equilateral", source=source,
                hub_args=camera if source == "tracker" else [],
                tracker_args=["--heading-noise", str(heading_noise_rad)] if source == "tracker" else [],
            )  # fmt: skip
            summary = launch(settings, lambda _line: None)
            steady = next(r for r in summary["results"] if r["window"] == "steady")
            rows[source].append(steady)
            if source == "tracker":
                tracking.append(summary["tracking"])
    out = {}
    for source, values in rows.items():
        out[source] = {k: float(np.mean([v[k] for v in values])) for k in ("err_t", "err_f", "err_t_rms", "err_f_rms")}
        out[source]["per_seed"] = [{"err_t": v["err_t"], "err_f": v["err_f"]} for v in values]
    out["ratio_err_t"] = out["tracker"]["err_t"] / out["hub"]["err_t"]
    out["ratio_err_f"] = out["tracker"]["err_f"] / out["hub"]["err_f"]
    out["tracking"] = tracking
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--policy", default="default")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_tracker.json"))
    args = parser.parse_args()
    camera = CameraConfig(miss_rate=0.1, false_positive_rate=0.02)
    results = {
        "date": date.today().isoformat(),
        "offline_10_fish": offline(10, 1500 if args.quick else 7500, camera),
    }
    tqdm.write(json.dumps(results["offline_10_fish"]))
    seeds, steps = ([0, 1], 300) if args.quick else ([0, 1, 2, 3, 4], 1500)
    results["table3"] = table3(seeds, steps, args.policy, 0.1)
    results["table3_heading_0.03"] = table3(seeds, steps, args.policy, 0.03)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
