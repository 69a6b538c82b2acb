"""Robots on their own hosts: router and hub in one network namespace, each agent and bridge in its own; a partition.

The namespaces, veth links, bridge and 198.18.0.0/24 addresses are made here (benchmarks/bench_hosts.Testbed)
and removed at the end of each test, passed or failed; without root the tests are skipped.
"""

import json
import os
import subprocess
import sys

import pytest
from procs import SHOAL

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
import bench_hosts as hosts  # noqa: E402

from simhub.hub import HubSettings  # noqa: E402

ROBOTS = 3


@pytest.fixture
def testbed():
    """A fresh testbed for 3 robots, deleted after the test however it ends."""
    reason = hosts.namespace_support()
    if reason:
        pytest.skip(f"cannot rehearse robots on their own hosts: {reason}")
    bed = hosts.Testbed(ROBOTS).open()
    try:
        yield bed
    finally:
        bed.close()
    assert bed.remaining() == []


def test_the_testbed_routes_nothing_beyond_its_segment_and_is_gone_after_a_failure():
    reason = hosts.namespace_support()
    if reason:
        pytest.skip(f"cannot rehearse robots on their own hosts: {reason}")
    bed = hosts.Testbed(ROBOTS)
    with pytest.raises(RuntimeError, match="a failing test"), bed:
        routes = subprocess.run(["ip", "-n", bed.robots[0], "route"], capture_output=True, text=True).stdout
        assert " ".join(routes.split()) == "198.18.0.0/24 dev eth0 proto kernel scope link src 198.18.0.10"
        for ns in (bed.hub, bed.robots[0]):  # the segment is reachable, nothing else is
            inside = subprocess.run(["ip", "-n", ns, "route", "get", hosts.HUB_ADDRESS], capture_output=True)
            assert inside.returncode == 0
            outside = subprocess.run(["ip", "-n", ns, "route", "get", "192.0.2.1"], capture_output=True, text=True)
            assert outside.returncode != 0 and "unreachable" in outside.stderr
        raise RuntimeError("a failing test")
    assert bed.remaining() == [] and bed.pids() == []
    host_addresses = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout
    assert "198.18." not in host_addresses  # the host itself never had an address on the segment


def _story(p: dict) -> str:
    """A partition's story without its error tables: what a failed assertion prints."""
    return json.dumps({k: v for k, v in p.items() if not k.startswith("errors")})


def test_a_partitioned_robot_is_stopped_the_others_swim_on_and_it_rejoins(testbed, tmp_path):
    setting = hosts.Setting("partition", partition_robot=2, partition_at_s=7.0, partition_s=3.0, secure=True)
    result = hosts.run(testbed, setting, hosts.RunSettings(robots=ROBOTS, seconds=16.0), tmp_path)
    p = result["partition"]
    stale = HubSettings().stale_steps
    # the hub stopped fish 2 (its actions went stale) for nearly the whole partition, and nobody else
    assert p["late_steps_robot_during"] >= p["steps_down"] - 2 * stale > 0
    assert p["late_steps_others_during"] <= 0.1 * p["steps_down"] * (ROBOTS - 1)
    # its robot was stopped by its bridge's watchdog, its agent's watchdog fired too (both reported once the link
    # was back); the fish stayed a member (the link was cut, the session lived)
    assert p["robot_stopped_by"] == "bridge" and p["telemetry_during_stopped"] >= 1, _story(p)
    assert p["agent_stops_during"] >= 1 and p["members_always"], _story(p)
    # it swam again after the link came back, and the others never left the circle (|d_i| <= 15 cm)
    assert p["back_step"] is not None and p["late_steps_robot_after"] <= 0.1 * p["steps_after"]
    assert p["robot_swims_after_s"] is not None  # the robot's telemetry shows the agent's actions again
    for phase in ("errors_during", "errors_after"):
        assert all(p[phase][str(i)]["first_off_step"] is None for i in (0, 1)), p[phase]
    # the recording says so: `shoal replay info` counts the late (step, fish 2) pairs
    info = subprocess.run([*SHOAL, "replay", "info", "--json", result["recording"]], capture_output=True, text=True)
    late = json.loads(info.stdout)["late"]
    assert late["fish_steps"] >= p["late_steps_robot_during"]
    print(_story(p))


def test_delay_and_loss_between_the_namespaces_leave_the_formation_swimming(testbed, tmp_path):
    setting = hosts.Setting("relay", delay_s=0.04, loss=0.05)
    result = hosts.run(testbed, setting, hosts.RunSettings(robots=ROBOTS, seconds=8.0, bridges=False), tmp_path)
    assert result["impairment"] is not None
    if "relay" in result["impairment"]:
        counts = result["relay"]
        assert counts is not None and "'dropped': 0" not in counts
    assert result["missing_actions"] < 0.25 * result["steps"] * ROBOTS
    assert result["errors"]["swarm"]["err_t_rms"] < 20.0  # on its way to the circle, not lost
