"""Pixels to detections: the synthetic camera, the calibration, the detector and `shoal camera` on real files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from shoal.cli import main  # noqa: E402
from simhub.errors import ShoalError  # noqa: E402
from simhub.render import Markings, SyntheticCamera, VideoSettings, pool_corners_px  # noqa: E402
from tracker.camera.calibration import fit_calibration, load_calibration  # noqa: E402
from tracker.camera.detect import Detector  # noqa: E402
from tracker.camera.node import CameraNode, decode_image, read_compressed_image  # noqa: E402

POOL = (300.0, 200.0)


def ring(n: int, radius_cm: float = 75.0, turn: float = 0.3, headings=None):
    """n fish on a circle about the pool centre, heading along it (or as given)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False) + turn
    xy = np.stack([150 + radius_cm * np.cos(a), 100 + radius_cm * np.sin(a)], axis=-1)
    return xy, (a + np.pi / 2 if headings is None else np.asarray(headings))


def camera_and_detector(**settings):
    s = VideoSettings(**{"occlusion_rate": 0.0, **settings})
    cam = SyntheticCamera(s, seed=3)
    return cam, Detector(fit_calibration(pool_corners_px(s), POOL, s.resolution))


def matched(blobs, xy):
    """For each true fish, the nearest detection within 10 cm (or None)."""
    out = []
    for p in xy:
        d = [math.dist((b.x_cm, b.y_cm), p) for b in blobs]
        j = int(np.argmin(d)) if d else -1
        out.append(blobs[j] if d and d[j] < 10 else None)
    return out


