"""What the thin rclpy nodes of every package share: declared and validated parameters, time
conversions, QoS, /diagnostics and the main() wrapper (clean exit on Ctrl-C and on bad parameters).
Not a core: this module imports rclpy."""

from __future__ import annotations

import math
import signal
import sys
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Callable, Sequence

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from ll_description.core.frames import body_rates, rpy_to_quaternion

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)

# Data topics and /clock: reliable and KEEP_ALL, on writers and readers, so that nothing recorded is
# ever overwritten. A KEEP_LAST(depth) writer drops the oldest sample for a reader that has fallen
# `depth` behind, and a KEEP_LAST reader drops its own backlog when it wakes up: a recorder stopped
# for 5 s lost a quarter of its samples that way (measured; KEEP_ALL on both ends lost none). The
# history grows while a reader stalls (about 1 kB a sample) and shrinks as it catches up. A
# KEEP_LAST reader of ours (any tool) stays compatible: history is not a requested/offered policy.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Our writers also offer liveliness (AUTOMATIC, lease LIVELINESS_LEASE): a process that dies
# without saying goodbye (SIGKILL) is seen as not alive within the lease, long before its endpoints
# leave the discovery graph. Readers keep DATA_QOS (no liveliness requested), so writers that offer
# none (other tools) still match them.
LIVELINESS_LEASE = 1.0  # s
PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE),
)
CLOCK_QOS = PUB_QOS

# The liveliness probe (sim_node's wait_for): best effort and one deep, so it matches any writer and holds
# nothing; it requests the lease our writers offer, so writers that offer none are not matched
# (and are counted as discovered, as before).
PROBE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE),
)
DIAG_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class ParameterError(ValueError):
    """A parameter value the node refuses; the message names the parameter."""


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    description: str
    lo: float | None = None  # inclusive bounds for numbers (each element of an array)
    hi: float | None = None
    choices: Sequence[str] | None = None
    length: int | None = None  # exact length of an array
    read_only: bool = True

    def constraint(self) -> str:
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        if self.lo is not None or self.hi is not None:
            parts.append(
                f"range [{self.lo if self.lo is not None else '-inf'}, {self.hi if self.hi is not None else 'inf'}]"
            )
        if self.length is not None:
            parts.append(f"{self.length} values")
        return "; ".join(parts)

    def check(self, value: Any) -> None:
        where = f"parameter '{self.name}'"
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f"{where}: '{value}' is not one of {', '.join(self.choices)}")
        values = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else [value]
        if self.length is not None and len(values) != self.length:
            raise ParameterError(f"{where}: expected {self.length} values, got {len(values)}")
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise ParameterError(f"{where}: {v} is not finite")
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if self.lo is not None and v < self.lo:
                    raise ParameterError(f"{where}: {v} is below {self.lo}")
                if self.hi is not None and v > self.hi:
                    raise ParameterError(f"{where}: {v} is above {self.hi}")


def declare(node: Node, specs: Sequence[Param]) -> SimpleNamespace:
    """Declare every parameter with its description (and range, for `ros2 param describe`), read
    the values (launch/params-file overrides included) and validate them."""
    out = {}
    for p in specs:
        c = p.constraint()
        d = ParameterDescriptor(
            description=p.description + (f" ({c})" if c else ""), read_only=p.read_only, additional_constraints=c
        )
        if isinstance(p.default, float) and (p.lo is not None or p.hi is not None):
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(p.lo if p.lo is not None else -1e308),
                    to_value=float(p.hi if p.hi is not None else 1e308),
                    step=0.0,
                )
            ]
        elif isinstance(p.default, int) and not isinstance(p.default, bool) and (p.lo is not None or p.hi is not None):
            d.integer_range = [
                IntegerRange(
                    from_value=int(p.lo if p.lo is not None else -(2**62)),
                    to_value=int(p.hi if p.hi is not None else 2**62),
                    step=1,
                )
            ]
        try:
            value = node.declare_parameter(p.name, p.default, d).value
        except Exception as exc:  # rclpy raises several exception types for a bad override
            raise ParameterError(f"parameter '{p.name}': {exc}") from None
        if hasattr(value, "tolist"):
            value = value.tolist()
        p.check(value)
        out[p.name] = value
    # A misspelt name (-p K_S:=30.0, a params-file key) would otherwise be ignored and the node
    # would run on its default: refuse it, naming it and the nearest declared names.
    known = {p.name for p in specs} | RCLPY_PARAMETERS
    unknown = sorted(
        k for k in getattr(node, "_parameter_overrides", {}) if k not in known and not k.startswith("qos_overrides.")
    )
    if unknown:
        import difflib

        hints = {k: difflib.get_close_matches(k, sorted(known), n=1, cutoff=0.5) for k in unknown}
        text = ", ".join(f"'{k}'" + (f" (did you mean '{h[0]}'?)" if h else "") for k, h in hints.items())
        raise ParameterError(f"unknown parameter(s) {text}: not declared by {node.get_name()}")
    return SimpleNamespace(**out)


