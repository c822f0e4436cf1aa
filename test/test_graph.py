"""The node graph: real processes (the installed executables), localhost DDS on a domain id of the
test's own, checked from outside the nodes and from the recording."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from ll_common.interfaces import typed_topics
from ll_experiment.bag_series import records_from_bag, topic_counts
from ll_experiment.compare import FIELDS, differences
from ll_experiment.graph_runner import run_graph
from ll_experiment.loop import run_offline
from ll_experiment.metrics import position_metrics
from ll_experiment.scenario import Scenario
from ll_experiment.summary import summarize
from ll_recording.core.sequence import parse_counts as not_received
from rosutil import new_domain_id, node_statuses, recorder_statuses

pytestmark = pytest.mark.ros
TOPICS = typed_topics()
DURATION = 3.0
N = int(round(DURATION / 0.01)) + 1
PER_STEP = [t for t in TOPICS if t != "/diagnostics"]


WALLS: dict[str, float] = {}  # each run's wall time, run_graph's call (the runs fixture)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for c in ("rise_ll", "rise_baseline", "pd_ll", "pd"):
        d = tmp_path_factory.mktemp(c)
        t0 = time.monotonic()
        out[c] = run_graph(c, Scenario(duration=DURATION), d, new_domain_id(), timeout=300)
        WALLS[c] = time.monotonic() - t0
    return out


def test_the_sim_says_how_long_its_lockstep_took(runs):
    """The sim's last status carries its lockstep's own wall time (run_wall_s, first sample to
    last: scripts/bench splits the graph row by it) and its sample count: more than nothing, less
    than run_graph's whole call (the domain check alone is 5 s)."""
    from ll_experiment.hil import last_counters

    for c, bag in runs.items():
        counters = last_counters(bag, "sim_node")
        assert int(counters["steps"]) == N
        assert 0.0 < float(counters["run_wall_s"]) < WALLS[c] - 5.0, (c, counters["run_wall_s"], WALLS[c])


@pytest.mark.parametrize("controller", ["rise_ll", "rise_baseline", "pd_ll", "pd"])
def test_graph_equals_offline_loop(runs, controller):
    """Bit for bit: every recorded field of every sample is equal (the heading after the odom
    message's quaternion round trip, which the offline loop's controller also sees)."""
    graph = records_from_bag(runs[controller])
    offline = run_offline(controller, Scenario(duration=DURATION))
    assert graph["t"].shape == offline["t"].shape == (N,)
    assert differences(graph, offline) == {k: 0.0 for k in FIELDS}
    sg, so = summarize({controller: graph}), summarize({controller: offline})
    assert sg["controllers"][controller] == so["controllers"][controller]


@pytest.mark.parametrize("controller", ["rise_ll", "rise_baseline", "pd_ll", "pd"])
def test_every_run_holds_one_message_per_sample_and_spans_its_clock(runs, controller):
    """Exactly one message per sample on every data topic (the fusion's wrench in runs whose
    controller does not use it included), and metadata.yaml's span is the /clock span (no
    wall-clock stamp in a sim-time recording)."""
    bag = runs[controller]
    counts = topic_counts(bag)
    assert {t: counts.get(t) for t in PER_STEP} == {t: N for t in PER_STEP}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    start = meta["starting_time"]["nanoseconds_since_epoch"]
    span = meta["duration"]["nanoseconds"]
    from ll_recording.bag import iter_raw

    clock = [t for topic, _, t, _ in iter_raw(bag) if topic == "/clock"]
    assert abs(start - clock[0]) <= 10_000_000 and abs(start + span - clock[-1]) <= 10_000_000, (start, span)
    assert clock[0] == 0 and clock[-1] == int(DURATION * 1e9)


def test_bag_holds_every_message_and_is_readable_by_three_readers(runs):
    bag = runs["rise_ll"]
    counts = topic_counts(bag)
    for topic in PER_STEP:
        assert counts[topic] == N, (topic, counts[topic])
    assert counts["/diagnostics"] > 0
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == sum(counts.values())
    recorded_types = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in meta["topics_with_message_count"]
    }
    assert recorded_types == TOPICS
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.chunk_count >= 1
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        n = sum(1 for _ in reader.iter_decoded_messages())
    assert n == sum(counts.values())


