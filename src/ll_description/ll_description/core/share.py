"""Find a package's installed data file (share/<pkg>/...), as ament_index would, without ROS.

The colcon install on AMENT_PREFIX_PATH wins; in a source checkout (tests, offline scripts) the
file next to the package's sources (src/<pkg>/<relative>) is used."""

from __future__ import annotations

import os
from pathlib import Path

SRC = Path(__file__).resolve().parents[3]  # src/ of a source checkout


def share_file(package: str, relative: str) -> Path:
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidate = Path(prefix) / "share" / package / relative
        if candidate.is_file():
            return candidate
    return SRC / package / relative


def package_share(package: str) -> Path:
    """share/<package> of the install on AMENT_PREFIX_PATH (as $(find-pkg-share) gives it), else
    the package's source folder."""
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidate = Path(prefix) / "share" / package
        if (candidate / "package.xml").is_file():
            return candidate
    if (SRC / package / "package.xml").is_file():
        return SRC / package
    raise FileNotFoundError(f"package '{package}' not found (AMENT_PREFIX_PATH, {SRC})")