RCLPY_PARAMETERS = {"use_sim_time", "start_type_description_service"}  # declared by rclpy for every node


VEHICLE_CONFIG = Param(
    "vehicle_config", "", "vehicle YAML; empty: the installed share/ll_description/config/cephalobot.yaml"
)


# Time as ROS nodes must take it (fusion, controller): a stamp far ahead of the node clock is
# refused and blocks nothing; a stamp far behind the last one answered means time restarted.
TIME_PARAMS = [
    Param(
        "future_tolerance",
        1.0,
        "refuse a stamp more than this ahead of the node clock [s]; 0: no check",
        lo=0.0,
        hi=1e6,
    ),
    Param(
        "jump_back",
        1.0,
        "a stamp this much older than the last one answered means time restarted (a new sim "
        "run, a looping bag): the node resets its state [s]",
        lo=1e-3,
        hi=1e9,
    ),
]


def stamp_check(node: Node, p, t_ns: int, last_ns: int | None) -> str:
    """'ok', 'future' (more than future_tolerance ahead of the node clock; not checked before the
    clock runs) or 'jump' (more than jump_back before last_ns)."""
    now = node.get_clock().now().nanoseconds
    if p.future_tolerance > 0 and now > 0 and t_ns - now > p.future_tolerance * 1e9:
        return "future"
    if last_ns is not None and last_ns - t_ns > p.jump_back * 1e9:
        return "jump"
    return "ok"