def test_topics_frames_stamps_and_units(runs, vehicle):
    from rosbags.highlevel import AnyReader

    from ll_sensors.core.cloud import unpack_msg

    bag = runs["pd_ll"]
    stamps = {t: [] for t in PER_STEP}
    frames = {}
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/diagnostics":
                continue
            st = msg.clock if conn.topic == "/clock" else msg.header.stamp
            stamps[conn.topic].append(st.sec * 10**9 + st.nanosec)
            if conn.topic != "/clock":
                frames[conn.topic] = (msg.header.frame_id, getattr(msg, "child_frame_id", None))
            if conn.topic == "/lateral_line/pressure":
                c = unpack_msg(msg)
                np.testing.assert_allclose(c.positions, vehicle.port_positions(), atol=1e-12)  # metres
                assert list(c.module_id) == list(vehicle.module_ids)
                assert np.abs(c.differential_pressure).max() < vehicle.sensor.full_scale  # Pa, not kPa
                assert np.abs(c.differential_pressure).max() > 500.0  # holds the head
            if conn.topic == "/thrusters/command":
                assert list(msg.name) == vehicle.thruster_names
                assert np.abs(msg.effort).max() <= 10.0 + 1e-9
            if conn.topic == "/odom":
                assert msg.pose.pose.position.z == pytest.approx(-vehicle.depth)
    expected = [k * 10_000_000 for k in range(N)]
    for topic in PER_STEP:
        assert stamps[topic] == expected, topic
    assert frames["/odom"] == ("odom", "base_link") and frames["/reference"] == ("odom", "base_link")
    for topic in (
        "/lateral_line/pressure",
        "/sim/true_wrench",
        "/lateral_line/wrench",
        "/control/wrench",
        "/thrusters/command",
    ):
        assert frames[topic][0] == "base_link", topic


def test_a_rolling_and_pitching_vehicle_flies_as_the_level_one(tmp_path):
    """The sim rolls +-10 deg at 1 Hz and pitches +-5 deg at 0.2 Hz: the fusion removes the head of
    imu/data's attitude, so the lateral line's error and rise_ll's tracking stay within 10 % of the
    level run; and the rolling graph equals the rolling offline loop bit for bit."""
    import math

    from ll_experiment.metrics import lateral_line_metrics
    from ll_sim.core.simulator import AttitudeMotion

    att = AttitudeMotion(math.radians(10.0), 1.0, math.radians(5.0), 0.2)
    sc = Scenario(duration=6.0).with_(attitude=att)
    graph = records_from_bag(run_graph("rise_ll", sc, tmp_path, new_domain_id(), timeout=300))
    rolled = run_offline("rise_ll", sc)
    assert differences(graph, rolled) == {k: 0.0 for k in FIELDS}
    assert np.abs(graph["attitude"]).max(axis=0) == pytest.approx([math.radians(10.0), math.radians(5.0)], rel=0.01)
    level = run_offline("rise_ll", Scenario(duration=6.0))
    for metrics, key in (
        (lateral_line_metrics, "max_abs_error_N"),
        (lateral_line_metrics, "rms_error_N"),
        (position_metrics, "rms_error_m"),
        (position_metrics, "mean_error_m"),
    ):
        ratio = metrics(graph)[key] / metrics(level)[key]
        assert 0.9 <= ratio <= 1.1, (key, ratio)


@pytest.mark.parametrize("period", [0.02, 0.005])
def test_graph_equals_offline_loop_at_other_control_periods(tmp_path, period):
    """The sim's and the controller's control_period other than the letter's 10 ms: still one
    message per sample and bit for bit the offline loop of the same period."""
    sc = Scenario(duration=1.0).with_(control_period=period)
    graph = records_from_bag(run_graph("rise_ll", sc, tmp_path, new_domain_id(), timeout=300))
    offline = run_offline("rise_ll", sc)
    assert graph["t"].shape == offline["t"].shape == (int(round(1.0 / period)) + 1,)
    assert np.diff(graph["t"]) == pytest.approx(period, abs=1e-12)
    assert differences(graph, offline) == {k: 0.0 for k in FIELDS}


