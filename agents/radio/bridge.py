"""`shoal bridge`: fish I's CPG actions to its robot's serial radio as frames, the robot's replies back as telemetry.

`BridgeCore` is the bridge without the network and the port: a checked `shoal.FishAction` in, a
command frame out (agents.radio.frame); reply bytes in, `shoal.FishTelemetry` messages out. Its
watchdog is the hub's realtime convention: an action older than `stale_steps` (5) control steps,
0.2 s, counts as missing, so the bridge sends the safe stop, and repeats it every 0.2 s until
actions return (it also starts with one: a robot left swimming by a previous bridge stops).

`run_bridge` puts it between a Zenoh session (subscribes only `fish/I/action`, publishes only
`fish/I/telemetry`) and a pyserial port. A port that vanishes while running is reopened: every
attempt is counted and logged, with a back-off, for `reconnect_s`; then the bridge exits with one
line naming the port (the robot's own watchdog has stopped it by then). Zenoh callbacks only queue.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import queue
import secrets
import select
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

from agents.radio.frame import KIND_TELEMETRY, MAX_SEQ, U16_MAX, Command, FrameReader, SequenceCheck, Telemetry
from simhub.actions import STEP_HZ
from simhub.errors import ShoalError, require_non_negative, require_positive
from simhub.hub import HubSettings
from simhub.wire.cpg import SAFE_STOP, check_action_cpg, cpg_parameters
from simhub.wire.keys import DEFAULT_NAMESPACE, Keys
from simhub.wire.messages import FishAction, FishTelemetry
from simhub.wire.schema import MessageError
from simhub.wire.session import RejectLog

log = logging.getLogger("shoal.bridge")

WATCHDOG_S = HubSettings.stale_steps / STEP_HZ
"""No action for this long (the hub's realtime `stale_steps`, 5 steps of 1/25 s = 0.2 s): send the safe stop."""
SENT_KEPT = 256
"""Command frames remembered for matching the robot's acknowledgements (10 s of actions at 25 Hz)."""
BACKOFF_S = (0.1, 1.0)
"""The first wait before reopening a vanished port, and the longest (it doubles in between)."""


@dataclass(frozen=True)
class BridgeSettings:
    """How the bridge runs; every field is an option of `shoal bridge`."""

    fish_id: int
    """The fish whose actions it forwards and whose robot it talks to."""
    port: str
    """The serial device of the robot's radio (e.g. /dev/ttyUSB0, or the path `shoal firmware` prints)."""
    baud: int = 115200
    """Line speed; a 48-byte command takes 4.2 ms on the wire at 115200 baud (8N1)."""
    namespace: str = DEFAULT_NAMESPACE
    watchdog_s: float = WATCHDOG_S
    """No action for this long: send the safe stop, and again every this long until actions return."""
    reconnect_s: float = 5.0
    """How long to keep reopening a port that vanished before giving up with an error (0: give up at once)."""
    frame_gap_s: float = 0.05
    """A reply still incomplete after the line has been quiet this long is dropped as truncated."""
    write_timeout_s: float = 0.1
    """A frame the port cannot take within this long is dropped (counted as a write timeout)."""

    def __post_init__(self) -> None:
        if isinstance(self.fish_id, bool) or int(self.fish_id) != self.fish_id or not 0 <= self.fish_id <= 2**31 - 1:
            raise ShoalError(f"fish id must be an integer 0..{2**31 - 1}, got {self.fish_id!r}")
        if isinstance(self.baud, bool) or int(self.baud) != self.baud or self.baud <= 0:
            raise ShoalError(f"baud must be a positive integer such as 115200, got {self.baud!r}")
        for name in ("watchdog_s", "frame_gap_s", "write_timeout_s"):
            require_positive(name, getattr(self, name))
        require_non_negative("reconnect_s", self.reconnect_s)
        Keys(self.namespace)


@dataclass
class _Sent:
    step: int
    by: str
    sent_s: float
    acked: bool = False


class BridgeCore:
    """The bridge between the wire and the radio, without either: messages and bytes in, frames and messages out."""

    def __init__(self, fish_id: int, now_s: float, where: str = "serial", session: int | None = None) -> None:
        self.fish_id = int(fish_id)
        self.session = session if session is not None else 1 + secrets.randbelow(U16_MAX)
        self.seq = 0
        self.rejects = RejectLog(log)
        """Reply frames dropped, by reason (agents.radio.frame.FRAME_REASONS)."""
        self.reader = FrameReader(KIND_TELEMETRY, self.rejects, where)
        self.sequence = SequenceCheck()
        self.sent: OrderedDict[int, _Sent] = OrderedDict()
        self.last_step = -1
        self.last_command_s = now_s - 1e9  # nothing sent yet: the safe stop is due at once
        self.safe_stops = 0

    def _frame(self, action: int, cpg: dict, step: int, by: str, now_s: float) -> bytes:
        if self.seq == MAX_SEQ:  # 5 years at 25 Hz: a new session rather than a wrap the robot would call stale
            self.session, self.seq = self.session % U16_MAX + 1, 0
            self.sent.clear()
        self.seq += 1
        self.sent[self.seq] = _Sent(step, by, now_s)
        if len(self.sent) > SENT_KEPT:
            self.sent.popitem(last=False)
        self.last_command_s = now_s
        params = tuple(cpg["amplitude_rad"]), tuple(cpg["offset_rad"]), cpg["frequency_hz"]
        return Command(self.fish_id, self.session, self.seq, action, *params).encode()  # type: ignore[arg-type]

    def command(self, msg: FishAction, now_s: float) -> bytes:
        """The command frame of an action; MessageError if it is another fish's, not Table I's, or older."""
        if msg.fish != self.fish_id:
            raise MessageError("other-fish", f"action of fish {msg.fish} reached the bridge of fish {self.fish_id}")
        check_action_cpg(msg)
        if msg.step < self.last_step and msg.step > 0:  # -1 and 0: a controller that restarted, a new run
            raise MessageError("stale", f"action for step {msg.step} after step {self.last_step}")
        self.last_step = msg.step
        return self._frame(msg.action, msg.cpg, msg.step, "agent", now_s)

    def safe_stop_due(self, now_s: float, watchdog_s: float) -> bool:
        """Whether the watchdog's safe stop is due: nothing sent for `watchdog_s`."""
        return now_s - self.last_command_s >= watchdog_s

    def safe_stop(self, now_s: float) -> bytes:
        """The watchdog's safe stop as a command frame."""
        self.safe_stops += 1
        return self._frame(SAFE_STOP, cpg_parameters(SAFE_STOP), self.last_step, "bridge", now_s)

    def on_bytes(self, data: bytes, now_s: float) -> list[FishTelemetry]:
        """The telemetry messages of the reply frames `data` completes."""
        return self._messages(self.reader.feed(data), now_s)

    def flush(self, now_s: float) -> list[FishTelemetry]:
        """The line went quiet: an incomplete reply is dropped as truncated."""
        return self._messages(self.reader.flush(), now_s)

    def _messages(self, frames: list, now_s: float) -> list[FishTelemetry]:
        out = []
        for t in frames:
            if t.fish != self.fish_id:  # a radio channel shared by several robots
                self.rejects.reject(self.reader.where, "other-fish", f"reply of fish {t.fish}")
            elif not self.sequence.accept(t.session, t.seq):
                self.rejects.reject(self.reader.where, "stale", f"reply {t.seq} after {self.sequence.last_seq}")
            else:
                message = self._telemetry(t, now_s)
                try:  # the message's own bounds are the last check (one declaration: simhub.wire.messages)
                    out.append(FishTelemetry.decode(message.encode()))
                except (MessageError, ShoalError) as e:
                    self.rejects.reject(self.reader.where, "value", str(e))
        return out

    def _telemetry(self, t: Telemetry, now_s: float) -> FishTelemetry:
        sent = self.sent.get(t.acked_seq) if t.acked_session == self.session else None
        round_trip = None
        if sent is not None and not sent.acked:
            sent.acked, round_trip = True, now_s - sent.sent_s
        robot_rejected = {"corrupt": t.rejected_corrupt, "invalid": t.rejected_invalid, "stale": t.rejected_stale}
        return FishTelemetry(
            fish=self.fish_id, stamp=time.time(), robot_time_s=t.clock_ms / 1000, acked_seq=t.acked_seq,
            acked_step=sent.step if sent else -1, commanded_by=sent.by if sent else "unknown", action=t.action,
            joint_rad=list(t.joint_rad), battery_v=t.battery_mv / 1000, robot_watchdog=t.robot_watchdog,
            round_trip_s=round_trip, robot_rejected=robot_rejected, bridge_rejected=self.rejects.counts(),
        )  # fmt: skip


class LinkLost(Exception):
    """The serial port stopped working (unplugged, the emulator gone); the text says how."""


class SerialLink:
    """The robot's serial port through pyserial: opened exclusively, read without blocking, reopenable."""

    def __init__(self, port: str, baud: int, write_timeout_s: float) -> None:
        self.port, self.baud, self.write_timeout_s = port, baud, write_timeout_s
        self.serial = None
        self.write_timeouts = 0

    @property
    def is_open(self) -> bool:
        """Whether the port is open now."""
        return self.serial is not None

    def open(self) -> None:
        """Open the port, or ShoalError in one line naming it and why."""
        import serial

        try:
            self.serial = serial.Serial(
                self.port, self.baud, timeout=0, write_timeout=self.write_timeout_s, exclusive=True
            )
        except (serial.SerialException, ValueError) as e:
            if getattr(e, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
                why = "it is in use by another process (another bridge?)"
            elif getattr(e, "errno", None):
                why = os.strerror(e.errno)  # type: ignore[arg-type]
            else:
                why = f"not a serial device ({str(e).splitlines()[0][:100]})"
            raise ShoalError(
                f"serial port {self.port!r} cannot be opened: {why}; expected the robot radio's serial device, "
                f"e.g. /dev/ttyUSB0, or the path `shoal firmware` prints"
            ) from None

    def fileno(self) -> int:
        """The descriptor to wait on."""
        return self.serial.fileno()  # type: ignore[union-attr]

    def read(self) -> bytes:
        """Whatever bytes are waiting; LinkLost if the port is gone."""
        import serial

        try:
            return self.serial.read(max(1, self.serial.in_waiting))  # type: ignore[union-attr]
        except (serial.SerialException, OSError) as e:
            raise LinkLost(str(e)) from None

    def write(self, frame: bytes) -> bool:
        """Write one frame; False (counted) if the port could not take it in time; LinkLost if the port is gone."""
        import serial

        try:
            self.serial.write(frame)  # type: ignore[union-attr]
            return True
        except serial.SerialTimeoutException:
            self.write_timeouts += 1
            return False
        except (serial.SerialException, OSError) as e:
            raise LinkLost(str(e)) from None

    def close(self) -> None:
        """Close the port (nothing if it is not open)."""
        if self.serial is not None:
            with contextlib.suppress(Exception):
                self.serial.close()
            self.serial = None


class _Reconnect:
    """A vanished port's reopening: when to try next, how often it was tried, when to give up."""

    def __init__(self, settings: BridgeSettings, reason: str, now_s: float) -> None:
        self.settings, self.reason = settings, reason
        self.since_s = self.next_s = now_s
        self.wait_s = BACKOFF_S[0]
        self.attempts = 0

    def attempt(self, link: SerialLink, now_s: float) -> bool:
        """Try to reopen the port; True once open. ShoalError once `reconnect_s` has passed."""
        self.attempts += 1
        try:
            link.open()
        except ShoalError as e:
            if now_s - self.since_s >= self.settings.reconnect_s:
                raise ShoalError(
                    f"serial port {self.settings.port!r} vanished ({self.reason}) and did not come back within "
                    f"{self.settings.reconnect_s:g} s ({self.attempts} attempts)"
                ) from None
            log.warning(
                "reopening %s: attempt %d failed (%s); next in %.1f s",
                self.settings.port,
                self.attempts,
                str(e).split(": ", 2)[-1].split(";")[0],
                self.wait_s,
            )
            self.next_s = now_s + self.wait_s
            self.wait_s = min(2 * self.wait_s, BACKOFF_S[1])
            return False
        log.info(
            "serial port %s is back after %d attempts, %.2f s", self.settings.port, self.attempts, now_s - self.since_s
        )
        return True


class BridgeNode:
    """`BridgeCore` between a Zenoh session and a serial port: one loop waits on both, callbacks only queue."""

    def __init__(self, session, settings: BridgeSettings, link: SerialLink) -> None:
        keys = Keys(settings.namespace)
        self.settings, self.link = settings, link
        self.core = BridgeCore(settings.fish_id, time.monotonic(), settings.port)
        self.action_key = keys.action(settings.fish_id)
        self.action_rejects = RejectLog(log)
        self.inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.wake_r, self.wake_w = os.pipe()
        os.set_blocking(self.wake_r, False)
        os.set_blocking(self.wake_w, False)
        self.counts = dict.fromkeys(
            ("frames_sent", "actions", "superseded", "telemetry", "link_losses", "reconnect_attempts", "reconnects",
             "unsent"), 0,
        )  # fmt: skip
        self.reconnect: _Reconnect | None = None
        self.starving = False
        self.last_rx_s = time.monotonic()
        self.subscriber = session.declare_subscriber(self.action_key, self.on_action)
        self.publisher = session.declare_publisher(keys.telemetry(settings.fish_id), express=True)
        log.info("fish %d bridge: %s -> %s at %d baud -> %s, watchdog %.2f s, session %d", settings.fish_id,
                 self.action_key, settings.port, settings.baud, keys.telemetry(settings.fish_id), settings.watchdog_s,
                 self.core.session)  # fmt: skip

    def on_action(self, sample) -> None:
        """Zenoh callback: queue the action and wake the loop (no zenoh here)."""
        self.inbox.put(sample.payload.to_bytes())
        with contextlib.suppress(BlockingIOError):
            os.write(self.wake_w, b"\0")

    def send(self, frame: bytes) -> None:
        """Write a frame to the robot, or count it unsent while the port is away."""
        if self.link.is_open and self.link.write(frame):
            self.counts["frames_sent"] += 1
        else:
            self.counts["unsent"] += 1

    def wait(self) -> list:
        """Block until an action, a reply, the watchdog or a reconnect attempt is due; the descriptors ready."""
        now = time.monotonic()
        due = self.core.last_command_s + self.settings.watchdog_s
        if self.reconnect is not None:
            due = min(due, self.reconnect.next_s)
        fds = [self.wake_r, self.link.fileno()] if self.link.is_open else [self.wake_r]
        ready, _, _ = select.select(fds, [], [], min(0.1, max(0.0, due - now)))
        if self.wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(self.wake_r, 4096)
        return ready

    def forward_actions(self, now: float) -> None:
        """Send the newest waiting action as a command frame, or the safe stop if the watchdog says so."""
        frame = None
        while True:  # only the newest of several waiting actions is sent
            try:
                payload = self.inbox.get_nowait()
            except queue.Empty:
                break
            try:
                newer = self.core.command(FishAction.decode(payload), now)
            except MessageError as e:
                self.action_rejects.reject(self.action_key, e.reason, str(e))
                continue
            self.counts["superseded"] += frame is not None
            frame = newer
        fish, counts = self.settings.fish_id, self.counts
        if frame is not None:
            self.send(frame)
            counts["actions"] += 1
            if self.starving:
                log.info("fish %d: actions are back at step %d", fish, self.core.last_step)
                self.starving = False
        elif self.core.safe_stop_due(now, self.settings.watchdog_s):
            if not self.starving and counts["actions"]:
                log.warning("fish %d: no action for %.2f s; sending the safe stop", fish, self.settings.watchdog_s)
            self.starving = counts["actions"] > 0
            self.send(self.core.safe_stop(now))

    def publish_replies(self, ready: list, now: float) -> None:
        """Read what the robot sent and publish its telemetry; an incomplete reply on a quiet line is truncated."""
        messages: list[FishTelemetry] = []
        if self.link.is_open and self.link.fileno() in ready:
            data = self.link.read()
            if data:
                self.last_rx_s = now
                messages = self.core.on_bytes(data, now)
        elif self.core.reader.pending and now - self.last_rx_s >= self.settings.frame_gap_s:
            messages = self.core.flush(now)
        for message in messages:
            self.publisher.put(message.encode())
        self.counts["telemetry"] += len(messages)

    def lost(self, error: LinkLost, now: float) -> None:
        """The port vanished: close it and start reopening it (or give up at once with --reconnect 0)."""
        port, reconnect_s = self.settings.port, self.settings.reconnect_s
        log.warning("serial port %s lost: %s; reopening for up to %g s", port, error, reconnect_s)
        self.link.close()
        self.core.flush(now)  # a reply cut off by the loss is truncated
        self.counts["link_losses"] += 1
        if reconnect_s == 0:
            raise ShoalError(f"serial port {port!r} vanished ({error})")
        self.reconnect = _Reconnect(self.settings, str(error), now)

    def try_reconnect(self, now: float) -> None:
        """Reopen a vanished port if an attempt is due (ShoalError once `reconnect_s` has passed)."""
        if self.reconnect is None or now < self.reconnect.next_s:
            return
        self.counts["reconnect_attempts"] += 1
        if self.reconnect.attempt(self.link, now):
            self.counts["reconnects"] += 1
            self.reconnect = None

    def run(self, stop: threading.Event) -> None:
        """The loop, until `stop` is set."""
        while not stop.is_set():
            ready = self.wait()
            now = time.monotonic()
            try:
                self.forward_actions(now)
                self.publish_replies(ready, now)
            except LinkLost as e:
                self.lost(e, now)
            self.try_reconnect(now)

    def close(self) -> dict:
        """Undeclare, close the port and the wake-up pipe; the counts of the run."""
        self.subscriber.undeclare()
        self.publisher.undeclare()
        self.link.close()
        os.close(self.wake_r)
        os.close(self.wake_w)
        core = self.core
        return {
            **self.counts, "safe_stops": core.safe_stops, "write_timeouts": self.link.write_timeouts,
            "rejected_actions": self.action_rejects.counts(), "rejected_frames": core.rejects.counts(),
            "discarded_bytes": core.reader.discarded_bytes, "session": core.session,
        }  # fmt: skip


def run_bridge(
    session, settings: BridgeSettings, stop: threading.Event | None = None, link: SerialLink | None = None
) -> dict:
    """Bridge fish `settings.fish_id` between `session` and its robot's port until `stop`; returns counts."""
    link = link or SerialLink(settings.port, settings.baud, settings.write_timeout_s)
    if not link.is_open:
        link.open()  # ShoalError in one line before anything is declared
    node = BridgeNode(session, settings, link)
    print(f"bridge {settings.fish_id} ready", flush=True)
    try:
        node.run(stop or threading.Event())
    finally:
        counts = node.close()
    return counts
