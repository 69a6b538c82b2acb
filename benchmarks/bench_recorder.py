"""The recorder (issue 15): its messages per second against a bare Zenoh subscriber's, and its cost to a lockstep run.

    python benchmarks/bench_recorder.py              # 5 throughput rounds, 5 + 5 lockstep pairs (about 8 min)
    python benchmarks/bench_recorder.py --rounds 7 --pairs 0 --bare-pairs 0 --profile /tmp/recorder-profile

Throughput: one router (bench_floor's: eclipse-zenoh in router mode as `shoal router` configures
it) and `--publishers` publisher processes that import zenoh and the standard library only. They
put the runtime's message pattern as fast as they can: per step the observation of each of 10
fish on `shoal/fish/{i}/obs`, its action on `shoal/fish/{i}/action` (both express) and the swarm
state on `shoal/swarm/state`, all reliable with congestion control BLOCK, as simhub/hub.py and
agents/controller.py declare them. The bytes are shoal's own messages of `CYCLE_STEPS`
consecutive steps of a 10-fish lockstep run (bench_floor.runtime_payloads), cycled. The receiver
is, alternating round by round (and which goes first alternating too): (a) a bare Zenoh
subscriber process on `shoal/**` whose callback appends the receive time (time.time_ns) to a
list, or (b) `shoal record -o FILE --connect ...`, whose callback takes the same time as the
message's log_time. Publishers start once the receiver is subscribed (its ready line, then each
publisher waits until every one of its publishers has a matching subscriber).

- received/s: (messages - 1) / (last - first receive time), the same formula for both.
- written/s (recorder): the same messages over first receive to the moment the recorder was
  done writing them: the first 50 ms window after the publishers finished in which the recorder
  used under 10% of a core (its main loop drains its queue at full speed until it is empty).
  A recorder that receives fast but writes slowly shows it here (and its queue grows meanwhile).
- dropped: published - received (bare) or published - recorded (in the file, read back with
  replay.recording.read_recording once the recorder has exited on SIGTERM; the file must be whole).
- CPU us per message of the receiver, router and publishers, from /proc/PID/task/*/schedstat.

Cost: `shoal launch --fish 10 --policy classical --steps 1000 --json` with and without
`--record FILE` (recorded on the router's own session, the launch's default), `--pairs` pairs, the
order within a pair alternating; each run's median step_ms from the launch summary, the ratio with /
without per pair, and the median of those ratios. The same with `--record-in process` (a `shoal
record` client, `--process-pairs`), and with, instead of any recorder, this file's bare subscriber
on the launch's router (`--bare-pairs`): the cost of any one more client subscribing to every
message (the router sends each message twice and one more process wakes for each), which a
recorder in the router does not pay.

Final figures should be taken on a quiet machine: before its first run and before each next one
the benchmark waits (polling every 30 s, at most `--wait-limit`, 40 min, in all) while another
benchmark (bench_soak.py, bench_camera.py, shoal train) runs; its JSON says how long it waited,
whether it gave up, and how many runs had another benchmark beside them at their end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_floor import (
    NAMESPACE,
    FloorProc,
    _config,
    _die_with_parent,
    _ready,
    _stop_event,
    cpu_ns,
    free_endpoint,
)

ROOT = Path(__file__).resolve().parents[1]
FISH = 10
CYCLE_STEPS = 10
"""Distinct steps of payloads the publishers cycle through (each step's values, step and stamp differ)."""
WRITING_REPEATS = 20
"""The writing side is fed the golden recording's messages this many times over (about 18,000)."""
MATCH_TIMEOUT_S = 30.0
IDLE_WINDOW_S = 0.05
IDLE_CPU_FRACTION = 0.10
"""A process using under this fraction of a core over IDLE_WINDOW_S is idle."""
QUIET_S = 0.5
"""After the publishers finish, the receiver and the router must be idle this long before anything is counted."""
RATIO_TARGET = 0.8
"""Issue 15: the recorder receives at least this fraction of what a bare subscriber receives per second."""
COST_TARGET = 1.10
"""Issue 15: a 10-fish lockstep run's median step with recording at most this many times without."""
OTHER_BENCHMARKS = ("bench_soak.py", "bench_camera.py", "shoal train")
"""Command lines (pgrep -f) of the other long measurements on this machine: final figures wait for them to end."""


# --- the children: zenoh and the standard library only ------------------------------------
def serve_publisher(endpoint: str, cycle_path: str, share: int, shares: int, steps: int) -> None:
    """Put `steps` steps of the runtime's pattern for fish i with i % shares == share (and the state if share is 0)."""
    import zenoh

    _stop_event()
    cycle = json.loads(Path(cycle_path).read_text())
    fish = [i for i in range(len(cycle[0]["obs"])) if i % shares == share]
    block, reliable = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
    with zenoh.open(_config("client", endpoint)) as session:

        def declare(key: str, express: bool):
            return session.declare_publisher(key, express=express, congestion_control=block, reliability=reliable)

        obs = [declare(f"{NAMESPACE}/fish/{i}/obs", True) for i in fish]
        act = [declare(f"{NAMESPACE}/fish/{i}/action", True) for i in fish]
        state = [declare(f"{NAMESPACE}/swarm/state", False)] if share == 0 else []
        steps_bytes = [
            ([m["obs"][i].encode() for i in fish], [m["action"][i].encode() for i in fish], m["state"].encode())
            for m in cycle
        ]
        _ready(f"publisher {share}")
        due = time.monotonic() + MATCH_TIMEOUT_S
        while not all(p.matching_status.matching for p in (*obs, *act, *state)):
            if time.monotonic() > due:
                raise SystemExit(f"publisher {share}: no matching subscriber within {MATCH_TIMEOUT_S:g} s")
            time.sleep(0.01)
        print("matched", flush=True)
        sys.stdin.readline()  # go
        start_ns = time.time_ns()
        for step in range(steps):
            obs_bytes, act_bytes, state_bytes = steps_bytes[step % len(steps_bytes)]
            for pub, payload in zip(obs, obs_bytes, strict=True):
                pub.put(payload)
            for pub, payload in zip(act, act_bytes, strict=True):
                pub.put(payload)
            for pub in state:
                pub.put(state_bytes)
        end_ns = time.time_ns()
        published = steps * (len(obs) + len(act) + len(state))
        print(json.dumps({"published": published, "start_ns": start_ns, "end_ns": end_ns}), flush=True)
        sys.stdin.readline()  # done: the receiver has counted; closing earlier could drop what is still queued
        for pub in (*obs, *act, *state):
            pub.undeclare()


def serve_subscriber(endpoint: str) -> None:
    """The bare subscriber: every sample under the namespace has its receive time appended; `count` prints them."""
    import zenoh

    _stop_event()
    received_ns: list[int] = []  # list.append is atomic: the callback does nothing else
    with zenoh.open(_config("client", endpoint)) as session:
        sub = session.declare_subscriber(f"{NAMESPACE}/**", lambda _sample: received_ns.append(time.time_ns()))
        _ready("subscriber")
        for line in sys.stdin:
            if line.strip() != "count":
                break
            n = len(received_ns)
            first, last = (received_ns[0], received_ns[n - 1]) if n else (None, None)
            print(json.dumps({"received": n, "first_ns": first, "last_ns": last}), flush=True)
        sub.undeclare()


# --- the parent -----------------------------------------------------------------------------
class Proc(FloorProc):
    """A child of this benchmark (`python ARGV...`), read and told as bench_floor's children are."""

    def __init__(self, role: str, argv: list[str]) -> None:
        super().__init__(role, argv=argv)


def own(role: str, *args: str) -> Proc:
    """One of this file's child roles."""
    return Proc(role, [str(Path(__file__).resolve()), "--role", role, *args])


def payload_cycle(n: int = FISH, steps: int = CYCLE_STEPS) -> list[dict]:
    """The runtime's messages of n fish at `steps` consecutive lockstep steps (bench_floor.runtime_payloads)."""
    from bench_floor import runtime_payloads

    return [runtime_payloads(n, 150 + k) for k in range(steps)]


def published_keys(n: int = FISH) -> set[str]:
    """The keys the publishers put on."""
    return {f"{NAMESPACE}/swarm/state"} | {f"{NAMESPACE}/fish/{i}/{k}" for i in range(n) for k in ("obs", "action")}


def wait_until_written(receiver: int, router: int, timeout_s: float = 300.0) -> int:
    """Wait for the receiver and router to be idle QUIET_S; returns when the receiver first went idle (time.time_ns).

    Called once the publishers have finished: the receiver is busy until its queue is empty.
    """
    last = {pid: cpu_ns(pid) for pid in (receiver, router)}
    first_idle_ns = None
    busy_at = time.monotonic()
    due = time.monotonic() + timeout_s
    while time.monotonic() - busy_at < QUIET_S:
        if time.monotonic() > due:
            raise RuntimeError(f"the receiver was still busy {timeout_s:g} s after the publishers finished")
        window_start_ns = time.time_ns()
        time.sleep(IDLE_WINDOW_S)
        now = {pid: cpu_ns(pid) for pid in (receiver, router)}
        busy = {pid: now[pid] - last[pid] > IDLE_CPU_FRACTION * IDLE_WINDOW_S * 1e9 for pid in now}
        last = now
        if first_idle_ns is None and not busy[receiver]:
            first_idle_ns = window_start_ns
        if any(busy.values()):
            busy_at = time.monotonic()
    assert first_idle_ns is not None
    return first_idle_ns


def rate_per_s(messages: int, first_ns: int, last_ns: int) -> float:
    """Messages per second over a span of receive times: (messages - 1) intervals."""
    return (messages - 1) / max((last_ns - first_ns) / 1e9, 1e-9)


def count_recording(path: Path, keys: set[str]) -> dict:
    """Messages on `keys` in a finished recording and the span of their receive times (log_time, ns)."""
    from replay.recording import read_recording

    entries = [e for e in read_recording(path).entries if e.topic in keys]
    times = [e.log_time_ns for e in entries]
    return {"received": len(entries), "first_ns": min(times, default=None), "last_ns": max(times, default=None)}


def throughput_run(
    receiver: str, steps: int, cycle_path: Path, publishers: int, folder: Path, profile: Path | None = None
) -> dict:
    """One round with `receiver` 'bare' or 'recorder': published, received, rates, dropped and CPU per message."""
    endpoint = free_endpoint()
    procs: list[FloorProc] = []
    record = folder / f"throughput-{time.time_ns()}.mcap"
    spy = None
    try:
        router = FloorProc("router", "--endpoint", endpoint, "--payloads", str(cycle_path))
        procs.append(router)
        router.wait_ready()
        if receiver == "bare":
            rx = own("subscriber", "--endpoint", endpoint)
            procs.append(rx)
            rx.wait_ready()
        else:
            rx = Proc("recorder", ["-m", "shoal", "record", "-o", str(record), "--connect", endpoint])
            procs.append(rx)
            rx.expect("recorder ready", 60)
            if profile is not None:
                spy = subprocess.Popen(
                    ["py-spy", "record", "-p", str(rx.popen.pid), "--rate", "200", "--threads", "--native",
                     "--format", "raw", "-o", str(profile)],
                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                )  # fmt: skip
                time.sleep(1.0)  # py-spy attaches
        pubs = []
        for k in range(publishers):
            pubs.append(own("publisher", "--endpoint", endpoint, "--payloads", str(cycle_path),
                            "--share", str(k), "--shares", str(publishers), "--steps", str(steps)))  # fmt: skip
            procs.append(pubs[-1])
        for p in pubs:
            p.wait_ready()
            p.expect("matched", MATCH_TIMEOUT_S + 10)
        pids = {p.popen.pid for p in procs}
        before = {pid: cpu_ns(pid) for pid in pids}
        for p in pubs:
            p.tell("go")
        sent = [json.loads(p.expect("{", 60 + steps * 0.05)) for p in pubs]
        idle_ns = wait_until_written(rx.popen.pid, router.popen.pid)
        after = {pid: cpu_ns(pid) for pid in pids}
        if receiver == "bare":
            rx.tell("count")
            got = json.loads(rx.expect("{", 30))
        else:
            rx.stop()
            if rx.popen.returncode != 0:
                raise RuntimeError(f"shoal record exited with code {rx.popen.returncode}: {rx.tail[-5:]}")
            got = count_recording(record, published_keys())
        for p in pubs:
            p.tell("done")
    finally:
        for p in reversed(procs):
            p.stop()
        if spy is not None:
            _, err = spy.communicate(timeout=60)
            if spy.returncode != 0:
                print(f"py-spy exited {spy.returncode}: {err.strip()[-500:]}", file=sys.stderr)
        record.unlink(missing_ok=True)
    published = sum(s["published"] for s in sent)
    used_us = {pid: (after[pid] - before[pid]) / 1e3 for pid in before}
    n = max(got["received"], 1)
    out = {
        "receiver": receiver,
        "published": published,
        "received": got["received"],
        "dropped": published - got["received"],
        "received_per_s": rate_per_s(got["received"], got["first_ns"], got["last_ns"]),
        "published_per_s": rate_per_s(published, min(s["start_ns"] for s in sent), max(s["end_ns"] for s in sent)),
        "cpu_us_per_message": {
            "receiver": used_us[rx.popen.pid] / n,
            "router": used_us[router.popen.pid] / n,
            "publishers": sum(used_us[p.popen.pid] for p in pubs) / n,
        },
        "shoal_modules_in_bare_children": sorted(
            {m for p in procs if p is not rx or receiver == "bare" for m in p.shoal_modules or []}
        ),
    }
    if receiver == "recorder":
        out["written_per_s"] = rate_per_s(got["received"], got["first_ns"], max(got["last_ns"], idle_ns))
        out["queue_drained_s_after_last"] = max(0.0, (idle_ns - got["last_ns"]) / 1e9)
    return out


def throughput(rounds: int, steps: int, publishers: int, folder: Path, bar, gate: QuietGate) -> dict:
    """`rounds` rounds of a bare run and a recorder run (which goes first alternating); medians and the ratio."""
    import numpy as np

    cycle_path = folder / "cycle.json"
    cycle_path.write_text(json.dumps(payload_cycle()))
    runs: dict[str, list[dict]] = {"bare": [], "recorder": []}
    for r in range(rounds):
        for receiver in ("bare", "recorder") if r % 2 == 0 else ("recorder", "bare"):
            gate.wait()
            runs[receiver].append(throughput_run(receiver, steps, cycle_path, publishers, folder))
            runs[receiver][-1]["other_benchmarks"] = len(others_running())
            bar.update()
    med = lambda xs: float(np.median(xs))  # noqa: E731
    rows = {}
    for receiver, rs in runs.items():
        rows[receiver] = {
            "received_per_s": med([x["received_per_s"] for x in rs]),
            "received_per_s_range": [min(x["received_per_s"] for x in rs), max(x["received_per_s"] for x in rs)],
            "published_per_s": med([x["published_per_s"] for x in rs]),
            "published": sum(x["published"] for x in rs),
            "received": sum(x["received"] for x in rs),
            "dropped": sum(x["dropped"] for x in rs),
            "cpu_us_per_message": {
                k: med([x["cpu_us_per_message"][k] for x in rs]) for k in rs[0]["cpu_us_per_message"]
            },
        }
    rec = runs["recorder"]
    rows["recorder"]["written_per_s"] = med([x["written_per_s"] for x in rec])
    rows["recorder"]["queue_drained_s_after_last"] = max(x["queue_drained_s_after_last"] for x in rec)
    per_round = [
        rr["received_per_s"] / b["received_per_s"] for b, rr in zip(runs["bare"], runs["recorder"], strict=True)
    ]
    ratio = rows["recorder"]["received_per_s"] / rows["bare"]["received_per_s"]
    return {
        "fish": FISH,
        "steps_per_run": steps,
        "messages_per_step": 2 * FISH + 1,
        "publishers": publishers,
        "rounds": rounds,
        "bare": rows["bare"],
        "recorder": rows["recorder"],
        "ratio": ratio,
        "ratio_written": rows["recorder"]["written_per_s"] / rows["bare"]["received_per_s"],
        "ratio_by_round": per_round,
        "runs_beside_other_benchmarks": sum(x["other_benchmarks"] > 0 for rs in runs.values() for x in rs),
        "ratio_met": ratio >= RATIO_TARGET,
        "ratio_written_met": rows["recorder"]["written_per_s"] / rows["bare"]["received_per_s"] >= RATIO_TARGET,
        "dropped_met": rows["recorder"]["dropped"] == 0,
        "shoal_modules_in_bare_children": sorted(
            {m for rs in runs.values() for x in rs for m in x["shoal_modules_in_bare_children"]}
        ),  # fmt: skip
        "runs": runs,
    }


def wait_for_port(endpoint: str, timeout_s: float = 30.0) -> None:
    """Wait until a tcp/HOST:PORT endpoint accepts connections (the launch's router is up)."""
    import socket

    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    due = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > due:
                raise RuntimeError(f"nothing listens on {endpoint} after {timeout_s:g} s") from None
            time.sleep(0.05)


RECORD_ARMS = {"record": "router", "record-process": "process"}
"""The cost arms that record, and where (`shoal launch --record-in`)."""


def launch_run(arm: str, fish: int, steps: int, policy: str, folder: Path) -> dict:
    """One `shoal launch ... --json`: alone (arm 'none'), with `--record FILE` on the router's session ('record') or
    in a `shoal record` process ('record-process'), or with this file's bare subscriber on the launch's router
    ('subscriber'); its median and p99 step, and what the arm received."""
    endpoint = free_endpoint()
    record = folder / f"cost-{time.time_ns()}.mcap"
    recording = ["--record", str(record), "--record-in", RECORD_ARMS[arm]] if arm in RECORD_ARMS else []
    cmd = [sys.executable, "-m", "shoal", "launch", "--fish", str(fish), "--policy", policy, "--steps", str(steps),
           "--listen", endpoint, "--json", *recording]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=folder)
    sub = None
    try:
        if arm == "subscriber":  # subscribed while the launch starts its agents, long before the hub's first step
            wait_for_port(endpoint)
            sub = own("subscriber", "--endpoint", endpoint)
            sub.wait_ready()
        stdout, stderr = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"shoal launch exited {proc.returncode}: {stderr[-2000:]}")
        if sub is not None:
            sub.tell("count")
            received = json.loads(sub.expect("{", 30))["received"]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if sub is not None:
            sub.stop()
    summary = json.loads(stdout)
    row = {
        "arm": arm,
        "steps": summary["steps"],
        "step_median_ms": summary["step_ms"]["median"],
        "step_p99_ms": summary["step_ms"]["p99"],
        "missing_actions": summary["missing_actions"],
        "cpu_s": summary["cpu_s"],
    }
    if arm == "subscriber":
        row["messages_received"] = received
        row["missed_some"] = received < summary["steps"] * (2 * fish + 1)  # each step's observations, actions, state
    if arm in RECORD_ARMS:
        from replay.recording import read_recording

        rec = read_recording(record)
        states = sum(e.schema == "shoal.SwarmState" for e in rec.entries)
        row["messages_recorded"] = len(rec.entries)
        row["states_recorded"] = states
        row["states_lost"] = summary["steps"] + 1 - states  # the start state, then one a step (as bench_soak counts)
        record.unlink()
    return row


