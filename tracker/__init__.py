"""tracker: overhead-camera detections to each fish's observations, so the same agents run in the real pool.

`tracker.tracker` filters (filterpy EKF per fish, association, coasting); `tracker.node` is the
process (observations by the model's own `simhub.observation.FormationObserver`); `tracker.files`
reads detections and start poses from files; `tracker.score` scores it against a simulated pool's truth.
"""

import simhub.determinism  # noqa: F401 - first: numpy's AVX-512 kernels off before numpy is imported
# isort: split
