"""The live view (ll_viz): the scene's geometry and colours against the vehicle description, and
a Foxglove WebSocket client (the `websockets` package, subprotocol foxglove.sdk.v1) connected to
the live server during a lockstep run: what it decodes equals what the bag holds for the same
samples, and a viewer that comes and goes changes nothing in the recording (graph = offline, bit
for bit)."""

from __future__ import annotations

import json
import math
import re
import struct
import threading
import time

import numpy as np
import pytest

from ll_viz.core.scene import SceneBuilder, SceneConfig, diverging_rgba, frames_reach


def yaw_matrix(psi):
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quaternion(psi):
    return (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2))


def test_the_colour_map_is_blue_white_red_and_clipped():
    rgba = diverging_rgba(np.array([0.0, 50.0, -50.0, 25.0, -25.0, 1e9, -1e9, np.nan]), 50.0)
    np.testing.assert_allclose(
        rgba[:, :3],
        [[1, 1, 1], [1, 0, 0], [0, 0, 1], [1, 0.5, 0.5], [0.5, 0.5, 1], [1, 0, 0], [0, 0, 1], [0.5, 0.5, 0.5]],
        atol=1e-15,
    )
    assert np.all(rgba[:, 3] == 1.0)


@pytest.mark.parametrize(
    "psi, at", [(0.0, (0.0, 0.0, 0.0)), (math.pi / 2, (1.5, -2.0, -0.4)), (2.3, (-3.0, 0.7, -1.0))]
)
def test_the_modules_sit_at_the_vehicle_descriptions_ports_and_every_frame_reaches_odom(vehicle, psi, at):
    b = SceneBuilder(vehicle)
    assert b.frame() is None  # no pose yet: nothing to place
    assert not all(frames_reach(b.transforms(), "odom").values())  # the modules hang from base_link only
    b.set_pose(5, at, yaw_quaternion(psi))
    f = b.frame()
    ports = vehicle.port_positions()
    np.testing.assert_allclose(f.module_positions, np.asarray(at) + ports @ yaw_matrix(psi).T, atol=1e-12)
    reach = frames_reach(f.transforms, "odom")
    assert len(reach) == 1 + vehicle.n_modules and all(reach.values())
    # base_link -> module_<id> is the port's position in the vehicle YAML, the module's own frame
    by_child = {t.child: t for t in f.transforms}
    for mid, port in zip(vehicle.module_ids, ports):
        np.testing.assert_array_equal(by_child[f"module_{mid}"].translation, port)
        assert by_child[f"module_{mid}"].parent == "base_link"
    assert by_child["base_link"].parent == "odom" and by_child["base_link"].translation == tuple(at)
    # the hull's cylinder lies along base_link x: its z axis turned onto the heading
    from ll_viz.core.scene import quaternion_matrix

    np.testing.assert_allclose(
        quaternion_matrix(f.hull_orientation)[:, 2], [math.cos(psi), math.sin(psi), 0.0], atol=1e-12
    )
    assert f.hull_size == (vehicle.diameter, vehicle.diameter, vehicle.length)


def test_a_module_is_coloured_by_its_reading_less_the_hydrostatic_head(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(pressure_scale=40.0))
    b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    ports, ref = vehicle.port_positions(), vehicle.reference_position()
    head = vehicle.rho * vehicle.g * (ref[2] - ports[:, 2])  # written out: the level water column
    b.set_pressures(head + 20.0)
    np.testing.assert_allclose(b.frame().module_rgba[:, :3], np.tile([1.0, 0.5, 0.5], (vehicle.n_modules, 1)))
    valid = np.ones(vehicle.n_modules, bool)
    valid[3] = False
    b.set_pressures(head, valid)
    rgba = b.frame().module_rgba
    np.testing.assert_allclose(rgba[3, :3], [0.5, 0.5, 0.5])  # left out: grey
    np.testing.assert_allclose(np.delete(rgba, 3, 0)[:, :3], 1.0)  # the head alone: white
    with pytest.raises(ValueError, match="expected 18 readings"):
        b.set_pressures(np.zeros(12))


def test_the_force_arrows_start_at_the_hull_and_turn_with_it(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(force_scale=0.05))
    b.set_pose(1, (2.0, 1.0, -0.5), yaw_quaternion(math.pi / 2))
    b.set_force("estimated", np.array([0.0, 10.0, 0.0]))  # 10 N to port (base_link +y)
    b.set_force("true", np.array([4.0, 0.0, 0.0]))
    arrows = {a.name: a for a in b.frame().arrows}
    np.testing.assert_allclose(arrows["estimated"].start, (2.0, 1.0, -0.5))
    np.testing.assert_allclose(arrows["estimated"].end, (2.0 - 0.5, 1.0, -0.5), atol=1e-12)  # port = west heading north
    np.testing.assert_allclose(arrows["true"].end, (2.0, 1.0 + 0.2, -0.5), atol=1e-12)
    b.set_force("true", np.array([np.nan, 0.0, 0.0]))  # not drawn rather than drawn wrong
    assert [a.name for a in b.frame().arrows] == ["estimated"]


