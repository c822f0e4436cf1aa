"""The thruster bus's wire format: command frames from the driver to the thruster electronics,
telemetry frames back, and a streaming decoder of either. Little endian; the CRC is the module
bus's (CRC-16/CCITT-FALSE, ll_sensors.core.wire.crc16) over the bytes after the sync word.

Command frame, 12 + 2n bytes (22 for 5 thrusters):

    offset  size  field
    0       2     sync word 0xC3 0x3C
    2       1     version (1)
    3       1     kind: 0x01 command
    4       1     n, number of thrusters
    5       1     flags: bit 0 armed (clear: the electronics hold zero thrust whatever follows)
    6       4     sequence number, uint32, +1 per frame (wraps)
    10      2n    throttle of each thruster, int16, +-32767 = full forward / reverse, in bus order
    10+2n   2     CRC-16/CCITT-FALSE of bytes 2 .. 9+2n

Telemetry frame, 12 + 8n bytes (52 for 5 thrusters):

    0       2     sync word 0xC3 0x3C
    2       1     version (1)
    3       1     kind: 0x02 telemetry
    4       1     n
    5       1     flags: bit 0 armed as applied, bit 1 timed out (no valid command for esc_timeout)
    6       4     sequence number of the last command applied
    10      8n    per thruster: speed int16 [rpm], current uint16 [mA], temperature int16 [0.01 degC],
                  fault bits uint16 (FAULTS)
    10+8n   2     CRC

A pure module: no ROS, no serial port."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ll_sensors.core.wire import align, crc16

SYNC = b"\xc3\x3c"
VERSION = 1
COMMAND, TELEMETRY = 0x01, 0x02
HEAD = struct.Struct("<2sBBBBI")  # sync, version, kind, n, flags, seq
MAX_THRUSTERS = 16
FULL = 32767
FAULTS = {0: "stalled", 1: "over_temperature", 2: "over_current", 3: "no_command"}
TELEMETRY_ITEM = np.dtype([("speed", "<i2"), ("current", "<u2"), ("temperature", "<i2"), ("faults", "<u2")])


def command_size(n: int) -> int:
    return 12 + 2 * n


def telemetry_size(n: int) -> int:
    return 12 + 8 * n


class Command(NamedTuple):
    seq: int
    armed: bool
    throttle: np.ndarray  # (n,) in [-1, 1]


class Telemetry(NamedTuple):
    seq: int
    armed: bool
    timed_out: bool
    speed_rpm: np.ndarray  # (n,) float
    current_a: np.ndarray
    temperature_c: np.ndarray
    faults: np.ndarray  # (n,) uint16 bits


def _check_n(n: int) -> None:
    if not 0 < n <= MAX_THRUSTERS:
        raise ValueError(f"a frame holds 1..{MAX_THRUSTERS} thrusters, got {n}")


def _seal(body: bytes) -> bytes:
    return body + struct.pack("<H", crc16(body[2:]))


def encode_command(seq: int, armed: bool, throttle) -> bytes:
    """A command frame; throttles outside [-1, 1] are clipped, NaN refused (never on the wire)."""
    thr = np.asarray(throttle, dtype=float)
    _check_n(thr.size)
    if not np.all(np.isfinite(thr)):
        raise ValueError("a command frame carries finite throttles only")
    q = np.round(np.clip(thr, -1.0, 1.0) * FULL).astype("<i2")
    return _seal(HEAD.pack(SYNC, VERSION, COMMAND, thr.size, 1 if armed else 0, seq & 0xFFFFFFFF) + q.tobytes())


def encode_telemetry(seq: int, armed: bool, timed_out: bool, speed_rpm, current_a, temperature_c, faults) -> bytes:
    speed = np.asarray(speed_rpm, dtype=float)
    n = speed.size
    _check_n(n)
    items = np.zeros(n, dtype=TELEMETRY_ITEM)
    items["speed"] = np.clip(np.round(speed), -32768, 32767)
    items["current"] = np.clip(np.round(np.asarray(current_a, dtype=float) * 1000.0), 0, 65535)
    items["temperature"] = np.clip(np.round(np.asarray(temperature_c, dtype=float) * 100.0), -32768, 32767)
    items["faults"] = np.asarray(faults, dtype=np.uint16)
    flags = (1 if armed else 0) | (2 if timed_out else 0)
    return _seal(HEAD.pack(SYNC, VERSION, TELEMETRY, n, flags, seq & 0xFFFFFFFF) + items.tobytes())


@dataclass
class BusStats:
    frames: int = 0  # good frames delivered
    bad_crc: int = 0  # a sync word whose frame failed its CRC (a cut-short frame too)
    bad_header: int = 0  # a sync word with a wrong version, kind or thruster count
    noise_bytes: int = 0  # bytes skipped while looking for a sync word

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class BusDecoder:
    """Feed bytes as they come off the port; get checked frames of one kind (COMMAND on the
    electronics' side, TELEMETRY on the driver's). Resynchronises on the sync word after any bad
    byte, and counts what it drops."""

    n: int
    kind: int
    stats: BusStats = field(default_factory=BusStats)

    def __post_init__(self) -> None:
        _check_n(self.n)
        if self.kind not in (COMMAND, TELEMETRY):
            raise ValueError(f"kind must be COMMAND or TELEMETRY, got {self.kind}")
        self._size = command_size(self.n) if self.kind == COMMAND else telemetry_size(self.n)
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Command] | list[Telemetry]:
        self._buf += data
        buf, size, out = self._buf, self._size, []
        while True:
            ready, dropped = align(buf, SYNC, size)
            self.stats.noise_bytes += dropped
            if not ready:
                break
            _, version, kind, n, flags, seq = HEAD.unpack_from(buf, 0)
            if version != VERSION or kind != self.kind or n != self.n:
                self.stats.bad_header += 1
                self.stats.noise_bytes += 1
                del buf[:1]
                continue
            (crc,) = struct.unpack_from("<H", buf, size - 2)
            if crc16(memoryview(buf)[2 : size - 2]) != crc:
                self.stats.bad_crc += 1
                self.stats.noise_bytes += 1
                del buf[:1]
                continue
            payload = bytes(buf[10 : size - 2])
            del buf[:size]
            self.stats.frames += 1
            if kind == COMMAND:
                thr = np.frombuffer(payload, dtype="<i2").astype(float) / FULL
                out.append(Command(seq, bool(flags & 1), thr))
            else:
                it = np.frombuffer(payload, dtype=TELEMETRY_ITEM)
                out.append(
                    Telemetry(
                        seq,
                        bool(flags & 1),
                        bool(flags & 2),
                        it["speed"].astype(float),
                        it["current"].astype(float) / 1000.0,
                        it["temperature"].astype(float) / 100.0,
                        it["faults"].copy(),
                    )
                )
        return out
