"""One copy of a policy's weights for every fish process of a host: arrays mapped read-only from a shared file.

A fish process keeps its network's float64 weights (282 KB for the shipped default's six streams) and acts
on cold caches: ten agents on two cores each bring their own copy back into a core's cache every step
(docs/benchmarks.md, *The Zenoh runtime*). Mapped from one file, the copies are the same physical pages, so
the cache lines one agent loaded serve the next. The file is named by a digest of the arrays' shapes and
bytes, written once (atomically) into a folder of the user's own, and checked against the arrays before use:
the values, and so every action, are those of the private copy, bit for bit.
"""

from __future__ import annotations

import hashlib
import mmap
import os
import tempfile
from pathlib import Path

import numpy as np

ALIGN_BYTES = 64
"""Each array starts on a cache line of the file."""


def weights_folder() -> Path:
    """Where shared weight files live: `SHOAL_WEIGHTS_DIR`, else a folder of this user's under the temp folder."""
    folder = os.environ.get("SHOAL_WEIGHTS_DIR")
    return Path(folder) if folder else Path(tempfile.gettempdir()) / f"shoal-weights-{os.getuid()}"


def _layout(arrays: list[np.ndarray]) -> tuple[list[int], int]:
    """Each array's byte offset in the file (cache-line aligned) and the file's size."""
    offsets, end = [], 0
    for a in arrays:
        start = -(-end // ALIGN_BYTES) * ALIGN_BYTES
        offsets.append(start)
        end = start + a.nbytes
    return offsets, end


def shared_arrays(arrays: list[np.ndarray], folder: Path | None = None) -> list[np.ndarray]:
    """Read-only copies of float64 `arrays` mapped from the file every process with the same arrays maps."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in arrays]
    digest = hashlib.sha256()
    for a in arrays:
        digest.update(repr(a.shape).encode())
        digest.update(a.tobytes())
    folder = Path(folder) if folder is not None else weights_folder()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = folder / f"{digest.hexdigest()[:40]}.f64"
    offsets, size = _layout(arrays)
    for attempt in range(2):
        if attempt or not path.is_file() or path.stat().st_size != size:  # none yet, or one that is not these arrays
            _write(path, arrays, offsets, size, replace=bool(attempt) or path.exists())
        with open(path, "rb") as f:
            try:
                mapped = mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ)
            except ValueError:  # shorter than these arrays: written again
                continue
        views = [np.ndarray(a.shape, np.float64, buffer=mapped, offset=o) for a, o in zip(arrays, offsets, strict=True)]
        if all(np.array_equal(v, a) for v, a in zip(views, arrays, strict=True)):
            return views
    raise OSError(f"shared weights file {path} does not hold the weights written to it")


def _write(path: Path, arrays: list[np.ndarray], offsets: list[int], size: int, replace: bool) -> None:
    """The file of `arrays` at `offsets`, written beside `path` and linked into place whole (readers see all or
    none). Agents started together all map the first one's file: a later one finds it there and keeps it, unless
    `replace` (the file there holds other bytes)."""
    data = bytearray(size)
    for a, o in zip(arrays, offsets, strict=True):
        data[o : o + a.nbytes] = a.tobytes()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        if replace:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                pass  # another process linked the same arrays first: map its file
    finally:
        Path(tmp).unlink(missing_ok=True)
