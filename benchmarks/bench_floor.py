"""The floor under shoal's lockstep runtime: its Zenoh graph, keys, payload sizes and options, and no shoal code.

    python benchmarks/bench_floor.py                          # 3 and 10 fish, 5 alternating rounds
    python benchmarks/bench_floor.py --fish 2 3 10 --steps 300 --rounds 7

One router process (eclipse-zenoh in router mode, configured as `shoal router` configures it),
one "hub" process and N "echo" processes, every one a separate interpreter that imports zenoh
and the standard library only. Each step the hub publishes fish i's observation on
`shoal/fish/{i}/obs` (batched, not express, congestion control BLOCK, as simhub/hub.py), waits for N
answers on `shoal/fish/*/action` (blocked in Zenoh's receive on a FIFO channel, a waker thread ending the wait at
the deadline, as simhub.hub_inbox) and publishes the
swarm state on `shoal/swarm/state` (BLOCK); it publishes a hub status once a second and waits
for the echoes' liveliness tokens `shoal/fish/{i}/alive` before the first step. Each echo does
what `agents.controller.run_agent` does around its controller: its main thread waits in Zenoh's
receive on a FIFO channel, takes the newest sample and publishes fish i's answer (express, BLOCK),
under the Zenoh runtime `shoal agent` uses (`simhub.wire.session.ONE_LINK_RUNTIME`). The payloads
are the runtime's own messages for N fish, encoded once by shoal in this (the parent) process
before anything starts; the children send those bytes. The hub times a step as shoal's hub
does (from the first observation out to the state out) and counts every step.

CPU per message: the parent reads each child's CPU (every thread's run time from
/proc/PID/task/*/schedstat, in ns) when the hub is about to send the first observation and
after the last state, while the graph is idle; the hub waits for the parent at both points.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMESPACE = "shoal"
DEADLINE_S = 1.0
"""How long the hub waits for a step's answers (shoal hub's --deadline default)."""
STATUS_PERIOD_S = 1.0
"""The hub's status period (simhub.hub.STATUS_PERIOD_S)."""
REALTIME_CATCH_UP = 0.5
"""Realtime: a step started later than this fraction of a period counts as late (simhub.hub.REALTIME_CATCH_UP)."""
STARTING_AT_ONCE = 4
"""Echoes started together before waiting for one to be ready (as shoal.launch starts agents)."""
CONNECT_TIMEOUT_MS = 5000
ACTION_QUEUE = 8192
"""Samples the hub's FIFO channel of answers holds (simhub.hub.ACTION_QUEUE; tests/test_floor.py checks)."""
WAKE_FISH = "hub-wake"
"""The key segment of the hub's own nudge (simhub.hub_inbox.WAKE_FISH)."""
WAKER_POLL_S = 0.1
"""How often the waker looks at the deadline (simhub.hub_inbox.WAKER_POLL_S)."""
OBS_EXPRESS = False
"""Whether the hub's observations are express (simhub.wire.session.OBSERVATIONS_EXPRESS; tests/test_floor.py
checks that the two agree)."""


# --- the children: zenoh and the standard library only ------------------------------------
def _die_with_parent() -> None:
    """Ask Linux for SIGTERM when the benchmark dies, so that no child outlives it."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop_event() -> threading.Event:
    """An Event set by SIGTERM or SIGINT, from a thread: set in the handler, it can deadlock a `stop.wait()` (as in
    shoal.process, which these shoal-free echoes do not import)."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: threading.Thread(target=stop.set, daemon=True).start())
    return stop


