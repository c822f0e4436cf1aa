"""Bad input to running nodes: a clear log line and a diagnostic, never a crash, never NaN out."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState, PointCloud2

from ll_common.time_checks import ns_stamp
from ll_experiment.graph_runner import Graph
from ll_sensors.cloud_msg import pressure_cloud_msg
from ll_sensors.core import cloud
from rosutil import Listener, counter_of, diagnostics_text, new_domain_id

pytestmark = pytest.mark.ros


def make_cloud(vehicle, t_ns, readings, n=None):
    n = vehicle.n_modules if n is None else n
    return pressure_cloud_msg(
        ns_stamp(t_ns),
        "base_link",
        vehicle.port_positions()[:n],
        readings[:n],
        np.ones(n),
        vehicle.module_ids[:n],
        None,
    )


@pytest.fixture
def fusion(tmp_path, vehicle):
    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/lateral_line/wrench": WrenchStamped, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_fusion", "fusion_node", {"max_age": 0.5})  # wall clock: no use_sim_time
        pub = lis.publisher(PointCloud2, "/lateral_line/pressure")
        assert lis.wait_for_subscriber(pub, "fusion_node") and lis.wait_reading("/lateral_line/wrench")
        yield g, lis, pub


def now_ns(lis):
    return lis.node.get_clock().now().nanoseconds


def test_fusion_drops_bad_clouds_and_fits_around_nan(fusion, vehicle):
    g, lis, pub = fusion
    from ll_fusion.core.fusion import LateralLineFusion

    head = LateralLineFusion(vehicle).hydrostatic
    good = head + 20.0 * np.cos(vehicle.module_azimuth)
    pub.publish(make_cloud(vehicle, now_ns(lis), good))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 1)
    # a NaN module: fitted without it, says so, publishes a finite wrench
    bad = good.copy()
    bad[4] = np.nan
    pub.publish(make_cloud(vehicle, now_ns(lis), bad))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 2)
    assert lis.wait_until(lambda: any("without module(s) 4 (non_finite)" in m for _, _, m in diagnostics_text(lis)))
    # wrong number of points, stale stamp, all NaN: dropped, each with its reason
    pub.publish(make_cloud(vehicle, now_ns(lis), good, n=12))
    assert lis.wait_until(
        lambda: any("expected 18 points (one per module), got 12" in m for _, _, m in diagnostics_text(lis))
    )
    pub.publish(make_cloud(vehicle, now_ns(lis) - 5_000_000_000, good))
    assert lis.wait_until(lambda: any("stale" in m for _, _, m in diagnostics_text(lis)))
    pub.publish(make_cloud(vehicle, now_ns(lis), np.full(18, np.nan)))
    assert lis.wait_until(lambda: any("at least 2" in m for _, _, m in diagnostics_text(lis)))
    time.sleep(0.5)
    wrenches = lis.got("/lateral_line/wrench")
    assert len(wrenches) == 2
    for w in wrenches:
        vals = [
            w.wrench.force.x,
            w.wrench.force.y,
            w.wrench.force.z,
            w.wrench.torque.x,
            w.wrench.torque.y,
            w.wrench.torque.z,
        ]
        assert all(math.isfinite(v) for v in vals)
    assert g.alive("fusion_node")
    log = (g.log_dir / "fusion_node.log").read_text()
    assert "dropped" in log and "Traceback" not in log


def test_a_node_logs_once_when_built_so_its_first_warning_is_not_the_processs_first_log_call(fusion, vehicle):
    """rclpy's first log call in a process walks every loaded module's file for its call site
    (55 ms here): node_main makes it when the node is built ("ready"), before the first sample,
    whose warning (here a cloud in the wrong frame) then costs what any log call does."""
    g, lis, pub = fusion
    pub.publish(PointCloud2())  # no frame_id
    assert lis.wait_until(lambda: "is not 'base_link'" in (g.log_dir / "fusion_node.log").read_text(), 10.0)
    lines = (g.log_dir / "fusion_node.log").read_text().splitlines()
    ready = [i for i, line in enumerate(lines) if line.endswith("[fusion_node]: ready")]
    refused = [i for i, line in enumerate(lines) if "is not 'base_link'" in line]
    assert len(ready) == 1 and refused and ready[0] < refused[0]


def test_fusion_leaves_out_readings_beyond_the_sensors_limits(fusion, vehicle):
    """1e300 Pa, 1e6 Pa (400x full scale), a saturated and an unknown status, a NaN port
    position and a negative variance: each module is left out, counted by module and reason, and
    the wrench is the one fitted without them (not 1.66e4 N or 1.66e298 N)."""
    g, lis, pub = fusion
    from ll_fusion.core.fusion import LateralLineFusion

    fus = LateralLineFusion(vehicle)
    good = fus.hydrostatic + 20.0 * np.cos(vehicle.module_azimuth)
    pc = make_cloud(vehicle, now_ns(lis), good)
    arr = np.frombuffer(bytes(pc.data), dtype=cloud.DTYPE).copy()
    arr["differential_pressure"][1] = 1e300
    arr["differential_pressure"][7] = 1e6
    arr["status"][2] = 1
    arr["status"][8] = 7
    arr["x"][13] = np.nan
    arr["variance"][15] = -1.0
    pc.data = arr.tobytes()
    pub.publish(pc)
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 1)
    w = lis.got("/lateral_line/wrench")[0].wrench
    valid = np.ones(18, bool)
    valid[[1, 7, 2, 8, 13, 15]] = False
    expected = fus.estimate(good, valid=valid).wrench
    np.testing.assert_allclose([w.force.y, w.torque.z], expected[[1, 5]], rtol=1e-9, atol=1e-9)
    assert abs(w.force.y) < 100.0
    want = {
        "excluded.module_1.beyond_full_scale",
        "excluded.module_7.beyond_full_scale",
        "excluded.module_2.saturated",
        "excluded.module_8.unknown_status",
        "excluded.module_13.bad_position",
        "excluded.module_15.bad_variance",
    }

    def counted():
        keys = {
            kv.key
            for arr_ in lis.got("/diagnostics")
            for st in arr_.status
            if st.name == "fusion_node"
            for kv in st.values
        }
        return want <= keys

    assert lis.wait_until(counted, 5), "per-module exclusion counters on /diagnostics"


def test_fusion_refuses_a_cloud_that_is_not_this_vehicle(fusion, vehicle):
    g, lis, pub = fusion
    pc = make_cloud(vehicle, now_ns(lis), np.zeros(18))
    arr = np.frombuffer(bytes(pc.data), dtype=cloud.DTYPE).copy()
    arr["x"][3] += 0.05
    pc.data = arr.tobytes()
    pub.publish(pc)
    assert lis.wait_until(lambda: any("vehicle YAML has it" in m for _, _, m in diagnostics_text(lis)))
    assert lis.got("/lateral_line/wrench") == [] and g.alive("fusion_node")


def test_unknown_controller_name_is_a_clear_error(tmp_path):
    d = new_domain_id()
    with Graph(d, tmp_path) as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        p = g.start("ll_control", "controller_node", {"controller": "mpc"})
        assert p.wait(30) == 2
        log = (g.log_dir / "controller_node.log").read_text()
        assert "parameter 'controller': 'mpc' is not one of rise_ll, rise_baseline, pd_ll" in log
        assert "Traceback" not in log
        assert lis.wait_until(lambda: any(lv == 2 and "mpc" in m for lv, _, m in diagnostics_text(lis)), 5)


@pytest.mark.parametrize(
    "node, pkg, params, text",
    [
        ("sim_node", "ll_sim", {"control_period": -0.01}, "control_period"),
        ("sim_node", "ll_sim", {"initial_state": [0.0, 1.0]}, "expected 6 values"),
        ("fusion_node", "ll_fusion", {"axial_fit": "spline"}, "'spline' is not one of"),
        ("controller_node", "ll_control", {"K_s": float("nan")}, "K_s"),
        # a misspelt name (params file or command line) is refused, not ignored for the default
        ("controller_node", "ll_control", {"K_S": 30.0}, "unknown parameter(s) 'K_S' (did you mean 'K_s'?)"),
        ("sim_node", "ll_sim", {"double_gyre": {"amplitude": 0.2}}, "unknown parameter(s) 'double_gyre.amplitude'"),
        ("fusion_node", "ll_fusion", {"axial_fti": "linear"}, "'axial_fti' (did you mean 'axial_fit'?)"),
        # a topic that is no topic name, a frame that is no frame id: refused by name, no traceback
        (
            "fusion_node",
            "ll_fusion",
            {"imu_topic": "bad topic!"},
            "parameter 'imu_topic': 'bad topic!' is not a valid topic name",
        ),
        ("fusion_node", "ll_fusion", {"base_frame": ""}, "parameter 'base_frame': '' is not a frame id"),
        ("controller_node", "ll_control", {"odom_frame": "/odom"}, "parameter 'odom_frame': '/odom' is not a frame id"),
        ("sim_node", "ll_sim", {"base_frame": "base link"}, "parameter 'base_frame': 'base link' is not a frame id"),
        ("live_view", "ll_viz", {"odom_frame": "/odom"}, "parameter 'odom_frame': '/odom' is not a frame id"),
        ("live_view", "ll_viz", {"topics": ["odm"]}, "parameter 'topics': 'odm' is not a topic of the graph"),
        ("live_view", "ll_viz", {"bag": "/nonexistent/bag"}, "parameter 'bag':"),
    ],
)
def test_invalid_parameters_are_refused_by_name(tmp_path, node, pkg, params, text):
    with Graph(new_domain_id(), tmp_path) as g:
        p = g.start(pkg, node, params)
        assert p.wait(30) == 2
        log = (g.log_dir / f"{node}.log").read_text()
        assert text in log and "Traceback" not in log


def test_controller_never_publishes_nan_and_sim_refuses_bad_commands(tmp_path, vehicle):
    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/thrusters/command": JointState, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_control", "controller_node", {"controller": "pd_ll", "pair_timeout": 10.0})
        odom_pub = lis.publisher(Odometry, "/odom")
        wrench_pub = lis.publisher(WrenchStamped, "/lateral_line/wrench")
        assert lis.wait_for_subscriber(odom_pub, "controller_node") and lis.wait_for_subscriber(
            wrench_pub, "controller_node"
        )
        assert lis.wait_reading("/thrusters/command")
        now = now_ns(lis)
        for k, x in enumerate([0.1, float("nan"), 0.2]):
            o = Odometry()
            o.header.stamp, o.header.frame_id = ns_stamp(now + (k + 1) * 10_000_000), "odom"
            o.child_frame_id = "base_link"
            o.pose.pose.position.x, o.pose.pose.orientation.w = x, 1.0
            w = WrenchStamped()
            w.header.stamp, w.header.frame_id = o.header.stamp, "base_link"
            wrench_pub.publish(w)
            odom_pub.publish(o)
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 2)
        assert lis.wait_until(lambda: any("not 3 + 3 finite values" in m for _, _, m in diagnostics_text(lis)))
        time.sleep(0.3)
        for cmd in lis.got("/thrusters/command"):
            assert all(math.isfinite(e) for e in cmd.effort) and list(cmd.name) == vehicle.thruster_names
        assert g.alive("controller_node")
        # Ctrl-C: a clean exit
        import os

        os.killpg(g.procs["controller_node"].pid, signal.SIGINT)
        assert g.procs["controller_node"].wait(10) == 0
        assert "Traceback" not in (g.log_dir / "controller_node.log").read_text()


def test_sim_holds_thrust_on_a_bad_command_and_exits_cleanly(tmp_path):
    d = new_domain_id()
    with Graph(d, tmp_path) as g, Listener(d, {"/odom": Odometry, "/diagnostics": DiagnosticArray}) as lis:
        cmd_pub = lis.publisher(JointState, "/thrusters/command")
        g.start("ll_sim", "sim_node", {"duration": 0.05, "command_timeout": 0.3, "wait_for": ["thrusters/command:1:1"]})
        assert lis.wait_until(lambda: len(lis.got("/odom")) >= 1, 30)
        bad = JointState(name=["a", "b"], effort=[1.0, 2.0])
        bad.header.stamp = lis.got("/odom")[0].header.stamp
        cmd_pub.publish(bad)
        assert g.procs["sim_node"].wait(30) == 0
        log = (g.log_dir / "sim_node.log").read_text()
        assert "thrusters/command refused" in log and "Traceback" not in log
        assert lis.wait_until(lambda: any("finished: 6 samples, 6 missed" in m for _, _, m in diagnostics_text(lis)))


def test_realtime_mode_paces_the_sim_to_the_wall_clock(tmp_path):
    d = new_domain_id()
    with Graph(d, tmp_path) as g:
        g.start("ll_control", "controller_node", {"controller": "rise_baseline", "use_sim_time": True})
        sim = g.start(
            "ll_sim",
            "sim_node",
            {
                "mode": "realtime",
                "duration": 2.0,
                "settle_time": 0.0,
                "wait_for": ["thrusters/command:1:0", "odom:1:1"],
            },
        )
        t0 = time.monotonic()
        assert sim.wait(60) == 0
        wall = time.monotonic() - t0
        log = (g.log_dir / "sim_node.log").read_text()
    assert wall >= 2.0  # paced: 2 s of sim time take at least 2 s of wall time
    import re

    m = re.search(r"finished: (\d+) samples, (\d+) missed command\(s\)", log)
    assert m and int(m.group(1)) == 201
    # With a controller, commands are taken: fewer misses than samples (a controller that never
    # answered in time would give 201). How many are missed is the machine's load, not a
    # property of the code: that figure is the benchmark's (scripts/bench, vehicle loop), not an
    # assertion here; the test below pins the count itself (no controller: every period a miss).
    assert 0 <= int(m.group(2)) < 201


def test_realtime_mode_counts_every_period_without_a_command_as_a_miss(tmp_path):
    """No controller at all: each of the 101 periods of a 1 s run is a deadline miss, counted, and
    the thrust held (zero); a sim that counted nothing would say 0."""
    import re

    d = new_domain_id()
    with Graph(d, tmp_path) as g:
        sim = g.start("ll_sim", "sim_node", {"mode": "realtime", "duration": 1.0, "settle_time": 0.0, "wait_for": [""]})
        assert sim.wait(60) == 0
        log = (g.log_dir / "sim_node.log").read_text()
    m = re.search(r"finished: (\d+) samples, (\d+) missed command\(s\)", log)
    assert m and (int(m.group(1)), int(m.group(2))) == (101, 101), log[-400:]


def _wrench(stamp_ns_, fy):
    w = WrenchStamped()
    w.header.stamp, w.header.frame_id = ns_stamp(stamp_ns_), "base_link"
    w.wrench.force.y = fy
    return w


def _odom(stamp_ns_, q=(0.0, 0.0, 0.0, 1.0), frame="odom", child="base_link"):
    o = Odometry()
    o.header.stamp, o.header.frame_id, o.child_frame_id = ns_stamp(stamp_ns_), frame, child
    o.pose.pose.orientation.x, o.pose.pose.orientation.y, o.pose.pose.orientation.z, o.pose.pose.orientation.w = q
    return o


def test_controller_refuses_future_and_stale_stamps_bad_quaternions_and_frames(tmp_path):
    """A stamp a day ahead is refused and blocks nothing; a zero quaternion and wrong frames are
    refused with a log line; an odom 30 s old, while the node clock went on, is stale: refused,
    no command, and the law is not reset (the next sample is answered as if it never came)."""
    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/thrusters/command": JointState, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_control", "controller_node", {"controller": "rise_baseline"})
        pub = lis.publisher(Odometry, "/odom")
        assert lis.wait_for_subscriber(pub, "controller_node") and lis.wait_reading("/thrusters/command")
        now = now_ns(lis)
        pub.publish(_odom(now + 86_400 * 10**9))  # a day ahead
        pub.publish(_odom(now + 10_000_000))  # good: answered, not blocked by the first
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 1)
        pub.publish(_odom(now + 20_000_000, q=(0.0, 0.0, 0.0, 0.0)))
        pub.publish(_odom(now + 30_000_000, frame="map"))
        pub.publish(_odom(now + 40_000_000, child="imu_link"))
        pub.publish(_odom(now - 30 * 10**9))  # 30 s old, the node clock did not go back: stale
        pub.publish(_odom(now + 50_000_000))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 2)
        time.sleep(0.5)
        cmds = lis.got("/thrusters/command")
        assert [stamp_ns_of(c) for c in cmds] == [now + 10_000_000, now + 50_000_000]

        def counter(key):
            return counter_of(lis, "controller_node", key)

        assert lis.wait_until(lambda: counter("wrong_frames") == "2" and counter("future_stamps") == "1", 5)
        assert lis.wait_until(lambda: counter("stale_stamps") == "1", 5)
        assert counter("bad_orientation") == "1" and counter("time_resets") is None
    log = (tmp_path / "controller_node.log").read_text()
    assert "ahead of the node clock: refused" in log and "not a unit quaternion (norm 0)" in log
    assert "frames 'map' -> 'base_link'" in log  # the second wrong frame within 1 s: counted, not logged again
    assert "is stale: refused" in log and "time jumped back" not in log and "Traceback" not in log


def test_a_stale_wrench_is_refused_without_resetting_the_law(tmp_path):
    """rise_ll fed odom/wrench pairs; a wrench stamped a day behind is refused and counted, and
    resets nothing: the law's integral is not cleared (time_resets stays absent)."""
    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/thrusters/command": JointState, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_control", "controller_node", {"controller": "rise_ll"})
        po, pw = lis.publisher(Odometry, "/odom"), lis.publisher(WrenchStamped, "/lateral_line/wrench")
        assert lis.wait_for_subscriber(po, "controller_node") and lis.wait_for_subscriber(pw, "controller_node")
        assert lis.wait_reading("/thrusters/command")
        now = now_ns(lis)
        for k in range(1, 6):
            pw.publish(_wrench(now + k * 10_000_000, 2.0))
            po.publish(_odom(now + k * 10_000_000))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 5)
        pw.publish(_wrench(now - 86_400 * 10**9, 2.0))  # a day behind
        for k in range(6, 8):
            pw.publish(_wrench(now + k * 10_000_000, 2.0))
            po.publish(_odom(now + k * 10_000_000))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 7)

        def counter(key):
            return counter_of(lis, "controller_node", key)

        assert lis.wait_until(lambda: counter("stale_stamps") == "1", 5)
        assert counter("time_resets") is None


