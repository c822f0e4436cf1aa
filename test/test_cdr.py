"""ll_common.cdr: each hand-serialised message type gives the bytes rclpy's typed publication puts
on the wire. The oracle is that publication itself, taken raw on a loopback (rclpy's
serialize_message is not one: it leaves padding bytes uninitialised and, for some types, returns
a longer buffer than it publishes). Random messages per type: frame ids and strings of every
length modulo 8, sequences empty and not, clouds of varied fields, UTF-8."""

from __future__ import annotations

import math
import struct
import time
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ll_common import cdr
from ll_common.messages import message_class
from rosutil import new_domain_id

QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
N = 24  # random messages per type


def _text(rng, k: int) -> str:
    letters = "abcdefghijklmnopqrstuvwxyz_/0123456789"
    s = "".join(rng.choice(list(letters), k)) if k else ""
    return s + ("\u00e9" if rng.random() < 0.2 else "")  # a two-byte UTF-8 character now and then


def _floats(rng, n: int) -> list[float]:
    x = rng.normal(size=n) * 10.0 ** rng.integers(-3, 4, n)
    return [float(v) for v in x]


def _stamp(m, rng, i) -> None:
    m.header.stamp.sec = int(rng.integers(-(2**31), 2**31))
    m.header.stamp.nanosec = int(rng.integers(0, 10**9))
    m.header.frame_id = _text(rng, i % 9)


def _vec(v, rng) -> None:
    v.x, v.y, v.z = _floats(rng, 3)


def _random(msgtype: str, rng, i: int):
    m = message_class(msgtype)()
    if msgtype == "rosgraph_msgs/msg/Clock":
        m.clock.sec, m.clock.nanosec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        return m
    if msgtype.endswith("MarkerArray"):
        m.markers = [_random_marker(rng, i + k) for k in range(i % 4)]
        return m
    _stamp(m, rng, i)
    if msgtype.endswith("WrenchStamped"):
        _vec(m.wrench.force, rng), _vec(m.wrench.torque, rng)
    elif msgtype.endswith("AccelWithCovarianceStamped"):
        _vec(m.accel.accel.linear, rng), _vec(m.accel.accel.angular, rng)
        m.accel.covariance = np.array(_floats(rng, 36))
    elif msgtype.endswith("Odometry"):
        m.child_frame_id = _text(rng, (i * 5) % 11)
        p, q = m.pose.pose.position, m.pose.pose.orientation
        _vec(p, rng)
        q.x, q.y, q.z, q.w = _floats(rng, 4)
        m.pose.covariance = np.array(_floats(rng, 36))
        _vec(m.twist.twist.linear, rng), _vec(m.twist.twist.angular, rng)
        m.twist.covariance = np.array(_floats(rng, 36))
    elif msgtype.endswith("Imu"):
        q = m.orientation
        q.x, q.y, q.z, q.w = _floats(rng, 4)
        _vec(m.angular_velocity, rng), _vec(m.linear_acceleration, rng)
        m.orientation_covariance = np.array(_floats(rng, 9))
        m.angular_velocity_covariance = np.array(_floats(rng, 9))
        m.linear_acceleration_covariance = np.array(_floats(rng, 9))
    elif msgtype.endswith("JointState"):
        k = i % 6
        m.name = [_text(rng, int(rng.integers(0, 10))) for _ in range(k)]
        m.position = _floats(rng, int(rng.integers(0, 6)))
        m.velocity = _floats(rng, int(rng.integers(0, 3)))
        m.effort = _floats(rng, k)
    elif msgtype.endswith("PointCloud2"):
        PointField = message_class("sensor_msgs/msg/PointField")
        m.fields = [
            PointField(
                name=_text(rng, int(rng.integers(0, 12))),
                offset=int(rng.integers(0, 2**32)),
                datatype=int(rng.integers(0, 256)),
                count=int(rng.integers(0, 2**32)),
            )
            for _ in range(i % 8)
        ]
        m.height, m.width = int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32))
        m.is_bigendian = bool(rng.random() < 0.5)
        m.point_step, m.row_step = int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32))
        m.data = rng.integers(0, 256, int(rng.integers(0, 60)), dtype=np.uint8).tobytes()
        m.is_dense = bool(rng.random() < 0.5)
    else:
        raise AssertionError(msgtype)
    return m


