"""The live view (ll_viz): a Foxglove WebSocket client (the `websockets` package, subprotocol
foxglove.sdk.v1) connected to the live server during a lockstep run: what it decodes equals what
the bag holds for the same samples, and a viewer that comes and goes changes nothing in the
recording (graph = offline, bit for bit); a bag served on its own timeline; bad input counted.
The scene's geometry is test_scene.py's."""

from __future__ import annotations

import json
import math
import re
import struct
import threading
import time

import numpy as np
import pytest
from test_scene import yaw_matrix

pytestmark = pytest.mark.ros

# --- the live server during a run --------------------------------------------------------------


def served_port(log, timeout: float, alive=lambda: True) -> int | None:
    """The port live_view says it serves on, from its log (it was started with port 0)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and alive():
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text() if log.exists() else "")
        if m:
            return int(m.group(1))
        time.sleep(0.1)
    return None


class FoxgloveClient:
    """A client of the Foxglove WebSocket protocol (serverInfo, advertise, subscribe, binary
    message data: opcode 1, subscription id u32, log time u64, payload)."""

    def __init__(self, url: str, topics: list[str]) -> None:
        import websockets.sync.client as wsc

        self.ws = wsc.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=20)
        self.ws.__enter__()
        self.channels: dict[str, dict] = {}
        end = time.monotonic() + 20
        while not set(topics) <= set(self.channels) and time.monotonic() < end:
            m = self.ws.recv(timeout=20)
            if isinstance(m, str):
                j = json.loads(m)
                if j["op"] == "advertise":
                    self.channels.update({c["topic"]: c for c in j["channels"]})
        self.sub_topic = {k + 1: t for k, t in enumerate(topics)}
        subs = [{"id": sid, "channelId": self.channels[t]["id"]} for sid, t in self.sub_topic.items()]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        self.got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        self.times: list[int] = []

    def read_for(self, seconds: float, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until is not None and until()):
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server went away (end of the run)
                return
            if isinstance(m, bytes) and m[0] == 1:
                sid, t = struct.unpack_from("<IQ", m, 1)
                self.got[self.sub_topic[sid]].append((t, bytes(m[13:])))
            elif isinstance(m, bytes) and m[0] == 2:  # the server's time
                self.times.append(struct.unpack_from("<Q", m, 1)[0])

    def close(self) -> None:
        self.ws.__exit__(None, None, None)


def test_a_foxglove_client_during_a_run_sees_what_the_bag_holds_and_changes_nothing(tmp_path, vehicle):
    from rosbags.typesys import Stores, get_typestore

    from ll_experiment.bag_series import records_from_bag
    from ll_experiment.compare import FIELDS, differences
    from ll_experiment.graph_runner import run_graph
    from ll_experiment.loop import run_offline
    from ll_experiment.scenario import Scenario
    from ll_recording.bag import iter_raw
    from rosutil import new_domain_id

    sc = Scenario(duration=4.0)
    result: dict = {}

    def run():
        try:
            result["bag"] = run_graph("rise_ll", sc, tmp_path, new_domain_id(), timeout=300, view=True, serve=True)
        except Exception as exc:  # said below, in the test's own thread
            result["error"] = exc

    runner = threading.Thread(target=run)
    runner.start()
    log = tmp_path / "logs" / "live_view.log"
    port = served_port(log, 120, runner.is_alive)
    assert port, "no live_view port in its log"
    topics = ["/lateral_line/pressure", "/lateral_line/wrench", "/scene/markers", "/tf"]
    # connects and subscribes mid-run (or before the first sample), leaves, and a second one comes
    a = FoxgloveClient(f"ws://127.0.0.1:{port}", topics)
    a.read_for(120.0, until=lambda: len(a.got["/lateral_line/pressure"]) >= 20)
    a.read_for(0.5)
    a.close()
    b = FoxgloveClient(f"ws://127.0.0.1:{port}", topics)
    while runner.is_alive():
        b.read_for(0.5)
    b.close()
    runner.join()
    assert "error" not in result, result.get("error")
    bag = result["bag"]

    # every message a client decoded equals the bag's of the same stamp, byte for byte and decoded
    store = get_typestore(Stores.ROS2_JAZZY)

    def scene_stamp(data: bytes) -> int:
        st = store.deserialize_cdr(data, "visualization_msgs/msg/MarkerArray").markers[0].header.stamp
        return st.sec * 1_000_000_000 + st.nanosec

    recorded: dict[str, dict[int, bytes]] = {}
    types = {}
    scene_msgs = []  # logged at the recorder's clock, which two scenes can share: a list
    for topic, msgtype, t, data in iter_raw(bag):
        recorded.setdefault(topic, {})[t] = bytes(data)
        types[topic] = msgtype
        if topic == "/scene/markers":
            scene_msgs.append(bytes(data))
    for client in (a, b):
        for topic in topics[:3]:
            got = client.got[topic]
            assert got, f"no {topic} reached the client"
            # the scene has no stamp first (a MarkerArray): the recorder logs it at its clock's time
            held = recorded[topic]
            if topic == "/scene/markers":
                held = {scene_stamp(d): d for d in scene_msgs}
            for t, data in got:  # forwarded as they came, and the scene encoded once for both: the bag's bytes
                if topic == "/scene/markers":  # live_view's own bytes; the recorder's came through DDS, which
                    # may end a payload with zeros to a multiple of 4 bytes (seen: 2373 -> 2376)
                    data = data if held.get(t) == data else data + bytes(-len(data) % 4)
                assert held.get(t) == data, f"{topic} at {t} ns differs from the bag's"
            t, data = got[-1]
            mine, theirs = store.deserialize_cdr(data, types[topic]), store.deserialize_cdr(held[t], types[topic])
            assert repr(mine) == repr(theirs)
    n = int(round(sc.duration / sc.control_period)) + 1
    assert len(a.got["/lateral_line/pressure"]) + len(b.got["/lateral_line/pressure"]) >= n // 4

    # /tf: every frame reaches odom, base_link where the odom of that stamp puts it
    t, data = b.got["/tf"][-1]
    tf = json.loads(data)["transforms"]
    parent = {x["child_frame_id"]: x["parent_frame_id"] for x in tf}
    assert set(parent) == {"base_link"} | {f"module_{m}" for m in vehicle.module_ids}
    assert all(parent[parent[c]] == "odom" for c in parent if c != "base_link") and parent["base_link"] == "odom"
    odom = store.deserialize_cdr(recorded["/odom"][t], "nav_msgs/msg/Odometry").pose.pose
    base = next(x for x in tf if x["child_frame_id"] == "base_link")
    assert [base["translation"][k] for k in "xyz"] == [odom.position.x, odom.position.y, odom.position.z]

    # the scene in the bag, read by rosbags and mcap: the modules at the description's ports
    scenes = {scene_stamp(d): d for d in scene_msgs}
    assert len(scenes) >= 10
    t = max(scenes)
    arr = store.deserialize_cdr(scenes[t], "visualization_msgs/msg/MarkerArray")
    mods = next(m for m in arr.markers if m.ns == "modules")
    pose = store.deserialize_cdr(recorded["/odom"][t], "nav_msgs/msg/Odometry").pose.pose
    q = pose.orientation
    psi = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    assert abs(q.x) < 1e-3 and abs(q.y) < 1e-3  # a level hull: the yaw alone places the ports
    at = np.array([pose.position.x, pose.position.y, pose.position.z])
    want = at + vehicle.port_positions() @ yaw_matrix(psi).T
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in mods.points], want, atol=2e-3 * vehicle.radius)
    assert mods.header.frame_id == "odom" and len(mods.colors) == vehicle.n_modules
    from mcap.reader import make_reader

    from ll_recording.bag import mcap_file

    with open(mcap_file(bag), "rb") as f:
        schemas = {s.name for s in make_reader(f).get_summary().schemas.values()}
    assert "visualization_msgs/msg/MarkerArray" in schemas

    # the report's scene figures, drawn from those scene messages: a frame and one per sim second
    from PIL import Image

    from ll_viz.render import render

    png, gif = render(bag, tmp_path / "figures")
    assert Image.open(png).size[0] > 300
    assert Image.open(gif).n_frames == int(sc.duration) + 1

    # and the run itself is the offline loop's, bit for bit: the viewers changed nothing
    assert differences(records_from_bag(bag), run_offline("rise_ll", sc)) == {k: 0.0 for k in FIELDS}


def test_bad_input_is_counted_and_the_view_goes_on(tmp_path, vehicle):
    """A zero quaternion, a cloud of 12 points and a flow view of another layout: each refused,
    counted by topic on /diagnostics, no traceback; the next good odom makes a scene."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from ll_common.messages import flow_cloud_msg
    from ll_common.time_checks import ns_stamp
    from ll_experiment.graph_runner import Graph
    from ll_sensors.cloud_msg import pressure_cloud_msg
    from ll_viz.nodes.live_view import SCENE_INPUTS
    from rosutil import Listener, counter_of, new_domain_id

    d = new_domain_id()
    with (
        Graph(d, tmp_path) as g,
        Listener(d, {"/scene/markers": MarkerArray, "/diagnostics": DiagnosticArray}) as lis,
    ):
        g.start("ll_viz", "live_view", {"serve": False, "scene_period": 0.0})
        odom = lis.publisher(Odometry, "/odom")
        pc = lis.publisher(PointCloud2, "/lateral_line/pressure")
        flow = lis.publisher(PointCloud2, "/sim/flow")
        for pub in (odom, pc, flow):
            assert lis.wait_for_subscriber(pub, "live_view")
        assert lis.wait_reading("/scene/markers")
        # without the server it reads the scene's inputs and nothing else (discovered with them)
        reads = {
            name
            for name, _ in lis.node.get_topic_names_and_types()
            if any(i.node_name == "live_view" for i in lis.node.get_subscriptions_info_by_topic(name))
        }
        scene_inputs = {t.resolved() for t in SCENE_INPUTS} | {"/clock"}  # (sim time's own reader)
        assert {"/odom", "/lateral_line/pressure", "/sim/flow"} <= reads <= scene_inputs, reads

        def od(k, w):
            o = Odometry()
            o.header.stamp, o.header.frame_id = ns_stamp(k * 10_000_000), "odom"
            o.pose.pose.orientation.w = w
            return o

        n = 12
        pc.publish(
            pressure_cloud_msg(
                ns_stamp(0),
                "base_link",
                vehicle.port_positions()[:n],
                np.zeros(n),
                np.ones(n),
                vehicle.module_ids[:n],
                None,
            )
        )
        bad_flow = flow_cloud_msg(ns_stamp(0), "odom", [0.0], [0.0], 0.0, [0.1], [0.2])
        bad_flow.fields = bad_flow.fields[:3]
        flow.publish(bad_flow)
        # The cloud and the flow are kept until an odom makes a scene, and decoded then: the node
        # takes the three topics in any order (CI: the odom before the cloud, whose refusal never
        # came), so zero-quaternion odoms go on until both kept inputs are refused, each odom
        # counted before the next is sent.
        kept = ("/lateral_line/pressure", "/sim/flow")
        sent = 0
        while sent < 10 and any(counter_of(lis, "live_view", f"refused:{t}") is None for t in kept):
            sent += 1
            odom.publish(od(sent, 0.0))  # a zero quaternion: no pose
            assert lis.wait_until(lambda k=sent: counter_of(lis, "live_view", "refused:/odom") == str(k), 10), sent
        for topic in kept:  # each decoded once, however many odoms it took
            assert counter_of(lis, "live_view", f"refused:{topic}") == "1", topic
        assert lis.got("/scene/markers") == []
        odom.publish(od(sent + 1, 1.0))
        assert lis.wait_until(lambda: len(lis.got("/scene/markers")) == 1, 10)
        assert g.alive("live_view")
    log = (tmp_path / "live_view.log").read_text()
    assert "refused" in log and "Traceback" not in log


