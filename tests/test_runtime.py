"""The Zenoh runtime across real processes on loopback: router, hub, one agent per fish, launcher.

Each test has its own router port, multicast scouting is off, and every wait is on an
event with a timeout.
"""

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from procs import SHOAL, Lines, ShoalProc, wait_until

from shoal.launch import free_endpoint
from simhub import run_episode
from simhub.core import join_pose
from simhub.wire.cpg import cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import FishAction, FishObservation, HubStatus, SwarmState
from simhub.wire.session import client_session

KEYS = Keys()


@pytest.fixture
def router(procs):
    endpoint = free_endpoint()
    procs("router", "--listen", endpoint).wait_line("router ready")
    return endpoint


class Watch:
    """A test-side session collecting every message on a key."""

    def __init__(self, session, key: str, cls) -> None:
        self.items: list = []
        self.cond = threading.Condition()

        def on_sample(sample) -> None:
            with self.cond:
                self.items.append(cls.decode(sample.payload.to_bytes()))
                self.cond.notify_all()

        self.sub = session.declare_subscriber(key, on_sample)

    def wait(self, predicate, timeout: float = 15.0):
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                hits = [m for m in self.items if predicate(m)]
                if hits:
                    return hits[0]
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"no matching message within {timeout} s (last: {self.items[-1:]})"
                self.cond.wait(remaining)


def hub_args(endpoint: str, *extra: str) -> list[str]:
    return ["hub", "--connect", endpoint, "--min-fish", "3", "--start-timeout", "30", *extra]


def agent(procs, endpoint: str, fish: int, *extra: str) -> ShoalProc:
    return procs("agent", "--id", str(fish), "--policy", "classical", "--connect", endpoint, *extra)


def run_lockstep(procs, endpoint: str, steps: int, seed: int) -> list[SwarmState]:
    with client_session(endpoint, "test") as session:
        states = Watch(session, KEYS.state, SwarmState)
        hub = procs(*hub_args(endpoint, "--steps", str(steps), "--seed", str(seed), "--json"))
        for i in range(3):
            agent(procs, endpoint, i)
        assert hub.popen.wait(60) == 0, hub.lines[-5:]
        states.wait(lambda s: s.action is None)  # the final state
        return states.items


def test_three_fish_lockstep_end_to_end_matches_the_offline_episode(procs, router):
    states = run_lockstep(procs, router, steps=60, seed=2)
    assert [s.step for s in states] == list(range(61))
    assert all(s.fish == [0, 1, 2] and s.late == [] for s in states)
    offline = run_episode(__import__("agents").ClassicalController(), 3, 60, seed=2, radius_cm=80.0)
    assert [s.xy_cm for s in states] == offline.poses[..., :2].tolist()
    assert [s.action for s in states[:-1]] == offline.actions.tolist()


def test_two_lockstep_runs_with_one_seed_give_identical_state_streams(procs, router):
    def strip(states):
        return [json.dumps({**s.to_dict(), "stamp": 0}) for s in states]

    first = strip(run_lockstep(procs, router, steps=40, seed=7))
    second = strip(run_lockstep(procs, router, steps=40, seed=7))
    other = strip(run_lockstep(procs, router, steps=40, seed=8))
    assert first == second
    assert first != other


def test_a_fish_joins_and_one_leaves_mid_run(procs, router):
    with client_session(router, "test") as session:
        states = Watch(session, KEYS.state, SwarmState)
        procs("hub", "--connect", router, "--min-fish", "2", "--mode", "realtime", "--seed", "5", "--radius", "70")
        a0, _ = agent(procs, router, 0), agent(procs, router, 1)
        states.wait(lambda s: s.fish == [0, 1] and s.step > 5)
        agent(procs, router, 4)
        joined = states.wait(lambda s: s.fish == [0, 1, 4])
        xy, heading = join_pose(5, 4, [150.0, 100.0], 70.0, __import__("simhub").TaskConfig())
        assert joined.xy_cm[2] == xy.tolist() and joined.heading_rad[2] == heading
        assert len(joined.formation["slots_rad"]) == 3
        a0.stop()
        left = states.wait(lambda s: s.fish == [1, 4], timeout=10)
        assert len(left.formation["slots_rad"]) == 2
        moving = states.wait(lambda s: s.step > left.step + 5)
        assert moving.fish == [1, 4] and moving.action is not None and -1 not in moving.action