def _random_marker(rng, i: int):
    """A Marker with every field set: strings of every length modulo 8, sequences empty and not."""
    Mk, P, C = (
        message_class(t) for t in ("visualization_msgs/msg/Marker", "geometry_msgs/msg/Point", "std_msgs/msg/ColorRGBA")
    )
    UV = message_class("visualization_msgs/msg/UVCoordinate")
    mk = Mk()
    _stamp(mk, rng, i)
    mk.ns = _text(rng, (i * 3) % 10)
    mk.id, mk.type, mk.action = (int(v) for v in rng.integers(-(2**31), 2**31, 3))
    _vec(mk.pose.position, rng)
    o = mk.pose.orientation
    o.x, o.y, o.z, o.w = _floats(rng, 4)
    _vec(mk.scale, rng)
    mk.color = C(**dict(zip("rgba", (float(v) for v in rng.random(4)))))
    mk.lifetime.sec, mk.lifetime.nanosec = int(rng.integers(-(2**31), 2**31)), int(rng.integers(0, 10**9))
    mk.frame_locked = bool(rng.random() < 0.5)
    mk.points = [P(x=x, y=y, z=z) for x, y, z in np.reshape(_floats(rng, 3 * (i % 5)), (-1, 3))]
    mk.colors = [C(**dict(zip("rgba", (float(v) for v in rng.normal(size=4))))) for _ in range((i * 7) % 4)]
    mk.texture_resource = _text(rng, (i * 5) % 7)
    _stamp(mk.texture, rng, i + 1)
    mk.texture.format = _text(rng, i % 5)
    mk.texture.data = rng.integers(0, 256, (i * 3) % 7, dtype=np.uint8).tobytes()
    mk.uv_coordinates = [UV(u=float(a), v=float(b)) for a, b in rng.normal(size=((i * 2) % 3, 2))]
    mk.text = _text(rng, (i * 7) % 9)
    mk.mesh_resource = _text(rng, (i + 3) % 6)
    mk.mesh_file.filename = _text(rng, (i + 1) % 8)
    mk.mesh_file.data = rng.integers(0, 256, i % 6, dtype=np.uint8).tobytes()
    mk.mesh_use_embedded_materials = bool(rng.random() < 0.5)
    return mk


@pytest.fixture(scope="module")
def loopback():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    node = rclpy.create_node("cdr_loopback", context=ctx, start_parameter_services=False)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _matched(pub, n: int) -> None:
    """Until `pub` has matched n readers (20 s at most)."""
    end = time.monotonic() + 20.0
    while pub.get_subscription_count() < n and time.monotonic() < end:
        time.sleep(0.02)


def _spin_until(ex, done) -> None:
    """Spin the loopback's executor until done() (20 s at most)."""
    end = time.monotonic() + 20.0
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)


def _wire(node, ex, msgtype: str, messages: list) -> tuple[list[bytes], list[bytes]]:
    """What a raw reader takes from the typed publication of each message, then from the encoder's."""
    cls = message_class(msgtype)
    topic = "/cdr_" + msgtype.replace("/", "_")
    got: list[bytes] = []
    node.create_subscription(cls, topic, got.append, QOS, raw=True)
    pub = node.create_publisher(cls, topic, QOS)
    _matched(pub, 1)
    for m in messages:
        pub.publish(m)
    for m in messages:
        pub.publish(cdr.ENCODERS[msgtype](m))
    _spin_until(ex, lambda: len(got) >= 2 * len(messages))
    assert len(got) == 2 * len(messages), f"{msgtype}: {len(got)} of {2 * len(messages)} received"
    return got[: len(messages)], got[len(messages) :]


@pytest.mark.parametrize("msgtype", sorted(cdr.ENCODERS))
def test_the_encoders_bytes_are_the_typed_publications(loopback, msgtype):
    node, ex = loopback
    rng = np.random.default_rng(sum(map(ord, msgtype)))
    messages = [_random(msgtype, rng, i) for i in range(N)]
    typed, ours = _wire(node, ex, msgtype, messages)
    for i, (a, b) in enumerate(zip(typed, ours)):
        assert b == a, f"{msgtype} message {i}: {len(b)} bytes\n ours  {b.hex()}\n typed {a.hex()}"


