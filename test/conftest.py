"""Test set-up: the packages are imported from the source tree (pytest.ini's `pythonpath` puts each
src/<pkg> first), so a test and a mutation run see the code as it stands. Node tests start the
colcon-installed executables (scripts/test builds first)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ll_description.core.vehicle import load_vehicle

REPO = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (REPO / "src").glob("*/package.xml"))


def source_env(**extra: str) -> dict[str, str]:
    """The environment for a Python subprocess that imports the packages from src/, as the tests do."""
    import os

    paths = [str(REPO / "src" / p) for p in PACKAGES] + [os.environ.get("PYTHONPATH", "")]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, paths)), **extra}


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle(REPO / "src" / "ll_description" / "config" / "cephalobot.yaml")


def pytest_collection_modifyitems(items):
    """Mark the pure-core tests (ll_devtools.mutation.CORE_SUITE) `core`: `pytest -m core` runs them."""
    from ll_devtools.mutation import CORE_SUITE

    core = {Path(f).name for f in CORE_SUITE}
    for item in items:
        if item.path.name in core:
            item.add_marker(pytest.mark.core)
