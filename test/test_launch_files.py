"""The launch files against the installed workspace: every node an installed executable, every file
it names there, every $(var) declared, every parameter one the node declares (also in the run
configuration it reads); the reader refuses what is outside the launch XML subset; and the launch
runner brings the letter's graph up and down as ros2 launch would."""

from __future__ import annotations

import importlib
import json
import os
import subprocess

import pytest
import yaml

from conftest import REPO
from ll_bringup.launch_xml import LaunchError, load_launch
from ll_experiment.graph_runner import installed, ros_env
from rosutil import new_domain_id

INSTALL = installed("ll_bringup").parent  # ros2_ws/install

LAUNCH_DIR = INSTALL / "ll_bringup" / "share" / "ll_bringup" / "launch"
FILES = sorted(p.name for p in (REPO / "src" / "ll_bringup" / "launch").glob("*.launch.xml"))
REQUIRED = {"replay.launch.xml": {"bag": "some/bag"}, "vehicle.launch.xml": {"port": "/dev/ttyUSB0"}}
ALWAYS = {"use_sim_time"}  # declared by rclpy for every node


def declared(pkg: str, exe: str) -> set[str]:
    return {p.name for p in importlib.import_module(f"{pkg}.nodes.{exe}").PARAMS} | ALWAYS


