"""The composed vehicle's per-frame CPU, without DDS readers or a bus: module_driver, fusion_node and
controller_node built as `ll_bringup vehicle` builds them (their arguments from vehicle.launch.xml
with composed:=true, as the bench's vehicle rows start them), then per frame an odom sample to the controller and a bus frame (stamped now) to the driver,
which runs the whole chain by direct calls up to the command's publication. The figure is the
chain's own time, what the vehicle rows add DDS hops and scheduling to. `scripts/bench --only chain`
runs it in its own process (its nodes read their parameters from the process's arguments).

    python -m ll_devtools.chain [FRAMES]
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 5000
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
    import rclpy

    from ll_bringup.launch_xml import load_launch
    from ll_bringup.vehicle_process import HANDED_OVER
    from ll_common.endpoints import compose
    from ll_common.messages import odometry_msg
    from ll_common.time_checks import ns_stamp
    from ll_experiment.graph_runner import share

    compose(HANDED_OVER)
    from ll_control.nodes.controller_node import ControllerNode
    from ll_fusion.nodes.fusion_node import FusionNode
    from ll_sensors.core.wire import FrameDecoder, encode
    from ll_sensors.nodes.module_driver import ModuleDriver

    # the port is never opened (frames are handed to publish()); bus stamps, as the bench's vehicle rows
    desc = load_launch(share("ll_bringup", "launch/vehicle.launch.xml"), {"port": "/dev/null", "composed": "true"})
    (spec,) = [spec for spec in desc.nodes if spec.exec == "vehicle"]
    rclpy.init(args=["chain", *spec.ros_args(), "-p", "module_driver:stamp:=bus"])
    nodes = [ModuleDriver(), FusionNode(), ControllerNode()]
    driver, _, controller = nodes
    controller._matched = True  # no reader to wait for
    rng = np.random.default_rng(0)
    decoder = FrameDecoder(driver.vehicle.n_modules)
    seq = 0

    def frame() -> None:
        nonlocal seq
        seq += 1
        (fr,) = decoder.feed(encode(seq, time.time_ns() // 1000 - 1000, rng.integers(8000, 8400, 18)))
        stamp = ns_stamp(fr.t_us * 1000)
        controller.on_odom(odometry_msg(stamp, "odom", "base_link", [0.0, 0.0, math.pi / 2], [0.0] * 3, -1.0))
        driver.publish(fr)

    try:
        for _ in range(200):  # the first fits, caches and log lines
            frame()
        before = controller.diag.counters.get("commands", 0)
        t = np.empty(n)
        for k in range(n):
            t0 = time.perf_counter()
            frame()
            t[k] = time.perf_counter() - t0
        commands = controller.diag.counters.get("commands", 0) - before
        t *= 1e6
        print(
            f"chain         composed vehicle, per frame (odom + frame -> command, direct calls, no reader): "
            f"median {np.median(t):.0f} us, p99 {np.percentile(t, 99):.0f} us; {commands} commands of {n} frames",
            flush=True,
        )
        return 0 if commands == n else 1
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