def cost(arm: str, pairs: int, fish: int, steps: int, policy: str, folder: Path, bar, gate: QuietGate) -> dict:
    """`pairs` pairs of launches without and with `arm` (record, subscriber), the order within a pair alternating."""
    import numpy as np

    rows = []
    for p in range(pairs):
        got = {}
        for what in ("none", arm) if p % 2 == 0 else (arm, "none"):
            gate.wait()
            got[what] = launch_run(what, fish, steps, policy, folder)
            got[what]["other_benchmarks"] = len(others_running())
            bar.update()
        rows.append({
            "order": "without, with" if p % 2 == 0 else "with, without",
            "without_ms": got["none"]["step_median_ms"],
            "with_ms": got[arm]["step_median_ms"],
            "ratio": got[arm]["step_median_ms"] / got["none"]["step_median_ms"],
            "without": got["none"],
            "with": got[arm],
        })  # fmt: skip
    ratios = [r["ratio"] for r in rows]
    with_what = {
        "record": "--record FILE (on the router's session)",
        "record-process": "--record FILE --record-in process (a shoal record process)",
    }.get(arm, "a bare Zenoh subscriber of shoal/** on its router")
    out = {
        "command": f"shoal launch --fish {fish} --policy {policy} --steps {steps} --json, with and without {with_what}",
        "pairs": pairs,
        "without_median_ms": float(np.median([r["without_ms"] for r in rows])),
        "with_median_ms": float(np.median([r["with_ms"] for r in rows])),
        "ratio": float(np.median(ratios)),
        "ratio_range": [min(ratios), max(ratios)],
        "ratio_met": float(np.median(ratios)) <= COST_TARGET if arm in RECORD_ARMS else None,
        "runs_beside_other_benchmarks": sum(r[k]["other_benchmarks"] > 0 for r in rows for k in ("with", "without")),
        "by_pair": rows,
    }
    if arm in RECORD_ARMS:
        out["states_lost"] = sum(r["with"]["states_lost"] for r in rows)
    else:
        out["runs_missing_messages"] = sum(r["with"]["missed_some"] for r in rows)
    return out