def test_the_controller_resets_when_its_clock_went_back(tmp_path):
    """On sim time: /clock itself jumping back 30 s (a new run) confirms the jump: the law resets
    and the new run's first odom is answered."""
    from rosgraph_msgs.msg import Clock

    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/thrusters/command": JointState, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_control", "controller_node", {"controller": "rise_baseline", "use_sim_time": True})
        clock, pub = lis.publisher(Clock, "/clock"), lis.publisher(Odometry, "/odom")
        assert lis.wait_for_subscriber(pub, "controller_node") and lis.wait_for_subscriber(clock, "controller_node")
        assert lis.wait_reading("/thrusters/command")
        t0 = 100 * 10**9
        clock.publish(Clock(clock=ns_stamp(t0)))
        time.sleep(0.3)
        pub.publish(_odom(t0))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 1)
        clock.publish(Clock(clock=ns_stamp(t0 - 30 * 10**9)))  # the sim restarted
        time.sleep(0.3)
        pub.publish(_odom(t0 - 30 * 10**9))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 2)
    assert "time jumped back" in (tmp_path / "controller_node.log").read_text()


def stamp_ns_of(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_fusion_refuses_a_future_stamp_and_resets_on_a_time_jump(fusion, vehicle):
    g, lis, pub = fusion
    from ll_fusion.core.fusion import LateralLineFusion

    good = LateralLineFusion(vehicle).hydrostatic + 20.0 * np.cos(vehicle.module_azimuth)
    now = now_ns(lis)
    pub.publish(make_cloud(vehicle, now + 86_400 * 10**9, good))
    pub.publish(make_cloud(vehicle, now_ns(lis), good))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 1)
    assert stamp_ns_of(lis.got("/lateral_line/wrench")[0]) < now + 10**9
    assert lis.wait_until(lambda: any("ahead of the node clock" in m for _, _, m in diagnostics_text(lis)))


