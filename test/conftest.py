"""Test set-up: the packages' cores are imported from the source tree (src/<pkg>), the tooling
from scripts/lltools. Node tests start the colcon-installed executables (scripts/test builds first)."""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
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
for p in [REPO / "scripts"] + [REPO / "src" / pkg for pkg in PACKAGES]:
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import pytest  # noqa: E402

from ll_description.core.vehicle import load_vehicle  # noqa: E402


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle(REPO / "src" / "ll_description" / "config" / "cephalobot.yaml")