def golden_messages(repeats: int = WRITING_REPEATS) -> list[tuple[str, bytes, int]]:
    """The shoal messages of the golden 4-fish recording (key, payload, log time), `repeats` times one after the
    other (log times shifted), what the writing side is fed."""
    from replay.recording import read_recording

    rec = read_recording(ROOT / "tests" / "golden" / "lockstep_4fish_default.mcap")
    once = [(e.topic, e.data, e.log_time_ns) for e in rec.entries if e.schema.startswith("shoal.")]
    span = once[-1][2] - once[0][2] + 1
    return [(topic, data, t + k * span) for k in range(repeats) for topic, data, t in once]


def write_mcap_python(messages: list[tuple[str, bytes, int]], path: Path) -> None:
    """mcap's pure-Python Writer (the recorder's until 2026-12-24 night): one JSON channel per key with its type's
    schema, zstd chunks of the recorder's size."""
    from mcap.writer import CompressionType, Writer

    from replay.recorder import CHUNK_BYTES, message_schema, message_type

    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        writer.start(profile="shoal", library="bench")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, payload, log_time_ns in messages:
            channel = channels.get(topic)
            if channel is None:
                kind = message_type(payload)
                if kind not in schemas:
                    schemas[kind] = writer.register_schema(kind, "jsonschema", message_schema(kind).data)
                channel = channels[topic] = writer.register_channel(topic, "json", schemas[kind])
            writer.add_message(channel, log_time_ns, payload, log_time_ns)
        writer.finish()


