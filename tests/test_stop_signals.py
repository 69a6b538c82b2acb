"""SIGTERM and SIGINT stop a shoal process even when they land where a Python signal handler would deadlock."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import pytest

CHILD = textwrap.dedent(
    """
    import sys, time
    from shoal.process import stop_event

    stop = stop_event()
    print("ready", flush=True)
    with stop._cond:  # the lock Event.wait holds for a few bytecodes: a signal that lands there once hung a recorder
        time.sleep(1.5)
    print("stopped" if stop.wait(10) else "not stopped", flush=True)
    """
)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_signal_that_lands_while_the_event_s_lock_is_held_still_stops_the_process(sig):
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        child.send_signal(sig)
        out, _ = child.communicate(timeout=20)  # with the event set inside the handler this never returns
    finally:
        child.kill()
    assert out.strip() == "stopped" and child.returncode == 0


def test_another_signal_with_a_python_handler_does_not_stop_it():
    handler = "stop = stop_event()\nimport signal\nsignal.signal(signal.SIGUSR1, lambda *_: None)"
    code = CHILD.replace("stop = stop_event()", handler)
    code = code.replace("time.sleep(1.5)", "time.sleep(0.5)").replace("stop.wait(10)", "stop.wait(1.5)")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        child.send_signal(signal.SIGUSR1)  # its number reaches the same wakeup pipe
        out, _ = child.communicate(timeout=20)
    finally:
        child.kill()
    assert out.strip() == "not stopped"
