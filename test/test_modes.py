"""Modes the letter's run does not exercise: the vehicle's input_sync latest and wrench (through the node), and
the recorder's default of recording every topic it discovers (the by-hand commands of docs/graph.md)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ll_common.messages import odometry_msg, wrench_msg
from ll_common.time_checks import ns_stamp
from ll_experiment.graph_runner import Graph
from ll_recording.core.sequence import parse_counts as not_received
from rosutil import Listener, diagnostics_text, new_domain_id, recorder_statuses

pytestmark = pytest.mark.ros


def test_latest_sync_takes_the_newest_fresh_wrench_and_falls_back_when_it_is_stale(tmp_path, vehicle):
    """pd_ll with input_sync latest on wall time: each odom sample is answered at once with the
    newest wrench no older than wrench_timeout. A step of +5 N in the sway force steps the
    requested sway force by -5 N (tau = tau_FB - tau_ll, eq. 7); a wrench older than wrench_timeout
    is stale: the baseline law answers, says so, and the lateral-line law takes over again with the
    next fresh wrench."""
    d = new_domain_id()
    topics = {"/control/wrench": WrenchStamped, "/thrusters/command": JointState, "/diagnostics": DiagnosticArray}
    with Graph(d, tmp_path) as g, Listener(d, topics) as lis:
        g.start(
            "ll_control",
            "controller_node",
            {"controller": "pd_ll", "input_sync": "latest", "wrench_timeout": 0.1, "future_tolerance": 0.0},
        )
        odom = lis.publisher(Odometry, "/odom")
        wrench = lis.publisher(WrenchStamped, "/lateral_line/wrench")
        assert lis.wait_for_subscriber(odom, "controller_node") and lis.wait_for_subscriber(wrench, "controller_node")
        assert lis.wait_reading("/thrusters/command") and lis.wait_reading("/control/wrench")
        time.sleep(0.5)

        def step(fy: float | None, wrench_age: float = 0.0) -> None:
            now = lis.node.get_clock().now().nanoseconds
            if fy is not None:
                w = np.array([0.0, fy, 0.0, 0.0, 0.0, 0.0])
                wrench.publish(wrench_msg(ns_stamp(now - int(wrench_age * 1e9)), "base_link", w))
                time.sleep(0.005)
            odom.publish(odometry_msg(ns_stamp(now), "odom", "base_link", [0.0, 0.0, np.pi / 2], [0.0] * 3, -2.0))
            n = len(lis.got("/control/wrench"))
            assert lis.wait_until(lambda: len(lis.got("/control/wrench")) == n + 1, 10)

        for _ in range(5):
            step(0.0)
        y0 = lis.got("/control/wrench")[-1].wrench.force.y
        step(5.0)
        y1 = lis.got("/control/wrench")[-1].wrench.force.y
        assert y1 - y0 == pytest.approx(-5.0, abs=0.2)  # the newest wrench, subtracted
        step(5.0, wrench_age=0.3)  # older than wrench_timeout: stale, the baseline law answers
        assert lis.wait_until(
            lambda: any("lateral line stale" in m and "rise_baseline" in m for _, _, m in diagnostics_text(lis))
        )
        step(5.0)  # fresh again: back to pd_ll
        y3 = lis.got("/control/wrench")[-1].wrench.force.y
        assert y3 == pytest.approx(y1, abs=0.6)  # the reference moves on meanwhile (about 0.1 N per step)
        log = (g.log_dir / "controller_node.log").read_text()
        assert "lateral line fresh again" in log and "Traceback" not in log
        assert len(lis.got("/thrusters/command")) == len(lis.got("/control/wrench")) == 8


def test_wrench_sync_answers_each_wrench_at_once_with_its_stamp_and_the_newest_odom(tmp_path, vehicle):
    """pd_ll with input_sync wrench (vehicle.launch.xml): odom alone gives no command while the
    lateral line is fresh; each wrench is answered at once, the command stamped with the wrench's
    stamp, with the newest odom (a step of +5 N in the sway force steps the request by -5 N, eq. 7);
    with odom older than odom_max_age there is no command; with the lateral line stale, each odom
    sample is answered by the baseline law."""
    d = new_domain_id()
    topics = {"/control/wrench": WrenchStamped, "/thrusters/command": JointState, "/diagnostics": DiagnosticArray}
    params = {"controller": "pd_ll", "input_sync": "wrench", "wrench_timeout": 0.1, "odom_max_age": 0.5}
    with Graph(d, tmp_path) as g, Listener(d, topics) as lis:
        g.start("ll_control", "controller_node", {**params, "future_tolerance": 0.0})
        odom = lis.publisher(Odometry, "/odom")
        wrench = lis.publisher(WrenchStamped, "/lateral_line/wrench")
        assert lis.wait_for_subscriber(odom, "controller_node") and lis.wait_for_subscriber(wrench, "controller_node")
        assert lis.wait_reading("/thrusters/command") and lis.wait_reading("/control/wrench")
        time.sleep(0.5)
        now = lambda: lis.node.get_clock().now().nanoseconds

        def send_odom() -> None:
            odom.publish(odometry_msg(ns_stamp(now()), "odom", "base_link", [0.0, 0.0, np.pi / 2], [0.0] * 3, -2.0))
            time.sleep(0.02)

        def send_wrench(fy: float) -> tuple[int, WrenchStamped | None]:
            n, t = len(lis.got("/control/wrench")), now()
            wrench.publish(wrench_msg(ns_stamp(t), "base_link", np.array([0.0, fy, 0.0, 0.0, 0.0, 0.0])))
            answered = lis.wait_until(lambda: len(lis.got("/control/wrench")) == n + 1, 2)
            return t, lis.got("/control/wrench")[-1] if answered else None

        wrench.publish(wrench_msg(ns_stamp(now()), "base_link", np.zeros(6)))  # the lateral line is fresh
        time.sleep(0.02)
        n0 = len(lis.got("/control/wrench"))
        send_odom()
        time.sleep(0.3)
        assert len(lis.got("/control/wrench")) == n0  # odom alone: the next wrench answers it
        t0, a = send_wrench(0.0)
        assert a is not None and (a.header.stamp.sec * 10**9 + a.header.stamp.nanosec) == t0
        cmd = lis.got("/thrusters/command")[-1]
        assert (cmd.header.stamp.sec * 10**9 + cmd.header.stamp.nanosec) == t0
        send_odom()
        _, b = send_wrench(5.0)
        assert b is not None and b.wrench.force.y - a.wrench.force.y == pytest.approx(-5.0, abs=0.2)
        time.sleep(0.6)  # the last odom is now older than odom_max_age
        assert send_wrench(5.0)[1] is None  # no pose young enough: no command
        time.sleep(0.15)  # no wrench for longer than wrench_timeout: the lateral line is stale
        n = len(lis.got("/control/wrench"))
        send_odom()
        assert lis.wait_until(lambda: len(lis.got("/control/wrench")) == n + 1, 5)  # odom alone, the baseline law
        assert lis.wait_until(
            lambda: any("lateral line stale" in m and "rise_baseline" in m for _, _, m in diagnostics_text(lis))
        )
        log = (g.log_dir / "controller_node.log").read_text()
        assert "Traceback" not in log


def test_recorder_without_topics_records_every_topic_it_discovers(tmp_path):
    """The default (topics ['']): every topic that appears is recorded, from its first message sent
    after the recorder subscribed, message by message, with its type; /rosout is excluded."""
    from ll_recording.bag import iter_raw

    d = new_domain_id()
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        g.start("ll_recording", "recorder", {"output": str(tmp_path / "bag"), "discovery_period": 0.1})
        a = lis.publisher(String, "/notes")
        b = lis.publisher(WrenchStamped, "/some/wrench")
        assert lis.wait_for_subscriber(a) and lis.wait_for_subscriber(b)
        assert lis.wait_for_recorder("/notes") and lis.wait_for_recorder("/some/wrench")
        time.sleep(0.3)
        for k in range(20):
            a.publish(String(data=f"note {k}"))
            b.publish(wrench_msg(ns_stamp(k * 1_000_000), "base_link", np.full(6, float(k))))
        time.sleep(1.0)
        assert g.stop("recorder") == 0
    got = {}
    for topic, ty, _t, _data in iter_raw(tmp_path / "bag"):
        got.setdefault(topic, [ty, 0])[1] += 1
    assert got["/notes"] == ["std_msgs/msg/String", 20]
    assert got["/some/wrench"] == ["geometry_msgs/msg/WrenchStamped", 20]
    assert "/rosout" not in got


def _ticks(bag) -> list[int]:
    """The index k carried in each recorded /ticks Header (stamp k ns), in the bag's order."""
    from ll_recording.bag import iter_raw, leading_stamp_ns

    return [leading_stamp_ns(data) for topic, _ty, _t, data in iter_raw(bag) if topic == "/ticks"]


