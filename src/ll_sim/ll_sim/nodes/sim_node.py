"""sim_node: the simulated CephaloBot. Publishes /clock, the 18 differential pressures, the vehicle
state (odom, and its attitude on imu/data) and the true hydrodynamic wrench; applies thrusters/command.

lockstep (default): sample k is published, then the sim waits (command_timeout, wall time) for the
thrusters/command stamped with sample k, and (fusion_timeout) for the fusion's lateral_line/wrench of
sample k while a fusion node publishes one (wait_for_fusion: the fusion is recorded in every run,
also where the controller does not use it, and a restarted fusion must catch up), before it
advances one control period; a missed command is counted, reported and the last thrust held, so
the run's numbers never depend on machine load.
realtime: a wall-clock timer advances the sim every control period; a command that has not arrived
by then is a deadline miss (counted; the last thrust is held).
hil: the hardware-in-the-loop bench. The physics runs on the wall clock and reaches the vehicle stack
(vehicle.launch.xml) only through two emulated buses (ll_sim.hil_buses): the readings go out as
module-bus frames on module_link, the thrust comes back from the thruster-bus emulator's spun-up
thrust on thruster_link. It publishes what the vehicle's navigation would (odom, imu/data) and the
true wrench, stamped with the wall clock; no /clock and no cloud (the module driver publishes it).
Until start_stamp the vehicle is held at its initial state (on the bench's cradle: the stack starts,
the thruster driver is armed); from start_stamp on, t = stamp - start_stamp.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ll_common.delivery import drain
from ll_common.diagnostics import ERROR, OK, WARN, Diagnostics, LogThrottle, RecorderWatch
from ll_common.endpoints import COMPOSITION, publisher, publishes_bytes, subscription
from ll_common.interfaces import CLOCK, COMMAND, IMU, LL_WRENCH, ODOM, PRESSURE, SIM_FLOW, TOPICS, TRUE_WRENCH
from ll_common.messages import flow_cloud_msg, imu_msg, message_class, odometry_msg, wrench_msg
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, ParameterError, declare, params_of, vehicle_from_param
from ll_common.qos import LIVELINESS_LEASE, PROBE_QOS
from ll_common.time_checks import ns_stamp, stamp_ns, watch_clock
from ll_description.core.settings import build
from ll_sensors.cloud_msg import pressure_cloud_msg
from ll_sim.core.flow import FLOWS, flow_choices, flow_parameters, make_flow, sample_grid
from ll_sim.core.gridded import OutsideGrid
from ll_sim.core.simulator import SimConfig, Simulator

# The graph's topics whose publishers (other nodes) the sim waits for, typed, so that their probes
# exist from the start (a probe created after its writer died would never see it alive or dead).
# Other wait_for topics count discovered publishers; the sim's own are not probed (a reader does not
# see the liveliness of a writer of its own participant).
KNOWN_TYPES = {t.name: t.type for t in TOPICS if t.qos == "data" and not t.publishers[0].startswith("sim_node")}

PARAMS = [
    VEHICLE_CONFIG,
    Param("flow", "double_gyre", "background flow (ll_sim.core.flow.FLOWS)", choices=tuple(FLOWS)),
    # Each registered flow's own fields, as '<flow>.<field>' (only the selected flow's are used).
    *[
        Param(
            f"{name}.{field}",
            default if isinstance(default, str) else float(default),
            f"{name}: {doc}",
            lo=lo,
            hi=hi,
            choices=flow_choices(name, field),
        )
        for name in FLOWS
        for field, default, doc, lo, hi in flow_parameters(name)
    ],
    *params_of(SimConfig),
    Param("duration", 60.0, "simulated seconds, then the node exits; 0: run until stopped", lo=0.0, hi=1e7),
    Param(
        "mode",
        "lockstep",
        "lockstep: wait for each command; realtime: pace to the wall clock; hil: the hardware-in-the-loop "
        "bench (the two emulated buses, the wall clock)",
        choices=("lockstep", "realtime", "hil"),
    ),
    Param("module_link", "", "hil: the module bus's pty symlink to create (module_driver's port)"),
    Param("thruster_link", "", "hil: the thruster bus's pty symlink to create (thruster_driver's port)"),
    Param("esc_timeout", 0.25, "hil: the emulated thruster electronics' own timeout [s, monotonic]", lo=1e-3, hi=10.0),
    Param(
        "start_stamp",
        0.0,
        "hil: the wall-clock stamp [s] of the run's t = 0 (the controller's reference_start); the vehicle is "
        "held at its initial state before it",
        lo=0.0,
        hi=1e10,
    ),
    Param("calibration", "", "hil: the module calibration YAML the frames are encoded with; empty: the installed one"),
    Param("thruster_log", "", "hil: JSON lines of every command frame the thruster bus received; empty: none"),
    Param(
        "command_timeout",
        5.0,
        "lockstep: wall seconds to wait for the command of a period before holding the last",
        lo=1e-3,
        hi=3600.0,
    ),
    Param(
        "wait_for_fusion",
        True,
        "lockstep: also wait for the lateral_line/wrench of each sample while a fusion node publishes it, so that "
        "the fusion (recorded in every run, used or not) never falls behind and a restarted one rejoins",
    ),
    Param(
        "fusion_timeout",
        1.0,
        "lockstep: wall seconds to wait for a sample's lateral_line/wrench before going on (counted)",
        lo=1e-3,
        hi=3600.0,
    ),
    Param(
        "drain_timeout",
        60.0,
        "wall seconds to wait at the end until every reader has acknowledged every sample (a stalled "
        "recorder catching up) before the node exits",
        lo=0.0,
        hi=3600.0,
    ),
    Param(
        "startup_timeout", 60.0, "wall seconds to wait for the graph in wait_for before giving up", lo=0.0, hi=3600.0
    ),
    Param(
        "wait_for",
        [f"{COMMAND.name}:1:0"],
        "before starting, wait until each 'topic:min_publishers:min_subscribers' holds (graph readiness; "
        "publishers of the graph's own topics count while alive); ['']: wait for nothing",
    ),
    Param("settle_time", 0.5, "wall seconds to wait after the graph is ready (endpoint matching)", lo=0.0, hi=60.0),
    Param(
        "wait_for_recorder",
        "",
        "before starting, also wait until the recorder of this node name reports on /diagnostics that its "
        "reader matched the wait_for publishers and this node's own of each topic it records (its own side "
        "of the match: a writer's samples sent before that are lost to it); '': do not wait",
    ),
    Param(
        "imu_variance",
        1e-8,
        "orientation and angular-velocity variance written into imu/data [rad^2, (rad/s)^2] (the sim's are exact)",
        lo=0.0,
        hi=1.0,
    ),
    Param("odom_frame", "odom", "frame of the pose"),
    Param("base_frame", "base_link", "frame of the twist, the pressure ports and the wrench"),
    Param(
        "flow_view_period",
        0.0,
        "publish sim/flow (the flow on a grid about the hull, for live_view) every this much sim time [s]; 0: off",
        lo=0.0,
        hi=3600.0,
    ),
    Param("flow_view_points", 9, "sim/flow: grid points per side", lo=2, hi=100),
    Param("flow_view_extent", 1.5, "sim/flow: the grid's half-width about the hull [m]", lo=1e-3, hi=1e4),
]


DIRECT_SERVE_EVERY = 10  # samples between two servings of the executor when direct calls answer each sample


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("sim_node")
        self.diag = Diagnostics(self)
        self.log_ok = LogThrottle()  # no rclpy logger call per sample
        self.diag.now = lambda: ns_stamp(self.sim.t_ns if hasattr(self, "sim") else 0)  # the sim is the clock
        p = self.p = declare(self, PARAMS)
        if self.get_parameter("use_sim_time").value:
            raise ParameterError("parameter 'use_sim_time': the sim is the clock; run it with use_sim_time false")
        self.vehicle = vehicle_from_param(p.vehicle_config)
        self.wait_for = []
        for item in p.wait_for:
            if not item:  # [''] (ROS has no empty string array on the command line): nothing to wait for
                continue
            parts = item.split(":")
            if len(parts) != 3 or not parts[1].isdigit() or not parts[2].isdigit():
                raise ParameterError(f"parameter 'wait_for': '{item}' is not 'topic:min_publishers:min_subscribers'")
            self.wait_for.append((parts[0], int(parts[1]), int(parts[2])))
        try:
            flow = make_flow(p.flow, **{f: vars(p)[f"{p.flow}.{f}"] for f, *_ in flow_parameters(p.flow)})
            if hasattr(flow, "check_span") and p.duration > 0:
                flow.check_span(0.0, p.duration)
        except (OSError, ValueError) as exc:
            raise ParameterError(f"parameter '{p.flow}': {exc}") from None
        self.flow = flow
        self._outside = 0
        self.failed = False
        try:
            config = build(SimConfig, vars(p))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.sim = Simulator(self.vehicle, flow, config)
        self.n_steps = int(round(p.duration / p.control_period)) if p.duration > 0 else None
        self.names = self.vehicle.thruster_names
        self.ports = self.vehicle.port_positions()
        self.hil = p.mode == "hil"
        self.buses = self._hil_buses() if self.hil else None
        if self.hil:  # the wall clock is the graph's: diagnostics too (a sim-time stamp would start the bag at 0)
            self.diag.now = lambda: self.get_clock().now().to_msg()
        # hil: no /clock (the stack runs on the wall clock) and no cloud (the module driver's)
        self.pub_clock = None if self.hil else publisher(self, CLOCK)
        self.pub_imu = publisher(self, IMU)
        self.pub_cloud = None if self.hil else publisher(self, PRESSURE)
        self._cloud_views = self.pub_cloud is not None and publishes_bytes(self.pub_cloud)  # (cloud_msg)
        self.pub_odom = publisher(self, ODOM)
        self.pub_true = publisher(self, TRUE_WRENCH)
        self.pub_flow = publisher(self, SIM_FLOW) if p.flow_view_period > 0 else None
        if self.pub_flow is not None:  # the view's compiled flow loaded now, not inside the run
            try:
                sample_grid(self.flow, 0.0, 0.0, 0.0, 2, 1e-3)
            except Exception:  # noqa: BLE001 - a flow that refuses the point: the view reports it in the run
                pass
        self._flow_view_ns: int | None = None
        self.latency_ns: list[int] = []  # hil: command receipt minus when its sample's module frame was written
        self.frame_written: dict[int, int] = {}  # hil: stamp -> wall ns the frame went on the bus
        # hil: the thrust comes from the thruster bus; the topic is only timed (the loop's latency)
        subscription(self, COMMAND, self.on_command_seen if self.hil else self.on_command)
        self._wrench_ns: int | None = None
        owned = (IMU, ODOM, TRUE_WRENCH) if self.hil else (IMU, PRESSURE, ODOM, TRUE_WRENCH)
        watch_clock(self, self.diag, own=1, owned=[t.name for t in owned])  # a second sim: ERROR
        if p.wait_for_fusion and p.mode == "lockstep":
            subscription(self, LL_WRENCH, self.on_wrench)
        self._cmd_ns: int | None = None
        self._cmd: np.ndarray | None = None
        self.k = 0
        self.misses = 0
        self._run_t0: float | None = None  # wall (monotonic) at the first sample: the run's own time
        self.recorder = RecorderWatch(self, p.wait_for_recorder) if p.wait_for_recorder else None
        self._probes: dict[str, tuple] = {}
        for t, np_, _ in self.wait_for:
            if np_ > 0 and t in KNOWN_TYPES:
                self._probe(t)

    def _hil_buses(self):
        from ll_sensors.core.calibration import load_calibration
        from ll_sim.hil_buses import HilBuses

        p = self.p
        if not (p.module_link and p.thruster_link):
            raise ParameterError("mode hil: give module_link and thruster_link (the two buses' pty symlinks)")
        if not p.start_stamp > 0:
            raise ParameterError(
                "parameter 'start_stamp': mode hil needs the wall-clock stamp of the run's t = 0 "
                "(the controller's reference_start)"
            )
        try:
            cal = load_calibration(p.calibration or None, self.vehicle)
            return HilBuses(p.module_link, p.thruster_link, self.vehicle, cal, p.esc_timeout, p.thruster_log or None)
        except (OSError, ValueError) as exc:
            raise ParameterError(f"mode hil: {exc}") from None

    def own_publishers(self) -> list:
        return [pub for pub in (self.pub_clock, self.pub_imu, self.pub_cloud, self.pub_odom, self.pub_true) if pub]

    # --- commands -------------------------------------------------------------------------
    def on_command(self, msg: JointState) -> None:
        try:
            if list(msg.name) != self.names:
                raise ValueError(f"thruster names {list(msg.name)} are not {self.names}")
            effort = np.asarray(msg.effort, dtype=float)
            if effort.shape != (len(self.names),) or not np.all(np.isfinite(effort)):
                raise ValueError(f"effort must be {len(self.names)} finite values, got {list(msg.effort)}")
        except ValueError as exc:
            self.diag.count("invalid_commands")
            if self.log_ok("invalid_commands", 1.0):
                self.get_logger().warning(f"thrusters/command refused: {exc}")
            self.diag.set(WARN, f"invalid thrusters/command: {exc}")
            return
        self._cmd_ns, self._cmd = stamp_ns(msg.header.stamp), effort

    def on_command_seen(self, msg: JointState, info: dict) -> None:
        """hil: when each command of the run reached this node [wall ns]; a measurement tap, the
        thrust the sim applies is the thruster bus's."""
        t = stamp_ns(msg.header.stamp)
        written = self.frame_written.pop(t, None)
        if written is None and self.frame_written:
            # a command clocked by the lateral line (input_sync wrench) carries its frame's stamp on
            # the node clock (the driver's bus_offset: the sample's stamp plus the bus delay): the
            # sample nearest to it within half a period; older samples are forgotten
            half = int(self.p.control_period * 0.5e9)
            for k in [k for k in self.frame_written if k < t - 1_000_000_000]:
                del self.frame_written[k]
            k = min(self.frame_written, key=lambda k: abs(k - t), default=None)
            if k is not None and abs(k - t) <= half:
                written = self.frame_written.pop(k)
                t = k
        if written is not None and t >= self.p.start_stamp * 1e9:
            self.latency_ns.append(int(info["received_timestamp"]) - written)

    def latency_counters(self) -> dict:
        """hil: the loop's figures, from module frame written to thrusters/command received."""
        lat = np.array(self.latency_ns, dtype=float) * 1e-6  # ms
        period_ms = self.p.control_period * 1e3
        if lat.size == 0:
            return {"commands_seen": 0}
        return {
            "commands_seen": int(lat.size),
            "latency_median_ms": round(float(np.median(lat)), 3),
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 3),
            "latency_max_ms": round(float(lat.max()), 3),
            "deadline_misses": int(np.sum(lat > period_ms)) + max(0, self.k - int(lat.size)),
        }

    def on_wrench(self, msg: WrenchStamped) -> None:
        self._wrench_ns = stamp_ns(msg.header.stamp)

    def _fusion_pending(self, t_ns: int) -> bool:
        """lockstep: the fusion's wrench for sample t_ns has not come, and a fusion is there to send it."""
        return (
            self.p.wait_for_fusion
            and (self._wrench_ns is None or self._wrench_ns < t_ns)
            and self.count_publishers(LL_WRENCH.name) > 0
        )

    # --- publishing -----------------------------------------------------------------------
    def publish_sample(self, stamp_ns: int | None = None) -> int:
        """Publish the sim's sample, stamped with its time (hil: stamp_ns, the wall clock's; the
        readings go out on the module bus instead of the cloud topic)."""
        smp = self.sim.sample()
        stamp = ns_stamp(smp.t_ns if stamp_ns is None else stamp_ns)
        p = self.p
        m = smp.measurement
        if self.buses is not None:
            self.buses.write_frame(stamp_ns, m.readings)
            self.frame_written[stamp_ns] = time.time_ns()
        else:
            self.pub_clock.publish(Clock(clock=stamp))
        # imu/data before the cloud, so that the fusion has the sample's attitude when the cloud comes
        self.pub_imu.publish(
            imu_msg(stamp, p.base_frame, smp.attitude, smp.attitude_rate, smp.state[2], smp.state[5], p.imu_variance)
        )
        if self.pub_cloud is not None:
            self.pub_cloud.publish(
                pressure_cloud_msg(
                    stamp,
                    p.base_frame,
                    self.ports,
                    m.readings,
                    m.variance,
                    self.vehicle.module_ids,
                    m.status,
                    view=self._cloud_views,
                )
            )
        self.pub_odom.publish(
            odometry_msg(
                stamp, p.odom_frame, p.base_frame, smp.state[:3], smp.state[3:], -self.vehicle.depth, smp.attitude
            )
        )
        self.pub_true.publish(wrench_msg(stamp, p.base_frame, smp.true_wrench))
        if self.pub_flow is not None:
            self.publish_flow_view(smp, stamp)
        return smp.t_ns if stamp_ns is None else stamp_ns

    def publish_flow_view(self, smp, stamp) -> None:
        """sim/flow every flow_view_period of sim time; a flow that refuses a point of the view's grid
        (outside:=error) only leaves that view out."""
        last, t_ns = self._flow_view_ns, smp.t_ns
        if last is not None and 0 <= t_ns - last < int(round(self.p.flow_view_period * 1e9)):
            return
        self._flow_view_ns = t_ns
        x, y = float(smp.state[0]), float(smp.state[1])
        try:
            X, Y, U, V = sample_grid(self.flow, x, y, self.sim.t, self.p.flow_view_points, self.p.flow_view_extent)
        except Exception as exc:  # noqa: BLE001 - the view must never end a run
            self.diag.count("flow_views_left_out")
            if self.log_ok("flow_view", 5.0):
                self.get_logger().warning(f"sim/flow left out: {exc}")
            return
        self.pub_flow.publish(flow_cloud_msg(stamp, self.p.odom_frame, X, Y, -self.vehicle.depth, U, V))

    def apply_command(self, t_ns: int) -> bool:
        """Take the command for sample t_ns if it arrived; else hold the last thrust."""
        if self._cmd_ns == t_ns and self._cmd is not None:
            self.sim.set_thrust(self._cmd)
            return True
        self.misses += 1
        self.diag.count("missed_commands")
        self.diag.set(WARN, f"{self.misses} control period(s) without a command; thrust held")
        return False

    # --- run loops ------------------------------------------------------------------------
    def _probe(self, topic: str) -> None:
        """A liveliness probe of topic's publishers (a topic of KNOWN_TYPES): our writers offer
        liveliness (PUB_QOS), so a SIGKILLed publisher stops being alive within LIVELINESS_LEASE,
        while its endpoint stays in the graph until the DDS participant lease runs out."""
        if topic in self._probes:
            return
        state = {"alive": 0, "matched": 0}

        def on_liveliness(info, state=state) -> None:
            state["alive"] = info.alive_count

        def on_matched(info, state=state) -> None:
            state["matched"] = info.current_count

        sub = self.create_subscription(
            message_class(KNOWN_TYPES[topic]),
            topic,
            lambda _msg: None,
            PROBE_QOS,
            # writers that offer no liveliness do not match the probe: expected, not worth a WARN
            event_callbacks=SubscriptionEventCallbacks(
                liveliness=on_liveliness, matched=on_matched, incompatible_qos=lambda _info: None
            ),
        )
        self._probes[topic] = (sub, state)

    def live_publishers(self, topic: str) -> int:
        """Publishers in the graph, of which those that offer liveliness (they match the probe)
        count only while alive: one killed (SIGKILL) or stalled, even before it ever asserted its
        liveliness, is left out, though its endpoint stays in the graph."""
        n = self.count_publishers(topic)
        probe = self._probes.get(topic)
        if probe is None or self._published_here(topic):
            return n
        return n - probe[1]["matched"] + probe[1]["alive"]

    def _published_here(self, topic: str) -> bool:
        """A node of this process publishes topic (sim_graph): alive while the sim is (the probe
        reports no liveliness of a writer in its own process)."""
        if not COMPOSITION.nodes:
            return False
        return any(COMPOSITION.here(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(topic))

    def _missing(self) -> list[str]:
        out = []
        for t, np_, ns in self.wait_for:
            pubs, subs = self.live_publishers(t), self.count_subscribers(t)
            if pubs < np_ or subs < ns:
                out.append(f"{t} ({pubs}/{np_} live publishers, {subs}/{ns} subscribers)")
        if self.recorder is not None:  # the recorder's names are absolute; the sim's own writers too
            wanted = [(self.resolve_topic_name(t), np_) for t, np_, _ in self.wait_for]
            out += self.recorder.missing(wanted + [(pub.topic_name, 1) for pub in self.own_publishers()])
        if self.buses is not None:
            out += self.buses.readers_missing()
        return out

    def wait_for_graph(self, executor) -> bool:
        """Wait until wait_for holds with live publishers, let the endpoints match (settle_time),
        and check once more when the run starts: a publisher that died meanwhile is waited for
        again. The probes are removed before the first sample."""
        deadline = time.monotonic() + self.p.startup_timeout
        said = None
        while True:
            missing = self._missing()
            if not missing:
                end = time.monotonic() + max(self.p.settle_time, LIVELINESS_LEASE + 0.2 if self._probes else 0.0)
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.02)
                missing = self._missing()  # the re-check at the start: a publisher lost meanwhile
                if not missing:
                    break
                self.get_logger().warning("graph lost " + "; ".join(missing) + " before the run started: waiting again")
                self.diag.count("lost_before_start")
            if time.monotonic() > deadline:
                msg = "graph not ready: " + "; ".join(missing)
                self.get_logger().error(msg)
                self.diag.set(ERROR, msg, force=True)
                return False
            if missing != said:  # one line whenever what is missing changes
                said = missing
                self.get_logger().info("waiting for the graph: " + "; ".join(missing))
            executor.spin_once(timeout_sec=0.05)
        for sub, _ in self._probes.values():
            self.destroy_subscription(sub)
        self._probes.clear()
        return True

    def run(self, executor) -> int:
        if not self.wait_for_graph(executor):
            return 1
        self.diag.set(OK, f"running ({self.p.mode})", force=True)
        try:
            if self.p.mode == "lockstep":
                return self.run_lockstep(executor)
            if self.hil:
                return self.run_hil(executor)
            return self.run_realtime(executor)
        except OutsideGrid as exc:  # outside:=error: the run ends here, said, not a traceback
            msg = f"flow: {exc}"
            self.get_logger().error(msg)
            self.diag.set(ERROR, msg, force=True)
            self.failed = True
            return self.finish()

    def _finished(self) -> bool:
        return self.n_steps is not None and self.k > self.n_steps

    def run_lockstep(self, executor) -> int:
        timeout = self.p.command_timeout
        self._run_t0 = time.monotonic()
        while not self._finished():
            t_ns = self.publish_sample()
            if self._cmd_ns == t_ns and self.k % DIRECT_SERVE_EVERY == 0:
                # Answered by direct calls (sim_graph): nothing to wait for; the executor (timers,
                # diagnostics, parameter services) is served every few samples, not every sample:
                # one spin_once builds a wait set of the three nodes' entities (about 1 ms).
                executor.spin_once(timeout_sec=0.0)
            deadline = time.monotonic() + timeout
            while self._cmd_ns != t_ns:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                executor.spin_once(timeout_sec=min(left, 0.1))
            deadline = time.monotonic() + self.p.fusion_timeout
            while self._fusion_pending(t_ns):
                left = deadline - time.monotonic()
                if left <= 0:
                    self.diag.count("missed_fusion_outputs")
                    break
                executor.spin_once(timeout_sec=min(left, 0.05))
            got = self.apply_command(t_ns)
            if not got and self.log_ok("missed_command", 1.0):
                self.get_logger().warning(f"lockstep: no command for t = {t_ns * 1e-9:.3f} s within {timeout} s")
            if self.n_steps is None or self.k < self.n_steps:
                self.step()
            self.k += 1
            if self.k % 100 == 0:
                self.diag.counters["sim_time_s"] = round(self.sim.t, 3)
                self.diag.set(self.diag.level, self.diag.message, stamp=ns_stamp(self.sim.t_ns))
        return self.finish()

    def run_realtime(self, executor) -> int:
        period = self.p.control_period
        next_tick = time.monotonic()
        t_ns = self.publish_sample()
        while True:
            next_tick += period
            while time.monotonic() < next_tick:
                executor.spin_once(timeout_sec=max(0.0, next_tick - time.monotonic()))
            if time.monotonic() - next_tick > period:
                self.diag.count("overruns")
            self.apply_command(t_ns)
            if self.n_steps is not None and self.k >= self.n_steps:
                self.k += 1
                break
            self.step()
            self.k += 1
            t_ns = self.publish_sample()
        return self.finish()

    def run_hil(self, executor) -> int:
        """The bench's loop: tick k at the wall-clock stamp start_stamp + k period (k < 0: held at
        the initial state); between ticks the thruster bus is served as its bytes come, and at least
        every millisecond (the electronics' spin-up is integrated at that step); at tick
        k > 0 the sim advances from k - 1 to k under the mean thrust the electronics gave."""
        b, p = self.buses, self.p
        period_ns = self.sim.period_ns
        start_ns = int(round(p.start_stamp * 1e9))
        wall_minus_mono = time.time() - time.monotonic()
        k = -((start_ns - time.time_ns()) // period_ns)  # the first tick still ahead (ceil)
        if k > 0:
            return self._hil_failed(
                f"the graph was ready {(time.time_ns() - start_ns) * 1e-9:.2f} s after start_stamp: start it earlier"
            )
        self.diag.counters["held_ticks"] = -k
        # The executor spins in a thread of its own (it blocks while nothing comes): the loop's
        # thread only serves the bus, waking on its bytes or every millisecond, so that the bench
        # takes little of the CPU the stack under test runs on.
        done = threading.Event()

        def spin() -> None:
            while not done.is_set():
                executor.spin_once(timeout_sec=0.05)

        spinner = threading.Thread(target=spin, name="hil_executor", daemon=True)
        spinner.start()
        try:
            return self._hil_loop(b, k, start_ns, period_ns, wall_minus_mono)
        finally:
            done.set()
            spinner.join(2.0)

    def _hil_loop(self, b, k: int, start_ns: int, period_ns: int, wall_minus_mono: float) -> int:
        p = self.p
        while not (self.n_steps is not None and k > self.n_steps):
            stamp = start_ns + k * period_ns
            due = stamp * 1e-9 - wall_minus_mono
            while (now := time.monotonic()) < due:
                b.poll(now)
                b.wait(min(0.001, due - now))
            if time.monotonic() - due > 0.5 * p.control_period:
                self.diag.count("late_ticks")  # the bench itself was late
            b.poll(time.monotonic())
            if k == 0:
                b.take_thrust()  # the cradle took what the thrusters gave while held
                if not b.bank.armed:
                    return self._hil_failed("the thrusters were not armed at start_stamp (thruster_driver ~/arm)")
                self.get_logger().info("start: the vehicle leaves the cradle")
            elif k > 0:
                self.sim.set_thrust(b.take_thrust())
                self.step()
            self.publish_sample(stamp)
            if k >= 0:
                self.k += 1
            k += 1
            if self.k % 100 == 0:
                self.diag.counters.update(sim_time_s=round(self.sim.t, 3), frames_sent=b.frames_sent)
                self.diag.set(self.diag.level, self.diag.message)
        time.sleep(0.2)  # the last commands in flight reach the executor's thread
        self.diag.counters.update(frames_sent=b.frames_sent, short_writes=b.short_writes, **self.latency_counters())
        self.get_logger().info(
            "hil: "
            + ", ".join(f"{k} {self.diag.counters[k]}" for k in ("held_ticks", "frames_sent"))
            + ", "
            + ", ".join(f"{k} {v}" for k, v in self.latency_counters().items())
        )
        return self.finish()

    def _hil_failed(self, msg: str) -> int:
        self.get_logger().error(msg)
        self.diag.set(ERROR, msg, force=True)
        self.failed = True
        return self.finish()

    def step(self) -> None:
        """One step of the sim. A point outside a gridded flow's grid is said (WARN); under
        outside:=error the flow raises OutsideGrid, which ends the run (run())."""
        self.sim.step()
        field = getattr(self.flow, "field", None)
        if field is not None and field.outside != self._outside:
            self._outside = field.outside
            self.diag.counters["flow_points_outside_grid"] = field.outside
            x, y, t = field.last_outside
            msg = f"the hull left the flow's grid at x = {x:.3f} m, y = {y:.3f} m, t = {t:.3f} s (outside:={field.policy})"
            if self.log_ok("outside_grid", 1.0):
                self.get_logger().warning(msg)
            self.diag.set(WARN, msg)

    def finish(self) -> int:
        self.diag.counters["sim_time_s"] = round(self.sim.t, 3)
        self.diag.counters["steps"] = self.k
        if self._run_t0 is not None:  # the lockstep's own wall time, first sample to last (no start-up, no drain)
            self.diag.counters["run_wall_s"] = round(time.monotonic() - self._run_t0, 3)
        level = OK if self.misses == 0 and not self._outside else WARN
        if self.failed:
            level = ERROR
        self.diag.set(level, f"finished: {self.k} samples, {self.misses} missed command(s)", force=True)
        self.get_logger().info(f"finished: {self.k} samples, {self.misses} missed command(s)")
        left = drain(self.own_publishers() + [self.diag.pub], self.p.drain_timeout)
        if left:
            msg = f"exiting with samples not acknowledged by every reader on {', '.join(left)}"
            self.get_logger().error(msg)
            self.diag.set(ERROR, msg, force=True)
        time.sleep(0.1)
        return 1 if self.failed else 0

    def close(self) -> None:
        if self.buses is not None:  # the links vanish: the drivers see their ports gone
            self.buses.close()


def main(args: list[str] | None = None) -> int:
    return main_for("sim_node", SimNode, args)


if __name__ == "__main__":
    sys.exit(main())
