"""`shoal launch`: the router, the hub and one agent process per fish as separate OS processes, then a summary.

Children run `python -m shoal ...` in their own session (a terminal's Ctrl-C reaches only
the launcher, which stops them in order: agents, hub, router) and die with the launcher if it
is killed (Linux parent-death signal, set by each child). Their output is prefixed with
their name. Peak RSS is each child's VmHWM, read from /proc before it is stopped; so is its CPU
time (`cpu_s`, user + system). An agent's CPU is also split at its first action: `cpu_s_startup`
(what it prints then: interpreter, imports, policy, session, and waiting for the first step) and
`cpu_s_steps` (the rest, up to when it is stopped); `agents_cpu_s` sums both over the agents.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from agents.controller import WATCHDOG_S
from shoal.process import PARENT_ENV, install_stop_signals
from simhub.actions import STEP_HZ
from simhub.errors import ShoalError
from simhub.formation import DEFAULT_RADIUS_CM
from simhub.render import VideoSettings
from simhub.wire.keys import DEFAULT_NAMESPACE
from simhub.wire.messages import MODES

RECORD_IN = ("router", "process")
"""Where `shoal launch --record` records: on the router's own session, or in a `shoal record` process."""

STOP_GRACE_S = 5.0
"""How long a child gets to exit after SIGTERM before it is killed."""
STARTING_AT_ONCE = 4
"""Agents started together before waiting for one of them to be ready."""
FIRST_ACTION = re.compile(r"agent \d+ first action: cpu_s (\d+(?:\.\d+)?)")
"""The line `agents.controller.run_agent` prints when its first action is on the wire: its CPU until then."""
AGENT_STOPPED = re.compile(r"agent \d+ stopped: (\{.*\})")
"""The line `shoal agent` prints last: run_agent's counts, `cpu_s_steps` among them (its own clock, to the us)."""