def test_a_stale_cloud_is_refused_without_resetting_the_fusion(fusion, vehicle):
    """A cloud stamped a day behind the last one, while the node clock went on: refused as stale,
    not a time reset."""
    g, lis, pub = fusion
    from ll_fusion.core.fusion import LateralLineFusion

    good = LateralLineFusion(vehicle).hydrostatic + 20.0 * np.cos(vehicle.module_azimuth)
    pub.publish(make_cloud(vehicle, now_ns(lis), good))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 1)
    pub.publish(make_cloud(vehicle, now_ns(lis) - 86_400 * 10**9, good))
    pub.publish(make_cloud(vehicle, now_ns(lis), good))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 2)
    time.sleep(1.2)
    assert counter_of(lis, "fusion_node", "stale") == "1"
    assert counter_of(lis, "fusion_node", "time_resets") is None


def test_a_second_clock_publisher_is_an_error(tmp_path):
    """Two sim graphs in one domain share /clock and corrupt each other: the nodes say so."""
    from rosgraph_msgs.msg import Clock

    d = new_domain_id()
    with Graph(d, tmp_path) as g, Listener(d, {"/diagnostics": DiagnosticArray}) as lis:
        g.start("ll_fusion", "fusion_node", {"use_sim_time": True})
        a, b = lis.publisher(Clock, "/clock"), lis.publisher(Clock, "/clock")
        assert lis.wait_for_subscriber(a)
        assert lis.wait_until(
            lambda: any(
                lv == 2 and "2 publishers of /clock" in m
                for lv, name, m in diagnostics_text(lis)
                if name == "fusion_node"
            ),
            10,
        )
        del a, b


