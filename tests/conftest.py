"""Shared test settings: hypothesis profile sized for a 2-core CI machine."""

import simhub.determinism  # noqa: F401, I001 - first: numpy's AVX-512 kernels off before anything imports numpy
from hypothesis import HealthCheck, settings

settings.register_profile("ci", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci")

from procs import procs, swarm  # noqa: E402, F401 - the shared fixtures (tests/procs.py)
