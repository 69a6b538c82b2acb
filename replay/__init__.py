"""replay: every message to MCAP and back — record, read, info, play, verify bit for bit, plot, recover, Foxglove.

Also F_s from recordings: the motion samples (`replay.fs_samples`) and their fit (`replay.fit_fs`, torch).
"""

import simhub.determinism  # noqa: F401 - first: numpy's AVX-512 kernels off before numpy is imported
# isort: split