def test_the_watchdog_sends_the_safe_stop_and_logs_it_once(procs, router):
    with client_session(router, "test") as session:
        actions = Watch(session, KEYS.action(2), FishAction)
        fish = agent(procs, router, 2, "--watchdog", "0.2")
        fish.wait_line("agent 2 ready")
        safe = actions.wait(lambda a: a.source == "watchdog")
        assert safe.action == -1 and safe.cpg == cpg_parameters(-1)
        actions.wait(lambda a: a.source == "watchdog" and a.stamp > safe.stamp + 0.3)  # it keeps stopping the fish
        obs = FishObservation(2, 0, time.time(), 1, [0.0, 0.1, 5.0, 50, 50, 0.1, 0.2, 0.3, 0.4, 50, 50], [0, 1])
        session.put(KEYS.obs(2), obs.encode())
        answer = actions.wait(lambda a: a.source == "policy")
        assert answer.step == 0 and 0 <= answer.action < 15
        fish.wait_line("observations are back")
    assert sum("no observation" in line for line in fish.lines) == 1


def test_a_fish_id_in_use_is_refused_in_one_line(procs, router):
    agent(procs, router, 3).wait_line("agent 3 ready")
    second = agent(procs, router, 3)
    assert second.popen.wait(20) == 2
    second.wait_line("already in use")


def test_an_agent_runs_zenoh_with_one_receiving_thread_for_its_one_link(procs, router):
    one = agent(procs, router, 4)
    one.wait_line("agent 4 ready")
    threads = [Path(f"/proc/{one.popen.pid}/task/{t}/comm").read_text().strip()
               for t in os.listdir(f"/proc/{one.popen.pid}/task")]  # fmt: skip
    assert "rx-0" in threads and "rx-1" not in threads, threads  # Zenoh runs two by default


