"""Whether another graph is on a ROS domain: `python -m ll_experiment.domain --domain-id N` looks
(localhost discovery) for a /clock publisher, a node of the graph's names or another runner's
hold, and prints what it found. Exit 0: the domain is free; 1: in use, with one line per user. A
user seen at first may be a participant of a process that died without saying goodbye: it is
watched until `--wait` seconds, and the domain is free when it has gone. Exit 3: stopped by a
SIGTERM or SIGINT before it could say.

`--hold`: once the domain is free, print `free` and stay on it as a user (a node named HOLDER)
until standard input closes (the runner's end of the pipe: its exit, whatever the cause) or a
SIGTERM, so that another runner's look finds the domain in use between this runner's graph runs
(graph_runner.hold_domain)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

HOLDER = "ll_domain_holder"  # a runner's hold on the domain (--hold)


def users(node, own: str = "") -> list[str]:
    """Who is on the domain as `node` sees it: the graph's nodes, /clock publishers and holders
    (`own`: this node's name, not counted once)."""
    from ll_common.interfaces import CLOCK, NODE_NAMES

    names = node.get_node_names_and_namespaces()
    found = sorted(f"node {ns.rstrip('/')}/{name}" for name, ns in names if name in NODE_NAMES)
    holders = sum(name == HOLDER for name, _ in names) - (own == HOLDER)
    clocks = node.count_publishers(CLOCK.name)
    return (
        found
        + ([f"{holders} other runner(s) holding it ({HOLDER})"] if holders > 0 else [])
        + ([f"{clocks} {CLOCK.name} publisher(s)"] if clocks else [])
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ll_experiment.domain", description=__doc__)
    ap.add_argument("--domain-id", type=int, required=True)
    ap.add_argument(
        "--discover",
        type=float,
        default=5.0,
        help="seconds to look before calling it free (discovery: a running graph was seen after "
        "0.01-0.15 s or 2.0-2.9 s here, docs/decisions.md)",
    )
    ap.add_argument(
        "--wait", type=float, default=20.0, help="seconds to wait for users seen to leave (a dead participant's lease)"
    )
    ap.add_argument("--hold", action="store_true", help="once free, stay on the domain until stdin closes")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    rclpy.init(domain_id=args.domain_id)
    # SIGTERM (the runner's death, PR_SET_PDEATHSIG) or a Ctrl-C at the runner's terminal ends it,
    # not rclpy's handlers (which shut the context down and leave the process); 3: stopped, neither
    # free nor in use
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: sys.exit(3))
    name = HOLDER if args.hold else "ll_domain_probe"
    node = rclpy.create_node(name, start_parameter_services=False, enable_rosout=False)
    t0 = time.monotonic()
    try:
        while True:
            seen, dt = users(node, name), time.monotonic() - t0
            if not seen and dt >= args.discover:
                break
            if seen and dt >= args.wait:
                print("\n".join(seen))
                return 1
            time.sleep(0.1)
        if args.hold:
            print("free", flush=True)
            sys.stdin.read()  # until the runner's end closes
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
