"""The real pool's camera end: `shoal camera` (pixels to detections) and `shoal camera calibrate` (tracker.camera)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shoal.cli import default_of, log_setup
from simhub.errors import ShoalError


def _pair(text: str) -> tuple[float, float]:
    try:
        u, v = (float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers U,V, got {text!r}") from None
    return u, v


def _mark(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    cm, sep, px = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected X_CM,Y_CM=U_PX,V_PX, got {text!r}")
    return _pair(cm), _pair(px)


def add_parsers(sub) -> None:
    """`shoal camera` and its `calibrate` subcommand."""
    from shoal.commands.runtime import connect_options
    from simhub.render import Markings
    from tracker.camera.detect import DetectorConfig

    cam = sub.add_parser("camera", help="overhead camera: robots in video frames to detections (docs/camera.md)")
    source = cam.add_mutually_exclusive_group()
    source.add_argument("--video", help="a video file (a camera that can be replayed)")
    source.add_argument("--device", type=int, help="a camera device number (OpenCV's, e.g. 0 for /dev/video0)")
    source.add_argument("--images", action="store_true",
                        help="images on NAMESPACE/camera/image (`shoal hub --output video`)")  # fmt: skip
    cam.add_argument("--calibration", help="calibration file from `shoal camera calibrate`")
    cam.add_argument("--fast", action="store_true", help="a video file as fast as it is read, not at its frame rate")
    cam.add_argument("--first-frame", type=int, default=0, help="frame index of a video's first frame (default 0)")
    cam.add_argument("-o", "--output", help="offline: write the frames (JSON lines of shoal.CameraFrame) here")
    cam.add_argument("--summary", help="write the stop summary (JSON) to this file")
    cam.add_argument("--dark-ratio", type=float, default=default_of(DetectorConfig, "dark_ratio"),
                     help="body pixels are darker than this fraction of the floor (default %(default)g)")  # fmt: skip
    cam.add_argument("--centre-offset", type=float, default=default_of(DetectorConfig, "centre_offset_cm"),
                     help="the robot's reference point lies this far ahead of the dark body's centre, cm")  # fmt: skip
    for name, what in (("body_length_cm", "dark body length"), ("body_width_cm", "dark body width"),
                       ("marker_diameter_cm", "white head disc diameter"),
                       ("marker_offset_cm", "disc centre ahead of the body centre")):  # fmt: skip
        flag = "--" + name.removesuffix("_cm").replace("_", "-")
        cam.add_argument(flag, type=float, default=default_of(Markings, name), help=f"{what}, cm (default %(default)g)")
    connect_options(cam)
    cam.set_defaults(func=cmd_camera)

    csub = cam.add_subparsers(dest="camera_command", metavar="calibrate")
    cal = csub.add_parser("calibrate", help="fit the pixel-to-pool homography from the pool's corners")
    cal.add_argument("image", nargs="?", help="an image of the pool from this camera (or a video: its first frame)")
    cal.add_argument("--corners", nargs="+", required=True, metavar="U,V",
                     help="the pool corners in pixels, in the order (0,0) (W,0) (W,H) (0,H) of the pool frame; "
                     "or 'synthetic': the synthetic camera's (`shoal hub --output video`) at this size")  # fmt: skip
    cal.add_argument("--point", type=_mark, action="append", metavar="X,Y=U,V",
                     help="a known mark on the floor: pool cm = pixels (repeatable; measures the error)")  # fmt: skip
    cal.add_argument("--pool", type=float, nargs=2, metavar=("W", "H"), help="pool size in cm (default the model's)")
    cal.add_argument("--resolution", help="with --corners synthetic and no IMAGE: the image size WIDTHxHEIGHT")
    cal.add_argument("-o", "--output", required=True, help="calibration file to write (JSON)")
    cal.add_argument("--check", help="also write the image with the fitted pool outline and a 50 cm grid drawn on it")
    cal.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit, check and write the calibration; report the reprojection error."""
    import cv2
    import numpy as np

    from simhub.config import ModelConfig
    from simhub.render import VideoSettings, pool_corners_px, resolution_arg
    from tracker.camera.calibration import fit_calibration

    image = _first_image(args.image) if args.image else None
    if image is None:
        if args.corners != ["synthetic"] or not args.resolution:
            raise ShoalError("give IMAGE (a frame of the camera), or --corners synthetic --resolution WIDTHxHEIGHT")
        w, h = resolution_arg(args.resolution)
        if args.check:
            raise ShoalError("--check draws on IMAGE: give one")
    else:
        h, w = image.shape[:2]
    model = ModelConfig()
    pool = tuple(args.pool) if args.pool else (model.pool_width_cm, model.pool_height_cm)
    if args.corners == ["synthetic"]:
        corners = pool_corners_px(VideoSettings(resolution=(w, h)), model)
    else:
        try:
            corners = np.array([_pair(c) for c in args.corners])
        except argparse.ArgumentTypeError as e:
            raise ShoalError(f"--corners: {e}") from None
        if corners.shape != (4, 2):
            raise ShoalError(f"--corners expects four U,V pixel corners (or 'synthetic'), got {len(corners)}")
    cal = fit_calibration(corners, pool, (w, h), args.point)
    cal.save(args.output)
    exact = " (an exact fit: four points; add --point marks to measure the error)" if cal.points == 4 else ""
    print(f"calibration written to {args.output}: {w}x{h}, {cal.points} points, reprojection RMS "
          f"{cal.reprojection_rms_px:.2f} px = {cal.reprojection_rms_px / cal.px_per_cm:.2f} cm{exact}, "
          f"{cal.px_per_cm:.2f} px/cm")  # fmt: skip
    if args.check:
        outline = cal.to_image(np.array([[0, 0], [pool[0], 0], [pool[0], pool[1]], [0, pool[1]]]))
        cv2.polylines(image, [np.round(outline).astype(np.int32)], True, (0, 0, 255), 2, cv2.LINE_AA)
        for x in np.arange(50.0, pool[0], 50.0):
            ends = np.round(cal.to_image(np.array([[x, 0.0], [x, pool[1]]]))).astype(np.int32)
            cv2.line(image, tuple(ends[0]), tuple(ends[1]), (0, 160, 255), 1, cv2.LINE_AA)
        for y in np.arange(50.0, pool[1], 50.0):
            ends = np.round(cal.to_image(np.array([[0.0, y], [pool[0], y]]))).astype(np.int32)
            cv2.line(image, tuple(ends[0]), tuple(ends[1]), (0, 160, 255), 1, cv2.LINE_AA)
        if not cv2.imwrite(args.check, image):
            raise ShoalError(f"cannot write the check image {args.check!r}")
    return 0


