"""The graph's interfaces, written once: every topic's name, type, QoS, who publishes it, who
subscribes, and what it carries. The nodes create their publishers and subscriptions from it
(ll_common.endpoints), the graph runner and the recorder take their typed topic list from it, the
bag readers and checks their topic names, and the docs' topic table is generated from it
(`python -m ll_devtools.docs`). Pure: no rclpy.

Names are relative (a pushed namespace moves them) except /clock and /diagnostics, which stay global."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # 'pkg/msg/Type'
    qos: str  # a profile of ll_common.qos: 'data', 'clock' or 'diagnostics'
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    content: str

    @property
    def msg(self) -> str:
        """'pkg/Type', as the docs write it."""
        pkg, _, name = self.type.split("/")
        return f"{pkg}/{name}"

    def resolved(self, namespace: str = "") -> str:
        """The absolute name under a pushed namespace ('' for the root)."""
        if self.name.startswith("/"):
            return self.name
        ns = namespace.strip("/")
        return f"/{ns}/{self.name}" if ns else f"/{self.name}"


CLOCK = Topic(
    "/clock",
    "rosgraph_msgs/msg/Clock",
    "clock",
    ("sim_node", "replay"),
    ("every node on sim time", "recorder"),
    "sim time, every control period (10 ms), before that period's data",
)
IMU = Topic(
    "imu/data",
    "sensor_msgs/msg/Imu",
    "data",
    ("sim_node (on the vehicle: its IMU driver)", "replay"),
    ("fusion_node", "recorder"),
    "REP-145: `orientation` of base_link in a z-up world frame (the fusion uses its roll and pitch only, so the "
    "world frame's yaw reference does not matter), `angular_velocity` in base_link (rad/s), no linear acceleration "
    "(`linear_acceleration_covariance[0] = -1`); `header.frame_id` base_link, stamp = the sample time; published "
    "before the pressure cloud of the same stamp. An IMU mounted off base_link needs its orientation turned into "
    "base_link's by its driver: the fusion refuses another frame",
)
PRESSURE = Topic(
    "lateral_line/pressure",
    "sensor_msgs/msg/PointCloud2",
    "data",
    ("sim_node or module_driver", "replay"),
    ("fusion_node", "recorder"),
    "one point per module, in the order of the vehicle YAML: `x, y, z` port position in base_link (m, float64), "
    "`differential_pressure` (Pa, float64, port minus reference, hydrostatic head included), `variance` (Pa^2, "
    "float64), `module_id` (uint16), `status` (uint8: 0 ok, 1 saturated, 2 invalid); `header.frame_id` base_link, "
    "stamp = sample time",
)
ODOM = Topic(
    "odom",
    "nav_msgs/msg/Odometry",
    "data",
    ("sim_node (on the vehicle: its navigation)", "replay"),
    ("controller_node", "recorder"),
    "pose in `odom` (z = -depth, orientation with the sim's roll and pitch), twist in `base_link` "
    "(`child_frame_id`; the planar model's u, v, r)",
)
TRUE_WRENCH = Topic(
    "sim/true_wrench",
    "geometry_msgs/msg/WrenchStamped",
    "data",
    ("sim_node",),
    ("recorder",),
    "ground truth: the hydrodynamic wrench on the hull (the pressure integral in sway/yaw, the axial model in "
    "surge), base_link, N and N m",
)
LL_WRENCH = Topic(
    "lateral_line/wrench",
    "geometry_msgs/msg/WrenchStamped",
    "data",
    ("fusion_node",),
    ("controller_node", "sim_node (lockstep)", "recorder"),
    "estimated hydrodynamic force and moment *on* the hull, base_link, stamp = the pressure sample's; force.x and "
    "torque.x are 0 (not sensed)",
)
LL_WRENCH_COV = Topic(
    "lateral_line/wrench_with_covariance",
    "geometry_msgs/msg/AccelWithCovarianceStamped",
    "data",
    ("fusion_node",),
    ("recorder",),
    "the same wrench with its 6x6 covariance (common_interfaces has no WrenchWithCovariance): `accel.linear` = "
    "force (N), `accel.angular` = torque (N m), covariance in N^2, N^2 m, N^2 m^2; surge and roll get "
    "`unobserved_variance` (1e6), and so do heave (no valid ring station) and pitch (fewer than two)",
)
COMMAND = Topic(
    "thrusters/command",
    "sensor_msgs/msg/JointState",
    "data",
    ("controller_node",),
    ("sim_node (on the vehicle: thruster_driver)", "recorder"),
    "`effort` in N, `name` in the fixed order `propeller, vrt_bow_port, vrt_bow_starboard, vrt_stern_port, "
    "vrt_stern_starboard`; propeller +-10 N, each VRT 0..10 N (it pushes one way: `vrt_bow_port` pushes the bow "
    "to port, +y); stamp = the odom sample it answers",
)
CONTROL_WRENCH = Topic(
    "control/wrench",
    "geometry_msgs/msg/WrenchStamped",
    "data",
    ("controller_node",),
    ("recorder",),
    "body wrench requested [X, Y, N], before allocation",
)
REFERENCE = Topic(
    "reference",
    "nav_msgs/msg/Odometry",
    "data",
    ("controller_node",),
    ("recorder",),
    "eta_d as the pose (odom), nu_d as the twist (base_link)",
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    "diagnostic_msgs/msg/DiagnosticArray",
    "diagnostics",
    ("every node",),
    ("recorder", "sim_node and replay (wait_for_recorder)"),
    "level, message and counters (missed commands, dropped or invalid samples, fits without modules, saturation)",
)

THRUSTER_STATE = Topic(
    "thrusters/state",
    "sensor_msgs/msg/JointState",
    "data",
    ("thruster_driver",),
    ("recorder",),
    "the thruster electronics' telemetry, SI, per thruster in the command's order: `velocity` the shaft speed "
    "[rad/s], `effort` the thrust that speed gives through the calibration [N], `position` unused (empty); "
    "on the vehicle only",
)

SCENE = Topic(
    "scene/markers",
    "visualization_msgs/msg/MarkerArray",
    "data",
    ("live_view (scene:=true)",),
    ("recorder", "ROS viewers"),
    "the scene, every `scene_period` of the stamps, each marker in `odom`: the hull (`hull` cylinder), the "
    "modules coloured by their dynamic pressure (`modules` sphere list, the vehicle YAML's order; blue -, white 0, "
    "red + `pressure_scale`), the estimated (id 0) and true (id 1) force as `wrench` arrows from base_link's "
    "origin, the travelled (id 0) and reference (id 1) `path` (docs/viewing.md)",
)

SIM_FLOW = Topic(
    "sim/flow",
    "sensor_msgs/msg/PointCloud2",
    "data",
    ("sim_node (flow_view_period > 0)",),
    ("live_view", "recorder"),
    "the background flow on a square grid about the hull, every `flow_view_period` of sim time (sim only): "
    "`x, y, z` in `odom` (m, float64; z the hull's), `u, v` the water's velocity along odom's x and y (m/s, "
    "float64); live_view draws it as arrows",
)

# Every topic of the graph, in the docs' order.
TOPICS: tuple[Topic, ...] = (
    CLOCK,
    PRESSURE,
    IMU,
    ODOM,
    TRUE_WRENCH,
    LL_WRENCH,
    LL_WRENCH_COV,
    CONTROL_WRENCH,
    COMMAND,
    REFERENCE,
    DIAGNOSTICS,
)


# Topics of the vehicle's hardware drivers only (not in the sim's graph, its runs and their checks).
HARDWARE_TOPICS: tuple[Topic, ...] = (THRUSTER_STATE,)

# Topics of the viewer (ll_viz's live_view): recorded when it runs, never waited for.
VIEW_TOPICS: tuple[Topic, ...] = (SIM_FLOW, SCENE)

# The graph's node names (each node's default name; a launch file may rename one).
NODE_NAMES = (
    "sim_node",
    "fusion_node",
    "controller_node",
    "module_driver",
    "thruster_driver",
    "recorder",
    "replay",
    "live_view",
)


def typed_topics(namespace: str = "") -> dict[str, str]:
    """{absolute name: 'pkg/msg/Type'} of every topic, under a pushed namespace (the recorder's list)."""
    return {t.resolved(namespace): t.type for t in TOPICS}


def by_name(name: str) -> Topic:
    """The topic of a relative or absolute name of the root namespace."""
    for t in TOPICS + HARDWARE_TOPICS + VIEW_TOPICS:
        if name in (t.name, t.resolved()):
            return t
    raise KeyError(f"'{name}' is not a topic of the graph (ll_common.interfaces.TOPICS)")


def topic_table() -> str:
    """The docs' topic table (Markdown)."""
    rows = ["| topic | type | QoS | published by | subscribed by | content |", "|---|---|---|---|---|---|"]
    for t in TOPICS + HARDWARE_TOPICS + VIEW_TOPICS:
        rows.append(
            f"| `{t.name}` | {t.msg} | {t.qos} | {', '.join(t.publishers)} | {', '.join(t.subscribers)} | {t.content} |"
        )
    return "\n".join(rows)
