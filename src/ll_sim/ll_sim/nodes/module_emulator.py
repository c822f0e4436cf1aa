"""module_emulator: a pseudo-terminal that speaks the module bus, for running and testing
module_driver without the vehicle.

    module_emulator --link /tmp/ttyLL0 [--bag BAG | --seconds 60] [--rate 100] [faults]

Source: the pressures of a recorded bag (at their recorded stamps), or the simulator's sensor
model (the vehicle drifting in the double gyre). Faults: --bad-crc N, --truncate N, --duplicate N,
--reorder N, --noise N (every N-th frame), --dead 3,7 (channels flagged invalid), --vanish-at S
--vanish-for S (the port disappears and comes back)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

import numpy as np

from ll_common.interfaces import PRESSURE
from ll_description.core.vehicle import load_vehicle
from ll_sensors.core.calibration import load_calibration
from ll_sim.core.flow import DoubleGyre
from ll_sim.core.simulator import SimConfig, Simulator
from ll_sim.module_bus import BusEmulator, Faults, samples_from_readings


def readings_from_bag(bag: Path, vehicle):
    from rosbags.typesys import Stores, get_typestore

    from ll_recording.bag import iter_raw
    from ll_sensors.core.cloud import match_modules, unpack_msg

    ts = get_typestore(Stores.ROS2_JAZZY)
    times, rows = [], []
    for topic, ty, _, data in iter_raw(bag):
        if not topic.endswith(PRESSURE.name):
            continue
        m = ts.deserialize_cdr(data, ty)
        c = unpack_msg(m)
        r, _, valid = match_modules(c, vehicle.module_ids, vehicle.port_positions())
        times.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        rows.append(np.where(valid, r, np.nan))
    return np.array(times, dtype=np.int64), np.array(rows)


def readings_from_sim(vehicle, seconds: float, rate: float):
    sim = Simulator(
        vehicle,
        DoubleGyre(),
        SimConfig(control_period=1.0 / rate, initial_state=(0.3, 0.0, math.pi / 2, 0.0, 0.2, 0.0)),
    )
    n = int(seconds * rate)
    times, rows = [], []
    for _ in range(n):
        s = sim.sample()
        times.append(s.t_ns)
        rows.append(s.measurement.readings)
        sim.step()
    return np.array(times, dtype=np.int64), np.array(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="module_emulator", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--link", type=Path, required=True, help="symlink to create for the pty (the driver's port)")
    ap.add_argument("--bag", type=Path, help="stream the pressures of this bag")
    ap.add_argument("--seconds", type=float, default=60.0, help="without --bag: seconds of sensor-model data")
    ap.add_argument("--rate", type=float, default=100.0, help="frames per second")
    ap.add_argument("--vehicle-config", default=None)
    ap.add_argument("--calibration", default=None)
    for name in ("bad-crc", "truncate", "duplicate", "reorder", "noise"):
        ap.add_argument(f"--{name}", type=int, default=0, metavar="N", help=f"{name} every N-th frame")
    ap.add_argument("--dead", default="", help="comma-separated channels flagged invalid")
    ap.add_argument("--vanish-at", type=float, default=-1.0)
    ap.add_argument("--vanish-for", type=float, default=0.0)
    ap.add_argument("--start-delay", type=float, default=1.0, help="seconds between creating the port and streaming")
    ap.add_argument(
        "--wait-reader",
        type=float,
        default=60.0,
        metavar="S",
        help="wait up to S seconds for a reader to open the port before streaming (0: do not wait)",
    )
    ap.add_argument(
        "--wall-clock",
        action="store_true",
        help="stamp each frame with the wall clock when it is written (for latency measurements)",
    )
    args = ap.parse_args(argv)
    if args.rate <= 0:
        ap.error("--rate must be > 0")
    vehicle = load_vehicle(args.vehicle_config)
    cal = load_calibration(args.calibration, vehicle)
    if args.bag:
        times, rows = readings_from_bag(args.bag, vehicle)
    else:
        times, rows = readings_from_sim(vehicle, args.seconds, args.rate)
    faults = Faults(
        args.bad_crc,
        args.truncate,
        args.duplicate,
        args.reorder,
        args.noise,
        tuple(int(c) for c in args.dead.split(",") if c.strip()),
        args.vanish_at,
        args.vanish_for,
    )
    emu = BusEmulator(args.link, faults, wall_clock=args.wall_clock)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    print(f"module_emulator: {args.link} -> {emu.link.resolve()}, {len(times)} frames at {args.rate} Hz", flush=True)
    try:
        import time

        if args.wait_reader > 0 and not emu.wait_for_reader(args.wait_reader):
            print(
                f"module_emulator: no reader opened {args.link} within {args.wait_reader} s; streaming anyway",
                flush=True,
            )
        time.sleep(args.start_delay)
        sent = emu.stream(samples_from_readings(times, rows, cal), args.rate)
        print(f"module_emulator: sent {sent} frames", flush=True)
        time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