def write_sdk(messages: list[tuple[str, bytes, int]], path: Path) -> None:
    """The Foxglove SDK's MCAP writer, as the recorder opens it, the same channels and messages."""
    import foxglove

    from replay.recorder import message_schema, message_type, open_writer

    context = foxglove.Context()
    writer = open_writer(path, context)
    channels: dict[str, foxglove.Channel] = {}
    for topic, payload, log_time_ns in messages:
        channel = channels.get(topic)
        if channel is None:
            schema = message_schema(message_type(payload))
            channel = channels[topic] = foxglove.Channel(topic, message_encoding="json", schema=schema,
                                                         context=context)  # fmt: skip
        channel.log(payload, log_time=log_time_ns)
    writer.close()


def write_recorder(messages: list[tuple[str, bytes, int]], path: Path) -> None:
    """The recorder's whole writing side (replay.recorder.Recorder.write: types, counts, scenes at SCENE_HZ)."""
    from replay.recorder import Recorder

    recorder = Recorder(path)
    for message in messages:
        recorder.write(*message)
    recorder.finish()


WRITERS = {"mcap_python": write_mcap_python, "sdk": write_sdk, "recorder": write_recorder}


def writing_side(rounds: int, folder: Path) -> dict:
    """CPU us per message of the recorder's writer (the Foxglove SDK's), of mcap's pure-Python Writer (the baseline,
    the same messages and channels) and of the recorder's whole writing side, in turn, `rounds` each: no Zenoh."""
    import numpy as np

    messages = golden_messages()
    times: dict[str, list[float]] = {arm: [] for arm in WRITERS}
    for r in range(rounds):
        for arm in list(WRITERS)[:: 1 if r % 2 == 0 else -1]:
            path = folder / f"writing-{arm}-{r}.mcap"
            start = time.process_time()
            WRITERS[arm](messages, path)
            times[arm].append((time.process_time() - start) / len(messages) * 1e6)
            path.unlink()
    medians = {arm: float(np.median(t)) for arm, t in times.items()}
    return {"messages": len(messages), "rounds": rounds, "cpu_us_per_message": medians, "by_round": times,
            "sdk_over_mcap_python": medians["sdk"] / medians["mcap_python"]}  # fmt: skip


