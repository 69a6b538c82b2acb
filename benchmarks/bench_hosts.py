"""Robots on their own hosts: the router, hub and recorder in one network namespace, each robot's agent in its own.

    python benchmarks/bench_hosts.py               # root; about 5 min: every setting, 36 s each
    python benchmarks/bench_hosts.py --seconds 20 --only partition

         hub ns: router A, hub, recorder ─ eth0 ─┐
        wire ns: router B, tests/wire_relay.py ─ eth0 ─┤ br0 (a Linux bridge, in its own switch ns)
    robot ns i: agent i ─ eth0 ────────────────────┘

Every host namespace has one veth link to the bridge and one address on 198.18.0.0/24, inside
198.18.0.0/15 (RFC 2544's range for network benchmarks); no namespace has a route beyond that
segment, and the bridge and the links' far ends live in a namespace of their own, so nothing
here touches the host's interfaces or routes. A partition takes one robot's link down at the
bridge. Delay and loss go on the path with `tc netem` where the kernel has it; where it does not
(`tc qdisc add ... netem` fails, as on the machine of docs/benchmarks.md) the agents connect to
router B in the wire namespace instead, and the test relay between router B and router A
delays and drops messages there. Every run is recorded in the hub's namespace and its formation
errors read back with `shoal replay errors`. Results: one JSON line per setting, and with
--json OUT all of them.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, replace
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shoal.process import PARENT_ENV  # noqa: E402

SEGMENT_PREFIX = "198.18.0."
"""The rehearsal's /24, inside 198.18.0.0/15; nothing outside it is ever configured."""
HUB_ADDRESS = SEGMENT_PREFIX + "1"
WIRE_ADDRESS = SEGMENT_PREFIX + "2"
PORT = 7447
"""Every router listens on this port of its own namespace's address (namespaces do not share ports)."""
STEP_S = 0.04
"""One realtime step at 25 Hz."""


def robot_address(i: int) -> str:
    """Robot i's address on the segment."""
    return f"{SEGMENT_PREFIX}{10 + i}"


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


def namespace_support() -> str | None:
    """Why network namespaces cannot be made here (a sentence), or None when they can."""
    if not sys.platform.startswith("linux"):
        return f"network namespaces are Linux only (this is {sys.platform})"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    if os.geteuid() != 0:
        return f"network namespaces, veth links and bridges need root (running as uid {os.geteuid()})"
    probe = f"shoal-probe-{os.getpid()}-{secrets.token_hex(2)}"
    made = _ip("netns", "add", probe)
    if made.returncode != 0:
        return f"cannot create a network namespace: {made.stderr.strip()}"
    try:
        veth = _ip("-n", probe, "link", "add", "a0", "type", "veth", "peer", "name", "b0")
        if veth.returncode != 0:
            return f"cannot create a veth pair: {veth.stderr.strip()}"
        bridge = _ip("-n", probe, "link", "add", "br0", "type", "bridge")
        if bridge.returncode != 0:
            return f"cannot create a Linux bridge: {bridge.stderr.strip()}"
    finally:
        _ip("netns", "del", probe)
    return None


