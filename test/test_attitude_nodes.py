"""fusion_node with imu/data (REP-145): the head is removed for the attitude at the sample's stamp;
no attitude: the level head, a WARN and the covariance of the head's error; bad imu/data: refused."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped, WrenchStamped
from sensor_msgs.msg import Imu, PointCloud2

from ll_common.messages import imu_msg
from ll_common.time_checks import ns_stamp
from ll_experiment.graph_runner import Graph
from ll_fusion.core.fusion import LateralLineFusion
from ll_sensors.cloud_msg import pressure_cloud_msg
from rosutil import Listener, diagnostics_text, new_domain_id

pytestmark = pytest.mark.ros

ROLL, PITCH = math.radians(10.0), math.radians(5.0)


def cloud(vehicle, t_ns, readings):
    n = vehicle.n_modules
    return pressure_cloud_msg(
        ns_stamp(t_ns), "base_link", vehicle.port_positions(), readings, np.ones(n), vehicle.module_ids, None
    )


def imu(t_ns, roll, pitch, frame="base_link"):
    return imu_msg(ns_stamp(t_ns), frame, (roll, pitch), (0.0, 0.0), 0.3, 0.0, 1e-8)


def counters(lis):
    return {
        kv.key: kv.value
        for a in lis.got("/diagnostics")
        for st in a.status
        if st.name == "fusion_node"
        for kv in st.values
    }


@pytest.fixture
def graph(tmp_path):
    d = new_domain_id()
    topics = {
        "/lateral_line/wrench": WrenchStamped,
        "/lateral_line/wrench_with_covariance": AccelWithCovarianceStamped,
        "/diagnostics": DiagnosticArray,
    }
    with Graph(d, tmp_path) as g, Listener(d, topics) as lis:
        g.start("ll_fusion", "fusion_node", {"max_age": 0.0, "future_tolerance": 0.0})
        pc = lis.publisher(PointCloud2, "/lateral_line/pressure")
        pi = lis.publisher(Imu, "/imu/data")
        assert lis.wait_for_subscriber(pc, "fusion_node") and lis.wait_for_subscriber(pi, "fusion_node")
        assert lis.wait_reading("/lateral_line/wrench") and lis.wait_reading("/lateral_line/wrench_with_covariance")
        yield g, lis, pc, pi


def test_the_head_of_the_imu_attitude_is_removed_and_a_held_cloud_waits_for_it(graph, vehicle):
    g, lis, pc, pi = graph
    f = LateralLineFusion(vehicle)
    B = vehicle.rho * vehicle.g * math.pi * vehicle.radius**2 * vehicle.length  # buoyancy of the hull
    rolled = f.hydrostatic_head(ROLL, PITCH)  # still water, rolled and pitched: only the head
    t = 1_000_000_000
    pi.publish(imu(t, ROLL, PITCH))
    time.sleep(0.3)  # the attitude is there before the cloud (else: level, and this test fails)
    pc.publish(cloud(vehicle, t, rolled))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 1)
    w = lis.got("/lateral_line/wrench")[0].wrench
    assert abs(w.force.y) < 1e-6 and abs(w.force.z) < 1e-6 and abs(w.torque.z) < 1e-6
    # The cloud of t + 10 ms comes before its attitude: held, then fused with it (not with t's).
    t2 = t + 10_000_000
    pc.publish(cloud(vehicle, t2, f.hydrostatic_head(-ROLL, PITCH)))
    time.sleep(0.01)
    pi.publish(imu(t2, -ROLL, PITCH))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) == 2)
    w = lis.got("/lateral_line/wrench")[1].wrench
    assert abs(w.force.y) < 1e-6, "fused with the previous attitude: 2 B sin(roll) of sway"
    # Level assumed where the vehicle is rolled: the buoyancy's sway component, B sin(roll) cos(pitch).
    level = LateralLineFusion(vehicle).estimate(rolled).wrench
    assert level[1] == pytest.approx(B * math.sin(ROLL) * math.cos(PITCH), rel=1e-6)
    log = (g.log_dir / "fusion_node.log").read_text()
    assert "level head removed" not in log and "Traceback" not in log


def test_without_imu_data_a_warn_and_the_covariance_of_the_head_error(graph, vehicle):
    g, lis, pc, pi = graph
    f = LateralLineFusion(vehicle)
    B = vehicle.rho * vehicle.g * math.pi * vehicle.radius**2 * vehicle.length
    pc.publish(cloud(vehicle, 2_000_000_000, f.hydrostatic + 20.0 * np.cos(vehicle.module_azimuth)))
    assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench_with_covariance")) == 1)
    cov = np.array(lis.got("/lateral_line/wrench_with_covariance")[0].accel.covariance).reshape(6, 6)
    s = math.radians(10.0)  # fallback_tilt_std
    # sway: the buoyancy's component at +-10 deg of roll; noise (1 Pa^2) adds little
    assert cov[1, 1] == pytest.approx((B * math.sin(s)) ** 2, rel=0.02)
    # heave: second order, B (1 - cos 10 deg) from roll and from pitch
    assert cov[2, 2] == pytest.approx(
        2 * (B * (1 - math.cos(s))) ** 2 + f.estimate(f.hydrostatic).covariance[2, 2], rel=0.02
    )
    assert lis.wait_until(lambda: any("level head removed" in m for lvl, n, m in diagnostics_text(lis) if lvl == 1))
    assert lis.wait_until(lambda: counters(lis).get("level_fallback") == "1")
    assert "level head removed" in (g.log_dir / "fusion_node.log").read_text()


def test_bad_imu_data_is_refused_counted_and_logged(graph, vehicle):
    g, lis, pc, pi = graph
    t = 3_000_000_000
    pi.publish(imu(t, ROLL, 0.0, frame="imu_link"))
    m = imu(t + 1, ROLL, 0.0)
    m.orientation.w *= 2.0
    pi.publish(m)
    m = imu(t + 2, ROLL, 0.0)
    m.orientation_covariance[0] = -1.0
    pi.publish(m)
    want = {"imu_wrong_frame": "1", "imu_bad_orientation": "1", "imu_no_orientation": "1"}
    assert lis.wait_until(lambda: all(counters(lis).get(k) == v for k, v in want.items()))
    # none of them was taken as an attitude: the next cloud falls back to level
    f = LateralLineFusion(vehicle)
    pc.publish(cloud(vehicle, t + 3, f.hydrostatic))
    assert lis.wait_until(lambda: counters(lis).get("level_fallback") == "1")
    log = (g.log_dir / "fusion_node.log").read_text()
    # one rate-limited line (1 s) for the three refusals, the first one's reason in it
    assert log.count("imu/data refused") == 1 and "frame 'imu_link' is not 'base_link'" in log
    assert "Traceback" not in log
