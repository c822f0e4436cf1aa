"""scripts/report: the summary.json, table and plots of recorded runs, from the bags alone.

scripts/report BAG [BAG ...] --out DIR      one run per bag (controller from the bag's metadata)
scripts/report BAG --compare BAG2 --out DIR the wrench of BAG against BAG2 (e.g. a replayed
                                            fusion variant), sample by sample
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ll_common.interfaces import LL_WRENCH

from .bag_series import (
    BagError,
    bag_namespace,
    check_bag,
    controller_of,
    declared_duration,
    read_messages,
    records_from_bag,
    wrench6,
)
from .figures import plots
from .summary import summarize, table, within_factor, write_summary


def compare(bag_a: Path, bag_b: Path, topic: str) -> dict:
    """Sample-by-sample difference of a WrenchStamped topic in two bags (matched by stamp)."""
    a = read_messages(bag_a, {topic})[topic]
    b = read_messages(bag_b, {topic})[topic]
    common = sorted(set(a) & set(b))
    if not common:
        raise ValueError(f"no common stamps on {topic} in {bag_a} and {bag_b}")
    d = np.array([wrench6(a[s]) for s in common]) - np.array([wrench6(b[s]) for s in common])
    return {
        "topic": topic,
        "samples_a": len(a),
        "samples_b": len(b),
        "common": len(common),
        "max_abs_diff": {k: float(v) for k, v in zip(("fx", "fy", "fz", "mx", "my", "mz"), np.abs(d).max(axis=0))},
        "rms_diff": {k: float(v) for k, v in zip(("fx", "fy", "fz", "mx", "my", "mz"), np.sqrt((d**2).mean(axis=0)))},
        "identical": bool(np.all(d == 0.0) and len(a) == len(b) == len(common)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="scripts/report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("bags", nargs="+", type=Path, help="rosbag2 directories")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--compare", type=Path, help="a second bag to compare the first with")
    ap.add_argument("--topic", default=LL_WRENCH.resolved(), help="topic for --compare")
    ap.add_argument("--controller", help="name of the run when the bag does not say")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        for b in args.bags + ([args.compare] if args.compare else []):
            check_bag(b)
        return _report(args)
    except (BagError, ValueError, KeyError) as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2


def _report(args) -> int:
    if args.compare:
        res = compare(args.bags[0], args.compare, args.topic)
        (args.out / "compare.json").write_text(json.dumps(res, indent=2) + "\n")
        print(json.dumps(res, indent=2))
        return 0
    records, durations = {}, {}
    for b in args.bags:
        name = args.controller or controller_of(b) or b.parent.name
        records[name] = records_from_bag(b, namespace=bag_namespace(b))
        durations[name] = declared_duration(b)
    summary = summarize(records, meta={"mode": "report", "bags": [str(b) for b in args.bags]}, durations=durations)
    summary["within_factor_2"] = within_factor(summary) if set(records) >= {"rise_ll"} else {}
    write_summary(summary, args.out)
    text = table(summary)
    (args.out / "table.md").write_text(text + "\n")
    figs = plots(records, args.out)
    from ll_viz.render import render

    for b, name in zip(args.bags, records):  # a bag that holds the scene: its frame and animation
        figs += render(b, args.out / name, namespace=bag_namespace(b))
    print(text)
    print(f"report: wrote {args.out / 'summary.json'}, {args.out / 'table.md'}, " + ", ".join(map(str, figs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
