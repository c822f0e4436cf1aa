"""The real-time path's opt-in scheduling (ll_common.node_main.apply_realtime: LL_RT_PRIORITY,
LL_CPUS, set by vehicle.launch.xml's rt_priority and cpus), each case in a child process so the
test process keeps its own scheduling."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ll_common.node_main import apply_realtime
from ll_common.run_config import RunConfigError

PROBE = (
    "import json, os, sys; from ll_common.node_main import apply_realtime; "
    "said = apply_realtime(json.loads(sys.argv[1])); "
    "print(json.dumps([said, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, "
    "sorted(os.sched_getaffinity(0))]))"
)


def probe(env: dict) -> tuple[str, int, int, list[int]]:
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(env)], capture_output=True, text=True, check=True)
    said, policy, prio, cpus = json.loads(out.stdout)
    return said, policy, prio, cpus


def test_off_by_default_and_with_zero():
    import os

    for env in ({}, {"LL_RT_PRIORITY": "0", "LL_CPUS": ""}):
        said, policy, _, cpus = probe(env)
        assert said == "" and policy == os.SCHED_OTHER and cpus == sorted(os.sched_getaffinity(0))


def test_fifo_and_pinning_are_applied_where_permitted():
    import os

    said, policy, prio, cpus = probe({"LL_RT_PRIORITY": "20", "LL_CPUS": "0"})
    assert cpus == [0] and "CPUs [0]" in said
    if "refused" in said:  # a machine without CAP_SYS_NICE: the default scheduling, said so
        assert policy == os.SCHED_OTHER
    else:
        assert (policy, prio) == (os.SCHED_FIFO, 20) and "SCHED_FIFO priority 20" in said


@pytest.mark.parametrize(
    "env, what",
    [
        ({"LL_RT_PRIORITY": "100"}, "1..99"),
        ({"LL_RT_PRIORITY": "high"}, "1..99"),
        ({"LL_RT_PRIORITY": "-3"}, "1..99"),
        ({"LL_CPUS": "one"}, "comma-separated"),
        ({"LL_CPUS": "4096"}, "LL_CPUS=4096"),
    ],
)
def test_invalid_settings_are_refused_before_anything_changes(env, what):
    with pytest.raises(RunConfigError, match=what):
        apply_realtime(env)