RECORD_TICKS = ["/ticks:std_msgs/msg/Header", "/diagnostics:diagnostic_msgs/msg/DiagnosticArray"]


def test_recorder_says_how_many_messages_a_writer_sent_before_it_matched(tmp_path):
    """A writer publishes ticks 1..40 into a graph without a recorder (a volatile writer keeps
    nothing for a reader that comes later), then a recorder starts and ticks 41..80 follow: the bag
    holds 41..80, and the recorder says, in its log, on /diagnostics and in the bag, that 40
    messages of /ticks were published and not received."""
    from std_msgs.msg import Header

    d = new_domain_id()
    bag = tmp_path / "bag"
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        pub = lis.publisher(Header, "/ticks")
        for k in range(1, 41):
            pub.publish(Header(stamp=ns_stamp(k)))
        g.start("ll_recording", "recorder", {"output": str(bag), "topics": RECORD_TICKS})
        assert lis.wait_for_subscriber(pub) and lis.wait_for_recorder("/ticks")
        time.sleep(0.5)
        for k in range(41, 81):
            pub.publish(Header(stamp=ns_stamp(k)))
            time.sleep(0.002)
        assert lis.wait_until(lambda: any("not received: /ticks 40" in m for _, _, m in diagnostics_text(lis)), 10)
        time.sleep(0.5)
        assert g.stop("recorder") == 0
        log = (g.log_dir / "recorder.log").read_text()
    assert _ticks(bag) == list(range(41, 81))
    assert "/ticks: 40 message(s) published before the first one received from a new writer" in log
    assert not_received(log) == {"/ticks": 40}
    assert any(m.endswith("not received: /ticks 40") for m in recorder_statuses(bag)), recorder_statuses(bag)


