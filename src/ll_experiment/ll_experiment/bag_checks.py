"""Check the recordings of a scripts/reproduce run, each bag by two readers:

    python -m ll_experiment.bag_checks OUT

Per bag: messages per data topic read by the mcap library with CRC validation and by rosbags
(both must be one per sample), and metadata.yaml's span against the /clock span (within one
control period). Exit 1 on any difference."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import yaml

from ll_common.interfaces import CLOCK, DIAGNOSTICS, TOPICS


def check(bag: Path, period_ns: int = 10_000_000) -> tuple[bool, str]:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from ll_recording.bag import mcap_file

    with open(mcap_file(bag), "rb") as f:
        msgs = [(ch.topic, m.log_time) for _, ch, m in make_reader(f, validate_crcs=True).iter_messages()]
    by_mcap = Counter(t for t, _ in msgs)
    with AnyReader([bag]) as r:
        by_rosbags = {c.topic: c.msgcount for c in r.connections}
    clock = sorted(t for topic, t in msgs if topic == CLOCK.name)
    n = len(clock)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    start, span = meta["starting_time"]["nanoseconds_since_epoch"], meta["duration"]["nanoseconds"]
    data = [t.resolved() for t in TOPICS if t is not DIAGNOSTICS]
    short = {t: (by_mcap.get(t, 0), by_rosbags.get(t, 0)) for t in data if not by_mcap.get(t) == by_rosbags.get(t) == n}
    span_ok = abs(start - clock[0]) <= period_ns and abs(start + span - clock[-1]) <= period_ns
    ok = not short and span_ok
    text = (
        f"{bag}: {len(data)} data topics x {n} messages (mcap with CRCs = rosbags)"
        if not short
        else f"{bag}: differs: {short}"
    ) + (
        f"; span {span / 1e9:.2f} s = /clock {(clock[-1] - clock[0]) / 1e9:.2f} s"
        if span_ok
        else f"; SPAN {span} ns against /clock {clock[0]}..{clock[-1]}"
    )
    return ok, text


def main(argv: list[str]) -> int:
    bad = 0
    for bag in sorted(Path(argv[0]).glob("*/bag")):
        ok, text = check(bag)
        bad += not ok
        print(text)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
