"""The worker processes of a training command: spawned fresh, one a core, and gone when the command is."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal the kernel sends a process when its parent exits."""


def spawn_pool(max_workers: int) -> ProcessPoolExecutor:
    """A pool of `max_workers` fresh (spawned) processes that end with the process that made them.

    Without it, a command killed from outside (SIGTERM, SIGKILL, a closed terminal) leaves its workers training on:
    each finishes its run and takes the next queued one, on the cores the next command needs."""
    return ProcessPoolExecutor(max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_end_with_parent, initargs=(os.getpid(),))  # fmt: skip


def _end_with_parent(parent_pid: int) -> None:
    """In a worker: ask the kernel for SIGTERM when the parent exits (Linux), and end now if it already has."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent_pid:
        os._exit(1)