@pytest.mark.parametrize("controller", ["rise_ll", "pd"])
def test_the_composed_graph_is_the_same_run_recorded_whole(tmp_path, controller):
    """sim.launch.xml composed:=true (ll_bringup sim_graph: sim, fusion and controller in one
    process, the hand-over a direct call): bit for bit the offline loop, one message per sample on
    every topic, each node's own diagnostics, and every subscriber of the run matched (the sim
    counts its own process's publishers as alive)."""
    bag = run_graph(controller, Scenario(duration=DURATION), tmp_path, new_domain_id(), timeout=300, composed=True)
    assert (tmp_path / "logs" / "sim_graph.log").exists() and not (tmp_path / "logs" / "sim_node.log").exists()
    graph = records_from_bag(bag)
    assert differences(graph, run_offline(controller, Scenario(duration=DURATION))) == {k: 0.0 for k in FIELDS}
    counts = topic_counts(bag)
    assert {t: counts.get(t) for t in PER_STEP} == {t: N for t in PER_STEP}
    for node in ("sim_node", "fusion_node", "controller_node"):
        assert node_statuses(bag, node), node
    log = (tmp_path / "logs" / "recorder.log").read_text()
    # Every data topic received whole. /diagnostics is not waited for: a node's first statuses can go
    # out before the recorder has matched its writer (seen in CI: 2, counted from that writer's
    # numbers while the recorder listed it alone); the lockstep waits for the recorder on the data
    # topics only (docs/decisions.md, "The recorder's side of a match").
    lost = not_received(log)
    lost.pop("/diagnostics", None)
    assert "closed" in log and lost == {}


def test_settings_changed_in_the_scenario_reach_every_node(tmp_path):
    """A setting of each node's core dataclass set by name in the offline scenario reaches the node
    through the run configuration: the graph equals the offline loop of the same scenario, and
    differs from the default run."""
    sc = Scenario(duration=1.0).with_(trajectory_y_offset=0.25, K_s=30.0, substeps=2, axial_fit="cubic")
    graph = records_from_bag(run_graph("rise_ll", sc, tmp_path, new_domain_id(), timeout=300))
    assert differences(graph, run_offline("rise_ll", sc)) == {k: 0.0 for k in FIELDS}
    default = run_offline("rise_ll", Scenario(duration=1.0))
    assert graph["eta_d"][0, 1] == 0.25 and default["eta_d"][0, 1] == 0.0
    assert not np.array_equal(graph["ll_wrench"], default["ll_wrench"])  # the fusion's fit changed


def test_baseline_does_not_subscribe_to_the_lateral_line(tmp_path):
    from ll_experiment.graph_runner import Graph
    from rosutil import Listener

    d = new_domain_id()
    with Graph(d, tmp_path) as g, Listener(d) as lis:
        g.start("ll_control", "controller_node", {"controller": "rise_baseline"})
        g.start(
            "ll_control",
            "controller_node",
            {"controller": "rise_ll"},
            name="ll_controller",
            extra=["-r", "__node:=ll_controller"],
        )
        assert lis.wait_until(lambda: len(lis.node.get_node_names()) >= 3, 20)
        lis.wait_until(lambda: lis.node.count_subscribers("/lateral_line/wrench") >= 1, 20)
        time.sleep(0.5)
        subs = dict(lis.node.get_subscriber_names_and_types_by_node("controller_node", "/"))
        assert "/odom" in subs and "/lateral_line/wrench" not in subs
        subs_ll = dict(lis.node.get_subscriber_names_and_types_by_node("ll_controller", "/"))
        assert "/lateral_line/wrench" in subs_ll


