"""`shoal firmware`: a fish robot's firmware, emulated on a pseudo-terminal so the bridge meets a real serial device.

`FirmwareCore` is the firmware without the device: command frames in (checked by
`agents.radio.frame`, then against the robot's safety limits), Eq. (1)'s CPG (`simhub.cpg`)
stepped at `control_hz`, telemetry frames out — one answering every command it applies, and one
at least every `telemetry_period_s` otherwise. A frame that fails any check is counted and never
applied. With no valid command for `watchdog_s` the robot stops itself (the safe stop: amplitude
and frequency 0), as a real robot must when its radio link is gone. `run_firmware` puts it on the
master side of a pty and prints the slave's path for `shoal bridge --serial`.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import secrets
import select
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.radio.frame import (
    KIND_COMMAND,
    MAX_SEQ,
    U16_MAX,
    Command,
    FrameReader,
    SequenceCheck,
    Telemetry,
)
from simhub.cpg import CPG, CPGState
from simhub.errors import ShoalError, require_non_negative, require_positive
from simhub.wire.cpg import SAFE_STOP
from simhub.wire.session import RejectLog

log = logging.getLogger("shoal.firmware")

CORRUPT = ("crc", "truncated", "length")
"""The reasons a telemetry frame reports as `rejected_corrupt`."""
INVALID = ("version", "kind", "value", "limit")
"""... as `rejected_invalid` (frames for another robot are not an error on a shared channel: counted, not reported)."""
_STOP_PARAMS = (np.zeros(3), np.zeros(3), 0.0)
MAX_CATCH_UP_S = 0.5
"""A firmware stalled longer than this (a stopped process) steps its CPG by this much, not by the whole gap."""


@dataclass(frozen=True)
class FirmwareSettings:
    """The emulated robot; every field is an option of `shoal firmware`."""

    fish_id: int = 0
    """The robot's fish id: it applies only frames addressed to it."""
    control_hz: float = 100.0
    """How often the CPG of Eq. (1) is stepped (its RK4 substeps are simhub.cpg's)."""
    telemetry_period_s: float = 0.1
    """The longest time between two replies: without commands the robot still reports this often."""
    watchdog_s: float = 0.5
    """No valid command for this long: the robot applies the safe stop itself."""
    frame_gap_s: float = 0.05
    """A frame still incomplete after the line has been quiet this long is dropped as truncated."""
    max_amplitude_rad: float = 1.0
    """Safety limit: a command with a larger R^_i is refused (`limit`), never applied."""
    max_offset_rad: float = 0.8
    """Safety limit on |X^_i|."""
    max_frequency_hz: float = 3.0
    """Safety limit on f."""
    battery_full_v: float = 8.4
    """The battery at boot (a 2-cell lithium pack, full)."""
    battery_drain_v_per_s: float = 0.002
    """How fast the battery falls while the fish swims (amplitude > 0)."""

    def __post_init__(self) -> None:
        if isinstance(self.fish_id, bool) or int(self.fish_id) != self.fish_id or not 0 <= self.fish_id <= 2**32 - 1:
            raise ShoalError(f"fish id must be an integer 0..{2**32 - 1}, got {self.fish_id!r}")
        for name in ("control_hz", "telemetry_period_s", "watchdog_s", "frame_gap_s", "max_amplitude_rad",
                     "max_offset_rad", "max_frequency_hz", "battery_full_v"):  # fmt: skip
            require_positive(name, getattr(self, name))
        require_non_negative("battery_drain_v_per_s", self.battery_drain_v_per_s)