def watch_clock(node: Node, diag: Diagnostics, own: int = 0, period: float = 1.0) -> None:
    """ERROR on /diagnostics (and the log) while /clock has more publishers than `own` + 1 expected:
    two sim graphs in one domain share /clock and corrupt each other's time."""
    from rclpy.clock import Clock, ClockType

    def check() -> None:
        n = node.count_publishers("/clock")
        if n > max(1, own):
            text = f"{n} publishers of /clock: two graphs share one clock (run them on different ROS_DOMAIN_IDs)"
            diag.counters["clock_publishers"] = n
            diag.set(ERROR, text)
            node.get_logger().error(text, throttle_duration_sec=10.0)

    node.create_timer(period, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


def vehicle_from_param(path: str):
    """The vehicle of the `vehicle_config` parameter, or a ParameterError naming the problem."""
    from ll_description.core.vehicle import VehicleConfigError, load_vehicle

    try:
        return load_vehicle(path or None)
    except VehicleConfigError as exc:
        raise ParameterError(f"parameter 'vehicle_config': {exc}") from None


def wait_matched(node: Node, publishers, timeout: float = 2.0) -> bool:
    """Before a node's first publication: wait (wall, up to `timeout`) until each publisher has
    matched every subscriber the graph lists for its topic. A volatile reader gets nothing sent
    before it matched, so a node started into a running graph (a restarted fusion) would lose its
    first outputs to a recorder that is slower to match than the others (seen: 770 samples)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(p.get_subscription_count() >= node.count_subscribers(p.topic_name) for p in publishers):
            return True
        time.sleep(0.005)
    return False


def drain(publishers, timeout: float) -> list[str]:
    """Wait (wall, at most `timeout` s in all) until every reliable reader has acknowledged every
    sample of these publishers; the topics still not acknowledged. A node that exits on its own
    (the sim at the end of its run, the replay) calls it first: a writer's history, which holds the
    samples a stalled reader (a stopped recorder) has not taken yet, dies with its process."""
    end = time.monotonic() + timeout
    left = []
    for pub in publishers:
        remaining = max(0.0, end - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            left.append(pub.topic_name)
    return left


def wrench_msg(stamp: Time, frame_id: str, w6):
    """geometry_msgs/WrenchStamped from [Fx, Fy, Fz, Mx, My, Mz]."""
    w = WrenchStamped()
    w.header.stamp, w.header.frame_id = stamp, frame_id
    w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = float(w6[0]), float(w6[1]), float(w6[2])
    w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = float(w6[3]), float(w6[4]), float(w6[5])
    return w


def odometry_msg(stamp: Time, odom_frame: str, base_frame: str, eta, nu, z: float, attitude=(0.0, 0.0)):
    """nav_msgs/Odometry of a planar state: pose [x, y, psi] in odom (at height z, with roll and pitch
    `attitude`), twist [u, v, r] in base_link (the planar model's)."""
    od = Odometry()
    od.header.stamp, od.header.frame_id, od.child_frame_id = stamp, odom_frame, base_frame
    pos, o = od.pose.pose.position, od.pose.pose.orientation
    pos.x, pos.y, pos.z = float(eta[0]), float(eta[1]), float(z)
    o.x, o.y, o.z, o.w = rpy_to_quaternion(float(attitude[0]), float(attitude[1]), float(eta[2]))
    tw = od.twist.twist
    tw.linear.x, tw.linear.y, tw.angular.z = float(nu[0]), float(nu[1]), float(nu[2])
    return od


def imu_msg(stamp: Time, frame: str, attitude, attitude_rate, yaw: float, yaw_rate: float, variance: float):
    """sensor_msgs/Imu as REP-145 describes it: orientation of `frame` relative to a z-up world frame
    (here odom), angular velocity in `frame`; no linear acceleration (covariance[0] = -1)."""
    m = Imu()
    m.header.stamp, m.header.frame_id = stamp, frame
    o = m.orientation
    o.x, o.y, o.z, o.w = rpy_to_quaternion(float(attitude[0]), float(attitude[1]), float(yaw))
    w = body_rates(float(attitude[0]), float(attitude[1]), float(attitude_rate[0]), float(attitude_rate[1]), yaw_rate)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(x) for x in w)
    diag = [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance]
    m.orientation_covariance = diag
    m.angular_velocity_covariance = diag
    m.linear_acceleration_covariance = [-1.0] + [0.0] * 8
    return m


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Type'."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


class Diagnostics:
    """One DiagnosticStatus per node on /diagnostics: level, message and counters, published on
    every change of level or message and otherwise at most once per `period` of wall time."""

    def __init__(self, node: Node, hardware_id: str = "cephalobot", period: float = 1.0) -> None:
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", DIAG_QOS)
        self.name = f"{node.get_name()}"
        self.hardware_id = hardware_id
        self.period = period
        self.counters: dict[str, Any] = {}
        self.level, self.message = OK, "starting"
        self._last_pub = 0.0
        # The stamp of a status without one of its own: the node's clock. A node that is the clock
        # (the sim, the replay) passes its own time here, so that a sim-time recording holds no
        # wall-clock stamp (a bag would otherwise span decades).
        self.now = lambda: node.get_clock().now().to_msg()

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def set(self, level: int, message: str, stamp: Time | None = None, force: bool = False) -> None:
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed or force or time.monotonic() - self._last_pub >= self.period:
            self.publish(stamp)

    def publish(self, stamp: Time | None = None) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = stamp if stamp is not None else self.now()
        st = DiagnosticStatus(level=self.level, name=self.name, message=self.message, hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        msg.status = [st]
        self.pub.publish(msg)
        self._last_pub = time.monotonic()


def make_executor():
    """The single-threaded executor. LL_EXECUTOR=events tries rclpy's experimental EventsExecutor,
    which is faster per hop but here spun without delivering callbacks (README, "Known issues")."""
    import os

    if os.environ.get("LL_EXECUTOR", "single") == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except Exception:  # pragma: no cover - older rclpy
            pass
    return SingleThreadedExecutor()


def report_parameter_error(node: Node | None, name: str, exc: ParameterError) -> None:
    """A clear log line, and an ERROR on /diagnostics for whoever watches it, before exiting."""
    text = f"{name}: invalid parameters: {exc}"
    if node is None:
        print(f"[ERROR] {text}", file=sys.stderr, flush=True)
        return
    node.get_logger().error(text)
    try:
        diag = Diagnostics(node)
        deadline = time.monotonic() + 1.0
        while diag.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        diag.set(ERROR, text, force=True)
        time.sleep(0.2)
    except Exception:  # pragma: no cover - diagnostics are best effort here
        pass


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _ignore_further_signals() -> None:
    """During shutdown: a second Ctrl-C (ros2 launch sends SIGINT again a few ms after the
    terminal's) or a SIGTERM must not interrupt the clean-up."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def _shutdown(node: Node | None) -> None:
    """Close the node's resources (a recorder's bag), destroy it and shut rclpy down, once,
    whatever signal or error comes in between; never a traceback."""
    steps = []
    if node is not None:
        close = getattr(node, "close", None)
        if close is not None:
            steps.append(close)
        steps.append(node.destroy_node)
    steps.append(rclpy.try_shutdown)
    for step in steps:
        while True:
            try:
                _ignore_further_signals()
                step()
                break
            except KeyboardInterrupt:
                continue  # a signal before the ignore took hold: do the step again
            except Exception as exc:  # e.g. a context already invalid: nothing left to release
                print(f"[WARN] shutdown: {getattr(step, '__name__', step)}: {exc}", file=sys.stderr, flush=True)
                break
    _ignore_further_signals()  # rclpy's shutdown restores the previous handlers


def main_for(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run a node: build it (parameters validated), spin it (or its own run loop) until Ctrl-C,
    SIGTERM or the end of its job, and shut down cleanly: exit 0 on one or two SIGINTs or a SIGTERM,
    without a traceback. Exit code 2 for invalid parameters."""
    signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM unwinds like Ctrl-C (rclpy chains to it)
    node = None
    rc = 0
    try:
        try:
            rclpy.init(args=args)
        except Exception as exc:  # e.g. an unreadable --params-file: rcl refuses to start
            print(f"[ERROR] {name}: cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        try:
            node = factory()
        except ParameterError as exc:
            probe = rclpy.create_node(name + "_parameter_error")
            report_parameter_error(probe, name, exc)
            probe.destroy_node()
            return 2
        executor = make_executor()
        executor.add_node(node)
        run = getattr(node, "run", None)
        if run is not None:
            rc = int(run(executor) or 0)
        else:
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _shutdown(node)
    return rc
