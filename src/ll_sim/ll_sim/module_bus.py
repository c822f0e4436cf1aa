"""An emulator of the lateral-line module bus: a pseudo-terminal that streams frames of the real
wire format (ll_sensors.core.wire), made from the sensor model or from a recorded bag, with faults
on request. The driver opens `link` (a symlink to the current pty), so a vanishing port and its
return can be emulated too. Not a ROS node: it needs no graph."""

from __future__ import annotations

import itertools
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from ll_sensors.core.calibration import Calibration
from ll_sensors.core.wire import encode
from ll_sensors.pty_link import PtyLink


@dataclass
class Faults:
    """Every n-th frame (0: never)."""

    bad_crc: int = 0
    truncate: int = 0
    duplicate: int = 0
    reorder: int = 0
    noise: int = 0  # random bytes before the frame
    dead: tuple[int, ...] = ()  # channels flagged invalid in every frame
    vanish_at: float = -1.0  # seconds after the start: the port disappears ...
    vanish_for: float = 0.0  # ... for this long


class BusEmulator(PtyLink):
    def __init__(self, link: Path, faults: Faults | None = None, seed: int = 0, wall_clock: bool = False) -> None:
        super().__init__(link)
        self.wall_clock = wall_clock  # stamp frames with time.time() at writing instead of the source's time
        self.faults = faults or Faults()
        self.rng = np.random.default_rng(seed)
        self.sent = 0
        self.open()

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.master, view)
                view = view[n:]
            except BlockingIOError:
                time.sleep(0.001)  # the reader is slow: the pty buffer is full

    def frames(self, samples: Iterable[tuple[int, np.ndarray, np.ndarray]]) -> Iterator[bytes]:
        """Wire bytes for (t_us, raw counts, invalid) samples, faults applied; one chunk per sample."""
        f = self.faults
        held: bytes | None = None
        for k, (t_us, raw, invalid) in enumerate(samples, 1):
            inv = np.array(invalid, bool)
            if f.dead:
                inv[list(f.dead)] = True
            frame = encode(k, int(time.time() * 1e6) if self.wall_clock else t_us, raw, inv)
            chunk = b""
            if f.noise and k % f.noise == 0:
                chunk += self.rng.integers(0, 256, int(self.rng.integers(1, 40)), dtype=np.uint8).tobytes()
            if f.bad_crc and k % f.bad_crc == 0:
                b = bytearray(frame)
                b[20] ^= 0xFF
                frame = bytes(b)
            if f.truncate and k % f.truncate == 0:
                frame = frame[: len(frame) // 2]
            if f.reorder and k % f.reorder == 0 and held is None:
                held = frame  # sent after the next one
                yield chunk
                continue
            chunk += frame
            if f.duplicate and k % f.duplicate == 0:
                chunk += frame
            if held is not None:
                chunk += held
                held = None
            yield chunk

    def stream(self, samples: Iterable[tuple[int, np.ndarray, np.ndarray]], rate: float) -> int:
        """Write the samples at `rate` frames per second (wall); returns frames sent."""
        f = self.faults
        t0 = time.monotonic()
        period = 1.0 / rate
        vanished = False
        gen = self.frames(samples)
        for i in itertools.count():
            due = t0 + i * period
            while time.monotonic() < due:
                time.sleep(min(0.001, max(0.0, due - time.monotonic())))
            chunk = next(gen, None)  # made now, so a wall-clock stamp is the writing time
            if chunk is None:
                break
            now = time.monotonic() - t0
            if f.vanish_at >= 0 and f.vanish_at <= now < f.vanish_at + f.vanish_for:
                if not vanished:
                    self.close()
                    vanished = True
                continue
            if vanished:
                self.open()
                vanished = False
            self._write(chunk)
            self.sent += 1
        return self.sent


def samples_from_readings(
    times_ns: np.ndarray,
    readings: np.ndarray,
    cal: Calibration,
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(t_us, counts, invalid) from vehicle-order readings in Pa (NaN = invalid)."""
    for t, r in zip(times_ns, readings):
        bad = ~np.isfinite(r)
        counts = cal.to_counts(np.where(bad, 0.0, r))
        yield int(t // 1000), counts, bad[cal.module_index]