def test_the_paths_keep_their_last_points(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(path_length=5))
    for k in range(12):
        b.set_pose(k, (float(k), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        b.set_reference((float(k), 1.0, 0.0))
    f = b.frame()
    assert f.travelled[:, 0].tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert f.reference[:, 1].tolist() == [1.0] * 5
    with pytest.raises(ValueError, match="pose not usable"):
        b.set_pose(13, (np.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


# --- the live server during a run --------------------------------------------------------------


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


@pytest.mark.ros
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
    port = None
    end = time.monotonic() + 120
    while port is None and time.monotonic() < end and runner.is_alive():
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text() if log.exists() else "")
        port = int(m.group(1)) if m else None
        time.sleep(0.1)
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
            for t, data in got:
                if topic == "/scene/markers":  # made by live_view: equal once decoded (CDR padding bytes are not set)
                    assert t in held, f"{topic} at {t} ns is not in the bag"
                    decoded = [repr(store.deserialize_cdr(x, types[topic])) for x in (data, held[t])]
                    assert decoded[0] == decoded[1], f"{topic} at {t} ns differs from the bag's"
                else:  # forwarded as they came: the bag's bytes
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


def test_the_flow_view_is_the_flows_velocity_on_a_grid_about_the_hull(vehicle):
    """sim/flow: the double gyre's (u, v) at each grid point, as the flow gives it; through the
    message and back, and drawn as segments flow_scale long per m/s."""
    from ll_common.messages import flow_cloud_msg
    from ll_common.time_checks import ns_stamp
    from ll_sim.core.flow import DoubleGyre, sample_grid
    from ll_viz.nodes.live_view import flow_columns

    flow = DoubleGyre()
    X, Y, U, V = sample_grid(flow, 0.3, -0.2, 2.5, 5, 1.0)
    assert X.shape == (25,) and X.min() == pytest.approx(-0.7) and Y.max() == pytest.approx(0.8)
    s = flow.sample(X, Y, 2.5)
    np.testing.assert_array_equal(U, s.u)
    np.testing.assert_array_equal(V, s.v)
    assert np.abs(U).max() > 0.01  # a flow worth drawing
    cols = flow_columns(flow_cloud_msg(ns_stamp(7), "odom", X, Y, -1.0, U, V))
    np.testing.assert_array_equal(cols, np.column_stack([X, Y, np.full(25, -1.0), U, V]))
    b = SceneBuilder(vehicle, SceneConfig(flow_scale=2.0))
    b.set_pose(1, (0.3, -0.2, -1.0), (0.0, 0.0, 0.0, 1.0))
    b.set_flow(cols[:, :3], cols[:, 3:5])
    f = b.frame()
    np.testing.assert_allclose(f.flow_end[:, :2] - f.flow_start[:, :2], 2.0 * np.column_stack([U, V]), atol=1e-15)
    bad = cols.copy()
    bad[:, 3] = np.where(np.arange(25) == 4, np.nan, bad[:, 3])
    b.set_flow(bad[:, :3], bad[:, 3:5])
    assert b.frame().flow_start.shape == (24, 3)  # a NaN velocity is left out, not drawn


def test_the_flow_view_leaves_a_gridded_flows_outside_count_alone(tmp_path):
    """A viewer's grid that reaches past a gridded flow's edge must not count as the hull leaving it."""
    from ll_sim.core.flow import DoubleGyre, make_flow, sample_grid
    from ll_sim.flow_files import write_netcdf

    g = np.linspace(-1.0, 1.0, 21)
    path = write_netcdf(DoubleGyre(), tmp_path / "gyre.nc", g, g, np.linspace(0.0, 3.0, 31))
    flow = make_flow("gridded", file=str(path), outside="hold")
    before = flow.field.outside
    sample_grid(flow, 0.9, 0.9, 1.0, 5, 1.0)  # half the grid is past the edge
    assert flow.field.outside == before


@pytest.mark.ros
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
        port = None
        end = time.monotonic() + 60
        while port is None and time.monotonic() < end:
            m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text() if log.exists() else "")
            port = int(m.group(1)) if m else None
            time.sleep(0.1)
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
