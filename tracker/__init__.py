"""tracker: turns overhead-camera detections into each fish's observations (filterpy; not built yet).

It will compute observations with `simhub.observation.observe`, the one observation code.
"""
