"""recover_bag BAG: mend a bag whose recorder was killed or whose file was damaged. Every message of
every intact chunk is kept, damaged chunks are skipped (not the rest). The mended copy is written
and verified beside the original before it takes its place; the original is kept as
<name>.mcap.damaged. Prints what was kept and what could not be; exit 0 when nothing was lost,
1 when something was, 2 when the input is not a bag of MCAP (it is left alone). No ROS graph needed."""

from __future__ import annotations

import argparse
import sys

from ll_recording.bag import recover
from ll_recording.recovery import NotMcap


def main(args: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="recover_bag", description=__doc__)
    ap.add_argument("bag", help="rosbag2 directory (or its .mcap)")
    ns = ap.parse_args(args)
    try:
        r = recover(ns.bag)
    except (NotMcap, FileNotFoundError) as exc:
        print(f"recover_bag: {exc}; nothing was changed", file=sys.stderr)
        return 2
    except (OSError, RuntimeError, ValueError) as exc:
        print(f"recover_bag: {exc}", file=sys.stderr)
        return 2
    kept = sum(r.kept.values())
    print(
        f"recover_bag: {ns.bag}: kept {kept} messages on {len(r.kept)} topics from {r.chunks - r.lost_chunks} "
        f"of {r.chunks} chunks"
    )
    for topic in sorted(set(r.kept) | set(r.lost)):
        lost = f", lost {r.lost[topic]}" if r.lost.get(topic) else ""
        print(f"  {topic}: kept {r.kept.get(topic, 0)}{lost}")
    if not r.complete:
        what = (
            [f"{r.lost_chunks} unreadable chunk(s) ({sum(r.lost.values())} messages by their index)"]
            if r.lost_chunks
            else []
        )
        what += [f"{r.unreadable_bytes} bytes in no record"] if r.unreadable_bytes else []
        what += [f"{r.orphans} messages of unknown channels"] if r.orphans else []
        print(f"recover_bag: could not keep: {'; '.join(what)}; the original is {r.damaged_copy}", file=sys.stderr)
        return 1
    if r.damaged_copy:
        print(f"recover_bag: the original (unclosed) is kept as {r.damaged_copy}")
    if r.metadata_written:
        print(f"recover_bag: {ns.bag}/metadata.yaml was missing or unreadable: written anew from the file")
    return 0


if __name__ == "__main__":
    sys.exit(main())
