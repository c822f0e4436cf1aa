"""live_view: the run as a viewer sees it, live (docs/viewing.md).

- scene:=true publishes scene/markers (visualization_msgs/MarkerArray, every marker in odom) from
  odom, the pressure cloud, the two wrenches and the reference, every `scene_period` of their
  stamps: the recorder records it, and any ROS viewer draws it.
- serve:=true runs a Foxglove WebSocket server (foxglove-sdk) on host:port that forwards every
  topic of the graph as it came (ROS 2 CDR, schema `ros2msg`: Foxglove and Lichtblick decode them
  without a plug-in), the scene, and the frames (odom -> base_link -> module_<id>) as Foxglove
  FrameTransforms on /tf; on sim time it broadcasts /clock as the server's time. A viewer that
  connects or leaves changes nothing in the graph: the node only reads the topics.

From a bag (bag:=DIR): the same server and scene, on the bag's timeline (`rate` times real time,
`loop` to start again at the end): every recorded topic as it was recorded, the scene made from
the bag's topics where the bag holds none, and /tf; the server's time is the bag's."""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from ll_common import cdr
from ll_common.diagnostics import OK, WARN, Diagnostics, LogThrottle
from ll_common.endpoints import publisher
from ll_common.interfaces import (
    CLOCK,
    LL_WRENCH,
    ODOM,
    PRESSURE,
    REFERENCE,
    SCENE,
    SIM_FLOW,
    TOPICS,
    TRUE_WRENCH,
    VIEW_TOPICS,
    by_name,
)
from ll_common.messages import FLOW_FIELDS, message_class
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, ParameterError, declare, params_of, vehicle_from_param
from ll_common.qos import SUBSCRIBER_QOS
from ll_recording.bag import leading_stamp_ns, message_definition
from ll_sensors.core import cloud
from ll_viz.core.scene import SceneBuilder, SceneConfig
from ll_viz.markers import FRAME_TRANSFORMS_SCHEMA, frame_transforms_json, scene_markers

PARAMS = [
    Param("serve", True, "run the Foxglove WebSocket server (foxglove-sdk)"),
    Param("host", "127.0.0.1", "address the server listens on (0.0.0.0: every interface)"),
    Param("port", 8765, "the server's TCP port; 0: a free one, said in the log and on /diagnostics", lo=0, hi=65535),
    Param("scene", True, "publish scene/markers (visualization_msgs/MarkerArray) for the recorder and ROS viewers"),
    Param("scene_period", 0.1, "one scene per this much of the stamps [s]; 0: one per odom sample", lo=0.0, hi=60.0),
    Param(
        "topics",
        [""],
        "topics the server forwards as they come (names of ll_common.interfaces); empty: every topic of the graph",
    ),
    Param("bag", "", "a rosbag2 directory to serve on its own timeline instead of the live topics"),
    Param("rate", 1.0, "bag:=DIR: playback speed as a multiple of real time", lo=1e-3, hi=1000.0),
    Param("loop", False, "bag:=DIR: start again at the end (else the node exits when the bag is served)"),
    Param("base_frame", "base_link", "the vehicle's body frame (REP-103)"),
    Param("odom_frame", "odom", "the world-fixed frame (REP-105)"),
    VEHICLE_CONFIG,
    *params_of(SceneConfig),
]

# The scene's inputs and what each sets.
SCENE_INPUTS = (ODOM, PRESSURE, LL_WRENCH, TRUE_WRENCH, REFERENCE, SIM_FLOW)


def flow_columns(msg) -> np.ndarray:
    """sim/flow's points as (k, 5) columns FLOW_FIELDS; a cloud of another layout is refused."""
    fields = [(f.name, f.offset, f.datatype) for f in msg.fields]
    want = [(n, 8 * k, 8) for k, n in enumerate(FLOW_FIELDS)]  # 8: PointField.FLOAT64
    if fields != want or msg.point_step != 8 * len(FLOW_FIELDS) or msg.is_bigendian:
        raise ValueError(f"sim/flow: fields {fields} are not {want}")
    n = msg.width * msg.height
    if len(msg.data) != n * msg.point_step:
        raise ValueError(f"sim/flow: {len(msg.data)} bytes for {n} points")
    return np.frombuffer(bytes(msg.data), dtype="<f8").reshape(n, len(FLOW_FIELDS))