def test_graph_agrees_with_offline_on_a_loaded_machine(tmp_path):
    """Two busy loops hog both cores; lockstep keeps the numbers identical."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        bag = run_graph("rise_ll", Scenario(duration=1.5), tmp_path, new_domain_id(), timeout=300)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    graph = records_from_bag(bag)
    offline = run_offline("rise_ll", Scenario(duration=1.5))
    np.testing.assert_allclose(graph["eta"][:, :2], offline["eta"][:, :2], atol=1e-9, rtol=0)
    assert position_metrics(graph)["rms_error_m"] == pytest.approx(position_metrics(offline)["rms_error_m"], abs=1e-12)


def run_with_a_node_killed_and_restarted(tmp_path, params, victim: str, topic: str, n: int):
    """A lockstep run of recorder, fusion, controller and sim (scenario_params `params`): SIGKILL
    `victim` once the run is 1 s of sim time in, start a new one (`<victim>_2`) 2 s (wall) later,
    wait for the sim to finish and for `n` messages of `topic` in the bag, stop everything.
    Returns the bag; the logs are in tmp_path/logs."""
    import os
    import signal as sg

    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    from ll_experiment.graph_runner import Graph, wait_recorded
    from rosutil import Listener

    bag = tmp_path / "bag"
    pkg = {"fusion_node": ("ll_fusion", "fusion"), "controller_node": ("ll_control", "controller")}
    with Graph(new_domain_id(), tmp_path / "logs") as g, Listener(g.domain_id) as lis:
        # the newest tick only (depth 1): a listener that falls behind must not see old sim time
        lis.subscribe("/clock", Clock, QoSProfile(depth=1))
        g.start(
            "ll_recording",
            "recorder",
            {
                "output": str(bag),
                "topics": [f"{k}:{v}" for k, v in TOPICS.items()],
                "metadata_period": 0.2,
                "use_sim_time": True,
            },
        )
        # The sim first: it waits for the fusion and the controller, and meanwhile this listener's
        # reader matches its /clock writer; a reader that matched late saw the run only near its end
        # (seen in CI: the kill landed 4 samples before the last, so only 4 were missed).
        sim = g.start("ll_sim", "sim_node", params["sim"])
        assert lis.wait_reading("/clock", timeout=60)
        g.start("ll_fusion", "fusion_node", params["fusion"])
        g.start("ll_control", "controller_node", params["controller"])
        assert lis.wait_until(lambda: any(c.clock.sec >= 1 for c in lis.got("/clock")[-1:]), 120, period=0.01)
        killed_at = lis.got("/clock")[-1].clock.sec
        os.killpg(g.procs[victim].pid, sg.SIGKILL)
        g.procs[victim].wait(10)
        assert killed_at < 3, f"the kill came late, at {killed_at} s of sim time"
        time.sleep(2.0)
        name, key = pkg[victim]
        g.start(name, victim, params[key], name=f"{victim}_2")
        assert sim.wait(300) == 0
        wait_recorded(bag, {topic: n}, 30)
        others = [x for x in ("controller_node", "fusion_node") if x != victim]
        g.stop_all([*others, f"{victim}_2", "recorder"])
    return bag


def test_fusion_killed_and_restarted_mid_run_the_controller_falls_back_and_resumes(tmp_path):
    """SIGKILL the fusion node about 1 s into a lockstep run, start a new one 2 s (wall) later: the
    controller answers every sample (baseline law while the lateral line is gone), reports it, and
    goes back to the lateral-line law; the recording holds every command."""
    from ll_experiment.graph_runner import scenario_params, wait_for_list

    sc = Scenario(duration=20.0)
    n = 2001
    params = scenario_params(sc, "rise_ll")
    params["sim"]["wait_for"] = wait_for_list("rise_ll")
    params["controller"]["pair_timeout"] = 0.3
    bag = run_with_a_node_killed_and_restarted(tmp_path, params, "fusion_node", "/thrusters/command", n)
    counts = topic_counts(bag)
    assert counts["/thrusters/command"] == n and counts["/odom"] == n
    # A gap while no fusion ran, and the new fusion's wrenches to the end. The recorder may match
    # the new writer seconds later (seen: 4 to 450 samples), so how many of its first wrenches the
    # bag holds is not promised (docs/faults.md).
    assert counts["/lateral_line/wrench"] < n
    # what the recorder did not receive (the new fusion's first outputs, if it matched late) is
    # said, per topic, and is the fusion's only
    lost = not_received((tmp_path / "logs" / "recorder.log").read_text())
    assert set(lost) <= {"/lateral_line/wrench", "/lateral_line/wrench_with_covariance", "/diagnostics"}, lost
    from ll_recording.bag import iter_raw

    wrench_t = [t for topic, _, t, _ in iter_raw(bag) if topic == "/lateral_line/wrench"]
    assert max(wrench_t) == int(sc.duration * 1e9)
    log = (tmp_path / "logs" / "controller_node.log").read_text()
    assert "stale" in log and "rise_baseline law" in log and "fresh again" in log
    import re

    stale_t = float(re.search(r"stale at t = ([0-9.]+) s", log).group(1))
    fresh_t = float(re.search(r"fresh again at t = ([0-9.]+) s", log).group(1))
    # The new fusion rejoins once the sim and the controller have discovered it: wall-clock DDS
    # start-up and discovery (about 2 s after its start), during which the sim runs on at full
    # speed (it waits only for a fusion it knows of). Seen: 0.1 to 5.0 s of sim time; the claim
    # is that it rejoins, well before the end of the 20 s run, and answers to the end (above).
    assert 0.0 < fresh_t - stale_t < 12.0, (stale_t, fresh_t)
    # the fallback and the return are on /diagnostics (read from the recording of the run)
    ctrl = node_statuses(bag, "controller_node")
    first = next(i for i, m in enumerate(ctrl) if "fallback" in m)
    assert any(m == "ok" for m in ctrl[first:])
    rec = records_from_bag(bag)
    assert np.isfinite(rec["thrust"]).all()
    assert position_metrics(rec)["max_error_m"] < 0.2  # the fallback law kept tracking


def test_controller_killed_and_restarted_mid_run_the_sim_holds_the_thrust_and_resumes(tmp_path):
    """SIGKILL the controller about 1 s into a lockstep run, start a new one 2 s (wall) later: every
    period without a command is counted by the sim (command_timeout 0.3 s) with the last thrust
    held, the new controller answers from the next sample it sees to the end, and the vehicle
    keeps tracking."""
    import re

    from ll_experiment.graph_runner import scenario_params, wait_for_list
    from ll_recording.bag import iter_raw

    sc = Scenario(duration=8.0)
    n = 801
    params = scenario_params(sc, "rise_ll")
    params["sim"]["wait_for"] = wait_for_list("rise_ll")
    params["sim"]["command_timeout"] = 0.3
    bag = run_with_a_node_killed_and_restarted(tmp_path, params, "controller_node", "/odom", n)
    log = (tmp_path / "logs" / "sim_node.log").read_text()
    missed = int(re.search(r"finished: 801 samples, (\d+) missed", log).group(1))
    cmd_t = sorted(t for topic, _, t, _ in iter_raw(bag) if topic == "/thrusters/command")
    assert topic_counts(bag)["/odom"] == n
    # 2 s of wall time without a controller at 0.3 s per period: at least 6 periods held, each counted
    assert missed >= 6, missed
    # Every period the sim answered has its command in the bag, or the recorder says it did not
    # receive it: the recorder can match the new controller's writer after the sim has (seen in CI,
    # 2026-12-13: 155 of its first commands), and counts what it missed from the writer's sequence
    # numbers. A command may also be recorded for a period the sim had already counted as missed:
    # the killed controller's last, or the first answers of the restarted one, a cold process that
    # can take more than 0.3 s under the suite's load.
    lost = not_received((tmp_path / "logs" / "recorder.log").read_text())
    cmd_lost = lost.pop("/thrusters/command", 0)
    assert n - missed <= len(cmd_t) + cmd_lost <= n - missed + 3, (len(cmd_t), cmd_lost, n, missed)
    # what the recorder missed is the new controller's only: its command, wrench and reference
    assert set(lost) <= {"/control/wrench", "/reference", "/diagnostics"}, lost
    if cmd_lost:  # and the recording itself says so, on the recorder's /diagnostics
        assert f"/thrusters/command {cmd_lost}" in recorder_statuses(bag)[-1]
    assert max(cmd_t) == int(sc.duration * 1e9)  # the new controller answered to the end
    gap = max(b - a for a, b in zip(cmd_t, cmd_t[1:]))
    assert gap >= 6 * 10_000_000  # the recorded commands have the hole the sim counted
    rec = records_from_bag(bag)
    assert position_metrics(rec)["max_error_m"] < 0.3  # held thrust, then a fresh law: still on track


def test_recorder_killed_keeps_what_it_wrote_and_recover_bag_mends_it(tmp_path):
    import os
    import signal as sg

    from ll_experiment.graph_runner import Graph, executable, ros_env
    from ll_recording.bag import iter_raw

    dom = new_domain_id()
    sc = Scenario(duration=8.0)
    from ll_experiment.graph_runner import scenario_params, wait_for_list

    params = scenario_params(sc, "pd_ll")
    params["sim"]["wait_for"] = wait_for_list("pd_ll")
    bag = tmp_path / "bag"
    with Graph(dom, tmp_path / "logs") as g:
        g.start(
            "ll_recording",
            "recorder",
            {
                "output": str(bag),
                "topics": [f"{k}:{v}" for k, v in TOPICS.items()],
                "chunk_size": 65536,
                "use_sim_time": True,
            },
        )
        g.start("ll_fusion", "fusion_node", params["fusion"])
        g.start("ll_control", "controller_node", params["controller"])
        g.start("ll_sim", "sim_node", params["sim"])
        end = time.monotonic() + 120
        while time.monotonic() < end and (
            not (bag / "bag_0.mcap").exists() or (bag / "bag_0.mcap").stat().st_size < 400_000
        ):
            time.sleep(0.1)
        os.killpg(g.procs["recorder"].pid, sg.SIGKILL)
        g.procs["recorder"].wait(10)
    msgs = list(iter_raw(bag, allow_partial=True))  # the open chunk may be cut off
    assert len(msgs) > 1000
    odom = [t for topic, _, t, _ in msgs if topic == "/odom"]
    assert odom == [k * 10_000_000 for k in range(len(odom))]  # every sample up to the cut, none missing
    rc = subprocess.run(
        [str(executable("ll_recording", "recover_bag")), str(bag)],
        capture_output=True,
        text=True,
        env=ros_env(dom),
        timeout=60,
    )
    assert rc.returncode in (0, 1), rc.stderr  # 1: the open chunk was cut off and is reported lost
    assert ("could not keep" in rc.stderr) == (rc.returncode == 1)
    counts = topic_counts(bag)  # rosbags reads the mended bag
    assert counts["/odom"] == len(odom)


def test_a_graph_refuses_a_domain_another_graph_is_on(tmp_path):
    """Another graph's sim on the domain (its /clock and node names): the runner refuses within
    30 s with one line naming the domain, and starts nothing."""
    from ll_experiment.graph_runner import DomainBusy, Graph
    from rosutil import Listener

    d = new_domain_id()
    with Graph(d, tmp_path / "other") as other, Listener(d) as lis:
        other.start("ll_sim", "sim_node", {"duration": 5.0})  # waits for a controller: holds the domain
        assert lis.wait_until(lambda: lis.node.count_publishers("/clock") >= 1, 30)
        t0 = time.monotonic()
        with pytest.raises(DomainBusy, match=f"ROS_DOMAIN_ID {d} is in use"):
            run_graph("rise_ll", Scenario(duration=1.0), tmp_path / "run", d, timeout=60)
        assert time.monotonic() - t0 < 30.0
        assert not (tmp_path / "run" / "logs").exists()  # nothing was started


def _probe(d: int, wait: float = 3.0) -> subprocess.CompletedProcess:
    """Another runner's look at domain d (its own process: check_domain's command)."""
    from ll_experiment.graph_runner import _probe as probe_command
    from ll_experiment.graph_runner import ros_env

    return subprocess.run(probe_command(d, wait), env=ros_env(d), capture_output=True, text=True, timeout=60)


def test_a_held_domain_is_refused_to_another_runner_and_free_once_released(tmp_path):
    """scripts/reproduce holds its domain for all its graph runs (hold_domain): another runner's
    look finds it in use between the runs; this process's own look is skipped (its runs pay one 5 s
    look, not one each); once the block ends the holder has left and the domain is free again."""
    from ll_experiment.graph_runner import check_domain, hold_domain

    d = new_domain_id()
    with hold_domain(d):
        r = _probe(d)
        assert r.returncode == 1 and "other runner(s) holding it (ll_domain_holder)" in r.stdout, (r.stdout, r.stderr)
        t0 = time.monotonic()
        check_domain(d)  # held by this process: no look
        assert time.monotonic() - t0 < 0.5
    r = _probe(d)
    assert r.returncode == 0, (r.stdout, r.stderr)


def test_a_runner_killed_while_holding_its_domain_leaves_it_free(tmp_path):
    """The holder leaves with its runner however it ends: a runner process SIGKILLed inside
    hold_domain (its pipe to the holder closes; PR_SET_PDEATHSIG) leaves no holder on the domain."""
    import os
    import signal

    from ll_experiment.graph_runner import ros_env

    d = new_domain_id()
    code = (
        "import sys, time\n"
        "from ll_experiment.graph_runner import hold_domain\n"
        f"with hold_domain({d}):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(600)\n"
    )
    runner = subprocess.Popen([sys.executable, "-c", code], env=ros_env(d), stdout=subprocess.PIPE, text=True)
    try:
        assert runner.stdout.readline().strip() == "held"
        assert _probe(d).returncode == 1  # held
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(10)
        r = _probe(d, wait=1.0)  # gone at once, not after a dead participant's lease (20 s)
        assert r.returncode == 0, (r.stdout, r.stderr)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()


def test_the_completeness_check_wants_exactly_one_message_per_sample():
    from ll_experiment.graph_runner import count_mismatches

    want = {"/odom": 101, "/clock": 101}
    assert count_mismatches({"/odom": 101, "/clock": 101}, want) == []
    assert count_mismatches({"/odom": 202, "/clock": 101}, want) == ["/odom 202 of 101"]
    assert count_mismatches({"/clock": 100}, want) == ["/odom 0 of 101", "/clock 100 of 101"]


def test_a_gridded_flow_through_the_graph_equals_the_offline_loop_and_says_when_the_hull_leaves_it(tmp_path):
    """Issue 19: the sim node reads the same file (gridded.* parameters from the scenario's
    run configuration) and the graph equals the offline loop bit for bit. The grid starts at
    y = -0.3 m, so the hull's tail (heading north from the origin, 0.45 m behind it) is outside:
    outside:=hold, and the sim's diagnostics say where it left the grid."""
    from ll_sim.core.flow import DoubleGyre
    from ll_sim.flow_files import write_netcdf

    path = write_netcdf(
        DoubleGyre(),
        tmp_path / "gyre.nc",
        np.arange(-1.6, 1.6 + 1e-9, 0.1),
        np.arange(-0.3, 0.9 + 1e-9, 0.1),
        np.arange(0.0, 2.5 + 1e-9, 0.1),
    )
    sc = Scenario(duration=2.0, flow="gridded", flow_params={"file": str(path), "outside": "hold"})
    bag = run_graph("rise_ll", sc, tmp_path / "run", new_domain_id(), timeout=300)
    graph, offline = records_from_bag(bag), run_offline("rise_ll", sc)
    assert graph["t"].shape == offline["t"].shape == (201,)
    assert differences(graph, offline) == {k: 0.0 for k in FIELDS}
    said = [m for m in node_statuses(bag, "sim_node") if "left the flow's grid" in m]
    assert said and "outside:=hold" in said[0], node_statuses(bag, "sim_node")[:5]
    assert float(said[0].split("y = ")[1].split(" m")[0]) < -0.3


