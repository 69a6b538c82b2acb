"""Test helpers: a `shoal` subprocess whose output is kept, and a router with a start-what-you-need fixture."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import pytest

from shoal.launch import free_endpoint

SHOAL = [sys.executable, "-m", "shoal"]


class ShoalProc:
    """`python -m shoal ARGS` with its output lines kept; `ready` is set when it prints "... ready"."""

    def __init__(self, *args: str) -> None:
        self.popen = subprocess.Popen([*SHOAL, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.ready = threading.Event()
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line)
            if line.strip().endswith("ready"):
                self.ready.set()

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Signal it (SIGTERM by default) and wait; its exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        return self.popen.wait(20)


@pytest.fixture
def swarm():
    """(endpoint, start): a router on its own loopback port and `start(*args)` for more; all stopped after."""
    procs: list[ShoalProc] = []
    endpoint = free_endpoint()

    def start(*args: str) -> ShoalProc:
        p = ShoalProc(*args)
        procs.append(p)
        return p

    assert start("router", "--listen", endpoint).ready.wait(15)
    yield endpoint, start
    for p in reversed(procs):
        p.stop()