def _stopped_during_burst(g, pub, ticks, stall: float) -> tuple[list[str], float]:
    """SIGSTOP the recorder, publish the ticks at once, SIGCONT it when `stall` s have passed (or
    when the burst is done, if later), and watch the domain's shared-memory ports from the SIGCONT
    for 1.5 s (past the next health checks; `PortWatch`: a port mid-regeneration is no file).
    Returns the regenerated ports (none where Fast DDS's shared memory is not in use) and how long
    the recorder was stopped."""
    import os
    import signal as sg

    from std_msgs.msg import Header

    from ll_devtools.faults import PortWatch

    ports = PortWatch(g.domain_id)
    pid = g.procs["recorder"].pid
    t0 = time.monotonic()
    os.killpg(pid, sg.SIGSTOP)
    try:
        for k in ticks:
            pub.publish(Header(stamp=ns_stamp(k)))
        time.sleep(max(0.0, stall - (time.monotonic() - t0)))
    finally:
        os.killpg(pid, sg.SIGCONT)
        stopped = time.monotonic() - t0
    ports.watch(1.5)
    return ports.regenerated(), stopped


SHALLOW_STALL = 0.15  # s: the shallow reader's stop (below)


def test_recorder_with_a_shallow_history_says_what_it_dropped_while_stopped(tmp_path):
    """depth 1 (a KEEP_LAST(1) reader, not the default): SIGSTOP the recorder for SHALLOW_STALL
    (0.15 s), publish 300 ticks meanwhile, SIGCONT it, publish 20 more. The reader drops its own
    backlog on waking; every tick the bag lacks is counted as not received, exactly, and the ticks
    it holds are in order. The stall stays short of Fast DDS's shared-memory health check: 0.5 s on top of
    the burst crossed it once in a loaded CI run (the port was regenerated and nothing after the
    stall arrived), and 0.3 s in 1 of 8 runs here; the port is checked to be the one the recorder
    opened, so a crossing says so."""

    from std_msgs.msg import Header

    d = new_domain_id()
    bag = tmp_path / "bag"
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        pub = lis.publisher(Header, "/ticks")
        g.start("ll_recording", "recorder", {"output": str(bag), "topics": RECORD_TICKS, "depth": 1})
        assert lis.wait_for_subscriber(pub) and lis.wait_for_recorder("/ticks")
        time.sleep(0.5)
        changed, stall = _stopped_during_burst(g, pub, range(1, 301), SHALLOW_STALL)
        for k in range(301, 321):
            pub.publish(Header(stamp=ns_stamp(k)))
            time.sleep(0.002)
        time.sleep(1.0)
        assert g.stop("recorder") == 0
        log = (g.log_dir / "recorder.log").read_text()
    assert changed == [], f"{changed}: regenerated while the recorder was stopped ({stall:.2f} s)"
    got = _ticks(bag)
    assert got == sorted(got) and got[-1] == 320
    missing = 320 - len(got)
    assert missing > 0  # the shallow reader did drop (else the test shows nothing)
    assert not_received(log)["/ticks"] == missing
    assert any(f"/ticks {missing}" in m for m in recorder_statuses(bag)), recorder_statuses(bag)


