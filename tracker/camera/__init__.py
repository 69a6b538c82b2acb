"""tracker.camera: pixels to detections (the real pool's overhead camera, or the synthetic one's images).

`calibration` maps pixels to pool centimetres (a homography fitted on the pool's corners);
`detect` finds each robot by its markings (simhub.render.Markings) in a frame; `node` reads
frames from a video file, a device or the swarm's image key and publishes `shoal.CameraFrame`.
"""
