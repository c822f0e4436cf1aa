"""scripts/faults as part of the suite: every fault row keeps its promise (the harness itself
injects the faults for real and checks what was kept, message by message)."""

import subprocess
import sys

import pytest

from conftest import REPO


def test_the_port_watch_sees_a_regeneration_that_a_single_look_misses():
    """A port mid-regeneration is no file: a single look at it calls it unchanged; the watch, which
    polls, names it from any other file it saw, counts each new file once, and does not call a port
    gone for good (its participant ended) regenerated."""
    from ll_devtools.faults import PortWatch

    looks = iter(
        [
            {"p1": 10, "p2": 20, "p3": 30},  # the watch's first look (before the stop)
            {"p1": 10, "p2": 20, "p3": 30},
            {"p2": 20, "p3": 30},  # p1 removed ...
            {"p1": 11, "p2": 20},  # ... and made again; p3 ended
            {"p1": 12, "p2": 20},  # again (a storm)
            {"p1": 12, "p2": 20},
            {"p2": 20},  # p1 mid-regeneration at the last look
        ]
    )
    w = PortWatch(0, ports=lambda: next(looks))
    for _ in range(6):
        w.poll()
    once = PortWatch(0, ports=iter([{"p1": 10, "p2": 20, "p3": 30}, {"p2": 20}]).__next__)
    once.poll()
    assert once.regenerated() == []  # the single look at the end saw nothing
    assert w.regenerated() == ["p1"]
    assert w.new_files() == 2
    quiet = PortWatch(0, ports=lambda: {"p1": 10})
    quiet.watch(0.05, every=0.01)
    assert quiet.regenerated() == [] and quiet.new_files() == 0


@pytest.mark.ros
@pytest.mark.slow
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
