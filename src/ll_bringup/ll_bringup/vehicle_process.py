"""vehicle: the composed vehicle. The module driver, the fusion and the controller in one process,
each still a node with its own name, parameters (its section of --params-file, or
`-p <node>:<name>:=value`), topics and diagnostics; a cloud goes from the driver to the fusion
and a wrench from the fusion to the controller by a direct call (ll_common.endpoints.compose, as
rclcpp's intra-process delivery does), and both are still published for the recorder and tools.
All three spin on one executor. The separate processes (vehicle.launch.xml without composed:=true)
are unchanged.

    ros2 run ll_bringup vehicle --ros-args -p module_driver:port:=/dev/ttyUSB0 \\
        --params-file $(ros2 pkg prefix ll_bringup)/share/ll_bringup/config/letter.yaml
"""

from __future__ import annotations

import sys

from ll_common.endpoints import compose
from ll_common.interfaces import LL_WRENCH, PRESSURE
from ll_common.node_main import main_composed

HANDED_OVER = [PRESSURE.name, LL_WRENCH.name]


def main(args: list[str] | None = None) -> int:
    compose(HANDED_OVER)
    from ll_control.nodes.controller_node import ControllerNode
    from ll_fusion.nodes.fusion_node import FusionNode
    from ll_sensors.nodes.module_driver import ModuleDriver

    return main_composed(
        [("module_driver", ModuleDriver), ("fusion_node", FusionNode), ("controller_node", ControllerNode)], args
    )


if __name__ == "__main__":
    sys.exit(main())
