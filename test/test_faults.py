"""scripts/faults as part of the suite: every fault row keeps its promise (the harness itself
injects the faults for real and checks what was kept, message by message)."""

import subprocess
import sys

import pytest

from conftest import REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_scripts_faults_keeps_every_promise():
    r = subprocess.run(
        [sys.executable, "-m", "ll_devtools.faults"], cwd=REPO, capture_output=True, text=True, timeout=1500
    )
    lines = r.stdout.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("| fault |")), len(lines))
    rows = [line for line in lines[start + 2 :] if line.startswith("| ")]
    assert len(rows) == 17 + 9, r.stdout + r.stderr  # the graph's and the files' rows, and the thruster bus's
    assert any(line.startswith("| second graph on a busy domain |") for line in rows), r.stdout
    assert sum(line.startswith("| thrusters: ") for line in rows) == 9, r.stdout
    assert r.returncode == 0 and all(line.endswith("| yes |") for line in rows), r.stdout + r.stderr[-3000:]