def others_running() -> list[str]:
    """The command lines of the other benchmarks running now (pgrep -f), this process excluded."""
    found = []
    for pattern in OTHER_BENCHMARKS:
        out = subprocess.run(["pgrep", "-af", pattern], capture_output=True, text=True)
        found += [line for line in out.stdout.splitlines() if int(line.split()[0]) != os.getpid()]
    return found


class QuietGate:
    """Waits while another benchmark runs (pgrep every poll_s), before the first run and before each next one,
    at most limit_s in all; then measures anyway and says so."""

    def __init__(self, limit_s: float, poll_s: float = 30.0) -> None:
        self.limit_s, self.poll_s = limit_s, poll_s
        self.found_at_start = others_running()
        self.waited_s = 0.0
        self.gave_up = False

    def wait(self) -> None:
        """Return once no other benchmark runs, or at once if the waiting budget is spent."""
        busy = others_running()
        while busy and self.waited_s < self.limit_s:
            print(f"waiting for {len(busy)} other benchmark process(es): {busy[0][:100]}", file=sys.stderr, flush=True)
            started = time.monotonic()
            time.sleep(min(self.poll_s, self.limit_s - self.waited_s))
            self.waited_s += time.monotonic() - started
            busy = others_running()
        self.gave_up = self.gave_up or bool(busy)

    def report(self) -> dict:
        """What was running at the start, the seconds waited in all, and whether it measured beside another."""
        return {"found_at_start": self.found_at_start, "waited_s": round(self.waited_s, 1), "gave_up": self.gave_up}


