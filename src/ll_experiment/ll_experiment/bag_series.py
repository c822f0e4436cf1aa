"""A recorded run (rosbag2 directory) -> the same time series as the offline loop, so that the
summary, table and plots are computed from the recording alone."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ll_common.interfaces import COMMAND, CONTROL_WRENCH, DIAGNOSTICS, LL_WRENCH, ODOM, PRESSURE, REFERENCE, TRUE_WRENCH
from ll_control.core.allocation import applied_wrench
from ll_description.core.frames import quaternion_to_roll_pitch, quaternion_to_yaw
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_sensors.core.cloud import match_modules, unpack_msg

from .loop import RECORD_FIELDS


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def wrench6(msg) -> np.ndarray:
    f, m = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z])


def read_messages(bag: Path, topics: set[str]) -> dict[str, dict[int, object]]:
    """{topic: {stamp_ns: deserialized message}} for stamped topics. A type ll_common.cdr decodes
    is read as the nodes read it (its view: every field of the message, the same values to the
    bit; 2.7x cheaper than rosbags' deserialisation, most of a 60-s bag's reading), anything else
    (another type, bytes the view cannot read) by rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from ll_common.cdr import DECODERS

    out: dict[str, dict[int, object]] = {t: {} for t in topics}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            decode, msg = DECODERS.get(conn.msgtype), None
            if decode is not None:
                try:
                    msg = decode(raw)
                except (ValueError, struct.error):  # NotLittleEndian is a ValueError
                    msg = None
            if msg is None:
                msg = reader.deserialize(raw, conn.msgtype)
            out[conn.topic][_stamp(msg)] = msg
    return out


def nearest(series: dict[int, object], tolerance_ns: int) -> dict[int, object]:
    """A lookup {stamp: message} that also answers a stamp within tolerance_ns of one it holds
    (the nearest): the cloud of a hardware bus is stamped by the bus's clock (module_driver's
    bus_offset), a little after the odom of the same sample."""
    keys = np.array(sorted(series), dtype=np.int64)

    class Near(dict):
        def get(self, t, default=None):
            if t in series:
                return series[t]
            i = int(np.searchsorted(keys, t))
            best = min((j for j in (i - 1, i) if 0 <= j < keys.size), key=lambda j: abs(int(keys[j]) - t), default=None)
            if best is None or abs(int(keys[best]) - t) > tolerance_ns:
                return default
            return series[int(keys[best])]

    return Near(series)


