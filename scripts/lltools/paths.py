"""Make the packages' pure cores importable from a source checkout (no colcon install needed)."""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = (
    "ll_description",
    "ll_common",
    "ll_sensors",
    "ll_sim",
    "ll_fusion",
    "ll_control",
    "ll_recording",
    "ll_bringup",
)


def add_source_paths() -> None:
    for pkg in PACKAGES:
        p = str(REPO / "src" / pkg)
        if p not in sys.path:
            sys.path.insert(0, p)


add_source_paths()
