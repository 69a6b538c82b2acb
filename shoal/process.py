"""What every shoal process does about its own life: stop cleanly on SIGINT/SIGTERM, and die with its launcher."""

from __future__ import annotations

import os
import signal
import sys
import threading
import weakref

PARENT_ENV = "SHOAL_PARENT_PID"
"""Set by the launcher for every child: the child asks the kernel for SIGTERM when the launcher dies."""


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_stop_events: weakref.WeakSet[threading.Event] = weakref.WeakSet()
_wakeup: list[int] = []
"""The read end of the pipe Python's C-level signal handler writes each signal's number to (set_wakeup_fd)."""


def _watch_stop_signals(read_fd: int) -> None:
    """The thread that sets the stop events when SIGINT or SIGTERM arrives (never the interrupted main thread)."""
    while True:
        received = os.read(read_fd, 64)
        if not received:
            return
        if any(number in _STOP_SIGNALS for number in received):
            for stop in list(_stop_events):
                stop.set()


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set `stop` (only the main thread can install handlers; elsewhere nothing happens).

    The event is set from a thread of its own, not from a Python signal handler: a handler runs in the main thread
    between two bytecodes, and if those are inside `stop.wait()` (which holds the event's lock for a few of them),
    `stop.set()` there waits for that lock forever (cpython#126434; a recorder once hung on SIGTERM this way)."""
    if threading.current_thread() is not threading.main_thread():
        return
    _stop_events.add(stop)
    if not _wakeup:
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        _wakeup.append(read_fd)
        threading.Thread(target=_watch_stop_signals, args=(read_fd,), name="shoal-stop-signals", daemon=True).start()
    for sig in _STOP_SIGNALS:
        signal.signal(sig, _ignore_in_main_thread)


def _ignore_in_main_thread(signum, frame) -> None:
    """The Python-level handler: nothing (the wakeup pipe's thread sets the stop events)."""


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