def records_from_bag(
    bag: Path, vehicle: Vehicle | None = None, namespace: str = "", bus_tolerance_ns: int = 0
) -> dict[str, np.ndarray]:
    """The offline loop's record fields, one row per odom sample of the bag. Every topic is matched
    to the odom by its stamp, exactly; bus_tolerance_ns > 0 (a run on the module bus: the HIL
    bench, the vehicle) matches the cloud and the lateral-line wrench to the nearest stamp within it."""
    v = vehicle or load_vehicle()
    ns = namespace.rstrip("/")
    names = {t: t.resolved(ns) for t in (ODOM, REFERENCE, TRUE_WRENCH, LL_WRENCH, CONTROL_WRENCH, COMMAND, PRESSURE)}
    m = read_messages(bag, set(names.values()))
    if bus_tolerance_ns > 0:  # the controller's outputs too: clocked by the lateral line (input_sync wrench)
        for t in (LL_WRENCH, PRESSURE, REFERENCE, CONTROL_WRENCH, COMMAND):
            m[names[t]] = nearest(m[names[t]], bus_tolerance_ns)
    odom = m[names[ODOM]]
    if not odom:
        raise ValueError(f"{bag}: no messages on {names[ODOM]}")
    B = v.thruster_matrix()
    ports = v.port_positions()
    nan3, nan6 = np.full(3, np.nan), np.full(6, np.nan)
    rec: dict[str, list] = {k: [] for k in RECORD_FIELDS}  # the offline loop's fields, one row per sample
    for t in sorted(odom):
        o = odom[t]
        p, q, tw = o.pose.pose.position, o.pose.pose.orientation, o.twist.twist
        rec["t"].append(t * 1e-9)
        rec["eta"].append([p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
        rec["attitude"].append(quaternion_to_roll_pitch(q.x, q.y, q.z, q.w))
        rec["nu"].append([tw.linear.x, tw.linear.y, tw.angular.z])
        r = m[names[REFERENCE]].get(t)
        if r is None:
            rec["eta_d"].append(nan3)
            rec["nu_d"].append(nan3)
        else:
            rp, rq, rt = r.pose.pose.position, r.pose.pose.orientation, r.twist.twist
            rec["eta_d"].append([rp.x, rp.y, quaternion_to_yaw(rq.x, rq.y, rq.z, rq.w)])
            rec["nu_d"].append([rt.linear.x, rt.linear.y, rt.angular.z])
        for key, topic in (("true_wrench", TRUE_WRENCH), ("ll_wrench", LL_WRENCH)):
            w = m[names[topic]].get(t)
            rec[key].append(nan6 if w is None else wrench6(w))
        cw = m[names[CONTROL_WRENCH]].get(t)
        rec["tau_request"].append(nan3 if cw is None else wrench6(cw)[[0, 1, 5]])
        cmd = m[names[COMMAND]].get(t)
        u = np.full(B.shape[1], np.nan) if cmd is None else np.array(cmd.effort, dtype=float)
        rec["thrust"].append(u)
        rec["tau_applied"].append(applied_wrench(B, u))  # the allocator's own B u: the same bits
        pc = m[names[PRESSURE]].get(t)
        if pc is None:
            rec["readings"].append(np.full(v.n_modules, np.nan))
        else:
            rec["readings"].append(match_modules(unpack_msg(pc), v.module_ids, ports)[0])
    return {k: np.asarray(val, dtype=float) for k, val in rec.items()}


class BagError(ValueError):
    """A bag that cannot be read as a run: the message names the problem in one line."""


def check_bag(bag: Path) -> None:
    """Raise BagError for a bag that is missing, has an unreadable metadata.yaml, no .mcap, or
    damaged chunks (recover_bag mends those); return quietly for a readable one."""
    import yaml

    from ll_recording.bag import describe_damage, mcap_file
    from ll_recording.recovery import NotMcap, scan

    bag = Path(bag)
    if not bag.is_dir():
        raise BagError(f"{bag}: no such bag directory")
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    except FileNotFoundError:
        raise BagError(f"{bag}: no metadata.yaml (a killed recording? run recover_bag, which writes it)") from None
    except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError) as exc:
        reason = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
        raise BagError(
            f"{bag}/metadata.yaml is not rosbag2 metadata ({reason}); run recover_bag, which writes it"
        ) from None
    try:
        sc = scan(mcap_file(bag))
    except (FileNotFoundError, NotMcap) as exc:
        raise BagError(str(exc)) from None
    if sc.damaged:
        raise BagError(f"{bag}: damaged: {describe_damage(sc)}; run recover_bag to keep the intact part")
    if not sc.closed:
        raise BagError(
            f"{bag}: the .mcap ends without its footer (a killed recorder?): run recover_bag, which closes it"
        )
    if not sc.messages:
        raise BagError(f"{bag}: the bag holds no messages")


def bag_topics(bag: Path) -> dict[str, str]:
    """{topic: type} from a bag's metadata.yaml."""
    import yaml

    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in meta["topics_with_message_count"]}


def bag_namespace(bag: Path) -> str:
    """The namespace the run's graph was pushed into ('' for the root), from where its odom is."""
    tail = "/" + ODOM.name
    odoms = sorted(t for t, ty in bag_topics(bag).items() if t.endswith(tail) and ty == ODOM.type)
    if tail in odoms or not odoms:
        return ""
    if len(odoms) > 1:
        raise ValueError(f"{bag}: several runs in one bag ({', '.join(odoms)}): give the namespace")
    return odoms[0][: -len(tail)]


def declared_duration(bag: Path) -> float | None:
    """The duration [s] the recorded run declared (custom_data, written by the launch files and
    scripts/reproduce), None where the bag does not say."""
    from ll_recording.bag import custom_data

    try:
        return float(custom_data(bag)["duration"])
    except (KeyError, ValueError, TypeError):
        return None


def controller_of(bag: Path) -> str | None:
    """The control law of a recorded run: the bag's custom_data (a launch file or scripts/reproduce
    writes it), else what controller_node said on /diagnostics (a by-hand recording)."""
    from ll_recording.bag import custom_data

    name = custom_data(bag).get("controller")
    if name:
        return name
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == DIAGNOSTICS.name]
        for conn, _, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if st.name.endswith("controller_node"):
                    for kv in st.values:
                        if kv.key == "controller":
                            return kv.value
    return None


def topic_counts(bag: Path) -> dict[str, int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}
