"""Stopping as ROS users stop a launch: Ctrl-C sends SIGINT to every process of the group and
ros2 launch sends each node a second SIGINT a few milliseconds later; a supervisor sends SIGTERM.
Every node exits 0 without a traceback, and the recorder's bag is closed (summary and metadata)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
import yaml

from ll_experiment.graph_runner import executable, ros_env
from rosutil import new_domain_id

pytestmark = pytest.mark.ros

NODES = {
    "sim_node": ("ll_sim", []),
    "fusion_node": ("ll_fusion", []),
    "controller_node": ("ll_control", []),
    "recorder": ("ll_recording", ["-p", "output:={tmp}/bag"]),
    "module_driver": ("ll_sensors", ["-p", "port:={tmp}/no_such_port"]),
}
CASES = {
    "SIGINT twice, 5 ms apart": [signal.SIGINT, signal.SIGINT],
    "SIGINT once": [signal.SIGINT],
    "SIGTERM": [signal.SIGTERM],
}


def _wait_started(log, proc, timeout=20.0) -> None:
    """Up: the process runs and has spun for a moment (its first log line or 2 s, whichever first)."""
    end = time.monotonic() + timeout
    t0 = time.monotonic()
    while time.monotonic() < end and proc.poll() is None:
        if log.exists() and log.stat().st_size > 0 and time.monotonic() - t0 > 1.0 or time.monotonic() - t0 > 2.0:
            return
        time.sleep(0.05)


def _started_then_signalled(log, proc, signals, timeout=20.0, started=_wait_started) -> int:
    """Wait until the process is up (`started(log, proc)`: _wait_started unless given), send it the
    signals 5 ms apart and return its exit code; a process still alive after `timeout` is killed
    (never left behind)."""
    try:
        started(log, proc)
        assert proc.poll() is None, log.read_text()
        for i, sig in enumerate(signals):
            if i:
                time.sleep(0.005)
            os.kill(proc.pid, sig)
        return proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("node", NODES)
def test_node_exits_cleanly_on_signals(node, case, tmp_path):
    pkg, extra = NODES[node]
    log = tmp_path / "out.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen(
            [str(executable(pkg, node)), "--ros-args", *[a.format(tmp=tmp_path) for a in extra]],
            stdout=f,
            stderr=subprocess.STDOUT,
            env=ros_env(new_domain_id()),
        )
    rc = _started_then_signalled(log, proc, CASES[case])
    text = log.read_text()
    assert rc == 0, f"{node} exited {rc} on {case}:\n{text}"
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "context is invalid" not in text, text
    if node == "recorder":
        meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["storage_identifier"] == "mcap"
        from mcap.reader import make_reader

        with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as fh:
            assert make_reader(fh).get_summary() is not None  # closed: the summary section is written


def test_recorder_refuses_a_topic_type_it_cannot_record(tmp_path):
    r = subprocess.run(
        [
            str(executable("ll_recording", "recorder")),
            "--ros-args",
            "-p",
            f"output:={tmp_path}/bag",
            "-p",
            "topics:=['/x:no_such_msgs/msg/Thing']",
        ],
        capture_output=True,
        text=True,
        env=ros_env(new_domain_id()),
        timeout=60,
    )
    assert (
        r.returncode == 2 and "cannot record /x: type 'no_such_msgs/msg/Thing' is not installed" in r.stderr + r.stdout
    )
    assert "Traceback" not in r.stderr
    # The bag it had opened is closed, not left as a bare header: a refusal (or a Ctrl-C) after the
    # bag is made and before the node is up left a 56-byte file with no summary.
    from mcap.reader import make_reader

    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as fh:
        assert make_reader(fh).get_summary() is not None


CRASH_AFTER_SHUTDOWN = """
import sys
import rclpy
from rclpy.node import Node
from ll_common.node_main import main_for


