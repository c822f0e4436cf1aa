"""scripts/faults as part of the suite: every fault row keeps its promise (the harness itself
injects the faults for real and checks what was kept, message by message)."""

import subprocess
import sys

import pytest

from conftest import REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_scripts_faults_keeps_every_promise():
    r = subprocess.run([sys.executable, "-m", "lltools.faults"], cwd=REPO, capture_output=True, text=True, timeout=1500)
    rows = [line for line in r.stdout.splitlines() if line.startswith("| ") and not line.startswith("| fault")]
    assert len(rows) == 14, r.stdout + r.stderr
    assert r.returncode == 0 and all(line.endswith("| yes |") for line in rows), r.stdout + r.stderr[-3000:]