PROFILE_FOCUS = ("replay/", "mcap/", "simhub/", "zstandard/", "json/", "foxglove/")
"""Frames of these paths get an inclusive share of their own (the recorder's work, not the interpreter's wrappers)."""


def summarise_profile(path: Path, top: int = 15) -> dict:
    """Shares of py-spy's raw (collapsed) stacks, `thread;frame;... count` a line: by thread, self, inclusive."""
    self_n: dict[str, int] = {}
    incl_n: dict[str, int] = {}
    threads: dict[str, int] = {}
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames, n = stack.split(";"), int(count)
        total += n
        threads[frames[0]] = threads.get(frames[0], 0) + n
        self_n[frames[-1]] = self_n.get(frames[-1], 0) + n
        for f in set(frames[1:]):
            incl_n[f] = incl_n.get(f, 0) + n

    def share(d: dict[str, int]) -> list[list]:
        return [[k, round(v / max(total, 1), 4)] for k, v in sorted(d.items(), key=lambda kv: -kv[1])[:top]]

    focus = {k: v for k, v in incl_n.items() if any(f"({p}" in k or f" {p}" in k for p in PROFILE_FOCUS)}
    return {
        "samples": total,
        "threads": share(threads),
        "self": share(self_n),
        "inclusive": share(incl_n),
        "inclusive_recorder_code": share(focus),
    }


