"""The source tree the developer tools work on: $LL_REPO (scripts/env.sh sets it), else the
nearest folder at or above the working directory that holds src/ and ros2_ws/."""

from __future__ import annotations

import os
from pathlib import Path


def find_repo() -> Path:
    if os.environ.get("LL_REPO"):
        return Path(os.environ["LL_REPO"]).resolve()
    here = Path.cwd().resolve()
    for d in (here, *here.parents):
        if (d / "src").is_dir() and (d / "ros2_ws").is_dir():
            return d
    raise SystemExit("not in the project's source tree: run from the repository or set LL_REPO")


REPO = find_repo()
