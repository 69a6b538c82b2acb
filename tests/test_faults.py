"""Faults across real processes: kill -9 an agent or the hub, and the swarm stops safely and resumes."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

from procs import SHOAL, Lines, wait_until

from simhub.wire.messages import FishAction, SwarmState
from simhub.wire.session import client_session


def _watch(session, key, cls):
    items, cond = [], threading.Condition()

    def on_sample(sample):
        with cond:
            items.append((time.monotonic(), cls.decode(sample.payload.to_bytes())))
            cond.notify_all()

    session.declare_subscriber(key, on_sample)
    return items, cond


def test_a_killed_agent_is_noticed_stopped_in_place_and_resumes_when_restarted(swarm):
    endpoint, start = swarm
    start("hub", "--connect", endpoint, "--min-fish", "3", "--mode", "realtime", "--on-leave", "stop")
    agents = [start("agent", "--id", str(i), "--policy", "classical", "--connect", endpoint) for i in range(3)]
    with client_session(endpoint, "test") as session:
        states, cond = _watch(session, "shoal/swarm/state", SwarmState)
        gone = threading.Event()
        gone_at = []
        session.liveliness().declare_subscriber(
            "shoal/fish/1/alive",
            lambda s: (gone_at.append(time.monotonic()), gone.set()) if str(s.kind).endswith("DELETE") else None,
        )
        with cond:
            assert cond.wait_for(lambda: any(s.step > 10 for _, s in states), timeout=30)
        killed_at = time.monotonic()
        os.kill(agents[1].popen.pid, signal.SIGKILL)
        assert gone.wait(5)
        assert gone_at[0] - killed_at < 1.0  # liveliness: the router sees the connection close
        with cond:
            assert cond.wait_for(lambda: any(t > gone_at[0] + 0.3 for t, _ in states), timeout=10)
        stopped = [s for t, s in states if t > gone_at[0] + 0.3][-1]
        assert stopped.fish == [0, 1, 2] and stopped.action[1] == -1 and stopped.action[0] != -1
        xy_stopped = stopped.xy_cm[1]
        start("agent", "--id", "1", "--policy", "classical", "--connect", endpoint)
        with cond:
            assert cond.wait_for(lambda: states[-1][1].action is not None and states[-1][1].action[1] != -1, timeout=20)
        back = states[-1][1].step
        with cond:  # the action of step k moves the fish in the state of step k + 1
            assert cond.wait_for(lambda: states[-1][1].step >= back + 3, timeout=10)
        resumed = states[-1][1]
        assert resumed.fish == [0, 1, 2] and resumed.xy_cm[1] != xy_stopped


def test_a_killed_hub_leaves_the_fish_stopped_and_a_new_hub_takes_over(swarm):
    endpoint, start = swarm
    hub = start("hub", "--connect", endpoint, "--min-fish", "2", "--mode", "realtime")
    for i in range(2):
        start("agent", "--id", str(i), "--policy", "classical", "--connect", endpoint, "--watchdog", "0.3")
    with client_session(endpoint, "test") as session:
        actions, cond = _watch(session, "shoal/fish/0/action", FishAction)
        with cond:
            assert cond.wait_for(lambda: sum(a.source == "policy" for _, a in actions) > 10, timeout=30)
        killed_at = time.monotonic()
        os.kill(hub.popen.pid, signal.SIGKILL)
        with cond:
            assert cond.wait_for(lambda: any(a.source == "watchdog" for _, a in actions), timeout=5)
        first_safe = next(t for t, a in actions if a.source == "watchdog")
        assert first_safe - killed_at < 0.3 + 0.5  # the watchdog period plus its polling slack
        start("hub", "--connect", endpoint, "--min-fish", "2", "--mode", "realtime", "--seed", "9")
        with cond:
            assert cond.wait_for(lambda: any(t > first_safe and a.source == "policy" for t, a in actions), timeout=30)


def test_launch_respawn_restarts_a_killed_agent():
    launcher = subprocess.Popen(
        [*SHOAL, "launch", "--fish", "3", "--policy", "classical", "--mode", "realtime", "--duration", "10",
         "--respawn", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip

    def agent_pids():
        try:
            kids = [int(c) for c in open(f"/proc/{launcher.pid}/task/{launcher.pid}/children").read().split()]
        except FileNotFoundError:
            return []
        return [c for c in kids if " agent " in open(f"/proc/{c}/cmdline").read().replace("\0", " ")]

    log = Lines(launcher.stderr)
    log.wait_line("running realtime with 3 fish", 30)  # every agent is in the pool and the hub steps
    wait_until(lambda: len(agent_pids()) == 3, 10, "three agent processes")
    os.kill(agent_pids()[1], signal.SIGKILL)
    launcher.wait(60)
    out, err = launcher.stdout.read(), log.text()
    assert launcher.returncode == 0, err[-2000:]
    summary = json.loads(out)
    assert summary["restarts"] == {"1": 1}
    assert "controller is back" in err


def test_the_formation_keeps_swimming_through_a_slow_lossy_wire():
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    from bench_wire import run

    result = run(delay_s=0.04, loss=0.05, seconds=12.0)
    assert result["steps"] >= 12 * 25 * 0.9  # the hub kept its clock
    assert "dropped" in result["relay"] and result["missing_action_fraction"] < 0.25
    assert result["steady"]["err_t_rms"] < 20.0  # still on its way to the circle, not lost
