"""Test set-up: the packages' cores are imported from the source tree (src/<pkg>), the tooling
from scripts/lltools. Node tests start the colcon-installed executables (scripts/test builds first)."""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))
from lltools.paths import PACKAGES  # noqa: E402, F401  (re-exported; importing it puts every package source on sys.path)

import pytest  # noqa: E402

from ll_description.core.vehicle import load_vehicle  # noqa: E402


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle(REPO / "src" / "ll_description" / "config" / "cephalobot.yaml")


def pytest_collection_modifyitems(items):
    """Mark the pure-core tests (lltools.mutation.CORE_SUITE) `core`: `pytest -m core` runs them."""
    from lltools.mutation import CORE_SUITE

    core = {Path(f).name for f in CORE_SUITE}
    for item in items:
        if item.path.name in core:
            item.add_marker(pytest.mark.core)