@dataclass(frozen=True)
class LaunchSettings:
    """What `shoal launch` starts; every field is one of its options."""

    fish: int = 3
    policy: str = "default"
    mode: str = "lockstep"
    steps: int | None = None
    duration_s: float | None = None
    seed: int = 0
    listen: str | None = None
    """Router endpoint; None picks a free loopback port."""
    record: str | None = None
    """Record every message to this MCAP file."""
    record_in: str = "router"
    """Where: 'router' (on the router's own session, `shoal router --record`: no extra hop or process) or 'process'
    (a `shoal record` client of its own, as on another host)."""
    radius_cm: float = DEFAULT_RADIUS_CM
    slots: str = "equal"
    hz: float = STEP_HZ
    """Realtime step rate."""
    deadline_s: float = 1.0
    """Lockstep: how long the hub waits for a step's actions."""
    watchdog_s: float = WATCHDOG_S
    """How long an agent waits for an observation before it sends the safe stop."""
    agent_nice: int = 0
    """The agents' CPU priority below the hub's and router's (`shoal agent --nice`, 0..19)."""
    namespace: str = DEFAULT_NAMESPACE
    start_timeout_s: float = 60.0
    plot: str | None = None
    respawn: bool = False
    """Restart agents that die, with a back-off; the hub keeps their fish stopped meanwhile (--on-leave stop)."""
    secure: bool = False
    """Per-fish credentials, certificates and access control in the router (simhub.wire.security); TLS
    on the default endpoint or a given `tls/` one."""
    source: str = "hub"
    """'hub': the hub observes; 'tracker': the hub publishes simulated detections and a tracker process observes;
    'camera': the hub publishes images of the pool (the synthetic camera), `shoal camera` detects the robots in
    them and the tracker observes (docs/camera.md)."""
    camera_args: list[str] = field(default_factory=list)
    """Extra `shoal camera` options (with source 'camera')."""
    hub_args: list[str] = field(default_factory=list)
    """Extra `shoal hub` options (e.g. --dynamics cpg)."""
    tracker_args: list[str] = field(default_factory=list)
    """Extra `shoal tracker` options (e.g. --heading-noise 0.03)."""
    view_port: int | None = None
    """Serve the run live to Foxglove (`shoal view`) on this port; None: no view."""

    def __post_init__(self) -> None:
        if isinstance(self.fish, bool) or int(self.fish) != self.fish or self.fish < 2:
            raise ShoalError(f"--fish must be an integer >= 2 (the task needs two fish), got {self.fish!r}")
        if self.mode not in MODES:
            raise ShoalError(f"--mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.steps is None and self.duration_s is None:
            raise ShoalError("give --steps T or --duration S: a launch must end")
        if self.record is not None and Path(self.record).is_dir():
            raise ShoalError(f"--record must be a file name, got the folder {self.record!r}")
        if self.record_in not in RECORD_IN:
            raise ShoalError(f"--record-in must be one of {', '.join(RECORD_IN)}, got {self.record_in!r}")
        if isinstance(self.agent_nice, bool) or not isinstance(self.agent_nice, int) or not 0 <= self.agent_nice <= 19:
            raise ShoalError(f"--agent-nice must be an integer 0..19, got {self.agent_nice!r}")
        if self.view_port is not None and not 0 <= self.view_port <= 65535:
            raise ShoalError(f"--view must be a TCP port 0..65535, got {self.view_port!r}")


def free_endpoint(protocol: str = "tcp") -> str:
    """A loopback endpoint (`tcp/` or `tls/`) on a port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"{protocol}/127.0.0.1:{s.getsockname()[1]}"


def peak_rss_mb(pid: int) -> float | None:
    """The process's peak resident set size (VmHWM) in MB, or None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """CPU time (user + system, s) the process has used so far, or None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Child:
    """One child process with its output copied, line by line, behind a name prefix."""

    def __init__(self, name: str, argv: list[str], sink) -> None:
        self.name = name
        env = {**os.environ, PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        self.started = time.monotonic()
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "shoal", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            text=True,
            bufsize=1,
        )
        self.ready = threading.Event()
        self.lines: list[str] = []
        self.rss_mb: float | None = None
        self.cpu_s: float | None = None
        self.cpu_s_startup: float | None = None
        """An agent's CPU time (s) when its first action was on the wire, as it printed it."""
        self.counts: dict = {}
        """An agent's counts as it printed them when it stopped."""
        self._signalled = False
        self._sink = sink
        self._reader = threading.Thread(target=self._copy, name=f"log-{name}", daemon=True)
        self._reader.start()

    def _copy(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            if line.endswith(" ready"):
                self.ready.set()
            elif self.cpu_s_startup is None and (m := FIRST_ACTION.search(line)):
                self.cpu_s_startup = float(m.group(1))
            elif m := AGENT_STOPPED.search(line):
                try:
                    self.counts = json.loads(m.group(1))
                except ValueError:
                    pass
            self.lines.append(line)
            del self.lines[:-50]
            self._sink(f"{self.name:>9} | {line}")

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self.popen.pid

    def sample_rss(self) -> None:
        """Remember the child's peak RSS while it is alive."""
        rss, cpu = peak_rss_mb(self.pid), cpu_s(self.pid)
        if rss is not None:
            self.rss_mb = rss
        if cpu is not None:
            self.cpu_s = cpu

    def terminate(self) -> None:
        """Ask the child to stop (SIGTERM), remembering its peak RSS and CPU first (once: not its shutdown's)."""
        if self.popen.poll() is None and not self._signalled:
            self.sample_rss()
            self._signalled = True
            self.popen.send_signal(signal.SIGTERM)

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_GRACE_S; returns the exit code."""
        self.terminate()
        try:
            code = self.popen.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            self._sink(f"{self.name:>9} | did not stop within {STOP_GRACE_S:g} s: killed")
            self.popen.kill()
            code = self.popen.wait()
        self._reader.join(timeout=2.0)
        return code


def launch(settings: LaunchSettings, sink=None, stop: threading.Event | None = None) -> dict:
    """Run router, hub and agents to the end of the run; returns the summary (steps, results, step_ms, agents)."""
    stop = stop or threading.Event()
    lock = threading.Lock()

    def default_sink(line: str) -> None:
        with lock:
            print(line, file=sys.stderr, flush=True)

    sink = sink or default_sink
    install_stop_signals(stop)
    endpoint = settings.listen or free_endpoint("tls" if settings.secure else "tcp")
    children: list[Child] = []
    agents: list[Child] = []
    restarts: dict[int, int] = {}
    with tempfile.TemporaryDirectory(prefix="shoal-launch-") as tmp:
        summary_path = Path(tmp) / "hub-summary.json"
        tracker_summary_path = Path(tmp) / "tracker-summary.json"
        creds: dict[str, list[str]] = {}
        if settings.secure:
            from simhub.wire.security import make_keys

            tls = endpoint.startswith("tls/")  # the default secure endpoint; a given tcp/ --listen: credentials only
            files = make_keys(Path(tmp) / "keys", settings.fish, endpoint, settings.namespace, tls=tls)
            creds = {role: ["--config", str(path)] for role, path in files.items()}
        try:
            meta = {
                "policy": settings.policy, "fish": settings.fish, "mode": settings.mode, "seed": settings.seed,
                "radius_cm": settings.radius_cm, "slots": settings.slots, "launched_by": "shoal launch",
            }  # fmt: skip
            meta_args = [a for k, v in meta.items() for a in ("--meta", f"{k}={v}")]
            recording = ["--namespace", settings.namespace, *meta_args]
            in_router = settings.record is not None and settings.record_in == "router"
            router_argv = ["router", "--listen", endpoint, *creds.get("router", [])]
            if in_router:
                router_argv += ["--record", settings.record, *recording]
            router = Child("router", router_argv, sink)
            children.append(router)
            _wait_ready(router, 20.0 if in_router else 10.0, stop)
            if settings.record is not None and not in_router:
                recorder = Child("recorder", ["record", "-o", settings.record, "--connect", endpoint, *recording,
                                              *creds.get("operator", [])], sink)  # fmt: skip
                children.append(recorder)
                _wait_ready(recorder, 20.0, stop)
            if settings.view_port is not None:
                view = Child("view", ["view", "--port", str(settings.view_port), "--connect", endpoint,
                                      "--namespace", settings.namespace, *creds.get("operator", [])], sink)  # fmt: skip
                children.append(view)
                _wait_ready(view, 20.0, stop)
            hub_argv = [
                "hub", "--mode", settings.mode, "--connect", endpoint, "--seed", str(settings.seed),
                "--min-fish", str(settings.fish), "--radius", str(settings.radius_cm), "--slots", settings.slots,
                "--hz", str(settings.hz), "--deadline", str(settings.deadline_s), "--namespace", settings.namespace,
                "--start-timeout", str(settings.start_timeout_s), "--summary", str(summary_path),
                *(["--steps", str(settings.steps)] if settings.steps is not None else []),
                *(["--duration", str(settings.duration_s)] if settings.duration_s is not None else []),
                *(["--plot", settings.plot] if settings.plot else []),
                *settings.hub_args, *creds.get("hub", []),
                *(["--on-leave", "stop"] if settings.respawn else []),
            ]  # fmt: skip
            if settings.source == "camera":
                hub_argv += ["--output", "video"]
                resolution = _option(hub_argv, "--resolution")
                calibration = Path(tmp) / "calibration.json"
                _calibrate_synthetic(calibration, resolution)
                camera_argv = ["camera", "--images", "--calibration", str(calibration), "--connect", endpoint,
                               "--namespace", settings.namespace, *settings.camera_args,
                               *creds.get("operator", [])]  # fmt: skip
                camera = Child("camera", camera_argv, sink)
                children.append(camera)
                _wait_ready(camera, 20.0, stop)
            if settings.source in ("tracker", "camera"):
                if settings.source == "tracker":
                    hub_argv += ["--output", "detections"]
                tracker_argv = [
                    "tracker",
                    "--connect",
                    endpoint,
                    "--namespace",
                    settings.namespace,
                    "--score",
                    "--summary",
                    str(tracker_summary_path),
                    *settings.tracker_args,
                ]
                tracker = Child("tracker", tracker_argv, sink)
                children.append(tracker)
                _wait_ready(tracker, 20.0, stop)
            hub = Child("hub", hub_argv, sink)
            children.append(hub)
            agent_argvs: list[list[str]] = []
            for i in range(settings.fish):
                # At most STARTING_AT_ONCE agents start together: on a small machine a hundred
                # interpreters starting at once would starve the router past the connect timeout.
                while sum(not c.ready.is_set() for c in agents) >= STARTING_AT_ONCE and not stop.is_set():
                    _check_started(agents)
                    stop.wait(0.02)
                agent_argvs.append([
                    "agent", "--id", str(i), "--policy", settings.policy, "--connect", endpoint,
                    "--namespace", settings.namespace, "--watchdog", str(settings.watchdog_s),
                    "--nice", str(settings.agent_nice), *creds.get(f"fish-{i}", []),
                ])  # fmt: skip
                agents.append(Child(f"agent {i}", agent_argvs[i], sink))
                children.append(agents[-1])
            backoff = [0.5] * len(agents)
            due: dict[int, float] = {}
            while hub.popen.poll() is None and not stop.is_set():
                if not settings.respawn:
                    _check_started(agents)
                hub.sample_rss()
                router.sample_rss()
                for i, c in enumerate(agents):
                    c.sample_rss()
                    if c.popen.poll() is not None and not getattr(c, "_reported", False):
                        c._reported = True  # type: ignore[attr-defined]
                        sink(f"{'launch':>9} | {c.name} (pid {c.pid}) exited with code {c.popen.returncode}")
                        if settings.respawn:
                            due[i] = time.monotonic() + backoff[i]
                            sink(f"{'launch':>9} | restarting {c.name} in {backoff[i]:g} s")
                            backoff[i] = min(2 * backoff[i], 8.0)
                for i, when in list(due.items()):
                    if time.monotonic() >= when:
                        del due[i]
                        peak = agents[i].rss_mb
                        agents[i] = Child(f"agent {i}", agent_argvs[i], sink)
                        agents[i].rss_mb = peak
                        children.append(agents[i])
                        restarts[i] = restarts.get(i, 0) + 1
                stop.wait(0.1)
        finally:
            interrupted = stop.is_set()
            for c in agents:
                c.terminate()  # all at once, then wait for each
            order = (
                "hub",
                "camera",
                "tracker",
                "recorder",
                "view",
                "router",
            )  # the recorder sees the agents leave and the hub's last state
            for c in [*agents, *[c for name in order for c in children if c.name == name]]:
                c.stop()
        hub_child = next((c for c in children if c.name == "hub"), None)
        hub_code = hub_child.popen.returncode if hub_child else None
        if not summary_path.exists():
            tail = "\n".join(hub_child.lines[-5:]) if hub_child else ""
            what = "interrupted before the hub finished" if interrupted else f"the hub exited with code {hub_code}"
            raise ShoalError(f"launch failed: {what}" + (f"; its last lines:\n{tail}" if tail else ""))
        summary = json.loads(summary_path.read_text())
        if settings.source in ("tracker", "camera"):
            summary["tracking"] = _tracking(summary, tracker_summary_path)
    summary["endpoint"] = endpoint
    summary["interrupted"] = interrupted
    summary["agents"] = [
        {
            "id": i,
            "pid": c.pid,
            "rss_mb": None if c.rss_mb is None else round(c.rss_mb, 1),
            "cpu_s": c.cpu_s,
            "cpu_s_startup": c.cpu_s_startup,
            "cpu_s_steps": _steps_cpu_s(c),
            "nice": c.counts.get("nice"),
            "exit_code": c.popen.returncode,
        }
        for i, c in enumerate(agents)
    ]
    summary["agents_cpu_s"] = {
        part: sum(a[f"cpu_s_{part}"] or 0.0 for a in summary["agents"]) for part in ("startup", "steps")
    }
    summary["restarts"] = {str(i): n for i, n in restarts.items()}
    summary["cpu_s"] = {
        c.name: c.cpu_s for c in children if c.name in ("router", "hub", "recorder", "camera", "tracker", "view")
    }
    if settings.record:
        summary["record"] = str(Path(settings.record).resolve())
    return summary


def _steps_cpu_s(agent: Child) -> float | None:
    """An agent's CPU time from its first action to its stop (None if it never acted).

    Its own figure when it printed one; else its /proc CPU time (in clock ticks) less its start-up.
    """
    if isinstance(agent.counts.get("cpu_s_steps"), (int, float)):
        return float(agent.counts["cpu_s_steps"])
    if agent.cpu_s is None or agent.cpu_s_startup is None:
        return None
    return max(0.0, round(agent.cpu_s - agent.cpu_s_startup, 4))


def _check_started(agents: list[Child]) -> None:
    """ShoalError if an agent exited before it was ready."""
    for c in agents:
        if not c.ready.is_set() and c.popen.poll() is not None:
            tail = "; ".join(c.lines[-2:])
            raise ShoalError(f"{c.name} exited with code {c.popen.returncode} while starting: {tail or 'no output'}")


def _wait_ready(child: Child, timeout_s: float, stop: threading.Event) -> None:
    deadline = time.monotonic() + timeout_s
    while not child.ready.wait(0.05):
        if child.popen.poll() is not None or time.monotonic() > deadline or stop.is_set():
            tail = "; ".join(child.lines[-3:])
            raise ShoalError(f"{child.name} did not start: {tail or 'no output'}")


def _option(argv: list[str], name: str) -> str | None:
    """The value of the last `name VALUE` in argv, or None."""
    values = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == name]
    return values[-1] if values else None


def _calibrate_synthetic(path: Path, resolution: str | None) -> None:
    """The synthetic camera's calibration (`shoal camera calibrate --corners synthetic`), written to `path`."""
    argv = [sys.executable, "-m", "shoal", "camera", "calibrate", "--corners", "synthetic", "-o", str(path)]
    argv += ["--resolution", resolution or "x".join(map(str, VideoSettings().resolution))]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise ShoalError(f"launch failed: the synthetic camera's calibration: {done.stderr.strip()[-300:]}")


def _tracking(hub_summary: dict, tracker_summary: Path) -> dict | None:
    """The tracker's score against the truth, with the camera's own error (the hub's) beside it."""
    if not tracker_summary.exists():
        return None
    tracking = json.loads(tracker_summary.read_text()).get("tracking") or {}
    return {**tracking, "raw_rmse_cm": hub_summary.get("camera", {}).get("raw_rmse_cm")}


def format_summary(summary: dict) -> str:
    """The launch summary as text: steps, error ROWs, step time, refusals, each agent's pid, peak RSS and CPU."""
    from simhub.metrics import format_rows

    lines = [f"{summary['steps']} steps, {summary['mode']}, seed {summary['seed']}, fish {summary['fish']}"]
    if summary["results"]:
        lines.append(format_rows(summary["results"], summary["radius_cm"]))
    step = summary["step_ms"]
    if step["median"] is not None:
        lines.append(
            f"step time: median {step['median']:.2f} ms, p99 {step['p99']:.2f} ms; late steps {summary['late_steps']}"
        )
    if summary["rejected"]:
        lines.append(f"messages refused by the hub: {summary['rejected']}")
    lines.append(f"{'agent':>5} {'pid':>8} {'peak RSS MB':>12} {'CPU s start-up':>15} {'CPU s steps':>12}")
    for a in summary["agents"]:
        rss = "?" if a["rss_mb"] is None else f"{a['rss_mb']:.1f}"
        startup = "?" if a.get("cpu_s_startup") is None else f"{a['cpu_s_startup']:.2f}"
        steps = "?" if a.get("cpu_s_steps") is None else f"{a['cpu_s_steps']:.2f}"
        lines.append(f"{a['id']:>5} {a['pid']:>8} {rss:>12} {startup:>15} {steps:>12}")
    return "\n".join(lines)
