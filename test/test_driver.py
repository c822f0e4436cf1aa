"""module_driver on the emulated module bus: the same wrench as the sim path, faults survived."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import PointCloud2

from ll_experiment.bag_series import read_messages
from ll_experiment.graph_runner import Graph, run_graph
from ll_experiment.scenario import Scenario
from ll_fusion.core.fusion import LateralLineFusion
from ll_sensors.core.calibration import load_calibration
from rosutil import Listener, diagnostics_text, new_domain_id

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return run_graph("rise_ll", Scenario(duration=2.0), tmp_path_factory.mktemp("rec"), new_domain_id(), timeout=300)


def graph_ready(lis) -> None:
    """Driver -> fusion -> this listener all matched before the bus starts streaming."""
    n = lis.node
    assert lis.wait_until(
        lambda: (
            n.count_publishers("/lateral_line/pressure") >= 1
            and n.count_subscribers("/lateral_line/pressure") >= 1
            and n.count_publishers("/lateral_line/wrench") >= 1
        ),
        60,
    )
    time.sleep(1.0)


def stamp(m):
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


def test_driver_path_gives_the_sim_paths_wrench_within_quantization(recorded, tmp_path, vehicle):
    dom = new_domain_id()
    link = tmp_path / "ttyLL0"
    with Graph(dom, tmp_path / "logs") as g, Listener(dom, {"/lateral_line/wrench": WrenchStamped}) as lis:
        g.start("ll_fusion", "fusion_node", {"max_age": 0.0})
        g.start("ll_sensors", "module_driver", {"port": str(link), "stamp": "bus"})
        graph_ready(lis)
        g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=["--link", str(link), "--bag", str(recorded), "--rate", "200", "--start-delay", "1"],
        )
        assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench")) >= 201, 60)
    got = {stamp(m): m for m in lis.got("/lateral_line/wrench")}
    rec = read_messages(recorded, {"/lateral_line/wrench"})["/lateral_line/wrench"]
    assert set(got) == set(rec)
    W, _ = LateralLineFusion(vehicle).weights()
    cal = load_calibration(None, vehicle)
    bound_y = float(np.abs(W[1]).sum() * cal.resolution.max() / 2)  # each reading re-quantized by <= q/2
    bound_n = float(np.abs(W[5]).sum() * cal.resolution.max() / 2)
    dy = max(abs(got[t].wrench.force.y - rec[t].wrench.force.y) for t in rec)
    dn = max(abs(got[t].wrench.torque.z - rec[t].wrench.torque.z) for t in rec)
    assert dy <= bound_y and dn <= bound_n, (dy, bound_y, dn, bound_n)
    assert dy > 0  # it really went through the counts


def test_faults_and_a_vanishing_port(tmp_path):
    dom = new_domain_id()
    link = tmp_path / "ttyLL0"
    with (
        Graph(dom, tmp_path / "logs") as g,
        Listener(dom, {"/lateral_line/pressure": PointCloud2, "/diagnostics": DiagnosticArray}) as lis,
    ):
        emu = g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=[
                "--link",
                str(link),
                "--seconds",
                "4",
                "--start-delay",
                "2",
                "--bad-crc",
                "7",
                "--truncate",
                "11",
                "--duplicate",
                "5",
                "--reorder",
                "13",
                "--noise",
                "3",
                "--vanish-at",
                "1.5",
                "--vanish-for",
                "1.0",
            ],
        )
        g.start("ll_sensors", "module_driver", {"port": str(link), "reconnect_period": 0.1})
        assert emu.wait(60) == 0
        time.sleep(1.5)
        clouds = lis.got("/lateral_line/pressure")
        diags = diagnostics_text(lis)
        assert g.alive("module_driver")
        log = (g.log_dir / "module_driver.log").read_text()
    stamps = [stamp(c) for c in clouds]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert 150 < len(clouds) < 400
    gaps = np.diff(stamps) * 1e-9
    assert gaps.max() > 0.8  # the port was gone for about a second ...
    assert (np.array(stamps) > stamps[0] + 2.4e9).any()  # ... and the driver read it again after
    assert "lost" in log and "is back" in log and "Traceback" not in log
    text = " ".join(m for _, _, m in diags)
    assert "dropped" in text and "noise bytes" in text


def test_dead_modules_are_fitted_around(tmp_path, vehicle):
    dom = new_domain_id()
    link = tmp_path / "ttyLL0"
    from geometry_msgs.msg import AccelWithCovarianceStamped

    with (
        Graph(dom, tmp_path / "logs") as g,
        Listener(
            dom,
            {
                "/lateral_line/wrench": WrenchStamped,
                "/lateral_line/wrench_with_covariance": AccelWithCovarianceStamped,
                "/diagnostics": DiagnosticArray,
            },
        ) as lis,
    ):
        g.start("ll_fusion", "fusion_node", {"max_age": 0.0})
        g.start("ll_sensors", "module_driver", {"port": str(link)})
        graph_ready(lis)
        g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=["--link", str(link), "--seconds", "2", "--start-delay", "1", "--dead", "2,14"],
        )
        assert lis.wait_until(lambda: len(lis.got("/lateral_line/wrench_with_covariance")) >= 100, 60)
        assert lis.wait_until(
            lambda: any("without module(s) 2 (invalid), 14 (invalid)" in m for _, _, m in diagnostics_text(lis)), 10
        )
    # the published covariance says the estimate is less certain than with all 18 modules
    var = (
        vehicle.sensor.noise_std**2 + load_calibration(None, vehicle).resolution ** 2 / 12 + vehicle.sensor.bias_std**2
    )
    full = LateralLineFusion(vehicle).estimate(np.zeros(18), variance=var).covariance
    cov = np.array(lis.got("/lateral_line/wrench_with_covariance")[-1].accel.covariance).reshape(6, 6)
    assert cov[1, 1] > 1.05 * full[1, 1] and cov[5, 5] > full[5, 5]
    assert cov[0, 0] == 1e6  # surge: not sensed


def test_the_composed_vehicle_is_the_three_nodes_with_a_direct_hand_over(recorded, tmp_path, vehicle):
    """vehicle.launch.xml composed:=true: one process (ll_bringup's vehicle) that is still the
    module_driver, fusion_node and controller_node, each with its name, parameters and
    diagnostics, the driver woken by select() in the process's loop (wake select). Every frame gives
    one cloud and one wrench, published for the recorder and tools (the fusion took each cloud once:
    by the direct call, not again from DDS, which it would refuse as out of order), the wrench the
    sim path's within quantization, and every wrench after the first odom one command, stamped as
    its frame."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from ll_bringup.launch_xml import load_launch
    from ll_common.messages import odometry_msg
    from ll_experiment.graph_runner import share

    dom = new_domain_id()
    link = tmp_path / "ttyLLc"
    desc = load_launch(share("ll_bringup", "launch/vehicle.launch.xml"), {"port": str(link), "composed": "true"})
    assert [(n.pkg, n.exec, n.named) for n in desc.nodes] == [("ll_bringup", "vehicle", False)]
    topics = {
        "/lateral_line/wrench": WrenchStamped,
        "/lateral_line/pressure": PointCloud2,
        "/thrusters/command": JointState,
        "/diagnostics": DiagnosticArray,
    }
    with Graph(dom, tmp_path / "logs") as g, Listener(dom, topics) as lis:
        odom = lis.publisher(Odometry, "/odom")
        answered: list[int] = []

        def on_wrench(m):  # a navigation stub: one odom per wrench, stamped as the sample
            answered.append(stamp(m))
            odom.publish(odometry_msg(m.header.stamp, "odom", "base_link", [0.0, 0.0, 1.5708], [0.0, 0.0, 0.0], -1.0))

        lis.node.create_subscription(WrenchStamped, "/lateral_line/wrench", on_wrench, 10)
        spec = desc.nodes[0]
        # bus stamps as sent (the recorded sample times) and no staleness check on those old stamps
        spec.extra_ros_args += ["-p", "module_driver:stamp:=bus", "-p", "fusion_node:max_age:=0.0"]
        spec.extra_ros_args += ["-p", "controller_node:max_age:=0.0"]
        g.start_node(spec)
        graph_ready(lis)
        assert lis.wait_until(lambda: lis.node.count_subscribers("/odom") >= 1, 30)
        names = {n for n, _ in lis.node.get_node_names_and_namespaces()}
        assert {"module_driver", "fusion_node", "controller_node"} <= names
        # the controller's own side of the odom match (the suite saw it match after the whole stream)
        assert lis.wait_matched_by("controller_node", "/odom")
        g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=["--link", str(link), "--bag", str(recorded), "--rate", "100", "--start-delay", "1"],
        )
        # the recording's 201 samples: the first wrench came before any odom
        assert lis.wait_until(
            lambda: len(lis.got("/lateral_line/wrench")) >= 201 and len(lis.got("/thrusters/command")) >= 198, 60
        )
        time.sleep(0.5)
        assert g.alive("vehicle")
        log = (g.log_dir / "vehicle.log").read_text()
    clouds = [stamp(m) for m in lis.got("/lateral_line/pressure")]
    wrenches = {stamp(m): m for m in lis.got("/lateral_line/wrench")}
    rec = read_messages(recorded, {"/lateral_line/wrench"})["/lateral_line/wrench"]
    assert sorted(clouds) == sorted(wrenches) == sorted(rec)  # one cloud and one wrench per frame
    W, _ = LateralLineFusion(vehicle).weights()
    bound_y = float(np.abs(W[1]).sum() * load_calibration(None, vehicle).resolution.max() / 2)
    assert max(abs(wrenches[t].wrench.force.y - rec[t].wrench.force.y) for t in rec) <= bound_y
    # input_sync wrench: each wrench is answered at once, with its stamp, with the newest odom (the
    # stub's answer to an earlier wrench); only the wrenches before the first odom came go unanswered
    commands = sorted(stamp(m) for m in lis.got("/thrusters/command"))
    assert len(set(commands)) == len(commands) and 1 <= len(answered) - len(commands) <= 3
    assert commands == sorted(answered)[len(answered) - len(commands) :]
    by_node = {name: msg for _, name, msg in diagnostics_text(lis)}
    assert {"module_driver", "fusion_node", "controller_node"} <= set(by_node)
    fusion_counts = [
        {kv.key: kv.value for kv in st.values}
        for m in lis.got("/diagnostics")
        for st in m.status
        if st.name == "fusion_node"
    ]
    assert fusion_counts and all(c.get("out_of_order", "0") == "0" for c in fusion_counts), "a cloud came twice"
    assert "Traceback" not in log and "out of order" not in log
