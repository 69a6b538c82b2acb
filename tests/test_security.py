"""Access control: only fish i's credential steers fish i; a session without credentials gets nothing through."""

import json
import subprocess
import threading
import time

import pytest
from procs import SHOAL, ShoalProc

from shoal.launch import free_endpoint
from simhub.errors import ShoalError
from simhub.wire.cpg import cpg_parameters
from simhub.wire.messages import FishAction, FishObservation, HubStatus, SwarmState
from simhub.wire.security import make_keys
from simhub.wire.session import client_session


@pytest.fixture
def secure_swarm(tmp_path):
    endpoint = free_endpoint()
    files = make_keys(tmp_path / "keys", 4, endpoint)
    procs = []

    def start(*args):
        p = ShoalProc(*args)
        procs.append(p)
        return p

    assert start("router", "--config", str(files["router"])).ready.wait(15)
    start("hub", "--connect", endpoint, "--config", str(files["hub"]), "--min-fish", "4", "--mode", "realtime")
    for i in range(4):
        start(
            "agent", "--id", str(i), "--policy", "classical", "--connect", endpoint, "--config", str(files[f"fish-{i}"])
        )
    yield endpoint, files
    for p in reversed(procs):
        p.stop()


def _collect(session, key, cls):
    items, cond = [], threading.Condition()

    def on_sample(sample):
        with cond:
            items.append(cls.decode(sample.payload.to_bytes()))
            cond.notify_all()

    session.declare_subscriber(key, on_sample)
    return items, cond


def test_only_fish_i_may_steer_fish_i_and_strangers_get_nothing(secure_swarm):
    endpoint, files = secure_swarm
    attempts = {"tried": 0, "blocked": 0}
    with client_session(endpoint, "operator", files["operator"]) as operator:
        actions3, _ = _collect(operator, "shoal/fish/3/action", FishAction)
        states, cond = _collect(operator, "shoal/swarm/state", SwarmState)
        statuses, _ = _collect(operator, "shoal/hub/status", HubStatus)
        with cond:
            assert cond.wait_for(lambda: any(s.step > 5 for s in states), timeout=30)
        # fish 2's credential tries to steer fish 3, read fish 3's observations and fake a fish 7
        with client_session(endpoint, "rogue", files["fish-2"]) as rogue:
            seen_obs3 = []
            rogue.declare_subscriber("shoal/fish/3/obs", lambda s: seen_obs3.append(s))
            token = rogue.liveliness().declare_token("shoal/fish/7/alive")
            forged = FishAction(3, 999_999, time.time(), 14, cpg_parameters(14), "policy")
            for _ in range(50):
                rogue.put("shoal/fish/3/action", forged.encode())
                attempts["tried"] += 1
            with cond:  # 40 more steps (1.6 s at 25 Hz) for anything forged to show, and a new hub status
                n = len(states)
                assert cond.wait_for(lambda: len(states) >= n + 40, timeout=30)
            assert seen_obs3 == [] and all(a.step != 999_999 for a in actions3)
            attempts["blocked"] += 50
            assert all(7 not in s.fish for s in statuses[-2:]) and 7 not in states[-1].fish
            token.undeclare()
        assert any(a.fish == 3 and a.source == "policy" for a in actions3)  # fish 3's own controller still steers it
    for bad in (None, "wrong"):
        conf = files["fish-1"].parent / f"bad-{bad}.json5"
        auth = {} if bad is None else {"transport": {"auth": {"usrpwd": {"user": "fish-1", "password": bad}}}}
        conf.write_text(json.dumps(auth))
        with pytest.raises(ShoalError, match="cannot open a Zenoh session"):
            client_session(endpoint, "stranger", conf)
    print(json.dumps(attempts))


def test_a_fish_credential_reads_its_own_observations(secure_swarm):
    endpoint, files = secure_swarm
    with client_session(endpoint, "fish 0 again", files["fish-0"]) as own:
        got, cond = _collect(own, "shoal/fish/0/obs", FishObservation)
        with cond:
            assert cond.wait_for(lambda: got, timeout=15)
        assert got[0].fish == 0


def test_launch_secure_runs_to_the_same_result():
    args = ["launch", "--fish", "3", "--policy", "classical", "--steps", "60", "--secure", "--json"]
    out = subprocess.run([*SHOAL, *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    plain = subprocess.run([*SHOAL, "sim", "--fish", "3", "--policy", "classical", "--steps", "60", "--radius", "80",
                            "--json"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert summary["results"] == json.loads(plain.stdout)["results"] and summary["missing_actions"] == 0