def _first_image(path: str):
    """An image file, or the first frame of a video file; a one-line ShoalError if it is neither."""
    import cv2

    from tracker.camera.node import open_video

    if not Path(path).is_file():
        raise ShoalError(f"image {path!r} does not exist")
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is not None:
        return image
    try:
        capture = open_video(path)
    except ShoalError:
        raise ShoalError(f"{path!r} is neither an image nor a video OpenCV can read") from None
    ok, image = capture.read()
    capture.release()
    if not ok:
        raise ShoalError(f"video {path!r} gave no frame to calibrate on")
    return image


def cmd_camera(args: argparse.Namespace) -> int:
    """Detect robots in every frame and publish (or write) the detections."""
    from simhub.render import Markings
    from tracker.camera.calibration import load_calibration
    from tracker.camera.detect import Detector, DetectorConfig
    from tracker.camera.node import CameraLoop, CameraNode, open_video, track_video

    if args.video is None and args.device is None and not args.images:
        raise ShoalError("give a source: --video FILE, --device N or --images (or `shoal camera calibrate`)")
    if not args.calibration:
        raise ShoalError("--calibration FILE is required (make one with `shoal camera calibrate IMAGE --corners ...`)")
    log_setup()
    markings = Markings(args.body_length, args.body_width, args.marker_diameter, args.marker_offset)
    config = DetectorConfig(markings, args.dark_ratio, centre_offset_cm=args.centre_offset)
    node = CameraNode(Detector(load_calibration(args.calibration), config))
    source = args.video if args.video is not None else args.device
    if args.output:
        if args.images:
            raise ShoalError("-o writes the frames of a --video or --device; --images come over Zenoh")
        with open(args.output, "w") as out:
            for frame in track_video(node, source, args.first_frame):
                out.write(frame.encode().decode() + "\n")
        summary = node.summary()
        print(f"{summary['frames']} frames, {summary['detections']} detections written to {args.output}",
              file=sys.stderr)  # fmt: skip
    else:
        from shoal.process import stop_event
        from simhub.wire.session import client_session

        stop = stop_event()
        capture = None if args.images else open_video(source)  # a source that will not open fails before Zenoh
        with client_session(args.connect, "shoal camera", args.config) as session:
            loop = CameraLoop(session, node, args.namespace)
            try:
                if args.images:
                    loop.run_images(stop)
                else:
                    loop.run_video(capture, source, stop, args.fast, args.first_frame)
            finally:
                loop.close()
            summary = loop.summary()
        print(f"camera stopped: {json.dumps(summary)}", flush=True)
    if args.summary:
        Path(args.summary).write_text(json.dumps(summary) + "\n")
    return 0
