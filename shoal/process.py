"""What every shoal process does about its own life: stop cleanly on SIGINT/SIGTERM, and die with its launcher."""

from __future__ import annotations

import os
import signal
import sys
import threading

PARENT_ENV = "SHOAL_PARENT_PID"
"""Set by the launcher for every child: the child asks the kernel for SIGTERM when the launcher dies."""


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set `stop` (only the main thread can install handlers; elsewhere nothing happens)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())


def die_with_parent() -> None:
    """In a child of the launcher: ask Linux for SIGTERM when the launcher dies (no orphans)."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # the launcher died before the request was in place
        os.kill(os.getpid(), signal.SIGTERM)


def stop_event() -> threading.Event:
    """An Event set by SIGINT/SIGTERM, and by the parent-death request of a launched child."""
    stop = threading.Event()
    install_stop_signals(stop)
    die_with_parent()
    return stop