def format_tables(results: dict) -> str:
    """The throughput and cost figures as markdown tables, with the targets."""
    w = results["waited_for_other_benchmarks"]
    lines = [
        f"{results['date']}, {results['machine']}; waited {w['waited_s']:g} s for other benchmarks"
        + (" and gave up: measured beside them" if w["gave_up"] else ""),
        "",
    ]
    ws = results.get("writing_side")
    if ws:
        c = ws["cpu_us_per_message"]
        lines += [
            f"Writing side, no Zenoh ({ws['messages']} messages of the golden run, {ws['rounds']} rounds each, "
            f"alternating), CPU us a message: the Foxglove SDK's writer {c['sdk']:.2f}, mcap's pure-Python Writer "
            f"{c['mcap_python']:.2f} (SDK / mcap: {ws['sdk_over_mcap_python']:.2f}); the recorder's whole writing "
            f"side {c['recorder']:.2f}",
            "",
        ]
    t = results.get("throughput")
    if t:
        lines += [
            f"Throughput: {t['fish']} fish, {t['steps_per_run']} steps x {t['messages_per_step']} messages a run, "
            f"{t['publishers']} publisher(s), {t['rounds']} rounds",
            "| receiver | received msg/s, median (range) | written msg/s | publishers' put msg/s | dropped "
            "| CPU us/msg: receiver / router / publishers |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for name in ("bare", "recorder"):
            r = t[name]
            lo, hi = r["received_per_s_range"]
            c = r["cpu_us_per_message"]
            written = f"{r['written_per_s']:,.0f}" if "written_per_s" in r else "-"
            lines.append(
                f"| {name} | {r['received_per_s']:,.0f} ({lo:,.0f}-{hi:,.0f}) | {written} | "
                f"{r['published_per_s']:,.0f} | {r['dropped']} of {r['published']} | "
                f"{c['receiver']:.1f} / {c['router']:.1f} / {c['publishers']:.1f} |"
            )
        verdict = {True: "met", False: "NOT met"}
        by_round = ", ".join(f"{x:.2f}" for x in t["ratio_by_round"])
        lines += [
            f"recorder / bare, received/s: {t['ratio']:.2f} (>= {RATIO_TARGET}: {verdict[t['ratio_met']]}; "
            f"by round {by_round}); written/s: {t['ratio_written']:.2f} ({verdict[t['ratio_written_met']]})",
            f"recorder dropped: {t['recorder']['dropped']} (0: {verdict[t['dropped_met']]}); runs beside another "
            f"benchmark: {t['runs_beside_other_benchmarks']} of {2 * t['rounds']}",
            "",
        ]
    costs = (
        ("cost", "Cost of recording in the router"),
        ("cost_record_process", "Cost of recording in a process of its own"),
        ("cost_bare_subscriber", "Cost of a bare subscriber"),
    )
    for key, title in costs:
        c = results.get(key)
        if not c:
            continue
        recorded = key != "cost_bare_subscriber"
        lost = "states lost" if recorded else "messages received"
        lines += [
            f"{title}: {c['command']}, {c['pairs']} pairs",
            f"| pair | order | without: median step ms | with | with / without | {lost} |",
            "|---:|---|---:|---:|---:|---:|",
        ]
        for i, p in enumerate(c["by_pair"]):
            got = p["with"]["states_lost"] if recorded else p["with"]["messages_received"]
            lines.append(
                f"| {i} | {p['order']} | {p['without_ms']:.2f} | {p['with_ms']:.2f} | {p['ratio']:.3f} | {got} |"
            )
        lo, hi = c["ratio_range"]
        target = f"<= {COST_TARGET}: {'met' if c['ratio_met'] else 'NOT met'}; " if recorded else ""
        lines += [
            f"median with / without: {c['ratio']:.3f} ({lo:.3f}-{hi:.3f}; {target}runs beside another benchmark: "
            f"{c['runs_beside_other_benchmarks']} of {2 * c['pairs']})",
            "",
        ]
    if results.get("cost_record_process") and results.get("cost_bare_subscriber"):
        lines.append(
            "a recording process's cost over a bare subscriber's: "
            f"{results['cost_record_process']['ratio'] / results['cost_bare_subscriber']['ratio']:.3f}"
        )
    return "\n".join(lines)


def machine() -> str:
    """The CPU model and core count (/proc/cpuinfo, nproc)."""
    model = next(
        (line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
         if line.startswith("model name")), "unknown CPU"
    )  # fmt: skip
    cores = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    return f"{model}, {cores} cores (nproc)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5, help="throughput rounds, each a bare and a recorder run")
    parser.add_argument("--writing-rounds", type=int, default=7,
                        help="writing side: rounds of the recorder and of mcap's Python Writer, no Zenoh")  # fmt: skip
    parser.add_argument("--steps", type=int, default=5000, help="throughput: steps of 21 messages per run")
    parser.add_argument("--publishers", type=int, default=1, help="publisher processes sharing the fish")
    parser.add_argument("--pairs", type=int, default=5, help="cost: launch pairs without and with --record")
    parser.add_argument("--process-pairs", type=int, default=5,
                        help="cost: launch pairs without and with --record --record-in process")  # fmt: skip
    parser.add_argument(
        "--bare-pairs",
        type=int,
        default=5,
        help="cost: launch pairs without and with a bare subscriber (any recorder's floor)",
    )
    parser.add_argument("--launch-steps", type=int, default=1000, help="cost: steps per launch")
    parser.add_argument("--policy", default="classical", help="cost: the launches' policy")
    parser.add_argument("--profile", type=Path, help="folder: one more recorder run under py-spy, its stacks there")
    parser.add_argument("--wait-limit", type=float, default=2400.0, help="s to wait in all for other benchmarks to end")
    parser.add_argument("--out", default=str(ROOT / "docs" / "runtime" / "bench_recorder.json"))
    parser.add_argument("--role", choices=["publisher", "subscriber"], help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--payloads", help=argparse.SUPPRESS)
    parser.add_argument("--share", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--shares", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        _die_with_parent()
        if args.role == "publisher":
            serve_publisher(args.endpoint, args.payloads, args.share, args.shares, args.steps)
        else:
            serve_subscriber(args.endpoint)
        return

    from datetime import datetime

    from tqdm import tqdm

    sys.path.insert(0, str(ROOT))
    gate = QuietGate(args.wait_limit)
    gate.wait()
    results: dict = {
        "date": datetime.now().isoformat(timespec="minutes"),
        "machine": machine(),
        "command": " ".join(["python", "benchmarks/bench_recorder.py", *sys.argv[1:]]),
        "load_average_at_start": os.getloadavg(),
    }
    with tempfile.TemporaryDirectory(prefix="shoal-bench-recorder-") as tmp:
        folder = Path(tmp)
        with tqdm(total=2 * (args.rounds + args.pairs + args.process_pairs + args.bare_pairs), desc="recorder") as bar:
            if args.writing_rounds:
                results["writing_side"] = writing_side(args.writing_rounds, folder)
            if args.rounds:
                results["throughput"] = throughput(args.rounds, args.steps, args.publishers, folder, bar, gate)
            if args.pairs:
                results["cost"] = cost("record", args.pairs, FISH, args.launch_steps, args.policy, folder, bar, gate)
            if args.process_pairs:
                results["cost_record_process"] = cost(
                    "record-process", args.process_pairs, FISH, args.launch_steps, args.policy, folder, bar, gate
                )
            if args.bare_pairs:
                results["cost_bare_subscriber"] = cost(
                    "subscriber", args.bare_pairs, FISH, args.launch_steps, args.policy, folder, bar, gate
                )
        results["waited_for_other_benchmarks"] = gate.report()
        results["other_benchmarks_at_end"] = others_running()
        if args.profile:
            args.profile.mkdir(parents=True, exist_ok=True)
            stacks = args.profile / "recorder.txt"
            cycle_path = folder / "cycle.json"
            if not cycle_path.exists():
                cycle_path.write_text(json.dumps(payload_cycle()))
            run = throughput_run("recorder", args.steps, cycle_path, args.publishers, folder, profile=stacks)
            results["profile"] = {"run": run, "stacks": str(stacks), **summarise_profile(stacks)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(format_tables(results))
    if "profile" in results:
        for what in ("threads", "inclusive_recorder_code", "self"):
            print(f"py-spy, recorder ({results['profile']['samples']} samples): {what}")
            for frame, share in results["profile"][what]:
                print(f"  {share:6.1%}  {frame}")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