def test_sim_waits_for_live_publishers_a_sigkilled_controller_does_not_count(tmp_path):
    """wait_for counts live publishers only: a controller SIGKILLed while the sim waits for the rest
    of the graph leaves its endpoint in the discovery graph (until the DDS participant lease runs
    out) but loses its liveliness within a second; the sim keeps waiting, says so, and starts when a
    new controller is there."""
    import os

    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    d = new_domain_id()
    ctrl = {"use_sim_time": True}
    with Graph(d, tmp_path) as g, Listener(d, {"/clock": Clock}) as lis:
        g.start("ll_control", "controller_node", ctrl, name="controller_1")
        assert lis.wait_until(lambda: lis.node.count_publishers("/thrusters/command") == 1)
        g.start(
            "ll_sim",
            "sim_node",
            {
                "wait_for": ["thrusters/command:1:0", "go:1:0"],
                "settle_time": 0.2,
                "duration": 0.5,
                "wait_for_fusion": False,
            },
        )
        log = g.log_dir / "sim_node.log"
        assert lis.wait_until(lambda: "waiting for the graph: go (0/1" in log.read_text(), 30)  # controller seen
        os.killpg(g.procs["controller_1"].pid, signal.SIGKILL)
        g.procs["controller_1"].wait(5)
        time.sleep(2.0)  # the liveliness lease (1 s) has run out; the endpoint is still discovered
        assert lis.node.count_publishers("/thrusters/command") == 1
        go = lis.publisher(String, "/go")
        import re

        only_ctrl = re.compile(
            r"waiting for the graph: thrusters/command \(0/1 live publishers, \d+/0 subscribers\)\n$"
        )
        assert lis.wait_until(lambda: only_ctrl.search(log.read_text()), 15), log.read_text()[-500:]
        time.sleep(3.0)  # the sim would have started by now (settle 0.2 s + the lease)
        assert lis.got("/clock") == [], "the sim started without a live controller"
        assert g.alive("sim_node")
        g.start("ll_control", "controller_node", ctrl, name="controller_2")
        assert lis.wait_until(lambda: not g.alive("sim_node"), 60)
        assert g.procs["sim_node"].returncode == 0
        assert len(lis.got("/clock")) == 51  # every sample of the 0.5 s run, answered by the new controller
        assert "Traceback" not in log.read_text()
        del go


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "/**/fusion_node:\n  ros__parameters:\n    axial_fit: linear\n    axial_fit: cubic\n",
            "duplicate key 'axial_fit' at line 4 (first at line 3)",
        ),
        (
            "/**/fusion_nod:\n  ros__parameters:\n    axial_fit: linear\n",
            "section '/**/fusion_nod' names no node (did you mean 'fusion_node'?)",
        ),
        (
            "/**/fusion_node:\n  ros__parameters:\n    axial_fit: linear\n/**/fusion_node:\n  ros__parameters: {}\n",
            "duplicate key '/**/fusion_node'",
        ),
    ],
)
def test_a_run_configuration_with_a_duplicate_key_or_a_misspelt_node_is_refused(tmp_path, text, message):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(text)
    with Graph(new_domain_id(), tmp_path) as g:
        p = g.start("ll_fusion", "fusion_node", None, [cfg])
        assert p.wait(30) == 2
    log = (tmp_path / "fusion_node.log").read_text()
    assert message in log and str(cfg) in log and "Traceback" not in log


def test_the_controller_says_on_diagnostics_while_it_has_no_odom(tmp_path):
    """No navigation in the graph: the controller says so on /diagnostics, WARN, again and again
    (a missing odom publisher is visible in the bag), and once odom comes it is answered."""
    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/thrusters/command": JointState, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_control", "controller_node", {"controller": "rise_baseline"})
        pub = lis.publisher(Odometry, "/odom")
        assert lis.wait_for_subscriber(pub)

        def no_odom():
            return [(lv, m) for lv, n, m in diagnostics_text(lis) if n == "controller_node" and "no odom" in m]

        assert lis.wait_until(lambda: len(no_odom()) >= 3, 8), diagnostics_text(lis)
        assert all(lv == 1 for lv, _ in no_odom())
        assert lis.wait_matched_by("controller_node", "/odom") and lis.wait_reading("/thrusters/command")
        pub.publish(_odom(now_ns(lis)))
        assert lis.wait_until(lambda: len(lis.got("/thrusters/command")) == 1)
