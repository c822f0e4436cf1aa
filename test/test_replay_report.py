"""Replay a recorded run into a fresh node; reports from bags alone."""

from __future__ import annotations

import json
import time

import pytest

from ll_common.qos import DATA_QOS
from ll_experiment.graph_runner import Graph, run_graph
from ll_experiment.loop import run_offline
from ll_experiment.report import compare
from ll_experiment.report import main as report_main
from ll_experiment.scenario import Scenario
from ll_experiment.summary import summarize
from rosutil import new_domain_id

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("recorded")
    return run_graph("rise_ll", Scenario(duration=2.0), d, new_domain_id(), timeout=300)


def test_replayed_pressures_into_a_fresh_fusion_node_reproduce_the_recorded_wrench(recorded, tmp_path):
    """The replay waits for the recorder's own side of its match with the fusion's writer
    (wait_for_recorder): 201 lockstep samples take under a second, and a recorder that had not
    matched the writer by then recorded nothing (seen in CI, and here 1 run in 3 under load)."""
    dom = new_domain_id()
    out = tmp_path / "replayed"
    with Graph(dom, tmp_path / "logs") as g:
        g.start(
            "ll_recording",
            "recorder",
            {
                "output": str(out),
                "topics": ["/lateral_line/wrench:geometry_msgs/msg/WrenchStamped"],
                "use_sim_time": True,
            },
        )
        g.start("ll_fusion", "fusion_node", {"use_sim_time": True})

        rp = g.start(
            "ll_recording",
            "replay",
            {
                "bag": str(recorded),
                "topics": ["/lateral_line/pressure"],
                "wait_topic": "/lateral_line/wrench",
                "wait_for_recorder": "recorder",
            },
        )
        assert rp.wait(120) == 0
        g.stop("fusion_node")
        g.stop("recorder")
    res = compare(recorded, out, "/lateral_line/wrench")
    assert res["common"] == 201 and res["identical"], res


def test_free_running_replay_keeps_the_timeline(recorded, tmp_path):
    """rate 4 from 1 s on: the payload stamps are the recorded ones, /clock is the recorded time,
    and the 1 s of data arrive over a quarter of a second of wall time: not dumped at once (paced),
    not at rate 1 (the rate is applied)."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from rosutil import Listener

    dom = new_domain_id()
    with (
        Graph(dom, tmp_path) as g,
        Listener(dom, {"/odom_replayed": Odometry, "/clock": Clock}) as lis,
    ):
        arrivals = []
        lis.node.create_subscription(Odometry, "/odom_replayed", lambda _m: arrivals.append(time.monotonic()), DATA_QOS)
        rp = g.start(
            "ll_recording",
            "replay",
            {
                "bag": str(recorded),
                "topics": ["/odom"],
                "rate": 4.0,
                "start_offset": 1.0,
                "remap": ["/odom:=/odom_replayed"],
            },
        )
        assert rp.wait(60) == 0
        lis.wait_until(lambda: len(lis.got("/odom_replayed")) >= 101, 5)
        odom = lis.got("/odom_replayed")
        clock = lis.got("/clock")
    stamps = [o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in odom]
    assert stamps == [1_000_000_000 + k * 10_000_000 for k in range(101)]
    assert clock and clock[0].clock.sec == 1
    span = arrivals[-1] - arrivals[0]
    assert 0.2 <= span <= 0.7, span  # 1 s of data at rate 4 is 0.25 s of wall time


def test_report_from_a_bag_gives_the_summary_of_the_run(recorded, tmp_path):
    assert report_main([str(recorded), "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    offline = summarize({"rise_ll": run_offline("rise_ll", Scenario(duration=2.0))})
    for k, v in offline["controllers"]["rise_ll"].items():
        assert s["controllers"]["rise_ll"][k] == pytest.approx(v, abs=1e-12), k
    assert s["lateral_line"]["max_abs_error_N"] == pytest.approx(offline["lateral_line"]["max_abs_error_N"], abs=1e-12)
    assert (tmp_path / "fig6_controllers.png").stat().st_size > 10_000


def test_a_start_offset_beyond_the_bag_is_a_clear_parameter_error(recorded, tmp_path):
    with Graph(new_domain_id(), tmp_path) as g:
        rp = g.start("ll_recording", "replay", {"bag": str(recorded), "start_offset": 1e6})
        assert rp.wait(30) == 2
    log = (tmp_path / "replay.log").read_text()
    assert "parameter 'start_offset': 1000000.0 s is beyond the bag" in log and "Traceback" not in log


def test_the_report_of_a_cut_short_run_says_how_much_of_its_declared_duration_it_holds(recorded, tmp_path):
    """A bag of 2 s whose run declared 20 s (custom_data duration): the report states 10 % of the
    run, in summary.json and in the table, not the coverage of the samples it holds (100 %)."""
    import shutil

    import yaml

    bag = tmp_path / "bag"
    shutil.copytree(recorded, bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"].setdefault("custom_data", {})["duration"] = "20.0"
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    assert report_main([str(bag), "--out", str(tmp_path / "report"), "--controller", "rise_ll"]) == 0
    c = json.loads((tmp_path / "report" / "summary.json").read_text())["controllers"]["rise_ll"]
    assert c["declared_duration_s"] == 20.0 and c["run_coverage"] == pytest.approx(201 / 2001)
    assert (
        "rise_ll: run recorded (% of its declared 20 s) | - | 10.0 |" in (tmp_path / "report" / "table.md").read_text()
    )


def test_a_recorded_replay_holds_every_replayed_message_from_the_first(recorded, tmp_path):
    """replay.launch.xml with record: the replay waits for the recorder too, so the new bag holds
    every replayed input from its first message (3 to 28 were lost when it did not)."""
    import subprocess

    from ll_experiment.bag_series import topic_counts
    from ll_experiment.graph_runner import installed, ros_env

    out = tmp_path / "replayed"
    runner = installed("ll_bringup") / "lib" / "ll_bringup" / "launch"
    r = subprocess.run(
        [str(runner), "ll_bringup", "replay.launch.xml", f"bag:={recorded}", f"record:={out}", "rate:=2.0"],
        env=ros_env(new_domain_id()),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    before, after = topic_counts(recorded), topic_counts(out)
    for topic in ("/lateral_line/pressure", "/imu/data", "/odom"):
        assert after.get(topic) == before[topic] == 201, (topic, after.get(topic))
