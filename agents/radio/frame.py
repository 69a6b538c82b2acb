"""The binary frames on a robot's serial radio: their layout, their CRC, and the checks every receiver makes.

A frame (docs/bridge.md, byte by byte; little-endian throughout):

    magic A5 5A | length L | version | kind | session | fish id | sequence | payload | CRC-32
      2 bytes     1 byte    1 byte    1 byte  uint16    uint32    uint32    L-12      uint32

L counts the bytes from `version` to the end of the payload; the CRC is zlib's CRC-32 (the
IEEE 802.3 polynomial of Ethernet, zip and PNG) of the bytes from `length` to the end of the
payload. A command (kind 1, bridge to robot) carries one action's CPG parameters as float32; a
telemetry reply (kind 2, robot to bridge) the command it applies, its clock, battery and joint
angles. `session` is the sender's random id for one run of it (a bridge start, a robot boot):
a receiver takes frames of one session in increasing sequence only, and starts afresh when the
session changes, so a restarted sender is not refused as stale.

`FrameReader` turns the bytes of a serial line into checked frames; everything else is dropped,
counted by reason (FRAME_REASONS) and logged once per reason, and never reaches the caller.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

from simhub.actions import N_ACTIONS
from simhub.wire.cpg import SAFE_STOP
from simhub.wire.session import RejectLog

MAGIC = b"\xa5\x5a"
"""The two bytes every frame starts with: where a receiver finds the next frame in a byte stream."""
FRAME_VERSION = 1
"""The frame layout's version (docs/bridge.md); a receiver refuses any other."""
KIND_COMMAND = 1
"""Bridge to robot: the CPG parameters of one action."""
KIND_TELEMETRY = 2
"""Robot to bridge: the command applied, the clock, the battery, the joint angles."""
MAX_SEQ = 2**32 - 1
"""The last sequence number of a session (a sender then starts a new session at 1)."""

_HEADER = struct.Struct("<BBHII")  # version, kind, session, fish id, sequence
_PAYLOADS = {
    KIND_COMMAND: struct.Struct("<b3f3ff"),  # action, R_1..3, X_1..3, f
    KIND_TELEMETRY: struct.Struct(
        "<HIbBIH3fHHH"
    ),  # acked session, acked seq, action, flags, clock, battery, theta, counts
}
_CRC = struct.Struct("<I")
_PREFIX = len(MAGIC) + 1  # magic and length: what comes before the bytes L counts
LENGTHS = {kind: _HEADER.size + p.size for kind, p in _PAYLOADS.items()}
"""The length byte L of each kind: 41 for a command, 44 for telemetry."""
FRAME_BYTES = {kind: _PREFIX + n + _CRC.size for kind, n in LENGTHS.items()}
"""Whole frames: 48 bytes for a command, 51 for telemetry."""
FLAG_ROBOT_WATCHDOG = 0x01
"""Telemetry flags bit 0: the robot stopped itself (no valid command for its watchdog period)."""
U16_MAX = 2**16 - 1

FRAME_REASONS = ("crc", "truncated", "length", "version", "kind", "value", "other-fish", "stale", "limit")
"""Why a frame is dropped (docs/bridge.md): crc = bytes corrupted; truncated = cut short (another frame starts inside
it, or the line went quiet mid-frame); length = a length byte of no known kind; version, kind = another layout or the
wrong direction; value = a field out of its range (NaN, an action index past Table I); other-fish = addressed to
another robot; stale = not newer than the last frame of its session (out of order or repeated); limit = the robot's
safety limits (firmware only)."""


class FrameError(Exception):
    """A frame refused; `reason` is one of FRAME_REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Command:
    """Kind 1, bridge to robot: one action's CPG parameters (Eq. (1)'s R^_i, X^_i and f)."""

    fish: int
    session: int
    seq: int
    action: int
    """Table I's action index, or -1 = safe stop (amplitude and frequency 0)."""
    amplitude_rad: tuple[float, float, float]
    offset_rad: tuple[float, float, float]
    frequency_hz: float

    def encode(self) -> bytes:
        """The 48 bytes of this frame (float32 parameters, so a robot decodes exactly what `decode_frame` returns)."""
        payload = _PAYLOADS[KIND_COMMAND].pack(self.action, *self.amplitude_rad, *self.offset_rad, self.frequency_hz)
        return _frame(KIND_COMMAND, self.session, self.fish, self.seq, payload)


