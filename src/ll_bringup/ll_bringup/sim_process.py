"""sim_graph: the letter's graph composed. The sim, the fusion and the controller in one process,
each still a node with its own name, parameters (its section of --params-file, or
`-p <node>:<name>:=value`), topics and diagnostics; the messages between them (the cloud, imu/data,
odom, the wrench, the command) go by a direct call (ll_common.endpoints.compose, as rclcpp's
intra-process delivery does) and are all still published for the recorder, the viewer and tools.
The sim's /clock sets the other nodes' sim time by a direct call too, in the same order as every
other message (over DDS it would arrive late, and out of step with the direct calls).

sim.launch.xml composed:=true starts it; the separate processes (the default) are unchanged, and
the run is the same bit for bit (test_graph).

    ros2 run ll_bringup sim_graph --ros-args -p controller_node:controller:=rise_ll -p use_sim_time:=true \\
        --params-file $(ros2 pkg prefix ll_bringup)/share/ll_bringup/config/letter.yaml
"""

from __future__ import annotations

import os
import sys

from ll_common.endpoints import COMPOSITION, compose
from ll_common.interfaces import CLOCK, COMMAND, IMU, LL_WRENCH, ODOM, PRESSURE
from ll_common.node_main import main_composed

HANDED_OVER = [CLOCK.name, IMU.name, PRESSURE.name, ODOM.name, LL_WRENCH.name, COMMAND.name]
# rmw_fastrtps's publication mode for this process's writers (the environment's, if it sets one).
# Asynchronous: a publish puts the sample in the writer's history (KEEP_ALL: nothing is dropped)
# and Fast DDS's own thread sends it, so the lockstep's Python goes on while the samples go out to
# the recorder on the other core. Here every reader of a DDS write is in another process and none
# of them clocks the lockstep (the hand-over is a direct call): the composed lockstep took 4.3-4.7
# against 5.4-5.5 s for 60 s, and the whole run 13.1-13.5 against 16.7-16.8 s (docs/benchmarks.md).
# Not for the separate processes (there every hop of the lockstep is a DDS write: 24.4 against
# 18.4 s) nor the vehicle (its command's latency is the figure).
PUBLICATION_MODE = ("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")


def composed(node):
    """A node of this process: its sim time set by the sim's /clock publisher here (a direct
    call) instead of its own /clock subscription, and its name known to the sim's graph check
    (its publishers are alive while the sim is). Returns the node."""
    COMPOSITION.nodes.add(node.get_fully_qualified_name())
    ts = node._time_source  # rclpy's TimeSource: it subscribes to /clock while use_sim_time is true
    if ts._clock_sub is not None:
        node.destroy_subscription(ts._clock_sub)
        ts._clock_sub = None
        COMPOSITION.local.setdefault(node.resolve_topic_name(CLOCK.name), []).append(ts.clock_callback)
    return node


def main(args: list[str] | None = None) -> int:
    os.environ.setdefault(*PUBLICATION_MODE)  # read when rmw_fastrtps creates each writer
    compose(HANDED_OVER)
    from ll_control.nodes.controller_node import ControllerNode
    from ll_fusion.nodes.fusion_node import FusionNode
    from ll_sim.nodes.sim_node import SimNode

    return main_composed(
        [
            ("sim_node", lambda: composed(SimNode())),  # first: its run loop drives the process
            ("fusion_node", lambda: composed(FusionNode())),
            ("controller_node", lambda: composed(ControllerNode())),
        ],
        args,
    )


if __name__ == "__main__":
    sys.exit(main())
