"""The real-time path's opt-in scheduling (ll_common.node_main.apply_realtime: LL_RT_PRIORITY,
LL_CPUS, LL_CPU_LATENCY_US, set by vehicle.launch.xml's rt_priority, cpus and cpu_latency), each
case in a child process so the test process keeps its own scheduling."""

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
        ({"LL_CPU_LATENCY_US": "-1"}, "0..2000000000"),
        ({"LL_CPU_LATENCY_US": "fast"}, "0..2000000000"),
        ({"LL_CPU_LATENCY_US": "2000000001"}, "0..2000000000"),
    ],
)
def test_invalid_settings_are_refused_before_anything_changes(env, what):
    with pytest.raises(RunConfigError, match=what):
        apply_realtime(env)


LATENCY_PROBE = (
    "import json, os, struct, sys; from ll_common.node_main import apply_realtime, CPU_LATENCY_DEVICE; "
    "said = apply_realtime(json.loads(sys.argv[1])); "
    "held = None if 'refused' in said else struct.unpack('=i', open(CPU_LATENCY_DEVICE, 'rb').read(4))[0]; "
    "print(json.dumps([said, held]))"
)


def _latency_now() -> int | None:
    """The machine's CPU latency target now [us] (the kernel's aggregate of every request); None
    where the device cannot be read."""
    import struct

    from ll_common.node_main import CPU_LATENCY_DEVICE

    try:
        with open(CPU_LATENCY_DEVICE, "rb") as f:  # an open adds a request of "no constraint"
            return struct.unpack("=i", f.read(4))[0]
    except OSError:
        return None


def test_the_cpu_latency_request_is_held_while_the_process_lives_and_dropped_at_its_end():
    """LL_CPU_LATENCY_US=7: while the process lives the machine's target is 7 us (the request is
    written and its descriptor kept open); after it exits the target is what it was before."""
    before = _latency_now()
    out = subprocess.run(
        [sys.executable, "-c", LATENCY_PROBE, json.dumps({"LL_CPU_LATENCY_US": "7"})],
        capture_output=True,
        text=True,
        check=True,
    )
    said, held = json.loads(out.stdout)
    if before is None:  # no device, or not permitted: the default idle states, said so
        assert said.startswith("CPU latency 7 us refused") and held is None
        return
    assert said == "CPU latency at most 7 us (/dev/cpu_dma_latency)"
    assert held == min(7, before)
    assert _latency_now() == before


def test_a_cpu_latency_the_machine_refuses_is_said_and_the_process_runs_on():
    from ll_common.node_main import _hold_cpu_latency

    said = _hold_cpu_latency("0", device="/nonexistent/cpu_dma_latency")
    assert said.startswith("CPU latency 0 us refused (") and said.endswith("): default idle states")