def angle_error(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("lighting", [0.0, 0.6])
def test_the_detector_finds_each_fish_within_half_a_centimetre_with_its_heading_either_way_round(lighting):
    cam, detector = camera_and_detector(lighting_gradient=lighting)
    rng = np.random.default_rng(1)
    xy, heading = ring(10, headings=rng.uniform(-np.pi, np.pi, 10))  # any heading: the marker must pick the end
    blobs = detector.detect(cam.render(0, xy, heading))
    assert len(blobs) == 10
    for blob, p, h in zip(matched(blobs, xy), xy, heading, strict=True):
        assert blob is not None
        assert math.dist((blob.x_cm, blob.y_cm), p) < 0.5
        assert angle_error(blob.heading_rad, h) < 0.05
        assert 0.5 < blob.confidence <= 1.0


def test_a_frame_is_a_pure_function_of_the_seed_and_the_step():
    cam, _ = camera_and_detector(resolution=(320, 180), occlusion_rate=1.0)
    xy, heading = ring(4)
    assert np.array_equal(cam.render(7, xy, heading), cam.render(7, xy, heading))
    assert not np.array_equal(cam.render(7, xy, heading), cam.render(8, xy, heading))  # the noise moves


def test_a_fish_under_the_occluder_is_hidden_and_not_detected():
    cam, detector = camera_and_detector(occlusion_rate=1.0, occluder_radius_cm=(30.0, 30.0))
    step = next(k for k in range(200) if cam.occluder(k) is not None)
    occ = cam.occluder(step)
    xy = np.array([occ.centre_cm, [occ.centre_cm[0] + 100 if occ.centre_cm[0] < 150 else occ.centre_cm[0] - 100,
                                   occ.centre_cm[1]]])  # fmt: skip
    heading = np.array([0.0, 0.0])
    assert cam.hidden(step, xy, heading).tolist() == [True, False]
    blobs = detector.detect(cam.render(step, xy, heading))
    assert [b is not None for b in matched(blobs, xy)] == [False, True]
    last = step + cam.settings.occlusion_frames - 1
    assert cam.occluder(last) == occ and (step == 0 or cam.occluder(step - 1) is None)  # it stays its 15 frames


def test_two_fish_touching_nose_to_tail_are_told_apart():
    cam, detector = camera_and_detector()
    m = Markings()
    xy = np.array([[120.0, 100.0], [120.0 + m.body_length_cm + 0.3, 100.0]])
    heading = np.array([0.0, 0.0])
    grey = cv2.cvtColor(cam.render(0, xy, heading), cv2.COLOR_BGR2GRAY)
    _, labels = cv2.connectedComponents(detector.body_mask(grey))
    assert len(np.unique(labels)) == 2  # one blob (and the floor): they touch in the image
    found = matched(detector.detect(grey), xy)
    assert all(b is not None for b in found)
    assert all(math.dist((b.x_cm, b.y_cm), p) < 2.0 for b, p in zip(found, xy, strict=True))


def test_two_fish_crossing_each_other_are_each_found_at_their_own_marker():
    cam, detector = camera_and_detector()
    xy = np.array([[150.0, 100.0], [152.0, 104.0]])  # an X: the bodies overlap in the middle, the discs show
    heading = np.array([0.5, 2.3])
    assert cam.hidden(0, xy, heading).all()  # no camera sees them whole
    found = matched(detector.detect(cam.render(0, xy, heading)), xy)
    assert all(b is not None for b in found)
    for b, p, h in zip(found, xy, heading, strict=True):
        assert math.dist((b.x_cm, b.y_cm), p) < 1.0 and angle_error(b.heading_rad, h) < 0.05


def test_fish_overlapping_each_other_are_hidden():
    cam, _ = camera_and_detector()
    xy = np.array([[150.0, 100.0], [155.0, 103.0], [60.0, 60.0]])
    assert cam.hidden(0, xy, np.array([0.0, 1.0, 0.0])).tolist() == [True, True, False]


def test_the_calibration_maps_the_corners_to_the_pool_and_measures_a_misplaced_mark(tmp_path):
    s = VideoSettings()
    corners = pool_corners_px(s)
    cal = fit_calibration(corners, POOL, s.resolution)
    assert np.allclose(cal.to_pool(corners), [[0, 0], [300, 0], [300, 200], [0, 200]], atol=1e-6)
    assert cal.reprojection_rms_px < 1e-3
    centre_px = cal.to_image(np.array([150.0, 100.0]))
    off = fit_calibration(corners, POOL, s.resolution, [((150.0, 100.0), tuple(centre_px + [6.0, 0.0]))])
    assert 0.5 < off.reprojection_rms_px < 6.0  # five points, one 6 px off: the error shows
    cal.save(tmp_path / "cal.json")
    again = load_calibration(tmp_path / "cal.json")
    assert np.allclose(again.pixel_to_pool, cal.pixel_to_pool) and again.image_size_px == s.resolution


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_calibrate_with_corners_in_a_line_is_a_one_line_error(tmp_path, capsys):
    image = tmp_path / "pool.png"
    cv2.imwrite(str(image), np.full((360, 640, 3), 200, np.uint8))
    code = main(["camera", "calibrate", str(image), "--corners", "10,10", "100,100", "200,200", "300,300",
                 "-o", str(tmp_path / "cal.json")])  # fmt: skip
    assert code == 2
    assert "in a line" in one_error_line(capsys)
    assert not (tmp_path / "cal.json").exists()


def test_calibrate_writes_a_file_that_the_camera_reads_and_reports_the_error(tmp_path, capsys):
    image = tmp_path / "pool.png"
    cam, _ = camera_and_detector(resolution=(640, 360))
    cv2.imwrite(str(image), cam.render(0, *ring(3)))
    assert main(["camera", "calibrate", str(image), "--corners", "synthetic", "-o", str(tmp_path / "c.json"),
                 "--check", str(tmp_path / "check.png")]) == 0  # fmt: skip
    assert "reprojection RMS 0.00 px" in capsys.readouterr().out
    assert load_calibration(tmp_path / "c.json").image_size_px == (640, 360)
    assert cv2.imread(str(tmp_path / "check.png")).shape == (360, 640, 3)


def calibration_text(homography, corners) -> str:
    return json.dumps({"type": "shoal.CameraCalibration", "version": 1, "image_size_px": [640, 360],
                       "pool_size_cm": [300, 200], "pixel_to_pool": homography, "corners_px": corners})  # fmt: skip


@pytest.mark.parametrize(
    "content, expected",
    [
        (None, "does not exist"),
        ("{not json", "not readable JSON"),
        (json.dumps({"type": "other"}), "is not a shoal.CameraCalibration"),
        (calibration_text(np.eye(3).tolist(), [[0, 0], [100, 100], [200, 200], [300, 300]]), "in a line"),
        (calibration_text([[1, 2, 0], [2, 4, 0], [0, 0, 0]], [[0, 0], [100, 0], [100, 100], [0, 100]]), "degenerate"),
    ],
)
def test_a_missing_or_unusable_calibration_file_is_a_one_line_error(tmp_path, capsys, content, expected):
    path = tmp_path / "cal.json"
    if content is not None:
        path.write_text(content)
    video = tmp_path / "v.avi"
    video.write_bytes(b"not read: the calibration fails first")
    assert main(["camera", "--video", str(video), "--calibration", str(path), "-o", str(tmp_path / "f.jsonl")]) == 2
    line = one_error_line(capsys)
    assert line.startswith("shoal camera: error: calibration file") and expected in line


@pytest.mark.parametrize("content", [None, b"", b"\x00\x01 not a video at all" * 100])
def test_a_video_that_cannot_be_opened_is_a_one_line_error(tmp_path, capsys, content):
    s = VideoSettings(resolution=(640, 360))
    fit_calibration(pool_corners_px(s), POOL, s.resolution).save(tmp_path / "c.json")
    video = tmp_path / "v.mp4"
    if content is not None:
        video.write_bytes(content)
    code = main(["camera", "--video", str(video), "--calibration", str(tmp_path / "c.json"),
                 "-o", str(tmp_path / "f.jsonl")])  # fmt: skip
    assert code == 2
    line = one_error_line(capsys)
    assert str(video) in line and ("cannot open" in line or "does not exist" in line or "no frame" in line)


def test_a_video_written_by_the_synthetic_camera_replays_to_detections_of_every_fish(tmp_path, capsys):
    video = tmp_path / "pool.avi"
    s = VideoSettings(resolution=(640, 360), occlusion_rate=0.0, video_file=str(video))
    cam = SyntheticCamera(s, seed=0)
    poses = []
    for k in range(6):
        xy, heading = ring(4, turn=0.05 * k)
        cam.frame(k, {i: (xy[i], heading[i]) for i in range(4)}, 1.0 + k)
        poses.append(xy)
    cam.close()
    fit_calibration(pool_corners_px(s), POOL, s.resolution).save(tmp_path / "c.json")
    out = tmp_path / "frames.jsonl"
    assert main(["camera", "--video", str(video), "--calibration", str(tmp_path / "c.json"), "-o", str(out)]) == 0
    frames = [json.loads(line) for line in out.read_text().splitlines()]
    assert [f["frame"] for f in frames] == list(range(6))
    for frame, xy in zip(frames, poses, strict=True):
        assert len(frame["detections"]) == 4
        for p in xy:
            assert min(math.dist((d["x_cm"], d["y_cm"]), p) for d in frame["detections"]) < 1.5


def test_an_image_on_the_wire_is_a_foxglove_compressed_image_and_bad_bytes_are_refused():
    cam, detector = camera_and_detector(resolution=(640, 360))
    xy, heading = ring(3)
    put = cam.frame(12, {i: (xy[i], heading[i]) for i in range(3)}, 1700000000.25)
    assert json.loads(put["attachment"]) == {"frame": 12}
    data, fmt = read_compressed_image(put["payload"])
    assert fmt == "jpeg" and data[:2] == b"\xff\xd8"
    frame = CameraNode(detector).on_image(12, decode_image(put["payload"]))
    assert frame.frame == 12 and len(frame.detections) == 3
    for bad in (b"", put["payload"][:-5], b"\x12\xff\xff\xff\xff\x0f", b"\x0b", b"\x12\x03abc"):
        with pytest.raises(ValueError):
            decode_image(bad)


def test_frames_of_another_size_than_the_calibration_are_refused():
    _, detector = camera_and_detector(resolution=(640, 360))
    with pytest.raises(ShoalError, match="640x360"):
        detector.detect(np.zeros((720, 1280), np.uint8))


def test_the_camera_node_drops_and_counts_bad_images_on_the_wire_and_detects_the_good_one():
    import queue
    import threading

    from shoal.launch import free_endpoint
    from simhub.render import image_key
    from simhub.wire.keys import Keys
    from simhub.wire.messages import CameraFrame
    from simhub.wire.session import open_session, zenoh_config
    from tracker.camera.node import CameraLoop

    cam, detector = camera_and_detector(resolution=(640, 360))
    xy, heading = ring(3)
    good = cam.frame(5, {i: (xy[i], heading[i]) for i in range(3)}, 1.0)
    other_size = SyntheticCamera(VideoSettings(resolution=(320, 180), occlusion_rate=0.0)).frame(6, {}, 1.0)
    frames: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    with open_session(zenoh_config("peer", listen=[free_endpoint()]), "test") as session:
        sub = session.declare_subscriber(Keys().detections, lambda s: frames.put(s.payload.to_bytes()))
        loop = CameraLoop(session, CameraNode(detector))
        runner = threading.Thread(target=loop.run_images, args=(stop,))
        runner.start()
        try:
            for _ in range(200):  # until the loop's subscriber is declared
                if loop.subscribers:
                    break
                stop.wait(0.01)
            key = image_key("shoal")
            session.put(key, b"\x00 not an image", attachment=b'{"frame": 1}')
            session.put(key, good["payload"], attachment=b"not json")
            session.put(key, other_size["payload"], attachment=other_size["attachment"])
            session.put(key, good["payload"], attachment=good["attachment"])
            frame = CameraFrame.decode(frames.get(timeout=10))
        finally:
            stop.set()
            runner.join(10)
            loop.close()
            sub.undeclare()
    assert frame.frame == 5 and len(frame.detections) == 3
    assert loop.published == 1 and loop.rejects.counts() == {"image": 2, "size": 1}