class Testbed:
    """Host namespaces (hub, wire, one per robot) joined by veth links to a bridge; `close` removes them all.

    Names are unique per instance (`shoal-PID-RANDOM-...`), so runs side by side do not meet.
    """

    def __init__(self, robots: int) -> None:
        self.tag = f"shoal-{os.getpid()}-{secrets.token_hex(3)}"
        self.switch = f"{self.tag}-sw"
        self.hub = f"{self.tag}-hub"
        self.wire = f"{self.tag}-wire"
        self.robots = [f"{self.tag}-r{i}" for i in range(robots)]
        self.ports = {self.hub: "hub", self.wire: "wire", **{ns: f"r{i}" for i, ns in enumerate(self.robots)}}
        """Host namespace -> the name of its link's end on the bridge."""
        self.addresses = {self.hub: HUB_ADDRESS, self.wire: WIRE_ADDRESS}
        self.addresses.update({ns: robot_address(i) for i, ns in enumerate(self.robots)})
        self.made: list[str] = []
        self.netem: bool | None = None
        """Whether `tc netem` works here (probed on the first `impair`)."""

    def run(self, *args: str) -> None:
        """`ip ARGS`; a RuntimeError with ip's message if it fails."""
        done = _ip(*args)
        if done.returncode != 0:
            raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")

    def open(self) -> Testbed:
        """Make the switch namespace and bridge, then each host namespace with its link and address."""
        try:
            self._add_namespace(self.switch)
            self.run("-n", self.switch, "link", "add", "br0", "type", "bridge")
            self.run("-n", self.switch, "link", "set", "br0", "up")
            for ns, port in self.ports.items():
                self._add_namespace(ns)
                self.run("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port, "netns", self.switch)
                self.run("-n", self.switch, "link", "set", port, "master", "br0", "up")
                self.run("-n", ns, "addr", "add", f"{self.addresses[ns]}/24", "dev", "eth0")
                self.run("-n", ns, "link", "set", "eth0", "up")
        except BaseException:
            self.close()
            raise
        return self

    def _add_namespace(self, ns: str) -> None:
        self.run("netns", "add", ns)
        self.made.append(ns)
        self.run("-n", ns, "link", "set", "lo", "up")

    def exec_argv(self, ns: str, argv: list[str]) -> list[str]:
        """argv run inside namespace `ns`."""
        return ["ip", "netns", "exec", ns, *argv]

    def cut(self, robot: int) -> None:
        """Take robot's link down at the bridge: its packets go nowhere, its sockets stay open."""
        self.run("-n", self.switch, "link", "set", self.ports[self.robots[robot]], "down")

    def heal(self, robot: int) -> None:
        """Bring robot's link back up at the bridge."""
        self.run("-n", self.switch, "link", "set", self.ports[self.robots[robot]], "up")

    def impair(self, delay_s: float, loss: float) -> bool:
        """Put `tc netem` delay and loss on every robot's link, both ways; False if this kernel has no netem."""
        if self.netem is False:
            return False
        spec = ["delay", f"{delay_s * 1000:g}ms", "loss", f"{loss * 100:g}%"]
        for ns in self.robots:  # the robot's egress, and the bridge port's egress towards the robot
            for where, dev in ((ns, "eth0"), (self.switch, self.ports[ns])):
                done = subprocess.run(["tc", "-n", where, "qdisc", "replace", "dev", dev, "root", "netem", *spec],
                                      capture_output=True, text=True, timeout=10)  # fmt: skip
                if done.returncode != 0:
                    self.netem = False
                    self.unimpair()
                    return False
        self.netem = True
        return True

    def unimpair(self) -> None:
        """Remove any netem qdisc from the robots' links."""
        for ns in self.robots:
            for where, dev in ((ns, "eth0"), (self.switch, self.ports[ns])):
                subprocess.run(["tc", "-n", where, "qdisc", "del", "dev", dev, "root"], capture_output=True, timeout=10)

    def pids(self) -> list[int]:
        """Processes still inside any of this testbed's namespaces."""
        out = []
        for ns in self.made:
            listed = _ip("netns", "pids", ns)
            out += [int(p) for p in listed.stdout.split()]
        return out

    def close(self) -> None:
        """End what is left inside the namespaces (processes this testbed's runs started), then delete them."""
        for pid in self.pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for ns in reversed(self.made):
            _ip("netns", "del", ns)
        self.made.clear()

    def remaining(self) -> list[str]:
        """This testbed's namespaces that still exist (none after close)."""
        listed = _ip("netns", "list").stdout.split()
        return [name for name in listed if name.startswith(self.tag)]

    def __enter__(self) -> Testbed:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


class NsProcess:
    """A process inside a network namespace (`python -m shoal ARGS` by default), its output lines kept.

    `ready` is set by a line ending in "ready"; `wait_line(text)` waits for a line containing text.
    """

    def __init__(self, bed: Testbed, ns: str, name: str, args: list[str], shoal: bool = True) -> None:
        argv = [sys.executable, "-m", "shoal", *args] if shoal else args
        self.name = name
        self.popen = subprocess.Popen(
            bed.exec_argv(ns, argv), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            text=True, bufsize=1, env={**os.environ, PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        self.lines: list[str] = []
        self.ready = threading.Event()
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True, name=f"out-{name}").start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
            if line.rstrip().endswith("ready"):
                self.ready.set()

    def wait_line(self, text: str, timeout_s: float) -> str:
        """The first line containing `text`; RuntimeError with the last lines after timeout_s."""
        with self._cond:
            found = self._cond.wait_for(lambda: next((x for x in self.lines if text in x), None), timeout=timeout_s)
        if not found:
            raise RuntimeError(f"{self.name}: no line with {text!r} within {timeout_s:g} s; last: {self.lines[-8:]}")
        return found

    def wait_ready(self, timeout_s: float = 20.0) -> None:
        """Block until it printed its ready line; RuntimeError (with its output) otherwise."""
        if not self.ready.wait(timeout_s):
            raise RuntimeError(f"{self.name} not ready within {timeout_s:g} s; last: {self.lines[-8:]}")

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM and wait; killed after timeout_s. Its exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            return self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            return self.popen.wait()


@dataclass(frozen=True)
class Setting:
    """One condition of the rehearsal."""

    name: str
    delay_s: float = 0.0
    """One-way delay added on each robot's path, s."""
    loss: float = 0.0
    """Probability that a message (relay) or packet (netem) is lost, each way."""
    partition_robot: int | None = None
    """This robot's link goes down at the bridge for partition_s, partition_at_s after the hub starts running."""
    partition_at_s: float = 18.0
    partition_s: float = 3.0
    secure: bool = False
    """`shoal keys --tls`: mutual TLS and per-fish credentials, the router's certificate naming 198.18.0.1."""
    loopback: bool = False
    """Every process in the hub's namespace on its loopback: the baseline of the same run."""


@dataclass(frozen=True)
class RunSettings:
    """What every setting shares."""

    robots: int = 3
    seconds: float = 36.0
    """Realtime running time of the hub, s (the steady window is its second half)."""
    policy: str = "classical"
    radius_cm: float = 80.0
    seed: int = 0
    watchdog_s: float = 0.5
    """The agents' watchdog: without an observation this long, an agent sends the safe stop."""
    bridges: bool = True
    """Beside each agent, its radio bridge (`shoal bridge`) to an emulated robot (`shoal firmware` on a pty)."""


SETTINGS = [
    Setting("loopback (one namespace)", loopback=True),
    Setting("no fault"),
    Setting("no fault, TLS", secure=True),
    Setting("delay 50 ms", delay_s=0.05),
    Setting("loss 5%", loss=0.05),
    Setting("delay 50 ms + loss 5%", delay_s=0.05, loss=0.05),
    Setting("partition 3 s (robot 2)", partition_robot=2),
]
"""The bench's rows, in order."""


def _replay_json(*args: str) -> dict:
    done = subprocess.run([sys.executable, "-m", "shoal", "replay", *args, "--json"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"shoal replay {' '.join(args)}: {done.stderr.strip()}")
    return json.loads(done.stdout)


def run(bed: Testbed, setting: Setting, run_settings: RunSettings, out: Path) -> dict:
    """One realtime run on the testbed; the hub's summary, `shoal replay errors`, and the partition's story."""
    from simhub.wire.security import make_keys

    rs = run_settings
    out.mkdir(parents=True, exist_ok=True)
    hub_ns = bed.hub
    proto = "tls" if setting.secure else "tcp"
    host = "127.0.0.1" if setting.loopback else HUB_ADDRESS
    endpoint = f"{proto}/{host}:{PORT}"
    creds: dict[str, list[str]] = {}
    if setting.secure:
        files = make_keys(out / "keys", rs.robots, endpoint, tls=True)
        creds = {role: ["--config", str(path)] for role, path in files.items()}
    recording = out / "run.mcap"
    summary_path = out / "hub.json"
    procs: list[NsProcess] = []
    agents: list[NsProcess] = []
    relay: NsProcess | None = None
    bridges: list[NsProcess] = []
    story: dict = {}
    impaired = setting.delay_s > 0 or setting.loss > 0
    try:
        # the emulated robots need no network: started first, ready by the time their bridges start
        robots = [(i, hub_ns if setting.loopback else bed.robots[i], out / f"robot-{i}.pty") for i in range(rs.robots)]
        firmware = [NsProcess(bed, ns, f"firmware {i}", ["firmware", "--id", str(i), "--link", str(pty)])
                    for i, ns, pty in (robots if rs.bridges else [])]  # fmt: skip
        procs += firmware
        router = NsProcess(bed, hub_ns, "router", ["router", "--listen", endpoint, *creds.get("router", [])])
        procs.append(router)
        router.wait_ready()
        recorder = NsProcess(bed, hub_ns, "recorder", ["record", "-o", str(recording), "--connect", endpoint,
                             "--meta", f"setting={setting.name}", "--meta", f"policy={rs.policy}",
                             *creds.get("operator", [])])  # fmt: skip
        procs.append(recorder)
        recorder.wait_ready()
        agent_endpoint = endpoint
        story["impairment"] = None
        if impaired:
            if setting.secure or setting.loopback:
                raise ValueError(f"{setting.name}: delay and loss are rehearsed without TLS, between namespaces")
            if bed.impair(setting.delay_s, setting.loss):
                story["impairment"] = "tc netem on each robot's link, both ways"
            else:
                story["impairment"] = "tests/wire_relay.py between router B (wire ns) and router A (hub ns)"
                agent_endpoint = f"tcp/{WIRE_ADDRESS}:{PORT}"
                router_b = NsProcess(bed, bed.wire, "router B", ["router", "--listen", agent_endpoint])
                procs.append(router_b)
                router_b.wait_ready()
                argv = [sys.executable, str(ROOT / "tests" / "wire_relay.py"), endpoint, agent_endpoint,
                        str(setting.delay_s), str(setting.loss), str(rs.seed)]  # fmt: skip
                relay = NsProcess(bed, bed.wire, "relay", argv, shoal=False)
                procs.append(relay)
                relay.wait_ready()
        for f in firmware:
            f.wait_ready()
        for i, ns, pty in robots if rs.bridges else []:
            argv = ["bridge", "--id", str(i), "--serial", str(pty), "--connect", agent_endpoint,
                    *creds.get(f"bridge-{i}", [])]  # fmt: skip
            bridges.append(NsProcess(bed, ns, f"bridge {i}", argv))
        procs += bridges
        for bridge in bridges:
            bridge.wait_ready()
        hub = NsProcess(bed, hub_ns, "hub", [
            "hub", "--mode", "realtime", "--connect", endpoint, "--min-fish", str(rs.robots),
            "--duration", str(rs.seconds), "--seed", str(rs.seed), "--radius", str(rs.radius_cm),
            "--on-leave", "stop", "--start-timeout", "60", "--summary", str(summary_path), *creds.get("hub", []),
        ])  # fmt: skip
        procs.append(hub)
        for i in range(rs.robots):
            ns = hub_ns if setting.loopback else bed.robots[i]
            argv = ["agent", "--id", str(i), "--policy", rs.policy, "--connect", agent_endpoint,
                    "--watchdog", str(rs.watchdog_s), *creds.get(f"fish-{i}", [])]  # fmt: skip
            agent = NsProcess(bed, ns, f"agent {i}", argv)
            agents.append(agent)
            procs.append(agent)
        hub.wait_line("running realtime", 90.0)
        t_running = time.time()
        if setting.partition_robot is not None:
            clock = threading.Event()  # the partition is the experiment's schedule, not a wait for something
            clock.wait(max(0.0, t_running + setting.partition_at_s - time.time()))
            story["down_at"] = time.time()
            bed.cut(setting.partition_robot)
            clock.wait(setting.partition_s)
            bed.heal(setting.partition_robot)
            story["up_at"] = time.time()
        if hub.popen.wait(rs.seconds + 90) != 0:
            raise RuntimeError(f"hub failed: {hub.lines[-8:]}")
    finally:
        exits = {p.name: p.stop() for p in reversed(procs)}  # agents, hub, relay, router B, recorder, router
        if bed.netem:
            bed.unimpair()
    if exits.get("recorder") != 0:  # its file would be truncated: say why, with what it printed
        raise RuntimeError(f"recorder exited {exits.get('recorder')}: {recorder.lines[-12:]}")
    summary = json.loads(summary_path.read_text())
    counts = [_stopped_counts(a) for a in agents]
    result = {
        "setting": asdict(setting),
        "steps": summary["steps"],
        "missing_actions": summary["missing_actions"],
        "late_steps": summary["late_steps"],
        "errors": _replay_json("errors", "--per-fish", str(recording)),
        "errors_full": _replay_json("errors", "--window", "full", str(recording))["swarm"],
        "agents_safe_actions": [c.get("safe_actions", 0) for c in counts],
        "bridges_safe_stops": [_stopped_counts(b).get("safe_stops", 0) for b in bridges],
        "recording": str(recording),
        **story,
    }
    if relay is not None:
        result["relay"] = next((x for x in reversed(relay.lines) if "relay" in x and "{" in x), None)
    if setting.partition_robot is not None:
        result["partition"] = partition_story(recording, setting.partition_robot, story["down_at"], story["up_at"])
    return result


def _stopped_counts(p: NsProcess) -> dict:
    """The counts an agent or bridge printed as it stopped ("... stopped: {json}"), or {}."""
    line = next((x for x in reversed(p.lines) if " stopped: " in x), None)
    return json.loads(line.split(" stopped: ", 1)[1]) if line else {}


def partition_story(recording: Path, robot: int, down_at: float, up_at: float) -> dict:
    """What the recording shows of a partition: when the hub stopped the robot's fish, when it swam again, and errors.

    `down_at`/`up_at` are the wall-clock times the link went down and up; the hub stamps its
    states with the same clock (every namespace shares it).
    """
    from replay.errors import fish_rows
    from replay.recording import read_recording

    rec = read_recording(recording)
    states = rec.of_type("shoal.SwarmState")
    late = [robot in s["late"] for s in states]
    down = next(k for k, s in enumerate(states) if s["stamp"] >= down_at)
    up = next(k for k, s in enumerate(states) if s["stamp"] >= up_at)
    stopped = next((k for k in range(down, len(states)) if late[k]), None)
    back = next((k for k in range(up, len(states)) if not late[k]), None)
    others = [i for i in states[0]["fish"] if i != robot]
    during = states[max(down - 1, 0) : up + 1]
    before = states[max(0, down - (up - down)) : down + 1]
    after = states[back:] if back is not None else []

    def rows(part: list[dict]) -> dict:
        if len(part) < 3:
            return {}
        _, per_fish = fish_rows(part, "full")
        keys = ("err_t_rms", "err_f_rms", "worst_d_cm", "first_off_step")
        return {str(r["id"]): {k: r[k] for k in keys} for r in per_fish}

    watchdog = [  # the agent's own safe stops sent while it was cut off, and when the recorder got them
        (e.log_time_ns / 1e9, m)
        for e in rec.entries
        if e.topic.endswith(f"/fish/{robot}/action")
        and (m := e.json() or {}).get("source") == "watchdog"
        and down_at <= m.get("stamp", 0) < up_at
    ]
    telemetry = [
        (e.log_time_ns / 1e9, e.json() or {}) for e in rec.entries if e.topic.endswith(f"/fish/{robot}/telemetry")
    ]
    cut = [(t, m) for t, m in telemetry if down_at <= m.get("stamp", 0) < up_at]
    robot_stop = next((m for _, m in cut if m.get("action") == -1), None)
    robot_back = next((m for _, m in telemetry if m.get("stamp", 0) >= up_at and m.get("commanded_by") == "agent"
                       and m.get("action", -1) >= 0), None)  # fmt: skip
    return {
        "robot": robot,
        "steps_down": up - down,
        "down_step": states[down]["step"],
        "up_step": states[up]["step"],
        "stopped_after_s": states[stopped]["stamp"] - down_at if stopped is not None else None,
        "late_steps_robot_during": sum(late[down:up]),
        "late_steps_others_during": sum(1 for s in states[down:up] for i in others if i in s["late"]),
        "back_step": states[back]["step"] if back is not None else None,
        "back_after_s": states[back]["stamp"] - up_at if back is not None else None,
        "steps_after": len(states) - up,
        "late_steps_robot_after": sum(late[up:]),
        "members_always": all(robot in s["fish"] for s in states),
        "agent_stops_during": len(watchdog),
        "agent_stops_during_recorded_after_up": sum(1 for t, _ in watchdog if t >= up_at),
        "telemetry_during": len(cut),
        "telemetry_during_stopped": sum(1 for _, m in cut if m.get("action") == -1),
        "telemetry_during_recorded_after_up": sum(1 for t, _ in cut if t >= up_at),
        "robot_stopped_after_s": robot_stop["stamp"] - down_at if robot_stop else None,
        "robot_stopped_by": robot_stop.get("commanded_by") if robot_stop else None,
        "robot_swims_after_s": robot_back["stamp"] - up_at if robot_back else None,
        "errors_before": rows(before),
        "errors_during": rows(during),
        "errors_after": rows(after),
    }


def row(result: dict) -> dict:
    """The figures docs/benchmarks.md quotes from one result."""
    steady = result["errors"]["swarm"]
    out = {
        "setting": result["setting"]["name"],
        "steps": result["steps"],
        "steady_err_t_rms": round(steady["err_t_rms"], 2),
        "steady_err_f_rms": round(steady["err_f_rms"], 2),
        "full_err_t_rms": round(result["errors_full"]["err_t_rms"], 2),
        "full_err_f_rms": round(result["errors_full"]["err_f_rms"], 2),
        "missing_actions": result["missing_actions"],
        "impairment": result.get("impairment"),
    }
    if "relay" in result:
        out["relay"] = result["relay"]
    if "partition" in result:
        p = result["partition"]
        out["partition"] = {k: v for k, v in p.items() if not k.startswith("errors")}
        out["partition"]["others_err_t_rms_during"] = {
            fish: round(r["err_t_rms"], 2) for fish, r in p["errors_during"].items() if fish != str(p["robot"])
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=RunSettings.seconds, help="hub running time per setting")
    parser.add_argument("--only", help="only settings whose name contains this")
    parser.add_argument("--json", help="write every result here")
    parser.add_argument("--keep", help="keep the recordings in this folder")
    args = parser.parse_args(argv)
    reason = namespace_support()
    if reason:
        print(f"bench_hosts: cannot run: {reason}", file=sys.stderr)
        return 2
    import tempfile

    rs = RunSettings(seconds=args.seconds)
    chosen = [s for s in SETTINGS if not args.only or args.only in s.name]
    results = {"date": date.today().isoformat(), "run": asdict(rs), "results": []}
    with tempfile.TemporaryDirectory(prefix="bench-hosts-") as tmp:
        folder = Path(args.keep or tmp)
        for k, setting in enumerate(chosen):
            if setting.partition_robot is not None:
                setting = replace(setting, partition_at_s=args.seconds / 2)
            with Testbed(rs.robots) as bed:
                t0 = time.monotonic()
                result = run(bed, setting, rs, folder / f"{k}-{setting.name.split()[0]}")
                result["wall_s"] = round(time.monotonic() - t0, 1)
            results["results"].append(result)
            print(json.dumps(row(result)), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