def test_an_unreachable_router_is_a_clear_error_after_a_bounded_wait():
    port = free_endpoint()
    t0 = time.monotonic()
    out = subprocess.run([*SHOAL, "agent", "--id", "0", "--connect", port], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert time.monotonic() - t0 < 20
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open a Zenoh session" in lines[0] and port in lines[0]


def test_bad_messages_are_dropped_and_counted_and_the_run_goes_on(procs, router):
    with client_session(router, "test") as session:
        states = Watch(session, KEYS.state, SwarmState)
        status = Watch(session, KEYS.hub_status, HubStatus)
        procs("hub", "--connect", router, "--min-fish", "2", "--mode", "realtime")
        agent(procs, router, 0), agent(procs, router, 1)
        start = states.wait(lambda s: s.step > 3)
        good = FishAction(1, start.step, time.time(), 5, cpg_parameters(5), "policy").to_dict()
        bad = [
            (KEYS.action(0), b"not json"),
            (KEYS.action(0), json.dumps({**good, "fish": 1}).encode()),  # fish 1 on fish 0's key
            (KEYS.action(1), json.dumps({**good, "action": 99}).encode()),
            (KEYS.action(1), json.dumps({**good, "cpg": cpg_parameters(6)}).encode()),
            (KEYS.action(1), json.dumps(good).replace("5", "NaN", 1).encode()),
            (KEYS.action(7), json.dumps({**good, "fish": 7}).encode()),  # not a member
            (KEYS.formation, b'{"type": "shoal.Formation"}'),
        ]
        for key, payload in bad:
            session.put(key, payload)
        counted = status.wait(lambda s: sum(s.rejected.values()) >= len(bad), timeout=10)
        assert {"json", "other-fish", "schema", "cpg", "not-member"} <= set(counted.rejected)
        later = states.wait(lambda s: s.step > counted.step + 10)
        assert later.fish == [0, 1] and later.formation["radius_cm"] == 80.0


def test_a_formation_published_at_run_time_is_in_force_within_a_step(procs, router):
    with client_session(router, "test") as session:
        states = Watch(session, KEYS.state, SwarmState)
        procs("hub", "--connect", router, "--min-fish", "3", "--mode", "realtime")
        for i in range(3):
            agent(procs, router, i)
        states.wait(lambda s: s.step > 3)
        out = subprocess.run(
            [*SHOAL, "formation", "--radius", "60", "--slots", "isosceles_right", "--connect", router],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        step = int(out.stdout.split("from step")[1])
        state = states.wait(lambda s: s.step == step)
        assert state.formation["radius_cm"] == 60.0 and state.formation["name"] == "isosceles_right"
        before = states.wait(lambda s: s.step == step - 2)
        assert before.formation["radius_cm"] == 80.0


def test_launch_runs_to_the_end_with_a_json_summary_and_leaves_no_process(tmp_path):
    out = subprocess.run(
        [*SHOAL, "launch", "--fish", "3", "--policy", "classical", "--steps", "50", "--seed", "1", "--json",
         "--agent-nice", "3"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    assert summary["steps"] == 50 and set(summary["step_ms"]) == {"median", "p99"}
    assert (
        summary["results"]
        == run_episode(__import__("agents").ClassicalController(), 3, 50, seed=1, radius_cm=80).rows()
    )
    assert [a["id"] for a in summary["agents"]] == [0, 1, 2]
    for a in summary["agents"]:
        assert 10 < a["rss_mb"] < 200
        assert not _alive(a["pid"])
        assert a["nice"] == min(19, os.nice(0) + 3)  # below the hub's and the router's priority
    assert "agent 1 |" in out.stderr  # prefixed child logs


@pytest.mark.parametrize("argv", [["launch", "--agent-nice", "20"], ["agent", "--id", "0", "--nice", "-1"]])
def test_a_priority_outside_0_19_is_refused_in_one_line(argv):
    out = subprocess.run([*SHOAL, *argv, "--steps", "5"] if argv[0] == "launch" else [*SHOAL, *argv],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode != 0
    expected = f"must be {'an integer ' if argv[0] == 'launch' else ''}0..19, got {argv[-1]}"
    assert out.stderr.strip().splitlines()[-1].endswith(expected)


def _alive(pid: int) -> bool:
    """Whether the process exists and is not a zombie waiting to be reaped."""
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _children(pid: int) -> list[int]:
    try:
        text = open(f"/proc/{pid}/task/{pid}/children").read()
    except FileNotFoundError:
        return []
    return [int(c) for c in text.split()]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_launch_stops_every_process_on_a_signal(sig):
    launcher = subprocess.Popen(
        [*SHOAL, "launch", "--fish", "2", "--policy", "classical", "--duration", "120", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    Lines(launcher.stderr).wait_line("running lockstep", 30)  # the swarm is stepping
    children = _children(launcher.pid)
    assert len(children) == 4  # router, hub, two agents
    launcher.send_signal(sig)
    launcher.wait(30)
    stdout = launcher.stdout.read()
    assert launcher.returncode == 130
    assert json.loads(stdout)["interrupted"] is True
    assert not any(_alive(c) for c in children)


def test_children_die_with_a_killed_launcher():
    launcher = subprocess.Popen(
        [*SHOAL, "launch", "--fish", "2", "--policy", "classical", "--duration", "120"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    wait_until(lambda: len(_children(launcher.pid)) >= 4, 30, "the launcher to start its children")
    children = _children(launcher.pid)
    launcher.kill()
    launcher.wait()
    wait_until(lambda: not any(_alive(c) for c in children), 15, "the children to die with their launcher")


def test_the_agent_loop_answers_the_newest_observation_and_a_stop_wakes_it_at_once(procs, router):
    """run_agent blocks in Zenoh's receive: the watchdog thread sends the safe stop and nudges it awake on stop."""
    from agents import ClassicalController
    from agents.controller import run_agent
    from simhub.observation import OBS_LAYOUT_VERSION, OBS_SIZE

    stop, result = threading.Event(), {}
    with client_session(router, "test agent") as agent_session, client_session(router, "test") as session:
        actions = Watch(session, KEYS.action(5), FishAction)
        loop = threading.Thread(
            target=lambda: result.update(run_agent(agent_session, 5, ClassicalController(), watchdog_s=0.3, stop=stop))
        )
        loop.start()
        safe = actions.wait(lambda a: a.source == "watchdog", timeout=10)  # no observation yet: the safe stop
        assert safe.step == -1
        pub = session.declare_publisher(KEYS.obs(5))
        obs = [0.0] * OBS_SIZE
        for step in range(3):
            pub.put(FishObservation(5, step, time.time(), OBS_LAYOUT_VERSION, obs, [6, 7]).encode())
        answered = actions.wait(lambda a: a.source == "policy" and a.step == 2)
        assert answered.fish == 5
        time.sleep(0.5)  # idle again: the watchdog takes over, and keeps to its period
        stopped = time.monotonic()
        stop.set()
        loop.join(timeout=5)
        took = time.monotonic() - stopped
        pub.undeclare()
        actions.sub.undeclare()
    assert not loop.is_alive() and took < 0.5, f"stopped after {took:.2f} s"
    steps = [a.step for a in actions.items if a.source == "policy"]
    assert steps[-1] == 2 and steps == sorted(set(steps))  # each answered once, in order; some may be superseded
    assert result["actions"] == len(steps) and result["actions"] + result.get("superseded", 0) == 3
    assert result["safe_actions"] >= 2 and result["rejected"] == {}


def test_the_hub_loop_ends_a_wait_at_the_deadline_when_a_waited_for_fish_goes_and_on_stop(router):
    """The hub blocks in Zenoh's receive for actions: its waker must end each wait that has to end."""
    import zenoh

    from simhub.hub import HubSettings, run_hub
    from simhub.swarm import SwarmSettings

    def run(deadline_s, during):
        """Fish 0 and 2 answer every observation, fish 1 never does; `during` runs after the first answers."""
        settings = HubSettings(swarm=SwarmSettings(seed=3), min_fish=3, steps=4, deadline_s=deadline_s)
        stop, result = threading.Event(), {}
        with client_session(router, "test hub") as hub_session, client_session(router, "test fish") as session:
            obs = session.declare_subscriber(KEYS.obs("*"), zenoh.handlers.FifoChannel(64))
            pubs = {f: session.declare_publisher(KEYS.action(f)) for f in (0, 2)}
            tokens = {f: session.liveliness().declare_token(KEYS.alive(f)) for f in (0, 1, 2)}
            hub = threading.Thread(
                target=lambda: result.update(summary=run_hub(hub_session, settings, stop)[0]), daemon=True
            )
            started = time.monotonic()
            hub.start()
            answered = 0
            while hub.is_alive() and time.monotonic() - started < 20:
                sample = obs.try_recv()
                if sample is None:
                    time.sleep(0.002)
                    continue
                o = FishObservation.decode(sample.payload.to_bytes())
                if o.fish in pubs:
                    pubs[o.fish].put(FishAction(o.fish, o.step, time.time(), 3, cpg_parameters(3), "policy").encode())
                    answered += 1
                    if answered == 2:
                        during(tokens, stop)
            hub.join(5)
            took = time.monotonic() - started
            obs.undeclare()
        assert not hub.is_alive()
        return result["summary"], took

    summary, took = run(0.3, lambda tokens, stop: None)
    assert summary["steps"] == 4 and summary["missing_actions"] == 4  # fish 1 got the safe stop each step
    assert 4 * 0.3 <= took < 4 * 0.3 + 5

    summary, took = run(30, lambda tokens, stop: tokens[1].undeclare())  # fish 1's controller goes in step 0
    assert summary["steps"] == 4 and summary["fish"] == [0, 2] and took < 10  # not 30 s: the wait ended at once

    summary, took = run(30, lambda tokens, stop: stop.set())
    assert summary["steps"] == 0 and took < 5
