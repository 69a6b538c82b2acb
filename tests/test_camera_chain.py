"""hub -> frames -> shoal camera -> tracker -> agents, every part a real process: the pool run with no real camera."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

cv2 = pytest.importorskip("cv2")

from procs import SHOAL  # noqa: E402

from replay.recording import read_recording  # noqa: E402
from simhub.render import VideoSettings, image_key, pool_corners_px  # noqa: E402
from tracker.camera.calibration import fit_calibration  # noqa: E402
from tracker.camera.node import decode_image  # noqa: E402

STEPS = 100


def test_the_hub_s_images_are_detected_tracked_and_acted_on_and_the_recording_shows_them(swarm, tmp_path):
    endpoint, start = swarm
    s = VideoSettings(resolution=(640, 360))
    calibration, video, recording = tmp_path / "cal.json", tmp_path / "pool.avi", tmp_path / "run.mcap"
    fit_calibration(pool_corners_px(s), (300.0, 200.0), s.resolution).save(calibration)
    net = ("--connect", endpoint)
    recorder = start("record", "-o", str(recording), *net)
    tracker = start("tracker", "--score", "--summary", str(tmp_path / "tracker.json"), *net)
    camera = start("camera", "--images", "--calibration", str(calibration), "--summary", str(tmp_path / "camera.json"),
                   *net)  # fmt: skip
    for p in (recorder, tracker, camera):
        assert p.ready.wait(30), p.lines[-5:]
    video_options = ("--output", "video", "--resolution", "640x360", "--video-file", str(video))
    hub = start("hub", *video_options, "--steps", str(STEPS), "--min-fish", "3", "--start-timeout", "60",
                "--summary", str(tmp_path / "hub.json"), *net)  # fmt: skip
    for i in range(3):
        start("agent", "--id", str(i), "--policy", "classical", *net)
    assert hub.popen.wait(180) == 0, hub.lines[-10:]
    for p in (camera, tracker, recorder):
        assert p.stop() == 0, p.lines[-5:]

    summary = json.loads((tmp_path / "hub.json").read_text())
    assert summary["steps"] == STEPS
    assert summary["missing_actions"] <= STEPS // 10  # the agents acted on what the camera saw (0 here)
    seen = json.loads((tmp_path / "camera.json").read_text())
    assert seen["frames"] == seen["published"] == STEPS and seen["rejected"] == {}
    assert seen["detections"] >= 3 * STEPS * 0.8  # three fish in most frames (an occluder may hide one)
    tracking = json.loads((tmp_path / "tracker.json").read_text())["tracking"]
    assert tracking["frames"] >= STEPS * 0.9 and tracking["id_switches"] == 0
    assert tracking["rmse_cm"] < 3.0  # against the true poses: the detections are in pool centimetres

    rec = read_recording(recording)
    images = [e for e in rec.entries if e.topic == image_key("shoal")]
    assert len(images) == STEPS and {e.schema for e in images} == {"foxglove.CompressedImage"}
    assert decode_image(images[-1].data).shape == (360, 640, 3)
    frames = [e.json() for e in rec.entries if e.schema == "shoal.CameraFrame"]
    assert [f["frame"] for f in frames] == list(range(STEPS))  # each image's frame index is the hub's step
    capture = cv2.VideoCapture(str(video))
    assert capture.get(cv2.CAP_PROP_FRAME_COUNT) == STEPS
    ok, first = capture.read()
    assert ok and first.shape == (360, 640, 3)
    capture.release()
    states = [e.json() for e in rec.entries if e.schema == "shoal.SwarmState"]
    last = states[-1]
    moved = [math.dist(a, b) for a, b in zip(states[0]["xy_cm"], last["xy_cm"], strict=True)]
    assert min(moved) > 10  # every fish swam


def test_launch_source_camera_runs_the_chain_with_the_synthetic_camera_s_calibration():
    """`shoal launch --source camera`: hub images -> shoal camera -> tracker -> agents, all by the launcher."""
    out = subprocess.run([*SHOAL, "launch", "--fish", "3", "--source", "camera", "--steps", "60", "--policy",
                          "classical", "--json"], capture_output=True, text=True, timeout=240)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    assert summary["steps"] == 60 and summary["missing_actions"] <= 6
    assert summary["tracking"]["frames"] >= 54 and summary["tracking"]["id_switches"] == 0
    assert summary["tracking"]["rmse_cm"] < 3.0 and summary["cpu_s"]["camera"] is not None
    assert "camera | camera stopped" in out.stderr