def test_a_bag_is_served_on_its_own_timeline(tmp_path, vehicle):
    """live_view bag:=DIR: a client decodes the bag's own messages at their recorded times, the
    server's time follows the bag, and /tf places every frame from the bag's odom."""
    from ll_experiment.graph_runner import Graph, run_graph
    from ll_experiment.scenario import Scenario
    from ll_recording.bag import iter_raw
    from rosutil import new_domain_id

    bag = run_graph("pd", Scenario(duration=2.0), tmp_path / "run", new_domain_id(), timeout=300)
    recorded = {(topic, t): bytes(d) for topic, _, t, d in iter_raw(bag)}
    with Graph(new_domain_id(), tmp_path / "logs") as g:
        g.start("ll_viz", "live_view", {"bag": str(bag), "port": 0, "rate": 2.0, "loop": True})
        log = tmp_path / "logs" / "live_view.log"
        port = served_port(log, 60)
        assert port, log.read_text()
        c = FoxgloveClient(f"ws://127.0.0.1:{port}", ["/odom", "/thrusters/command", "/tf"])
        c.read_for(60.0, until=lambda: len(c.got["/tf"]) >= 25 and len(c.got["/thrusters/command"]) >= 150)
        c.close()
        assert g.alive("live_view")
        g.stop("live_view")
    assert "/scene/markers" not in {topic for topic, _ in recorded}  # a bag without a scene: made from its topics
    stamps = sorted(t for _, t in recorded)
    assert len(c.times) > 100 and all(stamps[0] <= t <= stamps[-1] for t in c.times)  # the bag's clock
    for topic in ("/odom", "/thrusters/command"):
        for t, data in c.got[topic]:
            assert recorded.get((topic, t)) == data, f"{topic} at {t} ns is not the bag's"
    for t, data in c.got["/tf"]:
        tf = {x["child_frame_id"]: x for x in json.loads(data)["transforms"]}
        odom = recorded[("/odom", t)]
        from rosbags.typesys import Stores, get_typestore

        pos = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(odom, "nav_msgs/msg/Odometry").pose.pose.position
        assert [tf["base_link"]["translation"][k] for k in "xyz"] == [pos.x, pos.y, pos.z]
        assert len(tf) == 1 + vehicle.n_modules