def test_a_gridded_flow_whose_times_do_not_cover_the_run_is_refused_by_the_sim_node(tmp_path):
    from ll_experiment.graph_runner import Graph
    from ll_sim.core.flow import DoubleGyre
    from ll_sim.flow_files import write_netcdf

    path = write_netcdf(DoubleGyre(), tmp_path / "g.nc", np.linspace(-1, 1, 5), np.linspace(-1, 1, 5), [0.0, 1.0])
    with Graph(new_domain_id(), tmp_path / "logs") as g:
        sim = g.start("ll_sim", "sim_node", {"flow": "gridded", "gridded": {"file": str(path)}, "duration": 5.0})
        assert sim.wait(60) != 0
    log = (tmp_path / "logs" / "sim_node.log").read_text()
    assert "the run spans 0 to 5 s, the file's times 0 to 1 s" in log, log


def test_outside_error_ends_the_sims_run_with_an_error_naming_the_point(tmp_path):
    """outside:=error: the first sample the hull takes outside the grid ends the run (exit 1) with
    an ERROR that names the point and the grid, not a traceback."""
    from ll_experiment.graph_runner import Graph
    from ll_sim.core.flow import DoubleGyre
    from ll_sim.flow_files import write_netcdf

    # y from -0.3 m: the hull (heading north from the origin, 0.45 m behind it) pokes out of it
    path = write_netcdf(DoubleGyre(), tmp_path / "g.nc", np.linspace(-1, 1, 11), np.linspace(-0.3, 1, 11), [0.0, 2.0])
    with Graph(new_domain_id(), tmp_path / "logs") as g:
        sim = g.start(
            "ll_sim",
            "sim_node",
            {"flow": "gridded", "gridded": {"file": str(path)}, "duration": 1.0, "mode": "realtime", "wait_for": [""]},
        )
        assert sim.wait(60) == 1
    log = (tmp_path / "logs" / "sim_node.log").read_text()
    assert "is outside the grid (x -1 to 1 m, y -0.3 to 1 m, t 0 to 2 s); outside:=hold or uniform to go on" in log, log
    assert "Traceback" not in log
