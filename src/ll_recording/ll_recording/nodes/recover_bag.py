"""recover_bag BAG: mend a bag whose recorder was killed (every complete chunk is kept; the
summary and metadata.yaml are rewritten). Plain command, no ROS graph needed."""

from __future__ import annotations

import argparse
import sys

from ll_recording.bag import recover


def main(args: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="recover_bag", description=__doc__)
    ap.add_argument("bag", help="rosbag2 directory (or its .mcap)")
    ns = ap.parse_args(args)
    try:
        counts = recover(ns.bag)
    except (OSError, ValueError) as exc:
        print(f"recover_bag: {exc}", file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f"recover_bag: {ns.bag}: {total} messages on {len(counts)} topics")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
