"""Graph against offline loop, field by field and bit for bit:

    python -m ll_experiment.compare GRAPH_OUT OFFLINE_OUT     (two scripts/reproduce --out directories)

A graph run's record comes from its bag; the offline run's from offline.npz. The headings of the
graph's poses (odom, reference) went through a quaternion, so the offline headings are compared after
the same round trip (frames.through_message); every other value is compared as it is."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ll_description.core.frames import through_attitude_message, through_message

from .bag_series import records_from_bag
from .loop import RECORD_FIELDS

FIELDS = RECORD_FIELDS


def differences(graph: dict, offline: dict) -> dict[str, float]:
    """Max |graph - offline| per field (0.0 everywhere: bit for bit); inf where the shapes differ."""
    off = dict(offline)
    # poses the graph recorded as nav_msgs/Odometry: odom (with roll and pitch), reference (level)
    trip = [through_attitude_message(r, p, e[2]) for (r, p), e in zip(offline["attitude"], offline["eta"])]
    off["eta"] = np.array([[e[0], e[1], t[2]] for e, t in zip(offline["eta"], trip)])
    off["attitude"] = np.array([t[:2] for t in trip])
    off["eta_d"] = np.array([through_message(e) for e in offline["eta_d"]])
    out = {}
    for k in FIELDS:
        a, b = np.asarray(graph[k], dtype=float), np.asarray(off[k], dtype=float)
        out[k] = float(np.abs(a - b).max()) if a.shape == b.shape else float("inf")
    return out


def main(argv: list[str]) -> int:
    graph_dir, offline_dir = map(Path, argv)
    bad = 0
    for bag in sorted(graph_dir.glob("*/bag")):
        name = bag.parent.name
        npz = offline_dir / name / "offline.npz"
        if not npz.is_file():
            print(f"{name}: no offline run in {offline_dir}")
            bad += 1
            continue
        d = differences(records_from_bag(bag), dict(np.load(npz)))
        worst = max(d.values())
        bad += worst != 0.0
        print(
            f"{name}: {'identical (bit for bit)' if worst == 0.0 else 'DIFFERENT'}; max |diff| per field: "
            + ", ".join(f"{k} {v:.3g}" for k, v in d.items())
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
