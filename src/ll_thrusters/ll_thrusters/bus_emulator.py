"""An emulator of the thruster bus: a pseudo-terminal on which the thruster electronics' model
(ll_thrusters.core.esc) reads command frames and answers each with a telemetry frame, on its own
clock (time.monotonic), with its own timeout (esc_timeout). Faults on request: no reply, corrupt
replies, a stalled thruster, a vanishing port. `link` is a symlink to the current pty, as the
module bus emulator's. Every command frame it decodes is logged (JSON lines: receipt time,
sequence, armed, throttles, and the thrust the electronics give after it), so a test reads what
went over the bus, not the driver's own account. Not a ROS node."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ll_description.core.vehicle import load_vehicle
from ll_sensors.pty_link import PtyLink

from .core.esc import EscBank
from .core.wire import COMMAND, BusDecoder


@dataclass
class Faults:
    no_reply: bool = False  # read commands, never answer
    corrupt_every: int = 0  # every n-th reply with a flipped byte (0: never)
    stalled: tuple[int, ...] = ()  # thrusters held at zero speed, stalled bit set
    vanish_at: float = -1.0  # seconds after the start: the port disappears ...
    vanish_for: float = 0.0  # ... for this long


class ThrusterBusEmulator(PtyLink):
    def __init__(self, link: Path, bank: EscBank, faults: Faults | None = None, log: Path | None = None) -> None:
        super().__init__(link)
        self.bank = bank
        self.faults = faults or Faults()
        self.bank.stalled[list(self.faults.stalled)] = True
        self.decoder = BusDecoder(bank.n, COMMAND)
        self.log = open(log, "a", buffering=1) if log else None  # noqa: SIM115 - closed in close()
        self.replies = 0
        self.open()

    def close(self) -> None:
        super().close()
        if self.log is not None:
            self.log.close()
            self.log = None

    def poll(self, now: float) -> None:
        """Read what the driver wrote, apply each command frame, answer it (unless faulted)."""
        try:
            data = os.read(self.master, 65536)
        except (BlockingIOError, OSError):
            data = b""
        for frame in self.decoder.feed(data):
            self.bank.command(frame, now)
            if self.log is not None:
                self.log.write(
                    json.dumps({"t": now, "seq": frame.seq, "armed": frame.armed, "throttle": frame.throttle.tolist()})
                    + "\n"
                )
            if self.faults.no_reply:
                continue
            reply = bytearray(self.bank.telemetry(now))
            self.replies += 1
            if self.faults.corrupt_every and self.replies % self.faults.corrupt_every == 0:
                reply[12] ^= 0xFF
            try:
                os.write(self.master, bytes(reply))
            except (BlockingIOError, OSError):
                pass

    def run(self, seconds: float, dt: float = 0.002, state: Path | None = None) -> None:
        """Serve for `seconds` (0: until SIGTERM/SIGINT), stepping the electronics every dt; with
        `state`, the thrust each thruster gives is appended there every 10 ms (JSON lines)."""
        t0 = last = time.monotonic()
        next_state = t0
        vanished = False
        out = open(state, "a", buffering=1) if state else None  # noqa: SIM115
        try:
            while seconds <= 0 or time.monotonic() - t0 < seconds:
                now = time.monotonic()
                f = self.faults
                gone = f.vanish_at >= 0 and f.vanish_at <= now - t0 < f.vanish_at + f.vanish_for
                if gone and not vanished:
                    PtyLink.close(self)  # the port vanishes; the log stays open
                    vanished = True
                elif not gone and vanished:
                    self.open()
                    vanished = False
                if not vanished:
                    self.poll(now)
                self.bank.step(now, now - last)
                last = now
                if out is not None and now >= next_state:
                    next_state += 0.01
                    out.write(
                        json.dumps(
                            {
                                "t": now,
                                "thrust": self.bank.thrust().tolist(),
                                "no_command": bool(self.bank.timed_out(now)),
                            }
                        )
                        + "\n"
                    )
                time.sleep(dt)
        finally:
            if out is not None:
                out.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="thruster_emulator", description=__doc__.split("\n\n")[0])
    ap.add_argument("--link", type=Path, required=True, help="symlink to create to the pty (the driver's port)")
    ap.add_argument("--vehicle", type=Path, help="vehicle YAML (default: the installed description)")
    ap.add_argument("--esc-timeout", type=float, default=0.25, help="the electronics' own timeout [s] (0.25)")
    ap.add_argument("--seconds", type=float, default=0.0, help="serve this long (0: until stopped)")
    ap.add_argument("--log", type=Path, help="JSON lines: every command frame received")
    ap.add_argument("--state", type=Path, help="JSON lines: the thrust given, every 10 ms")
    ap.add_argument("--no-reply", action="store_true")
    ap.add_argument("--corrupt-every", type=int, default=0)
    ap.add_argument("--stalled", default="", help="comma-separated thruster indices held stalled")
    ap.add_argument("--vanish-at", type=float, default=-1.0)
    ap.add_argument("--vanish-for", type=float, default=0.0)
    a = ap.parse_args(argv)
    vehicle = load_vehicle(a.vehicle) if a.vehicle else load_vehicle()
    missing = [t.name for t in vehicle.thrusters if t.curve is None]
    if missing:
        print(f"thruster_emulator: no esc calibration for {', '.join(missing)} in the vehicle YAML", file=sys.stderr)
        return 2
    bank = EscBank([t.curve for t in vehicle.thrusters], esc_timeout=a.esc_timeout)
    faults = Faults(
        no_reply=a.no_reply,
        corrupt_every=a.corrupt_every,
        stalled=tuple(int(s) for s in a.stalled.split(",") if s),
        vanish_at=a.vanish_at,
        vanish_for=a.vanish_for,
    )
    emu = ThrusterBusEmulator(a.link, bank, faults, a.log)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        emu.run(a.seconds, state=a.state)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