def test_non_finite_values_and_the_largest_integers_go_through_unchanged(loopback):
    node, ex = loopback
    W = message_class("geometry_msgs/msg/WrenchStamped")
    m = W()
    m.header.stamp.sec, m.header.stamp.nanosec = 2**31 - 1, 999_999_999
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = math.nan, math.inf, -math.inf
    m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = -0.0, 5e-324, 1.7976931348623157e308
    typed, ours = _wire(node, ex, "geometry_msgs/msg/WrenchStamped", [m])
    assert ours == typed


def test_an_encoder_refuses_a_field_of_the_wrong_type():
    W = message_class("geometry_msgs/msg/WrenchStamped")

    class Bad:
        header = W().header
        wrench = type(
            "Wr", (), {"force": type("V", (), {"x": "1", "y": 0.0, "z": 0.0})(), "torque": W().wrench.torque}
        )()

    with pytest.raises(struct.error):
        cdr.wrench_stamped(Bad())


def test_the_nodes_publishers_send_the_bytes_unless_turned_off(loopback, monkeypatch):
    """endpoints.publisher: a RawPublisher for an encoded type (a message and ready bytes both go
    out as rclpy's typed publication would send the message), rclpy's own with LL_RAW_PUBLISH=0."""
    from rclpy.publisher import Publisher

    from ll_common.endpoints import RawPublisher, publisher
    from ll_common.interfaces import LL_WRENCH, Topic

    node, ex = loopback
    W = message_class(LL_WRENCH.type)
    m = W()
    m.header.frame_id = "base_link"
    m.wrench.force.y, m.wrench.torque.z = 1.5, -0.25
    got: list[bytes] = []
    topic = Topic("/cdr_endpoint", LL_WRENCH.type, LL_WRENCH.qos, (), (), "")
    node.create_subscription(W, topic.name, got.append, QOS, raw=True)
    pub = publisher(node, topic)
    assert isinstance(pub, RawPublisher)
    _matched(pub, 1)
    pub.publish(m)
    pub.publish(cdr.wrench_stamped(m))
    monkeypatch.setenv("LL_RAW_PUBLISH", "0")
    typed = publisher(node, topic)
    assert type(typed) is Publisher
    _matched(typed, 1)
    typed.publish(m)
    _spin_until(ex, lambda: len(got) >= 3)
    assert len(got) == 3 and got[0] == got[1] == got[2]


def _same(view, msg, path: str = "msg") -> None:
    """Every field of the typed take `msg` in the decoded `view`, with the same value (floats to the
    bit, NaN included), and no field more."""
    fields = list(msg.get_fields_and_field_types())
    if isinstance(view, SimpleNamespace):
        assert sorted(vars(view)) == sorted(fields), path
    elif isinstance(view, tuple) and hasattr(view, "_fields"):  # a NamedTuple: a cloud's immutable PointField
        assert sorted(view._fields) == sorted(fields), path
    else:  # the stamp: builtin_interfaces' Time itself
        assert type(view) is type(msg), path
    for name in fields:
        a, b = getattr(view, name), getattr(msg, name)
        where = f"{path}.{name}"
        if hasattr(b, "get_fields_and_field_types"):
            _same(a, b, where)
        elif isinstance(b, list) and b and hasattr(b[0], "get_fields_and_field_types"):
            assert len(a) == len(b), where
            for k, (x, y) in enumerate(zip(a, b)):
                _same(x, y, f"{where}[{k}]")
        elif isinstance(b, list) and all(isinstance(x, str) for x in b):
            assert list(a) == b and all(type(x) is str for x in a), where
        elif isinstance(b, (bytes, bytearray)) or (hasattr(b, "typecode") and b.typecode == "B"):
            assert bytes(a) == bytes(b), where
        elif isinstance(b, (str, bool, int)):
            assert type(a) is type(b) and a == b, where
        elif isinstance(b, float):
            assert type(a) is float and struct.pack("<d", a) == struct.pack("<d", b), where
        else:  # float64 arrays and sequences
            x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            assert x.shape == y.shape and x.tobytes() == y.tobytes(), where