class FirmwareCore:
    """The robot's firmware without its serial device: frames and a clock in, the CPG's joint angles out."""

    def __init__(self, settings: FirmwareSettings, now_s: float, session: int | None = None) -> None:
        self.settings = settings
        self.session = session if session is not None else 1 + secrets.randbelow(U16_MAX)
        self.rejects = RejectLog(log)
        self.reader = FrameReader(KIND_COMMAND, self.rejects, f"firmware {settings.fish_id}")
        self.sequence = SequenceCheck()
        self.cpg = CPG()
        self.state = CPGState.at_rest()
        self.target = _STOP_PARAMS
        self.action = SAFE_STOP
        self.applied: Command | None = None
        """The last command applied (None before the first)."""
        self.applied_count = 0
        self.robot_watchdog = False
        self.battery_v = settings.battery_full_v
        self.boot_s = self.last_tick_s = self.last_command_s = self.last_reply_s = now_s
        self.tx_seq = 0

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        """Feed bytes read from the line; the telemetry frames answering the commands applied."""
        return [self._apply(c, now_s) for c in self.reader.feed(data) if self._accept(c)]

    def flush(self, now_s: float) -> list[bytes]:
        """The line went quiet: an incomplete frame is dropped as truncated (complete ones are still applied)."""
        return [self._apply(c, now_s) for c in self.reader.flush() if self._accept(c)]

    def _accept(self, command) -> bool:
        s = self.settings
        if command.fish != s.fish_id:
            self.rejects.reject(self.reader.where, "other-fish", f"frame for fish {command.fish}")
            return False
        amplitude, offset = np.asarray(command.amplitude_rad), np.asarray(command.offset_rad)
        if (
            amplitude.max() > s.max_amplitude_rad
            or np.abs(offset).max() > s.max_offset_rad
            or (command.frequency_hz > s.max_frequency_hz)
        ):
            self.rejects.reject(self.reader.where, "limit", f"action {command.action} beyond the safety limits")
            return False
        if not self.sequence.accept(command.session, command.seq):
            self.rejects.reject(self.reader.where, "stale", f"sequence {command.seq} after {self.sequence.last_seq}")
            return False
        return True

    def _apply(self, command: Command, now_s: float) -> bytes:
        self.tick(now_s)
        self.target = (np.asarray(command.amplitude_rad), np.asarray(command.offset_rad), command.frequency_hz)
        self.action, self.applied = command.action, command
        self.applied_count += 1
        self.last_command_s = now_s
        self.robot_watchdog = False
        return self.telemetry(now_s)

    def tick(self, now_s: float) -> None:
        """Step the CPG (in whole control periods) and the battery up to `now_s`; trip the watchdog if due."""
        period = 1.0 / self.settings.control_hz
        n = int((now_s - self.last_tick_s) / period + 1e-6)  # whole periods (a tick at 0.03 is due at 0.03)
        if n <= 0:
            return
        swimming = float(np.max(self.target[0])) > 0
        self.state = self.cpg.step(self.state, *self.target, min(n * period, MAX_CATCH_UP_S))
        self.last_tick_s += n * period
        if swimming:
            self.battery_v = max(0.0, self.battery_v - self.settings.battery_drain_v_per_s * n * period)
        if not self.robot_watchdog and now_s - self.last_command_s >= self.settings.watchdog_s:
            if self.action != SAFE_STOP or float(np.max(self.target[0])) > 0:
                log.warning(
                    "fish %d: no valid command for %.2f s; stopping", self.settings.fish_id, self.settings.watchdog_s
                )
            self.target, self.action, self.robot_watchdog = _STOP_PARAMS, SAFE_STOP, True

    def telemetry(self, now_s: float) -> bytes:
        """A telemetry frame of the robot's state now."""
        self.tx_seq = self.tx_seq % MAX_SEQ + 1
        self.last_reply_s = now_s
        counts = self.rejects.counts()
        applied = self.applied
        return Telemetry(
            fish=self.settings.fish_id, session=self.session, seq=self.tx_seq,
            acked_session=applied.session if applied else 0, acked_seq=applied.seq if applied else 0,
            action=self.action, robot_watchdog=self.robot_watchdog,
            clock_ms=int((now_s - self.boot_s) * 1000) & 0xFFFFFFFF, battery_mv=round(self.battery_v * 1000),
            joint_rad=tuple(float(v) for v in self.state.joint_angles_rad()),  # type: ignore[arg-type]
            rejected_corrupt=sum(counts.get(r, 0) for r in CORRUPT),
            rejected_invalid=sum(counts.get(r, 0) for r in INVALID),
            rejected_stale=counts.get("stale", 0),
        ).encode()  # fmt: skip

    def due(self, now_s: float) -> float:
        """When the next control tick or periodic reply is due (monotonic s)."""
        return min(
            self.last_tick_s + 1.0 / self.settings.control_hz, self.last_reply_s + self.settings.telemetry_period_s
        )


class PtyDevice:
    """The master side of a fresh pseudo-terminal, in raw mode; `path` is the slave a serial client opens.

    The emulator keeps a descriptor of the slave open itself, so the master never reads EIO while
    no bridge has the port open. `link` is an optional symlink to the slave (a stable name, as
    udev's /dev/serial/by-id/ gives a real radio) re-pointed at each start.
    """

    def __init__(self, link: str | Path | None = None) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: the bytes are binary
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.link = Path(link) if link is not None else None
        self.tx_dropped = 0
        """Replies not written because the line's buffer was full (nobody reading)."""
        if self.link is not None:
            if self.link.exists() and not self.link.is_symlink():
                self.close()
                raise ShoalError(f"--link {str(self.link)!r} exists and is not a symlink: choose another path")
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
            self.link.symlink_to(self.path)

    def read(self) -> bytes:
        """What the bridge has written (b"" if nothing)."""
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""

    def write(self, frame: bytes) -> None:
        """Write a frame whole, or drop it (counted) if the line's buffer cannot take it."""
        try:
            written = os.write(self.master, frame)
        except BlockingIOError:
            written = 0
        except OSError as e:
            if e.errno != errno.EIO:
                raise
            written = 0
        if written < len(frame):
            self.tx_dropped += 1

    def close(self) -> None:
        """Close both sides; remove the symlink if it still points here."""
        if self.link is not None and self.link.is_symlink() and os.readlink(self.link) == self.path:
            self.link.unlink()
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def run_firmware(settings: FirmwareSettings, stop: threading.Event, link: str | Path | None = None) -> dict:
    """Emulate robot `settings.fish_id` on a new pty until `stop` is set; returns counts of what happened."""
    device = PtyDevice(link)
    core = FirmwareCore(settings, time.monotonic())
    where = f"{device.path} (link {device.link})" if device.link else device.path
    print(f"firmware {settings.fish_id} serial {device.path}", flush=True)
    log.info(
        "fish %d firmware on %s, session %d, CPG at %g Hz", settings.fish_id, where, core.session, settings.control_hz
    )
    print(f"firmware {settings.fish_id} ready", flush=True)
    replies = 0
    last_rx = time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            ready, _, _ = select.select([device.master], [], [], min(0.1, max(0.0, core.due(now) - now)))
            now = time.monotonic()
            out: list[bytes] = []
            if ready:
                data = device.read()
                if data:
                    last_rx = now
                    out += core.on_bytes(data, now)
            if core.reader.pending and now - last_rx >= settings.frame_gap_s:
                out += core.flush(now)
            core.tick(now)
            if not out and now - core.last_reply_s >= settings.telemetry_period_s:
                out.append(core.telemetry(now))
            for frame in out:
                device.write(frame)
            replies += len(out)
    finally:
        device.close()
    return {
        "applied": core.applied_count, "replies": replies, "tx_dropped": device.tx_dropped,
        "rejected": core.rejects.counts(), "discarded_bytes": core.reader.discarded_bytes,
        "battery_v": round(core.battery_v, 3), "session": core.session,
    }  # fmt: skip
