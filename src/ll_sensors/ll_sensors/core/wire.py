"""The wire format of the real lateral-line modules' bus, and a streaming decoder.

Frame, little endian, 22 + 2n bytes (58 for 18 modules):

    offset  size  field
    0       2     sync word 0xA5 0x5A
    2       1     version (1)
    3       1     n, number of modules
    4       4     sequence number, uint32, +1 per frame (wraps)
    8       8     timestamp of the sample on the bus clock, uint64, microseconds
    16      2n    raw reading of each module, uint16 ADC counts, in bus channel order
    16+2n   4     status bits, uint32: bit i set = channel i invalid (sensor fault, disconnected)
    20+2n   2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2 .. 19+2n

The decoder resynchronises on the sync word after any bad byte: line noise between frames, a frame
cut short by the next one, a bad CRC. It counts what it drops; duplicated and out-of-order frames
(by sequence number) are dropped too, and gaps are counted as lost frames.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER = struct.Struct("<2sBBIQ")  # sync, version, n, seq, t_us
MAX_MODULES = 32


def crc16_ccitt(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    for byte in bytes(data):
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE, the same as crc16_ccitt (the bit-wise reference, kept for the tests), by
    the standard library's C implementation (binascii.crc_hqx: polynomial 0x1021, not reflected;
    init 0xFFFF): 0.2 us for a frame, where a table-driven Python loop took 8 us."""
    return binascii.crc_hqx(data, 0xFFFF)


def align(buf: bytearray, sync: bytes, size: int) -> tuple[bool, int]:
    """Drop the bytes before the first sync word in buf (keeping a sync word split across reads):
    whether a whole frame of `size` bytes now starts buf, and how many bytes were dropped (noise).
    The module bus's decoder and the thruster bus's share it."""
    i = buf.find(sync)
    if i < 0:
        keep = 1 if buf[-1:] == sync[:1] else 0
        dropped = len(buf) - keep
        del buf[:dropped]
        return False, dropped
    if i:
        del buf[:i]
    return len(buf) >= size, i


def frame_size(n: int) -> int:
    return 22 + 2 * n


class Frame(NamedTuple):
    seq: int
    t_us: int
    raw: np.ndarray  # (n,) uint16 counts
    invalid: np.ndarray  # (n,) bool
    resync: bool = False  # the first frame after a sequence discontinuity (the bus clock may have restarted)


def encode(seq: int, t_us: int, raw: np.ndarray, invalid: np.ndarray | None = None) -> bytes:
    raw = np.asarray(raw)
    n = raw.size
    if not 0 < n <= MAX_MODULES:
        raise ValueError(f"a frame holds 1..{MAX_MODULES} modules, got {n}")
    bits = 0
    if invalid is not None:
        for i in np.flatnonzero(invalid):
            bits |= 1 << int(i)
    body = (
        HEADER.pack(SYNC, VERSION, n, seq & 0xFFFFFFFF, t_us)
        + np.clip(raw, 0, 65535).astype("<u2").tobytes()
        + struct.pack("<I", bits)
    )
    return body + struct.pack("<H", crc16(body[2:]))


@dataclass
class DecoderStats:
    frames: int = 0  # good frames delivered
    bad_crc: int = 0  # a sync word whose frame failed its CRC (includes truncated frames)
    bad_header: int = 0  # a sync word with a wrong version or module count
    noise_bytes: int = 0  # bytes skipped while looking for a sync word
    duplicates: int = 0  # same sequence number as the last good frame
    out_of_order: int = 0  # an older sequence number than the last good frame
    lost: int = 0  # sequence numbers skipped (frames never seen)
    resyncs: int = 0  # sequence discontinuities followed: a module reset, a counter jump
    wild: int = 0  # single frames with a sequence number far from their neighbours' (dropped)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class FrameDecoder:
    """Feed bytes as they come off the port; get complete, checked, in-order frames."""

    n_modules: int
    stats: DecoderStats = field(default_factory=DecoderStats)
    max_gap: int = 1000  # a jump of more frames than this (either way) is a discontinuity, not loss

    def __post_init__(self) -> None:
        self._buf = bytearray()
        self._size = frame_size(self.n_modules)
        self._bit = np.arange(self.n_modules, dtype=np.uint64)  # module k's status bit
        self._last_seq: int | None = None
        self._candidate: Frame | None = None  # a frame past a discontinuity, until the next one confirms it

    def reset_sequence(self) -> None:
        """Forget the last sequence number (after a reconnect the bus may have restarted)."""
        self._last_seq = None
        self._candidate = None

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out: list[Frame] = []
        buf, size = self._buf, self._size
        while True:
            ready, dropped = align(buf, SYNC, size)
            self.stats.noise_bytes += dropped
            if not ready:
                break
            _, version, n, seq, t_us = HEADER.unpack_from(buf, 0)
            if version != VERSION or n != self.n_modules:
                self.stats.bad_header += 1
                self.stats.noise_bytes += 1
                del buf[:1]
                continue
            (crc,) = struct.unpack_from("<H", buf, size - 2)
            if crc16(memoryview(buf)[2 : size - 2]) != crc:
                self.stats.bad_crc += 1
                self.stats.noise_bytes += 1
                del buf[:1]  # resynchronise on the next sync word
                continue
            raw = np.frombuffer(bytes(buf[16 : 16 + 2 * n]), dtype="<u2").copy()
            (bits,) = struct.unpack_from("<I", buf, 16 + 2 * n)
            del buf[:size]
            invalid = ((bits >> self._bit) & 1).astype(bool)
            frame = Frame(seq, t_us, raw, invalid)
            if self._candidate is not None:
                # After a discontinuity: the next frame says which side is true. Continuing from
                # the candidate, the bus restarted or jumped (a module reset): follow it. Continuing
                # from the old sequence, the candidate was one wild frame: drop it.
                cd = (seq - self._candidate.seq) & 0xFFFFFFFF
                if 0 < cd <= self.max_gap:
                    self.stats.resyncs += 1
                    self._last_seq = self._candidate.seq
                    self.stats.frames += 1
                    out.append(self._candidate._replace(resync=True))
                else:
                    self.stats.wild += 1
                self._candidate = None
            if self._last_seq is not None:
                delta = (seq - self._last_seq) & 0xFFFFFFFF
                if delta == 0:
                    self.stats.duplicates += 1
                    continue
                if self.max_gap < delta < 0x100000000 - self.max_gap:  # far from the last: hold it
                    self._candidate = frame
                    continue
                if delta > 0x7FFFFFFF:  # a little behind the last one (modulo wrap): reordered
                    self.stats.out_of_order += 1
                    continue
                self.stats.lost += delta - 1
            self._last_seq = seq
            self.stats.frames += 1
            out.append(frame)
        return out