def flatten(tree: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in tree.items():
        out |= flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
    return out


def test_the_three_launch_files_are_installed():
    assert FILES == ["replay.launch.xml", "sim.launch.xml", "vehicle.launch.xml"]
    assert sorted(p.name for p in LAUNCH_DIR.glob("*.launch.xml")) == FILES


@pytest.mark.parametrize("record", ["", "run/bag"])
@pytest.mark.parametrize("name", FILES)
def test_launch_file_matches_the_installed_workspace(name, record):
    desc = load_launch(LAUNCH_DIR / name, {**REQUIRED.get(name, {}), "record": record})
    assert desc.used_vars <= set(desc.args), desc.used_vars - set(desc.args)
    assert ("recorder" in [n.name for n in desc.nodes]) == bool(record)
    for node in desc.nodes:
        exe = INSTALL / node.pkg / "lib" / node.pkg / node.exec
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        known = declared(node.pkg, node.exec)
        assert set(node.param_names) <= known, (node.name, set(node.param_names) - known)
        for f in (p for p in node.params if not isinstance(p, dict)):
            assert f.is_file(), f
            assert str(f).startswith(str(INSTALL)), f"{f}: not the installed file"
            tree = yaml.safe_load(f.read_text())
            sections = [v["ros__parameters"] for k, v in tree.items() if k in (f"/**/{node.name}", node.name, "/**")]
            assert sections, f"{f} has no section for {node.name}"
            for sec in sections:
                assert flatten(sec) <= known, (f.name, node.name, flatten(sec) - known)


def test_every_section_of_the_run_configuration_is_a_node_of_a_launch_file():
    cfg = yaml.safe_load((REPO / "src" / "ll_bringup" / "config" / "letter.yaml").read_text())
    names = {n.name for f in FILES for n in load_launch(LAUNCH_DIR / f, REQUIRED.get(f, {})).nodes}
    assert {k.removeprefix("/**/") for k in cfg} <= names


def test_namespace_controller_and_substitutions(tmp_path):
    desc = load_launch(LAUNCH_DIR / "sim.launch.xml", {"namespace": "cephalobot", "controller": "pd", "duration": "5"})
    assert {n.namespace for n in desc.nodes} == {"/cephalobot"}
    ctrl = next(n for n in desc.nodes if n.name == "controller_node")
    assert ctrl.params[-1] == {"controller": "pd", "use_sim_time": True}
    sim = next(n for n in desc.nodes if n.name == "sim_node")
    assert sim.params[-1]["duration"] == 5 and sim.on_exit == "shutdown"
    assert str(sim.params[0]).endswith("share/ll_bringup/config/letter.yaml")
    assert {n.namespace for n in load_launch(LAUNCH_DIR / "sim.launch.xml").nodes} == {"/"}


@pytest.mark.parametrize(
    "body, message",
    [
        ('<include file="x.launch.xml"/>', "not in the supported"),
        ('<node pkg="a" exec="b" respawn="true"/>', "unsupported attribute"),
        ('<node pkg="$(command ls)" exec="b"/>', "not in the supported subset"),
        ('<node pkg="$(var nope)" exec="b"/>', "not declared"),
        ('<arg name="x"/>', "has no default"),
        ('<node pkg="a" exec="b" if="maybe"/>', "true/false"),
    ],
)
def test_the_reader_refuses_what_it_does_not_know(tmp_path, body, message):
    f = tmp_path / "bad.launch.xml"
    f.write_text(f"<launch>{body}</launch>")
    with pytest.raises(LaunchError, match=message):
        load_launch(f)
    with pytest.raises(LaunchError, match="unknown launch argument"):
        load_launch(LAUNCH_DIR / "sim.launch.xml", {"contoller": "pd"})


@pytest.mark.ros
def test_launch_runner_runs_sim_launch_and_stops_with_the_sim(tmp_path):
    """ros2 launch's behaviour: every node started, the sim's exit (on_exit="shutdown") ends the
    launch, the others get SIGINT and exit 0, and the recording is closed and complete."""
    runner = INSTALL / "ll_bringup" / "lib" / "ll_bringup" / "launch"
    bag = tmp_path / "bag"
    r = subprocess.run(
        [
            str(runner),
            "ll_bringup",
            "sim.launch.xml",
            "duration:=1.0",
            f"record:={bag}",
            "controller:=pd",
            "namespace:=cephalobot",
            "view_port:=0",
        ],
        env=ros_env(new_domain_id()),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    for node in ("recorder", "fusion_node", "controller_node", "live_view", "sim_node"):  # each node's exit, said
        assert f"[launch] /cephalobot/{node}: exit 0" in r.stdout, r.stdout
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts.get("/cephalobot/thrusters/command") == 101 and counts.get("/cephalobot/odom") == 101, counts
    assert counts.get("/clock") == 101, counts
    # the report reads such a recording without extra flags: the law from the bag, the namespace from its topics
    from ll_experiment.report import main as report

    assert report([str(bag), "--out", str(tmp_path / "report")]) == 0
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert list(summary["controllers"]) == ["pd"] and summary["controllers"]["pd"]["rms_error_m"] > 0
    # sim.launch.xml starts live_view by default: the bag holds the scene, and the report draws it
    # (the sim starts once live_view is up and the recorder has matched its scene writer; the
    # scenes of a 1 s run are as many as live_view's own readers matched in time: at least one)
    assert counts.get("/cephalobot/scene/markers", 0) >= 1 and counts.get("/cephalobot/sim/flow", 0) == 11, counts
    assert (tmp_path / "report" / "pd" / "scene.png").stat().st_size > 10_000


def test_a_replay_publishes_every_input_of_the_nodes_it_feeds():
    """replay.launch.xml's replay publishes each topic that a node of the launch reads (the topic
    table's subscribers) and no node of the launch publishes: imu/data too, or a fresh fusion has
    no attitude."""
    from ll_common.interfaces import CLOCK, TOPICS

    desc = load_launch(LAUNCH_DIR / "replay.launch.xml", REQUIRED["replay.launch.xml"])
    nodes = {n.name for n in desc.nodes} - {"replay", "recorder"}
    (replay,) = [n for n in desc.nodes if n.name == "replay"]
    topics = next(p["topics"] for p in replay.params if isinstance(p, dict) and "topics" in p)
    replayed = set(topics if isinstance(topics, list) else topics.split(","))

    def of(names, node):
        return any(n.split(" ")[0] == node for n in names)

    needed = {
        t.resolved()
        for t in TOPICS
        if t is not CLOCK and any(of(t.subscribers, n) for n in nodes) and not any(of(t.publishers, n) for n in nodes)
    }
    assert needed == {"/imu/data", "/lateral_line/pressure", "/odom"}
    assert needed <= replayed, needed - replayed


def per_node_params(spec, pkgs: dict[str, str], also: tuple[str, ...] = ()) -> dict[str, dict]:
    """A composed process's `-p <node>:<name>:=value` arguments as {node: {name: value}}, each name
    one its node declares (or in `also`: rclpy's own, such as use_sim_time)."""
    per_node: dict[str, dict] = {name: {} for name in pkgs}
    it = iter(spec.extra_ros_args)
    for flag in it:
        assert flag == "-p"
        node, rest = next(it).split(":", 1)
        key, value = rest.split(":=", 1)
        assert key in declared(pkgs[node], node) or key in also, (node, key)
        per_node[node][key] = yaml.safe_load(value)
    return per_node


@pytest.mark.parametrize("view", ["true", "false"])
@pytest.mark.parametrize("record", ["run/bag", ""])
def test_the_composed_sim_graph_gets_each_node_the_settings_of_the_separate_ones(view, record):
    """sim.launch.xml composed:=true starts one unnamed sim_graph process in place of the sim, the
    fusion and the controller, whose `-p <node>:<name>:=value` give each node exactly the inline
    parameters the separate layout gives it (each one it declares), with the same run configuration;
    the recorder and the viewer are the same in both."""
    args = {"controller": "pd_ll", "view": view, "record": record, "duration": "5", "flow": "karman_street"}
    separate = {n.name: n for n in load_launch(LAUNCH_DIR / "sim.launch.xml", args).nodes}
    composed = {n.name: n for n in load_launch(LAUNCH_DIR / "sim.launch.xml", {**args, "composed": "true"}).nodes}
    parts = {"sim_node": "ll_sim", "fusion_node": "ll_fusion", "controller_node": "ll_control"}
    assert set(separate) - set(parts) == set(composed) - {"sim_graph"}
    for name in set(separate) - set(parts):
        assert separate[name] == composed[name], name
    graph = composed["sim_graph"]
    assert (graph.pkg, graph.exec, graph.named, graph.on_exit) == ("ll_bringup", "sim_graph", False, "shutdown")
    per_node = per_node_params(graph, parts, also=("use_sim_time",))
    for name in parts:
        spec = separate[name]
        inline = {k: v for p in spec.params if isinstance(p, dict) for k, v in p.items()}
        assert per_node[name] == inline, name
        assert [p for p in spec.params if not isinstance(p, dict)] == [
            p for p in graph.params if not isinstance(p, dict)
        ]
    assert [p for p in graph.params if isinstance(p, dict)] == []  # inline params would reach all three


def test_the_composed_vehicle_gets_each_node_the_settings_of_the_separate_ones():
    """vehicle.launch.xml composed:=true starts one unnamed process (a name would rename all three
    nodes) whose `-p <node>:<name>:=value` and run configuration give each node the parameters
    the separate layout gives it; each one a parameter that node declares."""
    args = {"port": "/dev/ttyUSB0", "controller": "pd_ll"}
    separate = load_launch(LAUNCH_DIR / "vehicle.launch.xml", args).nodes
    (composed,) = load_launch(LAUNCH_DIR / "vehicle.launch.xml", {**args, "composed": "true"}).nodes
    assert (composed.pkg, composed.exec, composed.named) == ("ll_bringup", "vehicle", False)
    assert "__node:=" not in " ".join(composed.ros_args())
    pkgs = {"module_driver": "ll_sensors", "fusion_node": "ll_fusion", "controller_node": "ll_control"}
    per_node = per_node_params(composed, pkgs)
    for spec in separate:
        inline = {k: v for p in spec.params if isinstance(p, dict) for k, v in p.items()}
        files = [p for p in spec.params if not isinstance(p, dict)]
        assert per_node[spec.name] == inline, spec.name
        assert files == [p for p in composed.params if not isinstance(p, dict)] or not files, spec.name
    assert [p for p in composed.params if isinstance(p, dict)] == []  # inline params would reach all three
    # the real-time path spins on rclpy's EventsExecutor (<env>), with real-time scheduling off
    # unless asked for (rt_priority, cpus, cpu_latency); the recorder keeps the default
    rt_off = {"LL_EXECUTOR": "events", "LL_RT_PRIORITY": "0", "LL_CPUS": "", "LL_CPU_LATENCY_US": ""}
    assert composed.env == rt_off
    assert {s.name: s.env for s in separate} == {n: rt_off for n in pkgs}
    rt_on = {"LL_EXECUTOR": "events", "LL_RT_PRIORITY": "50", "LL_CPUS": "1", "LL_CPU_LATENCY_US": "0"}
    for c in ("false", "true"):
        asked = load_launch(
            LAUNCH_DIR / "vehicle.launch.xml",
            {**args, "composed": c, "rt_priority": "50", "cpus": "1", "cpu_latency": "0"},
        )
        assert [s.env for s in asked.nodes] == [rt_on] * (1 if c == "true" else 3)
    rec = [
        s for s in load_launch(LAUNCH_DIR / "vehicle.launch.xml", {**args, "record": "r"}).nodes if s.name == "recorder"
    ]
    assert rec and rec[0].env == {}


def test_the_vehicle_launch_starts_the_thruster_driver_on_its_port_and_the_reference_at_its_start():
    """thruster_port given: a thruster_driver on it (events executor), in the separate and the
    composed layout; not given: none. reference_start reaches the controller as a float, in both."""
    args = {"port": "/dev/ttyUSB0", "reference_start": "1797000000.5"}
    assert "thruster_driver" not in [s.name for s in load_launch(LAUNCH_DIR / "vehicle.launch.xml", args).nodes]
    for composed in ("false", "true"):
        nodes = load_launch(
            LAUNCH_DIR / "vehicle.launch.xml", {**args, "thruster_port": "/dev/ttyUSB1", "composed": composed}
        ).nodes
        (drv,) = [s for s in nodes if s.name == "thruster_driver"]
        assert (drv.pkg, drv.exec) == ("ll_thrusters", "thruster_driver")
        assert {k: v for p in drv.params if isinstance(p, dict) for k, v in p.items()} == {"port": "/dev/ttyUSB1"}
        assert drv.env == {"LL_EXECUTOR": "events", "LL_RT_PRIORITY": "0", "LL_CPUS": "", "LL_CPU_LATENCY_US": ""}
    separate = load_launch(LAUNCH_DIR / "vehicle.launch.xml", args).nodes
    (ctl,) = [s for s in separate if s.name == "controller_node"]
    inline = {k: v for p in ctl.params if isinstance(p, dict) for k, v in p.items()}
    assert inline["reference_start"] == 1797000000.5
    (veh,) = load_launch(LAUNCH_DIR / "vehicle.launch.xml", {**args, "composed": "true"}).nodes
    assert "controller_node:reference_start:=1797000000.5" in veh.extra_ros_args


def test_the_lockstep_graphs_hops_spin_on_the_events_executor():
    """sim.launch.xml: the sim, fusion and controller processes (separate) get LL_EXECUTOR=events
    (the lockstep's three hops, docs/decisions.md "Executor"); the recorder keeps its own loop on
    the single-threaded executor (it fails under the EventsExecutor); live_view picks its own."""
    nodes = {n.name: n for n in load_launch(LAUNCH_DIR / "sim.launch.xml", {"record": "r"}).nodes}
    for name in ("sim_node", "fusion_node", "controller_node"):
        assert nodes[name].env == {"LL_EXECUTOR": "events"}, name
    assert nodes["recorder"].env == {} and nodes["live_view"].env == {}