class Racy(Node):
    def __init__(self):
        super().__init__("racy")

    def run(self, executor):
        rclpy.try_shutdown()  # Ctrl-C came: rclpy's handler shut the context down ...
        # ... and the executor's take_message, in flight, fails on the dead context (seen under Ctrl-C)
        raise RuntimeError("Unable to convert call argument '0' to Python object")


sys.exit(main_for("racy", Racy))
"""


def test_a_take_that_fails_during_shutdown_is_a_clean_exit_not_a_traceback():
    import sys as _sys

    from conftest import source_env

    r = subprocess.run(
        [_sys.executable, "-c", CRASH_AFTER_SHUTDOWN], env=source_env(), capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr


HALF_BUILT = """
import sys
from rclpy.executors import SingleThreadedExecutor
from ll_common.node_main import _quiet_rclpy_teardown

sys.unraisablehook = _quiet_rclpy_teardown
half_built = object.__new__(SingleThreadedExecutor)  # its __init__ never ran (a signal stopped it)
del half_built


class Other:
    def __del__(self):
        raise AttributeError("not rclpy's: printed")


other = Other()
del other
print("done", flush=True)
"""


def test_an_executor_whose_constructor_a_signal_stopped_is_collected_without_a_traceback():
    """CI: a SIGTERM while controller_node built its executor left one without _sigint_gc, whose
    __del__ printed a traceback at exit. rclpy's half-built objects are quiet; others still print."""
    from conftest import source_env

    r = subprocess.run([sys.executable, "-c", HALF_BUILT], env=source_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "done\n", r.stderr
    assert "_sigint_gc" not in r.stderr, r.stderr
    assert "not rclpy's: printed" in r.stderr, r.stderr


CHATTY = """
import signal
import sys
from rclpy.node import Node
from ll_common.node_main import main_for


class Chatty(Node):
    def __init__(self):
        super().__init__("chatty")
        self.n = 0
        self.create_timer(0.05, self.tick)

    def tick(self):
        self.n += 1
        if self.n == 1:
            handler = signal.getsignal(signal.SIGINT)
            print(f"SIGINT raises in the main thread: {callable(handler)} ({handler})", flush=True)
        self.get_logger().info(f"tick {self.n}")


sys.exit(main_for("chatty", Chatty))
"""


def _sigint_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("inherited", ["SIGINT default", "SIGINT ignored"])
def test_a_node_started_with_sigint_ignored_still_stops_on_ctrl_c_in_its_main_thread(inherited, tmp_path):
    """A process can start with SIGINT ignored (a background job of a shell; the full suite's
    nodes did). rclpy's handler then shut the context down and chained to SIG_IGN: no
    KeyboardInterrupt, the callbacks kept running on a context already shut down, and one that
    logged printed "Failed to publish log message to rosout: publisher's context is invalid"
    (the controller's first "no odom" warning did, in CI). Now the node's own handler (a
    KeyboardInterrupt in the main thread) is installed whatever it inherited, before rclpy's,
    which chains to it; the node logging when the signal comes exits 0 without either line."""
    script = tmp_path / "chatty.py"
    script.write_text(CHATTY)
    for i in range(3):
        log = tmp_path / f"chatty{i}.log"
        with open(log, "wb") as f:
            proc = subprocess.Popen(
                [sys.executable, str(script)],
                stdout=f,
                stderr=subprocess.STDOUT,
                env=ros_env(new_domain_id()),
                preexec_fn=_sigint_ignored if inherited == "SIGINT ignored" else None,
            )
        rc = _started_then_signalled(log, proc, [signal.SIGINT])
        text = log.read_text()
        assert "SIGINT raises in the main thread: True" in text, text[-2000:]
        assert rc == 0, text[-2000:]
        assert "context is invalid" not in text and "Traceback" not in text, text[-2000:]


BUSY_IN_A_CALLBACK = """
import sys
import time

from rclpy.node import Node

from ll_common.node_main import main_for


class Busy(Node):
    def __init__(self):
        super().__init__("busy_node")
        self.n = 0
        self.create_timer(0.05, self.tick)

    def tick(self):
        self.n += 1
        if self.n == 3:
            print("in a callback", flush=True)
        if self.n >= 3:
            time.sleep(0.5)  # the signals come here
            self.get_logger().info("callback done")


sys.exit(main_for("busy_node", Busy, []))
"""


def _in_a_callback(log, proc) -> None:
    """Up and 0.1 s into one of BUSY_IN_A_CALLBACK's 0.5-s callbacks."""
    end = time.monotonic() + 30.0
    while "in a callback" not in log.read_text() and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.01)
    assert "in a callback" in log.read_text(), log.read_text()
    time.sleep(0.1)