def _config(mode: str, endpoint: str):
    """The zenoh.Config shoal's processes use (simhub.wire.session.zenoh_config): multicast scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if mode == "router":
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        conf.insert_json5("listen/exit_on_failure", "true")
    else:
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
        conf.insert_json5("connect/exit_on_failure", "true")
    return conf


def _ready(role: str) -> None:
    """Say ready, naming any shoal package this child has imported (there must be none)."""
    foreign = sorted(m for m in sys.modules if m.split(".")[0] in ("shoal", "simhub", "agents", "tracker", "replay"))
    print(f"{role} ready {json.dumps(foreign)}", flush=True)


def serve_router(endpoint: str) -> None:
    """The router: zenoh in router mode on `endpoint` until SIGTERM."""
    import zenoh

    stop = _stop_event()
    with zenoh.open(_config("router", endpoint)):
        _ready("router")
        stop.wait()


def serve_echo(endpoint: str, fish: int, payloads: dict) -> None:
    """Fish `fish`'s stand-in: answer the newest observation with the fish's action bytes until SIGTERM, receiving
    as `agents.controller.run_agent` does: blocked in Zenoh's own receive on a FIFO channel, woken on stop by an
    empty sample put on its own key that never leaves the session."""
    import zenoh

    stop = _stop_event()
    answer = payloads["action"][fish].encode()
    block = zenoh.CongestionControl.BLOCK
    obs_key = f"{NAMESPACE}/fish/{fish}/obs"
    with zenoh.open(_config("client", endpoint)) as session:
        pub = session.declare_publisher(f"{NAMESPACE}/fish/{fish}/action", express=True, congestion_control=block)
        sub = session.declare_subscriber(obs_key, zenoh.handlers.FifoChannel(64))
        token = session.liveliness().declare_token(f"{NAMESPACE}/fish/{fish}/alive")

        def wake_on_stop() -> None:
            stop.wait()
            session.put(obs_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

        threading.Thread(target=wake_on_stop, daemon=True).start()
        _ready(f"echo {fish}")
        try:
            while not stop.is_set():
                payload = sub.recv().payload.to_bytes()
                while (newer := sub.try_recv()) is not None:  # the newest of several waiting, as run_agent answers
                    payload = newer.payload.to_bytes()
                if payload:
                    pub.put(answer)
        finally:
            token.undeclare()
            sub.undeclare()
            pub.undeclare()


def serve_hub(endpoint: str, n: int, steps: int, payloads: dict, hz: float = 0.0) -> None:
    """The hub's stand-in: wait for n tokens, run `steps` lockstep steps (or realtime ones at `hz`), print the step
    times as JSON."""
    import zenoh

    _stop_event()
    block = zenoh.CongestionControl.BLOCK
    obs = [p.encode() for p in payloads["obs"]]
    state, status = payloads["state"].encode(), payloads["status"].encode()
    alive: queue.SimpleQueue = queue.SimpleQueue()
    deadline = [math.inf]
    """When the lockstep wait for answers ends (time.monotonic), as simhub.hub_inbox.HubWaker is armed."""
    with zenoh.open(_config("client", endpoint)) as session:
        put_kind = zenoh.SampleKind.PUT
        obs_pubs = [
            session.declare_publisher(f"{NAMESPACE}/fish/{i}/obs", express=OBS_EXPRESS, congestion_control=block)
            for i in range(n)
        ]
        state_pub = session.declare_publisher(f"{NAMESPACE}/swarm/state", congestion_control=block)
        status_pub = session.declare_publisher(f"{NAMESPACE}/hub/status")
        answers = session.declare_subscriber(f"{NAMESPACE}/fish/*/action", zenoh.handlers.FifoChannel(ACTION_QUEUE))
        wake_key = f"{NAMESPACE}/fish/{WAKE_FISH}/action"

        def waker() -> None:  # as HubWaker: polls, and ends a blocked receive once its deadline passed
            fired = None
            while True:
                due = deadline[0]
                time.sleep(WAKER_POLL_S if due == fired else min(WAKER_POLL_S, max(0.0, due - time.monotonic())))
                if due != fired and time.monotonic() >= due:
                    fired = due
                    session.put(wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

        threading.Thread(target=waker, daemon=True).start()
        subs = [
            answers,
            session.liveliness().declare_subscriber(
                f"{NAMESPACE}/fish/*/alive", lambda s: alive.put((str(s.key_expr), s.kind == put_kind)), history=True
            ),
        ]
        _ready("hub")
        members: set[str] = set()
        while len(members) < n:
            key, up = alive.get(timeout=120)
            (members.add if up else members.discard)(key)
        print("measuring", flush=True)
        sys.stdin.readline()  # the parent has read every process's CPU
        times, missed, last_status = [], 0, 0.0
        late, answered = 0, 0
        period, next_tick = (1.0 / hz if hz else 0.0), time.monotonic()
        for _ in range(steps):
            if time.monotonic() - last_status > STATUS_PERIOD_S:
                status_pub.put(status)
                last_status = time.monotonic()
            if hz:  # as simhub.hub's realtime loop: due at the tick, late past half a period, no catching up
                now = time.monotonic()
                if now < next_tick:
                    time.sleep(next_tick - now)
                    now = time.monotonic()
                late += now - next_tick > REALTIME_CATCH_UP * period
                next_tick += period
                if next_tick < now - period:
                    next_tick = now + period
                t0 = time.perf_counter()
                while (sample := answers.try_recv()) is not None:  # the answers that came since the last tick
                    answered += bool(sample.payload.to_bytes())
                state_pub.put(state)
                for pub, payload in zip(obs_pubs, obs, strict=True):
                    pub.put(payload)
                times.append(time.perf_counter() - t0)
                continue
            t0 = time.perf_counter()
            for pub, payload in zip(obs_pubs, obs, strict=True):
                pub.put(payload)
            deadline[0], got = time.monotonic() + DEADLINE_S, 0
            while got < n:  # blocked in Zenoh's receive, as simhub.hub's lockstep loop
                if answers.recv().payload.to_bytes():
                    got += 1
                elif time.monotonic() >= deadline[0]:  # the waker's nudge: the deadline passed
                    missed += n - got
                    break
            deadline[0] = math.inf
            state_pub.put(state)
            times.append(time.perf_counter() - t0)
        print("measured", flush=True)
        sys.stdin.readline()
        for sub in subs:
            sub.undeclare()
    print(json.dumps({"step_s": times, "missed": missed, "late": late, "answered": answered}), flush=True)


# --- the parent -----------------------------------------------------------------------------
def runtime_payloads(n: int, step: int = 150) -> dict:
    """The runtime's messages for fish 0..n-1 at `step` of a lockstep run, encoded by shoal: what the floor sends."""
    from shoal import __version__
    from simhub.swarm import SwarmSettings, SwarmSim
    from simhub.wire.cpg import cpg_parameters
    from simhub.wire.messages import FishAction, HubStatus

    sim = SwarmSim(SwarmSettings(seed=0), "lockstep")
    sim.set_members(list(range(n)))
    action = 7  # middle speed, straight on; the 15 actions encode to 199-207 bytes
    for _ in range(step):
        sim.advance({f: action for f in range(n)})
    now = time.time()
    status = HubStatus(now, "running", "lockstep", 0, step, 25.0, "table", list(range(n)), {}, __version__)
    return {
        "obs": [m.encode().decode() for m in sim.observations(now)],
        "action": [
            FishAction(f, step, now, action, cpg_parameters(action), "policy").encode().decode() for f in range(n)
        ],
        "state": sim.state(now, [action] * n, []).encode().decode(),
        "status": status.encode().decode(),
    }


