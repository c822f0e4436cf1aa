"""Whether another graph is on a ROS domain: `python -m ll_experiment.domain --domain-id N` looks
(localhost discovery) for a /clock publisher or a node of the graph's names, and prints what it
found. Exit 0: the domain is free; 1: in use, with one line per user. A user seen at first may be
a participant of a process that died without saying goodbye: it is watched until `--wait` seconds,
and the domain is free when it has gone."""

from __future__ import annotations

import argparse
import os
import sys
import time


def users(node) -> list[str]:
    from ll_common.interfaces import CLOCK, NODE_NAMES

    found = sorted(
        f"node {ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces() if name in NODE_NAMES
    )
    clocks = node.count_publishers(CLOCK.name)
    return found + ([f"{clocks} {CLOCK.name} publisher(s)"] if clocks else [])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ll_experiment.domain", description=__doc__)
    ap.add_argument("--domain-id", type=int, required=True)
    ap.add_argument(
        "--discover",
        type=float,
        default=5.0,
        help="seconds to look before calling it free (discovery on a busy machine)",
    )
    ap.add_argument(
        "--wait", type=float, default=20.0, help="seconds to wait for users seen to leave (a dead participant's lease)"
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    rclpy.init(domain_id=args.domain_id)
    node = rclpy.create_node("ll_domain_probe", start_parameter_services=False)
    t0 = time.monotonic()
    try:
        while True:
            seen, dt = users(node), time.monotonic() - t0
            if not seen and dt >= args.discover:
                return 0
            if seen and dt >= args.wait:
                print("\n".join(seen))
                return 1
            time.sleep(0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
