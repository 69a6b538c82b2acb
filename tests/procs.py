"""Test helpers: `shoal` subprocesses whose output is kept and watched, waits with timeouts, a router fixture."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

from shoal.launch import free_endpoint

SHOAL = [sys.executable, "-m", "shoal"]


def wait_until(predicate: Callable[[], object], timeout_s: float, what: str = "the condition") -> None:
    """Poll `predicate` (for what no event exists, such as a process table) until it holds; fail after timeout_s."""
    deadline = time.monotonic() + timeout_s
    tick = threading.Event()
    while not predicate():
        assert time.monotonic() < deadline, f"timed out after {timeout_s:g} s waiting for {what}"
        tick.wait(0.05)


class Lines:
    """A text stream read line by line in a thread; `wait_line(text)` blocks until a line contains `text`."""

    def __init__(self, stream, on_line: Callable[[str], None] | None = None) -> None:
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._on_line = on_line
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            line = line.rstrip("\n")
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
            if self._on_line is not None:
                self._on_line(line)

    def wait_line(self, text: str, timeout: float = 15.0) -> str:
        """The first line containing `text`; fails after `timeout` s, showing the last lines."""
        with self._cond:
            found = self._cond.wait_for(lambda: next((x for x in self.lines if text in x), None), timeout=timeout)
            assert found, f"no line with {text!r} within {timeout} s; got: {self.lines[-10:]}"
            return found

    def text(self, timeout: float = 10.0) -> str:
        """Everything read, once the stream has ended."""
        self._thread.join(timeout)
        with self._cond:
            return "\n".join(self.lines)


class ShoalProc:
    """`python -m shoal ARGS` with its output lines kept; `ready` is set when it prints "... ready"."""

    def __init__(self, *args: str) -> None:
        self.popen = subprocess.Popen(
            [*SHOAL, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.ready = threading.Event()
        self.output = Lines(self.popen.stdout, self._watch_ready)

    def _watch_ready(self, line: str) -> None:
        if line.strip().endswith("ready"):
            self.ready.set()

    @property
    def lines(self) -> list[str]:
        """The output lines so far."""
        return self.output.lines

    def wait_line(self, text: str, timeout: float = 15.0) -> str:
        """The first output line containing `text` (see Lines.wait_line)."""
        return self.output.wait_line(text, timeout)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Signal it (SIGTERM by default) and wait; its exit code (killed if it does not stop within 20 s)."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            return self.popen.wait(20)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            return self.popen.wait()


@pytest.fixture
def procs():
    """`start(*args)`: a shoal subprocess, stopped (last first) after the test."""
    started: list[ShoalProc] = []

    def start(*args: str) -> ShoalProc:
        p = ShoalProc(*args)
        started.append(p)
        return p

    yield start
    for p in reversed(started):
        p.stop()


@pytest.fixture
def swarm(procs):
    """(endpoint, start): a router on its own loopback port and `start(*args)` for more; all stopped after."""
    endpoint = free_endpoint()
    assert procs("router", "--listen", endpoint).ready.wait(15)
    return endpoint, procs
