"""The two emulated buses of the hardware-in-the-loop bench (sim_node mode:=hil), in the sim's own
process: the module bus, on which the sim's readings go out as frames of the real wire format
(ll_sensors.core.wire), and the thruster bus, whose emulated electronics (ll_thrusters: the
driver's command frames in, telemetry out, the first-order spin-up, the deadband, the thrust
curve and their own esc_timeout) give the thrust the sim applies. The vehicle stack
(vehicle.launch.xml: module_driver, fusion, controller, thruster_driver) opens the two links as
it opens the real serial ports. Not a ROS node."""

from __future__ import annotations

import os
import select
import time
from pathlib import Path

import numpy as np

from ll_description.core.vehicle import Vehicle
from ll_sensors.core.calibration import Calibration
from ll_sensors.core.wire import encode
from ll_sensors.pty_link import PtyLink
from ll_thrusters.bus_emulator import ThrusterBusEmulator
from ll_thrusters.core.esc import EscBank


class HilBuses:
    def __init__(
        self,
        module_link: Path,
        thruster_link: Path,
        vehicle: Vehicle,
        calibration: Calibration,
        esc_timeout: float = 0.25,
        thruster_log: Path | None = None,
    ) -> None:
        missing = [t.name for t in vehicle.thrusters if t.curve is None]
        if missing:
            raise ValueError(f"no esc calibration for {', '.join(missing)} in the vehicle description")
        self.cal = calibration
        self.modules = PtyLink(Path(module_link))
        self.modules.open()
        self.bank = EscBank([t.curve for t in vehicle.thrusters], esc_timeout=esc_timeout)
        self.thrusters = ThrusterBusEmulator(Path(thruster_link), self.bank, log=thruster_log)
        self.seq = 0
        self.frames_sent = 0
        self.short_writes = 0
        self._last: float | None = None
        self._impulse = np.zeros(self.bank.n)  # the thrust's integral since the last take_thrust [N s]
        self._span = 0.0

    def readers_missing(self) -> list[str]:
        """The links no driver has opened yet (frames written before would be flushed on open)."""
        out = []
        for name, link in (("module bus", self.modules), ("thruster bus", self.thrusters)):
            if not link.reader_attached():
                out.append(f"{name} {link.link} (no driver has it open)")
        return out

    def write_frame(self, t_ns: int, readings: np.ndarray) -> None:
        """One module-bus frame of the 18 readings [Pa] (vehicle order; NaN: flagged invalid),
        stamped with the bus time t_ns // 1000 [us]."""
        r = np.asarray(readings, dtype=float)
        bad = ~np.isfinite(r)
        counts = self.cal.to_counts(np.where(bad, 0.0, r))
        self.seq += 1
        frame = encode(self.seq, int(t_ns // 1000), counts, bad[self.cal.module_index])
        view = memoryview(frame)
        end = time.monotonic() + 0.005  # a reader that does not read: drop the rest, counted
        while view:
            try:
                view = view[os.write(self.modules.master, view) :]
            except BlockingIOError:
                if time.monotonic() > end:
                    self.short_writes += 1
                    return
                time.sleep(0.0002)
        self.frames_sent += 1

    def poll(self, now: float) -> None:
        """Serve the thruster bus (the driver's frames in, telemetry out) and advance the
        electronics to `now` [s, monotonic], integrating the thrust they give."""
        self.thrusters.poll(now)
        if self._last is not None:
            dt = now - self._last
            thrust = self.bank.thrust()
            self.bank.step(now, dt)
            self._impulse += 0.5 * (thrust + self.bank.thrust()) * dt  # trapezoid over the spin-up
            self._span += dt
        self._last = now

    def wait(self, timeout: float) -> None:
        """Sleep until the driver writes to the thruster bus or `timeout` [s] passes."""
        if self.thrusters.master >= 0:
            select.select([self.thrusters.master], [], [], max(0.0, timeout))
        else:
            time.sleep(max(0.0, timeout))

    def take_thrust(self) -> np.ndarray:
        """The mean thrust [N] since the last call (what the hull felt over that control period)."""
        out = self._impulse / self._span if self._span > 0 else self.bank.thrust()
        self._impulse[:] = 0.0
        self._span = 0.0
        return out

    def close(self) -> None:
        self.thrusters.close()
        self.modules.close()
