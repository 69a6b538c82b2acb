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


def run_bridge(
    session, settings: BridgeSettings, stop: threading.Event | None = None, link: SerialLink | None = None
) -> dict:
    """Bridge fish `settings.fish_id` between `session` and its robot's port until `stop`; returns counts."""
    stop = stop or threading.Event()
    keys = Keys(settings.namespace)
    if link is None:
        link = SerialLink(settings.port, settings.baud, settings.write_timeout_s)
    if not link.is_open:
        link.open()
    core = BridgeCore(settings.fish_id, time.monotonic(), settings.port)
    action_key = keys.action(settings.fish_id)
    action_rejects = RejectLog(log)
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)

    def on_action(sample) -> None:  # queue it and wake the loop: no zenoh here
        inbox.put(sample.payload.to_bytes())
        with contextlib.suppress(BlockingIOError):
            os.write(wake_w, b"\0")

    counts = {"frames_sent": 0, "actions": 0, "superseded": 0, "telemetry": 0, "link_losses": 0,
              "reconnect_attempts": 0, "reconnects": 0, "unsent": 0}  # fmt: skip
    subscriber = session.declare_subscriber(action_key, on_action)
    publisher = session.declare_publisher(keys.telemetry(settings.fish_id), express=True)
    log.info(
        "fish %d bridge: %s -> %s at %d baud -> %s, watchdog %.2f s, session %d",
        settings.fish_id,
        action_key,
        settings.port,
        settings.baud,
        keys.telemetry(settings.fish_id),
        settings.watchdog_s,
        core.session,
    )
    print(f"bridge {settings.fish_id} ready", flush=True)
    reconnect: _Reconnect | None = None
    starving = False
    last_rx = time.monotonic()

    def send(frame: bytes) -> None:
        if link.is_open and link.write(frame):
            counts["frames_sent"] += 1
        else:
            counts["unsent"] += 1

    try:
        while not stop.is_set():
            now = time.monotonic()
            due = core.last_command_s + settings.watchdog_s
            if reconnect is not None:
                due = min(due, reconnect.next_s)
            fds = [wake_r, link.fileno()] if link.is_open else [wake_r]
            ready, _, _ = select.select(fds, [], [], min(0.1, max(0.0, due - now)))
            now = time.monotonic()
            try:
                if wake_r in ready:
                    with contextlib.suppress(BlockingIOError):
                        os.read(wake_r, 4096)
                action = None
                while True:  # only the newest of several waiting actions is sent
                    try:
                        payload = inbox.get_nowait()
                    except queue.Empty:
                        break
                    try:
                        frame = core.command(FishAction.decode(payload), now)
                    except MessageError as e:
                        action_rejects.reject(action_key, e.reason, str(e))
                        continue
                    counts["superseded"] += action is not None
                    action = frame
                if action is not None:
                    send(action)
                    counts["actions"] += 1
                    if starving:
                        log.info("fish %d: actions are back at step %d", settings.fish_id, core.last_step)
                        starving = False
                elif core.safe_stop_due(now, settings.watchdog_s):
                    if not starving and counts["actions"]:
                        log.warning("fish %d: no action for %.2f s; sending the safe stop", settings.fish_id,
                                    settings.watchdog_s)  # fmt: skip
                    starving = counts["actions"] > 0
                    send(core.safe_stop(now))
                if link.is_open and link.fileno() in ready:
                    data = link.read()
                    if data:
                        last_rx = now
                        messages = core.on_bytes(data, now)
                    else:
                        messages = []
                elif core.reader.pending and now - last_rx >= settings.frame_gap_s:
                    messages = core.flush(now)
                else:
                    messages = []
                for message in messages:
                    publisher.put(message.encode())
                counts["telemetry"] += len(messages)
            except LinkLost as e:
                log.warning("serial port %s lost: %s; reopening for up to %g s", settings.port, e, settings.reconnect_s)
                link.close()
                core.flush(now)  # a reply cut off by the loss is truncated
                counts["link_losses"] += 1
                reconnect = _Reconnect(settings, str(e), now)
                if settings.reconnect_s == 0:
                    raise ShoalError(f"serial port {settings.port!r} vanished ({e})") from None
            if reconnect is not None and not link.is_open and now >= reconnect.next_s:
                counts["reconnect_attempts"] += 1
                if reconnect.attempt(link, now):
                    counts["reconnects"] += 1
                    reconnect = None
    finally:
        subscriber.undeclare()
        publisher.undeclare()
        link.close()
        os.close(wake_r)
        os.close(wake_w)
    counts.update(
        safe_stops=core.safe_stops, write_timeouts=link.write_timeouts, rejected_actions=action_rejects.counts(),
        rejected_frames=core.rejects.counts(), discarded_bytes=core.reader.discarded_bytes, session=core.session,
    )  # fmt: skip
    return counts