@pytest.mark.parametrize("msgtype", sorted(cdr.DECODERS))
def test_a_decoded_message_holds_every_field_of_the_typed_take(loopback, msgtype):
    node, ex = loopback
    cls = message_class(msgtype)
    rng = np.random.default_rng(sum(map(ord, msgtype)) + 1)
    messages = [_random(msgtype, rng, i) for i in range(N)]
    topic = "/cdr_take_" + msgtype.replace("/", "_")
    raw: list[bytes] = []
    typed: list = []
    node.create_subscription(cls, topic, raw.append, QOS, raw=True)
    node.create_subscription(cls, topic, typed.append, QOS)
    pub = node.create_publisher(cls, topic, QOS)
    _matched(pub, 2)
    for m in messages:
        pub.publish(m)
    _spin_until(ex, lambda: len(raw) >= N and len(typed) >= N)
    assert len(raw) == len(typed) == N
    for i, (b, m) in enumerate(zip(raw, typed)):
        _same(cdr.DECODERS[msgtype](b), m, f"{msgtype} message {i}")


def test_a_decoder_refuses_what_it_cannot_read():
    W = message_class("sensor_msgs/msg/JointState")
    m = W(name=["propeller", "vrt_1"], effort=[1.0, -2.0])
    m.header.frame_id = "base_link"
    b = cdr.joint_state(m)
    assert cdr.joint_state_from(b).effort == (1.0, -2.0)
    for cut in range(4, len(b)):  # every truncation: an error, never a view of garbage
        with pytest.raises((ValueError, struct.error)):
            cdr.joint_state_from(b[:cut])
    with pytest.raises(cdr.NotLittleEndian):
        cdr.joint_state_from(b"\x00\x00" + b[2:])
    bad = bytearray(b)
    bad[12:16] = struct.pack("<I", 10**6)  # the frame id's length beyond the message
    with pytest.raises(ValueError):
        cdr.joint_state_from(bytes(bad))
    bad = bytearray(b)
    bad[16 + 9] = ord("x")  # the frame id's NUL overwritten
    with pytest.raises(ValueError):
        cdr.joint_state_from(bytes(bad))
    pc = cdr.point_cloud2(_random("sensor_msgs/msg/PointCloud2", np.random.default_rng(3), 5))
    for cut in range(4, len(pc)):
        with pytest.raises((ValueError, struct.error)):
            cdr.point_cloud2_from(pc[:cut])


def test_the_nodes_subscriptions_decode_fall_back_and_drop(loopback, monkeypatch):
    """endpoints.subscription for a decoded type: the node's callback gets the view; a big-endian
    writer's message rclpy's deserialisation; bytes neither reads are dropped (the executor goes
    on); LL_RAW_TAKE=0 gives rclpy's typed take."""
    from ll_common.endpoints import subscription
    from ll_common.interfaces import LL_WRENCH, Topic

    node, ex = loopback
    W = message_class(LL_WRENCH.type)
    topic = Topic("/cdr_take_endpoint", LL_WRENCH.type, LL_WRENCH.qos, (), (), "")
    got: list = []
    node.diag = SimpleNamespace(
        counters={}, count=lambda k: node.diag.counters.__setitem__(k, node.diag.counters.get(k, 0) + 1)
    )
    subscription(node, topic, got.append)
    monkeypatch.setenv("LL_RAW_TAKE", "0")
    typed: list = []
    subscription(node, topic, typed.append)
    pub = node.create_publisher(W, topic.name, QOS)
    _matched(pub, 2)
    m = W()
    m.header.stamp.sec, m.header.frame_id = 5, "base_link"
    m.wrench.force.x, m.wrench.torque.z = 0.5, -1.25
    big = (
        b"\x00\x00\x00\x00"
        + struct.pack(">iII", 5, 0, 10)
        + b"base_link\x00"
        + bytes(2)
        + struct.pack(">6d", 0.5, 0.0, 0.0, 0.0, 0.0, -1.25)
    )
    for data in (cdr.wrench_stamped(m), big, b"\x00\x01\x00\x00\x07", cdr.wrench_stamped(m)):
        pub.publish(data)
    _spin_until(ex, lambda: len(got) >= 3 and len(typed) >= 3)
    assert [type(x).__name__ for x in got] == ["SimpleNamespace", "WrenchStamped", "SimpleNamespace"]
    assert [type(x).__name__ for x in typed[:1]] == ["WrenchStamped"]
    assert node.diag.counters == {"undecodable:/cdr_take_endpoint": 1}
    for x in got:
        assert (x.header.stamp.sec, x.header.frame_id) == (5, "base_link")
        assert (x.wrench.force.x, x.wrench.torque.z) == (0.5, -1.25)