@dataclass(frozen=True)
class Telemetry:
    """Kind 2, robot to bridge: the command it applies, its clock, its battery, the joint angles its CPG drives."""

    fish: int
    session: int
    """The robot's session: random at each boot."""
    seq: int
    acked_session: int
    """The session of the command applied (0: none yet)."""
    acked_seq: int
    """The sequence number of the command applied (0: none yet)."""
    action: int
    robot_watchdog: bool
    clock_ms: int
    """The robot's clock, ms since boot (wraps at 2^32)."""
    battery_mv: int
    joint_rad: tuple[float, float, float]
    rejected_corrupt: int
    """Command frames the robot dropped as crc, truncated or length (saturates at 65535)."""
    rejected_invalid: int
    """... as version, kind, value or limit."""
    rejected_stale: int
    """... as stale."""

    def encode(self) -> bytes:
        """The 51 bytes of this frame."""
        payload = _PAYLOADS[KIND_TELEMETRY].pack(
            self.acked_session, self.acked_seq, self.action, FLAG_ROBOT_WATCHDOG if self.robot_watchdog else 0,
            self.clock_ms, self.battery_mv, *self.joint_rad,
            *(min(n, U16_MAX) for n in (self.rejected_corrupt, self.rejected_invalid, self.rejected_stale)),
        )  # fmt: skip
        return _frame(KIND_TELEMETRY, self.session, self.fish, self.seq, payload)


Frame = Command | Telemetry


def _frame(kind: int, session: int, fish: int, seq: int, payload: bytes) -> bytes:
    body = bytes([LENGTHS[kind]]) + _HEADER.pack(FRAME_VERSION, kind, session, fish, seq) + payload
    return MAGIC + body + _CRC.pack(zlib.crc32(body))


def decode_frame(data: bytes) -> Frame:
    """The frame in exactly these bytes, or FrameError naming why not (length, crc, version, kind or value)."""
    if len(data) < _PREFIX or data[:2] != MAGIC:
        raise FrameError("length", f"{len(data)} bytes do not start a frame")
    length = data[2]
    if length not in LENGTHS.values() or len(data) != _PREFIX + length + _CRC.size:
        raise FrameError("length", f"length byte {length} for {len(data)} bytes; expected {sorted(LENGTHS.values())}")
    body, (crc,) = data[2:-4], _CRC.unpack_from(data, len(data) - 4)
    if zlib.crc32(body) != crc:
        raise FrameError("crc", f"CRC {crc:08x}, the bytes give {zlib.crc32(body):08x}")
    version, kind, session, fish, seq = _HEADER.unpack_from(data, _PREFIX)
    if version != FRAME_VERSION:
        raise FrameError("version", f"frame version {version}, this shoal speaks {FRAME_VERSION}")
    if kind not in LENGTHS:
        raise FrameError("kind", f"unknown frame kind {kind}")
    if LENGTHS[kind] != length:
        raise FrameError("length", f"a kind {kind} frame has length {LENGTHS[kind]}, got {length}")
    fields = _PAYLOADS[kind].unpack_from(data, _PREFIX + _HEADER.size)
    if not SAFE_STOP <= fields[0 if kind == KIND_COMMAND else 2] < N_ACTIONS:
        raise FrameError("value", f"action index out of {SAFE_STOP}..{N_ACTIONS - 1}")
    if seq == 0:
        raise FrameError("value", "sequence number 0 (a session's first frame is 1)")
    if kind == KIND_COMMAND:
        action, *params = fields
        if not all(map(math.isfinite, params)) or min(params[:3]) < 0 or params[6] < 0:
            raise FrameError("value", "CPG parameters must be finite, amplitudes and frequency >= 0")
        return Command(fish, session, seq, action, tuple(params[:3]), tuple(params[3:6]), params[6])  # type: ignore[arg-type]
    acked_session, acked_seq, action, flags, clock, battery, *rest = fields
    if not all(map(math.isfinite, rest[:3])):
        raise FrameError("value", "joint angles must be finite")
    return Telemetry(
        fish, session, seq, acked_session, acked_seq, action, bool(flags & FLAG_ROBOT_WATCHDOG), clock, battery,
        tuple(rest[:3]), *rest[3:],  # type: ignore[arg-type]
    )  # fmt: skip