@pytest.mark.parametrize("executor", ["events", "single"])
@pytest.mark.parametrize("case", CASES)
def test_a_signal_during_a_callback_stops_the_node_without_a_fatal_log(executor, case, tmp_path):
    """A node stopped while its executor runs one of its callbacks (the controller's supervisor
    tick, live_view's scene): exit 0 and nothing logged as a failure. rclpy's EventsExecutor logs a
    KeyboardInterrupt raised in a callback as the callback's FATAL error (with its traceback) before
    it passes it on, so under it the interrupt waits for the callback to end, on a live context
    (node_main.EventsSpin); the single-threaded executor's interrupt ends the callback silently."""
    from conftest import source_env

    log = tmp_path / "out.log"
    env = {**ros_env(new_domain_id()), "LL_EXECUTOR": executor}
    env = source_env(**{k: v for k, v in env.items() if k != "PYTHONPATH"})
    with open(log, "wb") as f:
        proc = subprocess.Popen([sys.executable, "-c", BUSY_IN_A_CALLBACK], stdout=f, stderr=subprocess.STDOUT, env=env)
    rc = _started_then_signalled(log, proc, CASES[case], started=_in_a_callback)
    text = log.read_text()
    assert rc == 0, text
    for bad in ("FATAL", "Exception in", "Traceback", "KeyboardInterrupt", "context is invalid"):
        assert bad not in text, text


def test_the_recorders_wait_set_returns_the_subscriptions_with_a_message():
    """recorder._SubscriptionWaiter: of three subscriptions, the ones a message came for, each
    only until it is taken; none after a full timeout when nothing came (not before it); a new wait
    set when the number of subscriptions changes."""
    from rclpy.context import Context
    from rclpy.qos import QoSProfile
    from std_msgs.msg import String

    from ll_recording.nodes.recorder import _SubscriptionWaiter

    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    node = rclpy.create_node("waiter_test", context=ctx, start_parameter_services=False)
    try:
        qos = QoSProfile(depth=10)
        subs = [node.create_subscription(String, f"/waiter_{k}", lambda m: None, qos, raw=True) for k in range(3)]
        pubs = [node.create_publisher(String, f"/waiter_{k}", qos) for k in range(3)]
        end = time.monotonic() + 20.0
        while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < end:
            time.sleep(0.02)
        waiter = _SubscriptionWaiter(ctx)
        t0 = time.monotonic()
        assert waiter.wait(subs, 0.3) == []
        assert 0.29 <= time.monotonic() - t0 < 2.0
        first = waiter.wait_set
        pubs[0].publish(String(data="a")), pubs[2].publish(String(data="b"))
        end = time.monotonic() + 10.0
        ready = []
        while len(ready) < 2 and time.monotonic() < end:
            ready = waiter.wait(subs, 0.5)
        assert ready == [subs[0], subs[2]]
        assert waiter.wait_set is first  # the same number of subscriptions: the same wait set
        with subs[0].handle:
            assert subs[0].handle.take_message(subs[0].msg_type, True) is not None
        assert waiter.wait(subs, 0.5) == [subs[2]]  # taken: no longer ready; the other still is
        assert waiter.wait(subs[1:], 0.5) == [subs[2]] and waiter.wait_set is not first
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