def test_a_subscription_callback_with_the_message_info_gets_it(loopback):
    """As rclpy does for a callback of two arguments (the HIL sim's command tap): the decoded view
    and the message info; CI: the wrapper called it with the view alone (a TypeError that stopped
    the HIL sim's executor thread at the first command). A callback of neither form is refused
    when the subscription is made."""
    from ll_common.endpoints import subscription
    from ll_common.interfaces import COMMAND, Topic

    node, ex = loopback
    J = message_class(COMMAND.type)
    topic = Topic("/cdr_take_with_info", COMMAND.type, COMMAND.qos, (), (), "")
    got: list = []
    subscription(node, topic, lambda msg, info: got.append((msg, info)))
    with pytest.raises(RuntimeError, match="neither"):
        subscription(node, topic, lambda a, b, c: None)
    pub = node.create_publisher(J, topic.name, QOS)
    _matched(pub, 1)
    m = J()
    m.header.stamp.sec, m.name, m.effort = 7, ["t0", "t1"], [1.5, -2.0]
    pub.publish(m)
    _spin_until(ex, lambda: len(got) >= 1)
    assert len(got) == 1, got
    view, info = got[0]
    assert type(view).__name__ == "SimpleNamespace" and view.header.stamp.sec == 7
    assert tuple(view.name) == ("t0", "t1") and tuple(view.effort) == (1.5, -2.0)
    assert info["source_timestamp"] > 0 and info["received_timestamp"] >= info["source_timestamp"] - 10**9


def test_a_handed_over_callback_with_the_message_info_gets_it(loopback):
    """In a composed process (the direct hand-over, as rclcpp's intra-process delivery) the same
    rule as a DDS take's: a callback of two arguments gets the message and an info dict of rclpy's
    keys (its times the call's, its sequence numbers counting from 1), one of the message alone the
    message, one of neither is refused; before, every handed-over callback was called with the
    message alone (a TypeError for an info taker, as the decoded take had in CI)."""
    from ll_common.endpoints import COMPOSITION, compose, publisher, subscription
    from ll_common.interfaces import COMMAND, Topic

    node, _ = loopback
    topic = Topic("/cdr_handed_over", COMMAND.type, COMMAND.qos, (), (), "")
    compose([topic.name])
    try:
        COMPOSITION.nodes.add(node.get_fully_qualified_name())
        with_info, alone = [], []
        assert subscription(node, topic, lambda msg, info: with_info.append((msg, info))) is None
        assert subscription(node, topic, alone.append) is None
        with pytest.raises(RuntimeError, match="neither"):
            subscription(node, topic, lambda a, b, c: None)
        pub = publisher(node, topic)
        m = message_class(COMMAND.type)()
        m.header.stamp.sec, m.name, m.effort = 7, ["t0"], [1.5]
        t0 = time.time_ns()
        pub.publish(m)
        pub.publish(m)
        t1 = time.time_ns()
    finally:
        compose([])
    assert alone == [m, m] and alone[0] is m
    assert [msg for msg, _ in with_info] == [m, m] and with_info[0][0] is m
    infos = [info for _, info in with_info]
    assert set(infos[0]) == {"source_timestamp", "received_timestamp", "publication_sequence_number",
                             "reception_sequence_number"}  # fmt: skip
    assert all(t0 <= i["source_timestamp"] == i["received_timestamp"] <= t1 for i in infos)
    assert [(i["publication_sequence_number"], i["reception_sequence_number"]) for i in infos] == [(1, 1), (2, 2)]


