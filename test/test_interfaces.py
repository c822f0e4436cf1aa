"""One table of the graph's interfaces (ll_common.interfaces): renaming a topic there renames it in
the nodes, the recorder's list, the graph runner and the bag readers; no other file spells a topic."""

from __future__ import annotations

import ast
import subprocess
import sys

from conftest import REPO, source_env
from ll_common.interfaces import HARDWARE_TOPICS, TOPICS, VIEW_TOPICS, by_name, topic_table, typed_topics
from rosutil import new_domain_id

RENAME = """
import ll_common.interfaces as I
for t in I.TOPICS:  # every topic of the one table renamed, before anything reads it
    object.__setattr__(t, "name", ("/" if t.name.startswith("/") else "") + "renamed/" + t.name.strip("/"))
import rclpy
from ll_control.nodes.controller_node import ControllerNode
from ll_experiment.graph_runner import wait_for_list
from ll_fusion.nodes.fusion_node import FusionNode
from ll_sim.nodes.sim_node import KNOWN_TYPES, SimNode
rclpy.init()
nodes = [SimNode(), FusionNode(), ControllerNode()]
for n in nodes:
    for e in [*n.publishers, *n.subscriptions]:
        print("node", n.get_name(), e.topic_name)
print("typed", *I.typed_topics("ns"))
print("wait_for", *(w.split(":")[0] for w in wait_for_list("rise_ll")))
print("probed", *KNOWN_TYPES)
for n in nodes:
    n.destroy_node()
rclpy.shutdown()
"""
ROS_OWN = {"/rosout", "/parameter_events"}


def test_renaming_a_topic_in_the_table_renames_it_in_the_nodes_the_recorder_list_and_the_runner():
    env = source_env(ROS_DOMAIN_ID=str(new_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-c", RENAME], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = [line.split() for line in r.stdout.splitlines()]
    used = {(w[1], w[2]) for w in lines if w[0] == "node" and w[2] not in ROS_OWN}
    assert used and all("/renamed/" in topic for _, topic in used), sorted(used)
    # every topic a node of the table publishes or reads, under its new name
    nodes = {"sim_node", "fusion_node", "controller_node"}
    expected = {
        (node, "/renamed/" + t.name.strip("/"))
        for t in TOPICS
        for node in nodes
        if any(e.startswith(node) for e in t.publishers + t.subscribers)
    }
    assert expected - used == set(), sorted(expected - used)
    rows = {w[0]: w[1:] for w in lines if w[0] != "node"}
    assert rows["typed"] == [
        ("/renamed/" if t.name.startswith("/") else "/ns/renamed/") + t.name.strip("/") for t in TOPICS
    ]
    assert rows["wait_for"] and all(w.startswith(("renamed/", "/renamed/")) for w in rows["wait_for"]), rows
    assert rows["probed"] and all(w.startswith("renamed/") for w in rows["probed"]), rows


def _topic_literals(path):
    """String constants of a module that spell a topic of the table ('odom' as a frame parameter's
    default, a `*_frame` argument's default or odometry_msg's frame is a frame, not the topic)."""
    names = {t.name for t in TOPICS} | {t.resolved() for t in TOPICS}
    tree = ast.parse(path.read_text())
    frames = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Param" and len(node.args) > 1:
            first = node.args[0]
            if isinstance(first, ast.Constant) and str(first.value).endswith("_frame"):
                frames.add(id(node.args[1]))
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "odometry_msg":
            frames |= {id(a) for a in node.args}
        if isinstance(node, ast.arguments):  # a function's frame argument's default
            positional = node.posonlyargs + node.args
            pairs = list(zip(positional[len(positional) - len(node.defaults) :], node.defaults))
            pairs += [(a, d) for a, d in zip(node.kwonlyargs, node.kw_defaults) if d is not None]
            frames |= {id(d) for a, d in pairs if a.arg.endswith("_frame")}
    return [
        f"{path.relative_to(REPO)}:{node.lineno}: {node.value!r}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and node.value in names and id(node) not in frames
    ]


def test_no_file_of_the_workspace_spells_a_topic_outside_the_table():
    table = REPO / "src" / "ll_common" / "ll_common" / "interfaces.py"
    found = [hit for p in sorted(REPO.glob("src/*/*/**/*.py")) if p != table for hit in _topic_literals(p)]
    assert not found, found


def test_the_table_gives_each_topic_once_with_a_type_a_qos_and_both_ends():
    every = TOPICS + HARDWARE_TOPICS + VIEW_TOPICS  # the sim's graph, the vehicle's drivers', the viewer's
    assert len({t.name for t in every}) == len(every)
    for t in every:
        assert t.type.count("/") == 2 and "/msg/" in t.type, t
        assert t.qos in ("data", "clock", "diagnostics"), t
        assert t.publishers and t.subscribers and t.content, t
        assert by_name(t.name) is t and by_name(t.resolved()) is t
    assert typed_topics("/cephalobot/")["/cephalobot/odom"] == "nav_msgs/msg/Odometry"
    assert "/clock" in typed_topics("cephalobot") and "/diagnostics" in typed_topics("cephalobot")
    assert topic_table().count("\n") == len(every) + 1
    assert not set(HARDWARE_TOPICS) & set(TOPICS)  # a sim run's completeness checks never wait for them
    assert not set(VIEW_TOPICS) & set(TOPICS)  # nor for a viewer's


def test_a_message_filled_again_is_the_message_built_new():
    """The controller and the fusion fill one message object per topic for every sample (a new
    Odometry is ~25 us of Python): filled again with other values it equals a new one, field by
    field; a handed-over topic's publisher (the composed graphs' direct calls) gets new ones."""
    import copy

    from builtin_interfaces.msg import Time

    from ll_common.endpoints import DirectPublisher, reusable
    from ll_common.messages import odometry_msg, wrench_msg

    a = (Time(sec=3, nanosec=7), "odom", "base_link", (1.0, -2.0, 0.3), (0.1, 0.2, -0.3), -1.0, (0.01, -0.02))
    b = (Time(sec=4, nanosec=9), "odom2", "base2", (0.5, 0.25, -3.0), (0.0, -0.4, 0.2), -2.5, (0.0, 0.0))
    od = odometry_msg(*a)
    assert odometry_msg(*b, out=od) is od and od == odometry_msg(*b) and od != odometry_msg(*a)
    w = wrench_msg(a[0], "base_link", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    fresh = wrench_msg(b[0], "base2", [-1.0, 0.5, 0.0, 0.25, -7.0, 8.0])
    assert wrench_msg(b[0], "base2", [-1.0, 0.5, 0.0, 0.25, -7.0, 8.0], copy.deepcopy(w)) == fresh
    assert not reusable(DirectPublisher(object(), [])) and reusable(object())