class LiveView(Node):
    def __init__(self) -> None:
        super().__init__("live_view")
        self.diag = Diagnostics(self)
        self.log_ok = LogThrottle()
        p = self.p = declare(self, PARAMS)
        self.vehicle = vehicle_from_param(p.vehicle_config)
        names = [t for t in p.topics if t]
        try:
            forwarded = [by_name(t) for t in names] if names else [*TOPICS, SIM_FLOW]
        except KeyError as exc:
            raise ParameterError(f"parameter 'topics': {exc.args[0]}") from None
        config = SceneConfig(**{f: getattr(p, f) for f in SceneConfig.__dataclass_fields__})
        self.scene = SceneBuilder(self.vehicle, config, p.base_frame, p.odom_frame)
        self.scene_pub = publisher(self, SCENE) if p.scene else None
        self._last_scene_ns: int | None = None
        self.pending: dict = {}  # scene inputs kept until the next scene (_take)
        self.server = None
        self.channels: dict[str, object] = {}
        self.tf_channel = None
        if p.bag:
            self._load_bag(p.bag)
            forwarded = []
        if p.serve:
            self._start_server(forwarded)
        self.subs = []
        if p.bag:
            self.run = self._serve_bag  # main_for runs it instead of spinning
            return
        # serve:=false: the scene's inputs only (every other topic would be delivered to no use,
        # a DDS delivery per message to this process and to its writers, on a CPU-bound lockstep)
        wanted = {t.resolved(self.get_namespace()) for t in forwarded} if self.server is not None else set()
        if p.scene or p.serve:
            wanted |= {t.resolved(self.get_namespace()) for t in SCENE_INPUTS}
        wanted.discard(SCENE.resolved(self.get_namespace()))
        for topic in TOPICS + VIEW_TOPICS:
            name = topic.resolved(self.get_namespace())
            if name in wanted:
                self.subs.append(
                    self.create_subscription(
                        message_class(topic.type),
                        topic.name,
                        lambda data, topic=topic: self.on_message(topic, data),
                        SUBSCRIBER_QOS[topic.qos],
                        raw=True,
                    )
                )
        self.diag.set(OK, f"viewing{f' on ws://{p.host}:{self.port}' if self.server else ''}", force=True)

    # --- the server -----------------------------------------------------------------------
    def _start_server(self, forwarded) -> None:
        import foxglove
        from foxglove import Capability, Channel, Schema

        try:
            self.server = foxglove.start_server(
                name="cephalobot", host=self.p.host, port=self.p.port, capabilities=[Capability.Time]
            )
        except Exception as exc:
            raise ParameterError(f"parameter 'port': cannot serve on {self.p.host}:{self.p.port}: {exc}") from None
        self.port = self.server.port
        self.get_logger().info(f"Foxglove WebSocket server on ws://{self.p.host}:{self.port}")
        self.diag.counters["port"] = self.port
        shown = {t.resolved(self.get_namespace()): t.type for t in forwarded}
        if self.p.bag:
            shown = dict(self.bag_types)
        if self.p.scene:
            shown.setdefault(SCENE.resolved(self.get_namespace()), SCENE.type)
        for name, msgtype in shown.items():
            text, _ = message_definition(msgtype)
            self.channels[name] = Channel(
                name,
                message_encoding="cdr",
                schema=Schema(name=msgtype, encoding="ros2msg", data=text.encode()),
            )
        self.tf_channel = Channel(
            "/tf",
            message_encoding="json",
            schema=Schema(name="foxglove.FrameTransforms", encoding="jsonschema", data=FRAME_TRANSFORMS_SCHEMA),
        )

    # --- a bag ----------------------------------------------------------------------------
    def _load_bag(self, path: str) -> None:
        from pathlib import Path

        from ll_recording.bag import DamagedBag, iter_raw

        try:
            msgs = list(iter_raw(Path(path)))
        except (OSError, DamagedBag, ValueError) as exc:
            raise ParameterError(f"parameter 'bag': {exc}") from None
        if not msgs:
            raise ParameterError(f"parameter 'bag': {path} holds no message")
        msgs.sort(key=lambda m: m[2])  # the timeline: log time (file order is per chunk)
        self.bag_msgs = msgs
        self.bag_types = {topic: msgtype for topic, msgtype, _, _ in msgs}
        self.bag_has_scene = SCENE.resolved(self.get_namespace()) in self.bag_types
        by_name = {t.resolved(self.get_namespace()): t for t in TOPICS + VIEW_TOPICS}
        self.bag_topics = {name: by_name.get(name) for name in self.bag_types}

    def _serve_bag(self, executor) -> int:
        import time

        p = self.p
        self.diag.set(OK, f"serving {p.bag} at {p.rate}x", force=True)
        while True:
            t0, w0 = self.bag_msgs[0][2], time.monotonic()
            for name, _, t_ns, data in self.bag_msgs:
                due = w0 + (t_ns - t0) * 1e-9 / p.rate
                while True:
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    executor.spin_once(timeout_sec=min(left, 0.05))
                data = bytes(data)
                if self.server is not None:
                    self._log(name, data, t_ns)
                    self.server.broadcast_time(t_ns)
                topic = self.bag_topics.get(name)
                if topic in SCENE_INPUTS:
                    self._take(topic, data, t_ns)
            if not p.loop:
                self.get_logger().info(f"served {len(self.bag_msgs)} messages of {p.bag}")
                return 0
            self.scene = SceneBuilder(self.vehicle, self.scene.config, p.base_frame, p.odom_frame)
            self._last_scene_ns, self.pending = None, {}

    def _log(self, name: str, data: bytes, t_ns: int) -> None:
        ch = self.channels.get(name)
        if ch is not None:
            ch.log(data, log_time=t_ns)

    # --- the topics -----------------------------------------------------------------------
    def on_message(self, topic, data: bytes) -> None:
        name = topic.resolved(self.get_namespace())
        t_ns = leading_stamp_ns(data)
        if t_ns is None:  # no stamp first (diagnostics' header has one; a few types have none)
            t_ns = self.get_clock().now().nanoseconds
        if self.server is not None:
            self._log(name, data, t_ns)
            if topic is CLOCK:
                self.server.broadcast_time(t_ns)
        if topic in SCENE_INPUTS:
            self._take(topic, data, t_ns)

    def _take(self, topic, data: bytes, t_ns: int) -> None:
        """A scene input: the latest of each kept as it came; when an odom makes a scene due (every
        scene_period of the stamps), the kept ones and the odom are decoded and the scene made.
        Decoding only then keeps the view's cost to the graph small."""
        if topic is not ODOM:
            self.pending[topic] = data
            return
        last = self._last_scene_ns
        if last is not None and 0 <= t_ns - last < int(round(self.p.scene_period * 1e9)):
            return
        ok = True
        for t, raw in [*self.pending.items(), (ODOM, data)]:
            name = t.resolved(self.get_namespace())
            try:
                self._scene_input(t, deserialize_message(raw, message_class(t.type)), t_ns)
            except Exception as exc:  # noqa: BLE001 - a bad input (or bytes rclpy cannot decode): said, counted, the scene keeps the last good one
                ok = ok and t is not ODOM
                self.diag.count(f"refused:{name}")
                if self.log_ok(f"refused:{name}", 5.0):
                    self.get_logger().warning(f"{name} refused: {exc}")
                self.diag.set(WARN, f"{name} refused: {exc}")
        self.pending.clear()
        if ok:
            self._last_scene_ns = t_ns
            self._publish_scene(t_ns)

    def _scene_input(self, topic, msg, t_ns: int) -> None:
        s = self.scene
        if topic is ODOM:
            pos, q = msg.pose.pose.position, msg.pose.pose.orientation
            s.set_pose(t_ns, (pos.x, pos.y, pos.z), (q.x, q.y, q.z, q.w))
        elif topic is REFERENCE:
            pos = msg.pose.pose.position
            s.set_reference((pos.x, pos.y, pos.z))
        elif topic is SIM_FLOW:
            cols = flow_columns(msg)
            s.set_flow(cols[:, :3], cols[:, 3:5])
        elif topic is PRESSURE:
            pc = cloud.unpack_msg(msg)  # a CloudError is a ValueError
            index = {int(m): i for i, m in enumerate(pc.module_id)}
            order = [index.get(int(m)) for m in self.vehicle.module_ids]
            if None in order or len(index) != len(order):
                raise ValueError(f"modules {sorted(index)} are not the vehicle YAML's")
            readings = pc.differential_pressure[order]
            s.set_pressures(readings, (pc.status[order] == 0) & np.isfinite(readings))
        else:
            f = msg.wrench.force
            s.set_force("estimated" if topic is LL_WRENCH else "true", np.array([f.x, f.y, f.z]))

    def _publish_scene(self, t_ns: int) -> None:
        frame = self.scene.frame()
        if frame is None:
            return
        if (self.scene_pub is not None or self.server is not None) and not getattr(self, "bag_has_scene", False):
            # encoded from the frame's arrays (ll_common.cdr): rclpy's conversion of a message of
            # hundreds of Point objects was the viewer's largest cost (docs/benchmarks.md)
            data = cdr.marker_array(scene_markers(frame, self.p.odom_frame, self.scene.config.module_diameter))
            if self.scene_pub is not None:
                self.scene_pub.publish(data)
            if self.server is not None:
                self._log(SCENE.resolved(self.get_namespace()), data, t_ns)
        if self.tf_channel is not None:
            self.tf_channel.log(frame_transforms_json(frame.transforms, t_ns), log_time=t_ns)
        self.diag.count("scenes")
        if self.diag.level != OK and self.log_ok("recovered", 1.0):
            self.diag.set(OK, "viewing")

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None


def main(args: list[str] | None = None) -> int:
    import os

    # rclpy's EventsExecutor unless told otherwise: the single-threaded one rebuilds its wait set
    # for every message (docs/benchmarks.md), which a viewer of every topic pays a hundred times a
    # sample; live_view needs no guard condition, which the EventsExecutor lacks
    os.environ.setdefault("LL_EXECUTOR", "events")
    return main_for("live_view", LiveView, args)


if __name__ == "__main__":
    raise SystemExit(main())