def test_a_cloud_view_is_the_cloud_message_field_by_field_and_byte_for_byte(vehicle):
    """pressure_cloud_msg(..., view=True), what the driver and the sim publish through a
    publisher that encodes its messages itself: every field of the rclpy PointCloud2 with the same
    value (as a decoder's view holds it), the same CDR bytes as the message's (whose encoder
    test_the_encoders_bytes_are_the_typed_publications pins), and the same arrays read by the
    fusion's matcher; on 200 random clouds with NaN, saturated and invalid modules.
    publishes_bytes says which publishers take views."""
    from rclpy.serialization import serialize_message

    from ll_common.endpoints import DirectPublisher, RawPublisher, publishes_bytes
    from ll_common.time_checks import ns_stamp
    from ll_sensors.cloud_msg import pressure_cloud_msg
    from ll_sensors.core.cloud import ModuleMatcher, Packer

    rng = np.random.default_rng(2)
    ports, ids, n = vehicle.port_positions(), vehicle.module_ids, vehicle.n_modules
    var = rng.uniform(1.0, 9.0, n)
    pack, matcher = Packer(ports, var, ids), ModuleMatcher(ids, ports, 1e-3, vehicle.sensor.full_scale)
    for trial in range(200):
        r = rng.normal(0.0, 300.0, n)
        status = rng.choice([0, 0, 0, 1, 2], n).astype(np.uint8)
        r[rng.random(n) < 0.1] = np.nan
        args = (
            ns_stamp(int(rng.integers(0, 2**31 - 1)) * 10**9 + int(rng.integers(0, 10**9))),
            ("base_link", "cb/base_link", "")[trial % 3],
            ports,
            r,
            var,
            ids,
            status,
        )
        for packer in (None, pack):
            msg, view = pressure_cloud_msg(*args, packer), pressure_cloud_msg(*args, packer, view=True)
            _same(view, msg)
            assert cdr.point_cloud2(view) == cdr.point_cloud2(msg)
            _same(cdr.point_cloud2_from(serialize_message(msg)), msg)  # rclpy's bytes (their padding unset)
            for a, b in zip(matcher.read(view), matcher.read(msg)):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)
    raw = RawPublisher(object(), cdr.point_cloud2)
    assert publishes_bytes(raw) and publishes_bytes(DirectPublisher(raw, []))
    assert not publishes_bytes(object()) and not publishes_bytes(DirectPublisher(object(), []))


def test_a_clouds_field_list_is_encoded_and_decoded_by_its_content():
    """The field-list caches (cdr._field_block, cdr._point_fields_from): 600 clouds with one of six
    field lists that share long prefixes, frame ids of every length modulo 4, the lists given as an
    immutable tuple (a decoder's, a view's) or as a list of mutable fields changed in place between
    messages. rclpy's deserialisation of the encoded bytes and our decoder both give each message's
    own list; the decoded tuples of one list are one object while it is among the recent ones."""
    from rclpy.serialization import deserialize_message

    PointCloud2 = message_class("sensor_msgs/msg/PointCloud2")
    rng = np.random.default_rng(5)
    base = [("x", 0, 8, 1), ("y", 8, 8, 1), ("differential_pressure", 16, 8, 1)]
    layouts = [
        base,
        base[:2],
        [*base[:2], ("differential_pressure", 16, 8, 2)],
        [*base[:2], ("differential_pressure", 17, 8, 1)],
        [*base[:2], ("differential_pressurf", 16, 8, 1)],
        [*base, ("status", 24, 2, 1)],
    ]
    mutable = [SimpleNamespace(name=n, offset=o, datatype=d, count=c) for n, o, d, c in layouts[0]]
    last: dict[int, tuple] = {}
    for k in range(600):
        j = int(rng.integers(len(layouts)))
        want = layouts[j]
        if k % 2:
            fields = (
                tuple(cdr.PointField(*f) for f in want)
                if k % 4 == 1
                else last.get(j) or tuple(cdr.PointField(*f) for f in want)
            )
        else:  # the same list object, its fields rewritten where they lie
            del mutable[len(want) :]
            while len(mutable) < len(want):
                mutable.append(SimpleNamespace(name="", offset=0, datatype=0, count=0))
            for f, (n, o, d, c) in zip(mutable, want):
                f.name, f.offset, f.datatype, f.count = n, o, d, c
            fields = mutable
        m = SimpleNamespace(
            header=SimpleNamespace(stamp=SimpleNamespace(sec=k, nanosec=0), frame_id="f" * (k % 8)),
            height=1,
            width=1,
            fields=fields,
            is_bigendian=bool(k % 3 == 1),
            point_step=int(rng.integers(1, 2**32)),
            row_step=int(rng.integers(1, 2**32)),
            data=rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes(),
            is_dense=bool(k % 5 < 3),
        )
        b = cdr.point_cloud2(m)
        typed = deserialize_message(b, PointCloud2)
        assert [(f.name, f.offset, f.datatype, f.count) for f in typed.fields] == want, k
        decoded = cdr.point_cloud2_from(b)
        _same(decoded, typed, f"cloud {k}")  # the fields, and what follows them read where they end
        got = decoded.fields
        assert got == tuple(want) and type(got) is tuple and all(type(f) is cdr.PointField for f in got), k
        if j in last and cdr._FIELD_LISTS and any(f is last[j] for _, f in cdr._FIELD_LISTS):
            assert got is last[j], k
        last[j] = got