STALL = (
    0.3  # s: a frozen waiting listener is found at the earliest after 2/3 s (the 1 s health check less its 1/3 s wait)
)


def test_a_recorder_stopped_while_it_waits_keeps_every_message_and_its_port(tmp_path):
    """The recorder SIGSTOPped for 0.3 s while it waits on its port, 1000 ticks published at once
    meanwhile (more than its shared-memory port holds: the rest is repaired by reliable DDS from the
    writer's KEEP_ALL history): every tick is in the bag, in order, none counted as not received,
    and the recorder's port is the one it opened. A stall longer than Fast DDS's 1 s health check
    regenerates the port (this test with 3 s: it fails here), after which a writer process can go
    on writing into a port nobody reads: docs/faults.md, the limitation and its row."""

    from rclpy.duration import Duration
    from std_msgs.msg import Header

    d = new_domain_id()
    bag = tmp_path / "bag"
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        pub = lis.publisher(Header, "/ticks")
        g.start("ll_recording", "recorder", {"output": str(bag), "topics": RECORD_TICKS})
        assert lis.wait_for_subscriber(pub) and lis.wait_for_recorder("/ticks")
        for k in range(1, 101):
            pub.publish(Header(stamp=ns_stamp(k)))
            time.sleep(0.002)
        assert pub.wait_for_all_acked(Duration(seconds=10.0))
        time.sleep(0.5)  # the recorder idle, its transport thread waiting on the port
        changed, stall = _stopped_during_burst(g, pub, range(101, 1101), STALL)
        for k in range(1101, 1121):
            pub.publish(Header(stamp=ns_stamp(k)))
            time.sleep(0.002)
        assert pub.wait_for_all_acked(Duration(seconds=20.0))
        time.sleep(0.5)
        assert g.stop("recorder") == 0
        log = (g.log_dir / "recorder.log").read_text()
    assert _ticks(bag) == list(range(1, 1121))
    assert not_received(log) == {}
    assert changed == [], f"{changed}: regenerated while the recorder was stopped ({stall:.2f} s)"


