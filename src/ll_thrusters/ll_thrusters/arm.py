"""thruster_arm: arm (or disarm) the thruster driver through its ~/arm service (std_srvs/SetBool),
as `ros2 service call /thruster_driver/arm std_srvs/srv/SetBool "{data: true}"` does, retrying
while the driver refuses (a stale command stream, a thruster fault) until --timeout.

    thruster_arm [--disarm] [--service /thruster_driver/arm] [--timeout 10]

Exit 0: the driver said yes (its message printed); 1: refused or no driver until the timeout."""

from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="thruster_arm", description=__doc__.split("\n\n")[0])
    ap.add_argument("--disarm", action="store_true", help="disarm instead (always accepted)")
    ap.add_argument("--service", default="/thruster_driver/arm", help="the driver's arm service")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to keep asking [wall]")
    a = ap.parse_args(argv)
    import rclpy
    from std_srvs.srv import SetBool

    rclpy.init()
    node = rclpy.create_node("thruster_arm", start_parameter_services=False)
    client = node.create_client(SetBool, a.service)
    end = time.monotonic() + a.timeout
    said = ""
    try:
        while time.monotonic() < end:
            if not client.wait_for_service(timeout_sec=min(1.0, max(0.0, end - time.monotonic()))):
                said = f"no {a.service} service"
                continue
            future = client.call_async(SetBool.Request(data=not a.disarm))
            rclpy.spin_until_future_complete(node, future, timeout_sec=max(0.1, end - time.monotonic()))
            resp = future.result()
            if resp is not None and resp.success:
                print(f"thruster_arm: {resp.message}", flush=True)
                return 0
            said = resp.message if resp is not None else "no answer"
            time.sleep(0.2)
        print(
            f"thruster_arm: not {'disarmed' if a.disarm else 'armed'} within {a.timeout:g} s: {said}", file=sys.stderr
        )
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
