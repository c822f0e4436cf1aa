"""module_driver: the real lateral-line modules -> lateral_line/pressure, exactly as the sim
publishes it (so sim_node can be swapped for it).

Reads the modules' byte stream from a serial port (pyserial), decodes the frames of the documented
wire format (ll_sensors.core.wire: sync word, sequence number, timestamp, 18 raw readings, status
bits, CRC), applies the per-module calibration (config/modules_calibration.yaml: channel ->
module, offset, gain, checked port position) and publishes one cloud per frame. Frames with a bad
CRC, truncated, duplicated or out of order, and line noise are counted and dropped; the decoder
resynchronises on the next sync word. A module flagged invalid is published with a NaN reading and
status 2. If the port vanishes the driver reports it and reopens it every reconnect_period.

The port is read every read_period (wake "poll", the default), or when it has data: wake "select"
(vehicle.launch.xml): the process's main loop blocks in select() on the port for at most
read_period, reads the moment bytes come, and then spins the executor without waiting (the other
callbacks: odom, timers, parameter services), so a frame is decoded and handed on within tens of
microseconds of its arrival; wake "data": a thread blocks in select() and wakes the executor
through a guard condition (the single-threaded executor only; a worse tail, docs/benchmarks.md).
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ll_common.diagnostics import ERROR, OK, WARN, Diagnostics
from ll_common.endpoints import publisher, publishes_bytes
from ll_common.interfaces import PRESSURE
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, ParameterError, declare, vehicle_from_param
from ll_common.time_checks import ns_stamp
from ll_description.core.physics import sensor_variance
from ll_description.core.vehicle import VehicleConfigError
from ll_sensors.cloud_msg import pressure_cloud_msg
from ll_sensors.core.bus_clock import BusClock
from ll_sensors.core.calibration import load_calibration
from ll_sensors.core.cloud import Packer
from ll_sensors.core.sensor_model import STATUS_INVALID, STATUS_OK, STATUS_SATURATED
from ll_sensors.core.wire import FrameDecoder

PARAMS = [
    Param("port", "", "serial device of the module bus (e.g. /dev/ttyUSB0, or module_emulator's --link)"),
    Param("baud", 921600, "baud rate", lo=1200, hi=12_000_000),
    VEHICLE_CONFIG,
    Param("calibration", "", "calibration YAML; empty: the installed share/ll_sensors/config/modules_calibration.yaml"),
    Param(
        "stamp",
        "bus_offset",
        "receive: the node clock when a frame is read; bus_offset: the bus timestamp on the node clock "
        "(the least-delayed frame's offset over the last 10 s, slewed: ll_sensors.core.bus_clock); bus: the bus timestamp as is "
        "(modules synchronised to ROS time, or the emulator)",
        choices=("receive", "bus_offset", "bus"),
    ),
    Param(
        "wake",
        "poll",
        "poll: read the port every read_period; select: the main loop waits in select() on the port (at most "
        "read_period) and reads when it has data; data: select() in a thread, a guard condition wakes the "
        "executor (single-threaded executor only; a worse tail here, docs/benchmarks.md)",
        choices=("poll", "select", "data"),
    ),
    Param(
        "read_period",
        0.002,
        "how often the port is read (wake poll), or the longest select() wait (wake select) [s, wall]",
        lo=1e-4,
        hi=1.0,
    ),
    Param("reconnect_period", 0.5, "how often a lost port is reopened [s, wall]", lo=0.01, hi=60.0),
    Param("base_frame", "base_link", "frame of the cloud"),
]


class ModuleDriver(Node):
    def __init__(self) -> None:
        super().__init__("module_driver")
        self.diag = Diagnostics(self, hardware_id="lateral_line_bus")
        p = self.p = declare(self, PARAMS)
        if not p.port:
            raise ParameterError("parameter 'port': give the serial device of the module bus")
        if p.wake == "data" and os.environ.get("LL_EXECUTOR") == "events":
            raise ParameterError(
                "parameter 'wake': 'data' needs a guard condition, which rclpy's EventsExecutor "
                "(LL_EXECUTOR=events) does not support: use wake:=poll or LL_EXECUTOR=single"
            )
        self.vehicle = vehicle_from_param(p.vehicle_config)
        try:
            self.cal = load_calibration(p.calibration or None, self.vehicle)
        except VehicleConfigError as exc:
            raise ParameterError(f"parameter 'calibration': {exc}") from None
        v = self.vehicle
        self.decoder = FrameDecoder(v.n_modules)
        self.ports = v.port_positions()
        q = self.cal.resolution[np.argsort(self.cal.module_index)]
        self.variance = sensor_variance(v.sensor, q)
        self.pub = publisher(self, PRESSURE)
        self.pack = Packer(self.ports, self.variance, v.module_ids)
        self._views = publishes_bytes(self.pub)  # the cloud as a view, not an rclpy message (cloud_msg)
        self.serial = None
        self.bus_clock = BusClock()
        self.last_open_try = 0.0
        self.connected_once = False
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._stop = threading.Event()
        self._read = threading.Event()  # set by poll() once it has read what woke it
        if p.wake == "poll":
            self.create_timer(p.read_period, self.poll, clock=wall)
        elif p.wake == "select":
            self.create_timer(p.reconnect_period, self._reconnect, clock=wall)
        else:
            self._wake = self.create_guard_condition(self.poll)
            self.create_timer(p.reconnect_period, self._reconnect, clock=wall)
            self._waiter = threading.Thread(target=self._wait_for_data, name="module_driver.select", daemon=True)
            self._waiter.start()
        self.create_timer(1.0, self.report, clock=wall)

    def run(self, executor) -> int:
        """The process's loop (this node's, and the composed vehicle's other nodes on the same
        executor). wake select: wait in select() on the open port, read what came, then run the
        executor's ready callbacks without waiting; otherwise spin the executor."""
        import rclpy

        while rclpy.ok():
            port = self.serial
            if self.p.wake != "select" or port is None:
                executor.spin_once(timeout_sec=0.2 if self.p.wake != "select" else self.p.read_period)
                continue
            try:
                ready = select.select([port.fileno()], [], [], self.p.read_period)[0]
            except (OSError, ValueError):  # closed under us: poll() reports the loss
                ready = [True]
            if ready:
                self.poll()
            executor.spin_once(timeout_sec=0.0)
        return 0

    def _reconnect(self) -> None:
        if self.serial is None:
            self.poll()

    def _wait_for_data(self) -> None:
        """The select() thread: wait until the open port is readable, wake the executor, and wait
        until poll() has read (so one batch of bytes wakes it once). Touches no node state but the
        port's descriptor."""
        while not self._stop.is_set():
            port = self.serial
            try:
                fd = port.fileno() if port is not None else None
            except Exception:  # closed meanwhile
                fd = None
            if fd is None:
                self._stop.wait(0.05)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.1)
            except (OSError, ValueError):  # closed under us: poll() reports the loss
                ready = [fd]
            if ready and not self._stop.is_set():
                self._read.clear()
                self._wake.trigger()
                self._read.wait(0.1)

    def open_port(self) -> None:
        import serial

        now = time.monotonic()
        if now - self.last_open_try < self.p.reconnect_period:
            return
        self.last_open_try = now
        try:
            self.serial = serial.Serial(self.p.port, self.p.baud, timeout=0)
        except (serial.SerialException, OSError) as exc:
            self.serial = None
            self.diag.set(ERROR, f"cannot open {self.p.port}: {exc}")
            return
        self.decoder.reset_sequence()
        self.bus_clock.reset()
        if self.connected_once:
            self.diag.count("reconnects")
            self.get_logger().info(f"{self.p.port} is back")
        self.connected_once = True
        self.diag.set(OK, f"reading {self.p.port}")

    def poll(self) -> None:
        import serial

        if self.serial is None:
            self.open_port()
            if self.serial is None:
                return
        try:
            data = self.serial.read(65536)
            self._read.set()
        except (serial.SerialException, OSError) as exc:
            self._read.set()
            self.get_logger().warning(f"{self.p.port} lost: {exc}")
            self.diag.count("port_lost")
            self.diag.set(ERROR, f"{self.p.port} lost: {exc}")
            try:
                self.serial.close()
            except Exception:
                pass
            self.serial = None
            return
        if not data:
            return
        for frame in self.decoder.feed(data):
            if frame.resync:  # a module reset: its bus clock restarted with its sequence
                self.bus_clock.reset()
                self.diag.count("resyncs")
            self.publish(frame)

    def publish(self, frame) -> None:
        v = self.vehicle
        now = self.get_clock().now().nanoseconds
        if self.p.stamp == "receive":
            t_ns = now
        else:
            bus_ns = frame.t_us * 1000
            if self.p.stamp == "bus":
                t_ns = bus_ns
            else:
                t_ns = self.bus_clock.stamp(bus_ns, now)
        readings = self.cal.to_pascal(frame.raw)
        status = np.where(np.abs(readings) >= v.sensor.full_scale, STATUS_SATURATED, STATUS_OK).astype(np.uint8)
        flagged = frame.invalid.any()
        if flagged:
            invalid = np.empty(v.n_modules, bool)
            invalid[self.cal.module_index] = frame.invalid
            status[invalid] = STATUS_INVALID
            readings[invalid] = np.nan
        self.pub.publish(
            pressure_cloud_msg(
                ns_stamp(t_ns),
                self.p.base_frame,
                self.ports,
                readings,
                self.variance,
                v.module_ids,
                status,
                self.pack,
                self._views,
            )
        )
        if flagged:
            self.diag.count("frames_with_invalid_modules")

    def report(self) -> None:
        s = self.decoder.stats.as_dict()
        self.diag.counters.update(s)
        dropped = s["bad_crc"] + s["bad_header"] + s["duplicates"] + s["out_of_order"]
        if self.serial is not None:
            level = WARN if dropped or s["lost"] else OK
            self.diag.set(
                level,
                f"{s['frames']} frames, {dropped} dropped, {s['lost']} lost, {s['noise_bytes']} noise bytes",
                force=True,
            )
        else:
            self.diag.publish()

    def close(self) -> None:
        self._stop.set()
        self._read.set()
        waiter = getattr(self, "_waiter", None)
        if waiter is not None:
            waiter.join(timeout=1.0)
        if self.serial is not None:
            self.serial.close()


def main(args: list[str] | None = None) -> int:
    return main_for("module_driver", ModuleDriver, args)


if __name__ == "__main__":
    sys.exit(main())
