"""`shoal bridge` against `shoal firmware` as real processes: a real pty between them, real Zenoh on loopback, a real
recording; bad bytes from either end, and a serial port that vanishes."""

import os
import threading
import tty

import serial

from agents.radio.frame import KIND_TELEMETRY, Command, FrameReader, Telemetry, decode_frame
from replay.recording import read_recording
from simhub.wire.cpg import SAFE_STOP, cpg_parameters
from simhub.wire.keys import Keys
from simhub.wire.messages import FishAction, FishTelemetry
from simhub.wire.session import RejectLog, client_session

KEYS = Keys()
PACE_S = 0.04
"""The control period (25 Hz) at which the tests publish actions: the workload's rate, not a wait for anything."""


class Watch:
    """Every telemetry message of one fish, as the test's own Zenoh session receives them."""

    def __init__(self, session, fish: int) -> None:
        self.items: list[FishTelemetry] = []
        self.cond = threading.Condition()
        self.sub = session.declare_subscriber(KEYS.telemetry(fish), self._on_sample)

    def _on_sample(self, sample) -> None:  # decode and file only
        with self.cond:
            self.items.append(FishTelemetry.decode(sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait(self, predicate, what: str, after: int = 0, timeout: float = 15.0) -> FishTelemetry:
        """The first message from index `after` on that satisfies `predicate`."""
        with self.cond:
            found = self.cond.wait_for(lambda: next((m for m in self.items[after:] if predicate(m)), None), timeout)
            assert found, f"no telemetry with {what} within {timeout} s; last: {self.items[-1:]}"
            return found


def firmware(start, *args: str, fish: int = 0):
    """A `shoal firmware` process and the pty path it prints."""
    proc = start("firmware", "--id", str(fish), *args)
    path = proc.wait_line(f"firmware {fish} serial ").split(" serial ", 1)[1].strip()
    assert proc.ready.wait(15)
    return proc, path


def bridge(start, endpoint: str, port: str, *args: str, fish: int = 0):
    proc = start("bridge", "--id", str(fish), "--serial", port, "--connect", endpoint, *args)
    assert proc.ready.wait(20), proc.lines[-5:]
    return proc


def publish_actions(session, fish: int, steps: range, action: int = 12) -> None:
    publisher = session.declare_publisher(KEYS.action(fish))
    tick = threading.Event()
    for k in steps:
        publisher.put(FishAction(fish, k, 1.7e9, action, cpg_parameters(action), "policy").encode())
        tick.wait(PACE_S)
    publisher.undeclare()


def test_the_bridge_drives_the_emulated_robot_over_a_pty_and_publishes_what_it_answers(swarm):
    endpoint, start = swarm
    _, port = firmware(start)
    with client_session(endpoint, "test") as session:
        watch = Watch(session, 0)
        bridge(start, endpoint, port)
        first = watch.wait(lambda m: m.acked_seq > 0, "an acknowledged frame")
        assert (first.commanded_by, first.action) == ("bridge", SAFE_STOP)  # it starts with the safe stop
        publish_actions(session, 0, range(25))
        acked = watch.wait(lambda m: m.acked_step == 24, "step 24 acknowledged")
        swum = [m for m in watch.items if m.commanded_by == "agent"]
        assert {m.acked_step for m in swum} == set(range(25))  # every action reached the robot and was applied
        assert all(m.action == 12 for m in swum) and acked.round_trip_s is not None and acked.round_trip_s > 0
        assert max(abs(a) for m in swum for a in m.joint_rad) > 0.1  # its CPG swings the joints
        assert acked.battery_v < 8.4 and not acked.robot_watchdog
        n = len(watch.items)
        stop = watch.wait(lambda m: m.commanded_by == "bridge", "the bridge's safe stop", after=n)
        assert stop.action == SAFE_STOP and stop.acked_step == 24  # the actions stopped: its watchdog stopped it
        still = watch.wait(lambda m: max(map(abs, m.joint_rad)) < 0.01, "the joints at rest", after=n)
        assert still.robot_rejected == {"corrupt": 0, "invalid": 0, "stale": 0} and still.bridge_rejected == {}


def test_a_recording_made_while_the_bridge_runs_keeps_the_robots_telemetry(swarm, tmp_path):
    endpoint, start = swarm
    _, port = firmware(start)
    path = tmp_path / "pool.mcap"
    recorder = start("record", "-o", str(path), "--connect", endpoint)
    assert recorder.ready.wait(15)
    bridge(start, endpoint, port)
    for fish in (0, 1):
        start("agent", "--id", str(fish), "--policy", "classical", "--connect", endpoint)
    hub = start("hub", "--mode", "realtime", "--steps", "40", "--connect", endpoint, "--start-timeout", "60")
    assert hub.popen.wait(90) == 0, hub.lines[-5:]
    with client_session(endpoint, "test") as session:  # once the bridge's watchdog takes over, the agent's last
        Watch(session, 0).wait(lambda m: m.commanded_by == "bridge", "the bridge's safe stop")  # action is recorded
    assert recorder.stop() == 0
    rec = read_recording(path)
    telemetry = [e for e in rec.entries if e.topic == "shoal/fish/0/telemetry"]
    assert telemetry and {e.schema for e in telemetry} == {"shoal.FishTelemetry"}
    messages = [FishTelemetry.from_dict(e.json()) for e in telemetry]
    steps_sent = {a["step"] for a in rec.of_type("shoal.FishAction") if a["fish"] == 0 and a["source"] == "policy"}
    steps_applied = {m.acked_step for m in messages if m.commanded_by == "agent"}
    assert steps_applied <= steps_sent and max(steps_applied) == max(steps_sent) > 30  # the agent's own actions
    assert not any(e.topic == "shoal/fish/1/telemetry" for e in rec.entries)  # fish 1 has no robot


def command(seq: int, action: int = 7, fish: int = 0) -> bytes:
    cpg = cpg_parameters(action)
    return Command(fish, 500, seq, action, cpg["amplitude_rad"], cpg["offset_rad"], cpg["frequency_hz"]).encode()


def test_the_firmware_counts_and_never_applies_corrupted_truncated_and_reordered_frames_over_its_pty(procs):
    import logging

    proc, port = firmware(procs)
    replies = FrameReader(KIND_TELEMETRY, RejectLog(logging.getLogger("test")), port)
    with serial.Serial(port, 115200, timeout=5) as line:

        def next_reply() -> Telemetry:
            while True:
                data = line.read(max(1, line.in_waiting))
                assert data, "no reply from the firmware within 5 s"
                for t in replies.feed(data):
                    return t

        line.write(command(5))
        assert next_reply().acked_seq == 5
        corrupted = bytearray(command(6, 12))
        corrupted[20] ^= 0x10
        line.write(bytes(corrupted) + command(7, 12)[:25] + command(4, 12) + command(8, 3, fish=1))
        line.write(command(9, 2))  # the only good frame after the first
        reply = next(t for t in iter(next_reply, None) if t.acked_seq != 5)
        assert (reply.acked_seq, reply.action) == (9, 2)  # 6, 7 (cut), 4 (older) and fish 1's never applied
        assert (reply.rejected_corrupt, reply.rejected_invalid, reply.rejected_stale) == (2, 0, 1)
    assert proc.stop() == 0
    summary = proc.wait_line("firmware 0 stopped:")
    assert '"applied": 2' in summary and '"other-fish": 1' in summary


def test_the_bridge_counts_and_never_publishes_bad_replies_from_the_robot(swarm):
    """The test is the robot: it holds the pty's master and writes replies, good and bad, to the bridge."""
    endpoint, start = swarm
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with client_session(endpoint, "test") as session:
            watch = Watch(session, 0)
            bridge(start, endpoint, os.ttyname(slave))
            assert decode_frame(os.read(master, 48)).action == SAFE_STOP  # the bridge's first frame

            def reply(seq: int, fish: int = 0, clock_ms: int = 0) -> bytes:
                return Telemetry(fish, 9, seq, 0, 0, -1, False, clock_ms or seq, 8000, (0, 0, 0), 0, 0, 0).encode()

            bad = bytearray(reply(2))
            bad[30] ^= 0x01
            os.write(master, reply(1) + bytes(bad) + reply(3)[:30] + reply(1, clock_ms=99) + reply(4, fish=5))
            os.write(master, reply(5))
            last = watch.wait(lambda m: m.robot_time_s == 0.005, "reply 5")
            assert [m.robot_time_s for m in watch.items] == [0.001, 0.005]  # 2 corrupt, 3 cut, 1 again, fish 5's
            assert last.bridge_rejected == {"crc": 1, "truncated": 1, "stale": 1, "other-fish": 1}
    finally:
        os.close(master)
        os.close(slave)


def test_a_vanished_port_is_reopened_counted_and_logged_and_one_that_stays_away_ends_the_bridge(swarm, tmp_path):
    endpoint, start = swarm
    link = str(tmp_path / "radio0")
    first, _ = firmware(start, "--link", link)
    with client_session(endpoint, "test") as session:
        watch = Watch(session, 0)
        proc = bridge(start, endpoint, link, "--reconnect", "1.5")
        before = watch.wait(lambda m: m.acked_seq > 0, "the first robot's reply")
        assert before.battery_v == 8.4
        second, _ = firmware(start, "--link", link, "--battery", "7.5")  # the name now leads to a rebooted robot
        first.stop()
        proc.wait_line("lost: ")
        proc.wait_line("is back after 1 attempts")
        rebooted = watch.wait(lambda m: m.battery_v == 7.5 and m.acked_seq > 0, "the rebooted robot's reply")
        assert rebooted.commanded_by == "bridge" and rebooted.action == SAFE_STOP  # the bridge's watchdog at once
        second.stop()  # and now nothing comes back under that name
        assert proc.popen.wait(30) == 2
    error = proc.lines[-1]
    assert error.startswith(f"shoal bridge: error: serial port {link!r} vanished (") and "within 1.5 s" in error
    assert any("reopening" in line and "attempt 1 failed" in line for line in proc.lines)


def test_a_serial_port_that_does_not_exist_is_one_line_naming_it(procs, tmp_path):
    missing = str(tmp_path / "ttyUSB9")
    proc = procs("bridge", "--id", "0", "--serial", missing, "--connect", "tcp/127.0.0.1:9")
    assert proc.popen.wait(30) == 2
    assert proc.output.text().splitlines() == [
        f"shoal bridge: error: serial port {missing!r} cannot be opened: No such file or directory; expected the "
        "robot radio's serial device, e.g. /dev/ttyUSB0, or the path `shoal firmware` prints"
    ]
