"""lateral_line/pressure as a sensor_msgs/PointCloud2 (the layout of ll_sensors.core.cloud), for
the sim node, the module driver and the tools. Not a core: imports ROS messages."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField

from ll_description.core.kernels import all_finite
from ll_sensors.core import cloud

_CLOUD_FIELDS = [PointField(name=name, offset=o, datatype=d, count=1) for name, o, d in cloud.FIELDS]


def pressure_cloud_msg(
    stamp: Time, frame_id: str, positions, readings, variance, module_ids, status, packer=None, view: bool = False
):
    """lateral_line/pressure as the sim and the driver publish it (layout: ll_sensors.core.cloud);
    packer: a cloud.Packer made from the same positions, variance and module_ids (the driver's).
    view: the message as a view of the same fields (cloud.view: nested SimpleNamespaces, as
    ll_common.cdr's decoders give a subscriber), not an rclpy PointCloud2, whose checked setters
    cost about 10 us: for a publisher that encodes its messages itself (endpoints.publishes_bytes),
    whose handed-over subscribers then get what a subscriber in another process gets."""
    n = len(readings)
    data = cloud.pack(positions, readings, variance, module_ids, status) if packer is None else packer(readings, status)
    if view:
        return cloud.view(data, n, stamp, frame_id, all_finite(readings))
    pc = PointCloud2()
    pc.header.stamp, pc.header.frame_id = stamp, frame_id
    pc.height, pc.width = 1, n
    pc.fields = _CLOUD_FIELDS
    pc.is_bigendian = False
    pc.point_step, pc.row_step = cloud.POINT_STEP, cloud.POINT_STEP * n
    pc.data = data
    pc.is_dense = all_finite(readings)
    return pc
