"""Time as ROS nodes must take it: stamps in nanoseconds, a stamp from the future refused, a jump
back in time seen, and a second /clock on the domain reported."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.node import Node

from .diagnostics import ERROR, Diagnostics
from .interfaces import CLOCK
from .parameters import Param

# A stamp far ahead of the node clock (fusion, controller) is refused and blocks nothing; so is a
# stamp older than max_age against the node clock, or far behind the last one answered while the
# clock is not: one such message is refused, never a reason to reset. Time restarted (a new sim
# run, a looping bag) only when the node clock itself went back: then the node resets its state.
TIME_PARAMS = [
    Param(
        "future_tolerance",
        1.0,
        "refuse a stamp more than this ahead of the node clock [s]; 0: no check",
        lo=0.0,
        hi=1e6,
    ),
    Param("max_age", 0.5, "refuse a sample older than this against the node clock [s]; 0: no check", lo=0.0, hi=3600.0),
    Param(
        "jump_back",
        1.0,
        "a stamp this much older than the last one answered, with the node clock gone back as far, "
        "means time restarted (a new sim run, a looping bag): the node resets its state; without the "
        "clock it is a stale stamp, refused [s]",
        lo=1e-3,
        hi=1e9,
    ),
]


def stamp_check(node: Node, p, t_ns: int, last_ns: int | None) -> str:
    """'ok'; 'future' (more than future_tolerance ahead of the node clock; not checked before the
    clock runs); 'jump' (more than jump_back before last_ns, and the node clock too: time
    restarted); 'stale' (older than max_age against the clock, or more than jump_back before
    last_ns while the clock is not)."""
    now = node.get_clock().now().nanoseconds
    if p.future_tolerance > 0 and now > 0 and t_ns - now > p.future_tolerance * 1e9:
        return "future"
    if last_ns is not None and last_ns - t_ns > p.jump_back * 1e9:
        return "jump" if last_ns - now > p.jump_back * 1e9 else "stale"
    if p.max_age > 0 and now > 0 and now - t_ns > p.max_age * 1e9:
        return "stale"
    return "ok"


def watch_clock(node: Node, diag: Diagnostics, own: int = 0, period: float = 1.0, owned=()) -> None:
    """ERROR on /diagnostics (and the log) while /clock has more publishers than `own` + 1 expected
    (two sim graphs in one domain share /clock and corrupt each other's time), or while a topic the
    node owns (`owned`: it is the one publisher) has a second publisher (another graph, a stray
    `ros2 topic pub`)."""
    from rclpy.clock import Clock, ClockType

    def check() -> None:
        n = node.count_publishers(CLOCK.name)
        if n > max(1, own):
            text = f"{n} publishers of /clock: two graphs share one clock (run them on different ROS_DOMAIN_IDs)"
            diag.counters["clock_publishers"] = n
            diag.set(ERROR, text)
            node.get_logger().error(text, throttle_duration_sec=10.0)
        for topic in owned:
            n = node.count_publishers(topic)
            if n > 1:
                text = f"{n} publishers of {topic}, which this node owns: another graph on the domain?"
                diag.counters[f"publishers:{topic}"] = n
                diag.set(ERROR, text)
                node.get_logger().error(text, throttle_duration_sec=10.0)

    node.create_timer(period, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))