def _status_stamps(arrays, node: str) -> list[int]:
    """The header stamps (ns) of the DiagnosticArrays that carry a status of `node`."""
    return [
        a.header.stamp.sec * 1_000_000_000 + a.header.stamp.nanosec
        for a in arrays
        if any(s.name == node for s in a.status)
    ]


def test_a_nodes_statuses_from_before_the_recorder_started_are_in_the_bag(tmp_path):
    """The fusion node runs for a while before a recorder starts (a node up before the recording,
    a recorder restarted, or a recorder's reader that matches a node late): every status the node
    published meanwhile is in the bag, from its writer's history (our /diagnostics writers are
    transient-local, KEEP_LAST 100), for a recorder of every topic it discovers and for one given
    /diagnostics by type, and neither counts a message as not received."""
    from rosbags.highlevel import AnyReader

    d = new_domain_id()
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        g.start("ll_fusion", "fusion_node")
        assert lis.wait_until(lambda: len(_status_stamps(lis.got("/diagnostics"), "fusion_node")) >= 3, 30)
        before = _status_stamps(lis.got("/diagnostics"), "fusion_node")
        g.start("ll_recording", "recorder", {"output": str(tmp_path / "all"), "discovery_period": 0.1})
        g.start(
            "ll_recording",
            "recorder",
            {"output": str(tmp_path / "typed"), "topics": ["/diagnostics:diagnostic_msgs/msg/DiagnosticArray"]},
            name="recorder_typed",
            extra=["-r", "__node:=recorder_typed"],
        )
        for rec in ("recorder", "recorder_typed"):
            assert lis.wait_matched_by(rec, "/diagnostics", 3), rec  # the fusion's writer and the two recorders'
        time.sleep(1.5)
        logs = {}
        for rec in ("recorder", "recorder_typed"):
            assert g.stop(rec) == 0
            logs[rec] = (g.log_dir / f"{rec}.log").read_text()
    for rec, bag in (("recorder", tmp_path / "all"), ("recorder_typed", tmp_path / "typed")):
        with AnyReader([bag]) as r:
            conns = [c for c in r.connections if c.topic == "/diagnostics"]
            arrays = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
        recorded = _status_stamps(arrays, "fusion_node")
        assert set(before) <= set(recorded), (rec, before, recorded)
        assert not_received(logs[rec]) == {}, logs[rec]


def test_a_writer_the_recorders_reader_cannot_match_is_said_not_silent(tmp_path):
    """A recorder of /diagnostics asks for transient-local (our writers offer it); a driver's
    volatile /diagnostics writer that appears later is never matched by DDS, so nothing it sends
    reaches the bag: the recorder says so, in its log and on /diagnostics (incompatible_writers)."""
    from ll_common.qos import DIAG_QOS

    d = new_domain_id()
    with Graph(d, tmp_path / "logs") as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        g.start("ll_recording", "recorder", {"output": str(tmp_path / "bag"), "topics": RECORD_TICKS})
        assert lis.wait_matched_by("recorder", "/diagnostics", 1)
        lis.node.create_publisher(DiagnosticArray, "/diagnostics", DIAG_QOS)  # volatile: a vendor's driver
        from rosutil import counter_of

        assert lis.wait_until(lambda: counter_of(lis, "recorder", "incompatible_writers:/diagnostics") == "1", 20)
        assert g.stop("recorder") == 0
        log = (g.log_dir / "recorder.log").read_text()
    assert "/diagnostics: 1 writer(s) offer a QoS this recorder's reader does not accept (policy DURABILITY" in log, log