def free_endpoint() -> str:
    """A tcp loopback endpoint on a port that was free a moment ago (as shoal.launch.free_endpoint)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def cpu_ns(pid: int) -> int:
    """CPU time (ns) of every live thread of process `pid`, from /proc/PID/task/*/schedstat."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            pass  # a thread that ended meanwhile
    return total


def peak_rss_mb(pid: int) -> float | None:
    """The process's peak resident set size (VmHWM) in MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return None


class FloorProc:
    """One child of the floor (`bench_floor.py --role ...`), its output lines queued by a reader thread."""

    def __init__(self, role: str, *args: str, argv: list[str] | None = None, env: dict | None = None) -> None:
        """`bench_floor.py --role ROLE ARGS...`, or `python ARGV...` when argv is given; `env` added to its
        environment."""
        self.role = role
        argv = [str(Path(__file__).resolve()), "--role", role, *args] if argv is None else argv
        self.popen = subprocess.Popen(
            [sys.executable, *argv],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        )
        self.lines: queue.SimpleQueue = queue.SimpleQueue()
        self.tail: list[str] = []
        self.shoal_modules: list[str] | None = None
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def expect(self, prefix: str, timeout_s: float) -> str:
        """The next output line starting with `prefix` (earlier lines are kept as the tail); RuntimeError otherwise."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                line = None
            if line is None:
                raise RuntimeError(f"no {prefix!r} from the floor's {self.role}; its last lines: {self.tail[-5:]}")
            if line.startswith(prefix):
                return line
            self.tail = [*self.tail[-20:], line]

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Wait for its ready line and remember the shoal modules it names."""
        line = self.expect(self.role, timeout_s)
        self.shoal_modules = json.loads(line.split(" ready ", 1)[1])

    def tell(self, text: str) -> None:
        """One line to the child's stdin."""
        assert self.popen.stdin is not None
        self.popen.stdin.write(text + "\n")
        self.popen.stdin.flush()

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after 5 s."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            self.popen.wait(5)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()


def run_floor(n: int, steps: int = 300, payloads: dict | None = None, hz: float = 0.0) -> dict:
    """One floor run of n echoes and `steps` lockstep steps (realtime ones at `hz`): step time, CPU per message,
    payload sizes (and late steps)."""
    import numpy as np

    from simhub.wire.session import ONE_LINK_RUNTIME

    payloads = payloads or runtime_payloads(n)
    echo_env = {"ZENOH_RUNTIME": os.environ.get("ZENOH_RUNTIME", ONE_LINK_RUNTIME)}  # as `shoal agent` runs Zenoh
    endpoint = free_endpoint()
    procs: list[FloorProc] = []
    with tempfile.TemporaryDirectory(prefix="shoal-floor-") as tmp:
        path = Path(tmp) / "payloads.json"
        path.write_text(json.dumps(payloads))
        common = ["--endpoint", endpoint, "--payloads", str(path)]
        try:
            router = FloorProc("router", *common)
            procs.append(router)
            router.wait_ready()
            hub = FloorProc("hub", *common, "--n", str(n), "--steps", str(steps), "--hz", str(hz))
            procs.append(hub)
            hub.wait_ready()
            echoes: list[FloorProc] = []
            for i in range(n):
                if len(echoes) >= STARTING_AT_ONCE:
                    echoes[-STARTING_AT_ONCE].wait_ready()
                echoes.append(FloorProc("echo", *common, "--id", str(i), env=echo_env))
            procs.extend(echoes)
            for e in echoes[-STARTING_AT_ONCE:]:
                e.wait_ready()
            hub.expect("measuring", 120)
            before = {p.popen.pid: cpu_ns(p.popen.pid) for p in procs}
            hub.tell("go")
            hub.expect("measured", 60 + steps * 2 * DEADLINE_S)
            after = {p.popen.pid: cpu_ns(p.popen.pid) for p in procs}
            rss = [peak_rss_mb(e.popen.pid) for e in echoes]
            hub.tell("done")
            result = json.loads(hub.expect("{", 30))
        finally:
            for p in reversed(procs):  # echoes, hub, router
                p.stop()
    used_us = {pid: (after[pid] - before[pid]) / 1e3 for pid in before}
    echo_round_us = [used_us[e.popen.pid] / steps for e in echoes]
    echo_start_s = [before[e.popen.pid] / 1e9 for e in echoes]
    messages = 2 * n + 1  # per step: n observations and n answers through the router, one state
    times_ms = np.asarray(result["step_s"]) * 1e3
    hub_step_us = used_us[hub.popen.pid] / steps
    router_step_us = used_us[router.popen.pid] / steps
    return {
        "fish": n,
        "steps": steps,
        "step_median_ms": float(np.median(times_ms)),
        "step_p99_ms": float(np.percentile(times_ms, 99)),
        "missed_answers": result["missed"],
        "hz": hz,
        "late_steps": result["late"],
        "late_fraction": result["late"] / steps,
        "answers_per_step": result["answered"] / steps if hz else float(n),
        "payload_bytes": {
            "obs": int(np.median([len(p) for p in payloads["obs"]])),
            "action": int(np.median([len(p) for p in payloads["action"]])),
            "state": len(payloads["state"]),
            "status": len(payloads["status"]),
        },
        "cpu_us_per_step": {
            "hub": hub_step_us,
            "router": router_step_us,
            "echoes": float(np.sum(echo_round_us)),
            "all": hub_step_us + router_step_us + float(np.sum(echo_round_us)),
        },
        "cpu_us_per_message": {
            "hub": hub_step_us / messages,  # n sent, n received, one state sent
            "router": router_step_us / messages,  # every message of the step passes it once
            "echo": float(np.median(echo_round_us)) / 2,  # one received, one sent
        },
        "echo_cpu_us_per_round": {"median": float(np.median(echo_round_us)), "max": float(np.max(echo_round_us))},
        "echo_startup_cpu_s": {"median": float(np.median(echo_start_s)), "max": float(np.max(echo_start_s))},
        "echo_rss_mb_max": max(r for r in rss if r is not None),
        "shoal_modules_in_children": sorted({m for p in procs for m in p.shoal_modules or []}),
    }


def summarise(runs: list[dict]) -> dict:
    """Medians over the rounds of one fish count (and each round's medians, for the spread)."""
    import numpy as np

    def med(get) -> float:
        return float(np.median([get(r) for r in runs]))

    return {
        "fish": runs[0]["fish"],
        "steps": runs[0]["steps"],
        "rounds": len(runs),
        "step_median_ms": med(lambda r: r["step_median_ms"]),
        "step_p99_ms": med(lambda r: r["step_p99_ms"]),
        "step_median_ms_range": [min(r["step_median_ms"] for r in runs), max(r["step_median_ms"] for r in runs)],
        "missed_answers": sum(r["missed_answers"] for r in runs),
        "payload_bytes": runs[0]["payload_bytes"],
        "cpu_us_per_step": {k: med(lambda r, k=k: r["cpu_us_per_step"][k]) for k in runs[0]["cpu_us_per_step"]},
        "cpu_us_per_message": {
            k: med(lambda r, k=k: r["cpu_us_per_message"][k]) for k in runs[0]["cpu_us_per_message"]
        },
        "echo_cpu_us_per_round": med(lambda r: r["echo_cpu_us_per_round"]["median"]),
        "echo_startup_cpu_s": med(lambda r: r["echo_startup_cpu_s"]["median"]),
        "echo_rss_mb_max": max(r["echo_rss_mb_max"] for r in runs),
        "shoal_modules_in_children": sorted({m for r in runs for m in r["shoal_modules_in_children"]}),
        "runs": [{k: r[k] for k in ("step_median_ms", "step_p99_ms", "missed_answers")} for r in runs],
    }


def format_table(rows: list[dict]) -> str:
    """The floor's figures, one line per fish count."""
    head = (
        "| fish | step median ms (range) | step p99 ms | CPU us/step: hub / router / echoes | "
        "CPU us/message: hub / router / echo | echo start-up CPU s | payload B: obs / action / state |"
    )
    lines = [head, "|" + "---:|" * 7]
    for r in rows:
        c, m, b = r["cpu_us_per_step"], r["cpu_us_per_message"], r["payload_bytes"]
        lo, hi = r["step_median_ms_range"]
        lines.append(
            f"| {r['fish']} | {r['step_median_ms']:.2f} ({lo:.2f}-{hi:.2f}) | {r['step_p99_ms']:.2f} | "
            f"{c['hub']:.0f} / {c['router']:.0f} / {c['echoes']:.0f} | "
            f"{m['hub']:.0f} / {m['router']:.0f} / {m['echo']:.0f} | {r['echo_startup_cpu_s']:.2f} | "
            f"{b['obs']} / {b['action']} / {b['state']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fish", type=int, nargs="+", default=[3, 10])
    parser.add_argument("--steps", type=int, default=300, help="lockstep steps per run, every one counted")
    parser.add_argument("--rounds", type=int, default=5, help="runs per fish count, the counts alternating")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "floor.json"))
    parser.add_argument("--role", choices=["router", "hub", "echo"], help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--payloads", help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--hz", type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("--id", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        _die_with_parent()
        payloads = json.loads(Path(args.payloads).read_text())
        if args.role == "router":
            serve_router(args.endpoint)
        elif args.role == "hub":
            serve_hub(args.endpoint, args.n, args.steps, payloads, args.hz)
        else:
            serve_echo(args.endpoint, args.id, payloads)
        return

    import platform
    from datetime import date

    from tqdm import tqdm

    sys.path.insert(0, str(ROOT))
    payloads = {n: runtime_payloads(n) for n in args.fish}
    runs: dict[int, list[dict]] = {n: [] for n in args.fish}
    with tqdm(total=args.rounds * len(args.fish), desc="floor") as bar:
        for _ in range(args.rounds):
            for n in args.fish:
                runs[n].append(run_floor(n, args.steps, payloads[n]))
                bar.update()
    rows = [summarise(runs[n]) for n in args.fish]
    out = {"date": date.today().isoformat(), "machine": platform.processor() or platform.machine(),
           "cpus": os.cpu_count(), "floor": rows}  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(format_table(rows))


if __name__ == "__main__":
    main()