class SequenceCheck:
    """One sender's frames in order: within a session only increasing sequence numbers pass."""

    def __init__(self) -> None:
        self.session: int | None = None
        self.last_seq = 0

    def accept(self, session: int, seq: int) -> bool:
        """Whether a frame (session, seq) is new; False for one out of order or repeated (stale)."""
        if session != self.session:
            self.session, self.last_seq = session, seq
            return True
        if seq <= self.last_seq:
            return False
        self.last_seq = seq
        return True


class FrameReader:
    """Bytes of a serial line in, whole checked frames of one kind out; the rest dropped, counted and logged.

    `feed` keeps an incomplete frame for the next bytes; `flush` (the line went quiet, or closed)
    drops what is left as truncated. A frame that fails its CRC costs only its first byte: the
    search for the next frame restarts inside it, so a frame cut short never hides the next one.
    """

    def __init__(self, kind: int, rejects: RejectLog, where: str) -> None:
        self.kind, self.rejects, self.where = kind, rejects, where
        self.discarded_bytes = 0
        """Bytes that were not part of a frame passed on: noise between frames and every dropped frame's bytes."""
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held for a frame not complete yet."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        """The frames completed by `data`."""
        self._buf += data
        return self._scan(final=False)

    def flush(self) -> list[Frame]:
        """The frames still in the buffer; an incomplete one is dropped as truncated."""
        return self._scan(final=True)

    def _reject(self, reason: str, detail: str) -> None:
        self.rejects.reject(self.where, reason, detail)

    def _discard(self, n: int) -> None:
        del self._buf[:n]
        self.discarded_bytes += n

    def _scan(self, final: bool) -> list[Frame]:
        out: list[Frame] = []
        buf = self._buf
        while buf:
            start = buf.find(MAGIC)
            if start < 0:  # no frame starts here; a last A5 may be the first half of the next magic
                self._discard(len(buf) - (0 if final or buf[-1] != MAGIC[0] else 1))
                break
            self._discard(start)
            total = _PREFIX + LENGTHS[self.kind] + _CRC.size
            if len(buf) >= _PREFIX:
                if buf[2] not in LENGTHS.values():
                    self._reject("length", f"length byte {buf[2]}")
                    self._discard(1)
                    continue
                total = _PREFIX + buf[2] + _CRC.size
            if len(buf) < total:
                if not final:
                    break
                self._reject("truncated", f"{len(buf)} of {total} bytes when the line went quiet")
                self._discard(1)
                continue
            frame = bytes(buf[:total])
            try:
                decoded = decode_frame(frame)
            except FrameError as e:
                if e.reason == "crc" and frame.find(MAGIC, 1) > 0:
                    self._reject("truncated", f"another frame starts at byte {frame.find(MAGIC, 1)} of {total}")
                else:
                    self._reject(e.reason, str(e))
                self._discard(1 if e.reason == "crc" else total)  # a bad CRC: not a frame; look for one inside it
                continue
            if (KIND_COMMAND if isinstance(decoded, Command) else KIND_TELEMETRY) != self.kind:
                self._reject("kind", f"a kind {decoded.__class__.__name__} frame where {self.kind} was expected")
                self._discard(total)
                continue
            del buf[:total]
            out.append(decoded)
        return out
