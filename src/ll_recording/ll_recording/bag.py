"""rosbag2 directories (metadata.yaml + one .mcap) written without ROS: what `ros2 bag info`,
rosbags' AnyReader, Foxglove and the mcap library's ROS 2 decoder all read.

The .mcap is chunked and zstd-compressed, and schema and channel records are written into the
chunks, so a recording whose writer is killed keeps every chunk written so far; `recover()` (the
`recover_bag` command) rewrites such a file with its summary and a true metadata.yaml.
Not a core (it does I/O with the mcap, rosbags and yaml libraries); it imports no rclpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

ROSBAG2_VERSION = 9  # Jazzy
# Types whose CDR payload starts with a builtin_interfaces/Time (a std_msgs/Header or Clock.clock).
STAMPED_FIRST = {
    "rosgraph_msgs/msg/Clock",
    "sensor_msgs/msg/PointCloud2",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/WrenchStamped",
    "sensor_msgs/msg/JointState",
    "diagnostic_msgs/msg/DiagnosticArray",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TwistStamped",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/AccelWithCovarianceStamped",
}


def leading_stamp_ns(data: bytes | memoryview) -> int | None:
    """The Time at the start of a CDR payload (after the 4-byte encapsulation header)."""
    if len(data) < 12 or data[1] not in (0, 1):
        return None
    order = "little" if data[1] == 1 else "big"
    sec = int.from_bytes(bytes(data[4:8]), order, signed=True)
    nsec = int.from_bytes(bytes(data[8:12]), order, signed=False)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


_TYPESTORE = None


def message_definition(msgtype: str) -> tuple[str, str]:
    """(concatenated .msg definition, RIHS01 type hash) from rosbags' Jazzy type store."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    try:
        return _TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0], _TYPESTORE.hash_rihs01(msgtype)
    except Exception:  # a type rosbags does not know: recorded without a schema text
        return "", ""


def default_qos() -> list[dict]:
    inf = {"sec": 9223372036, "nsec": 854775807}
    return [
        {
            "history": "keep_last",
            "depth": 1000,
            "reliability": "reliable",
            "durability": "volatile",
            "deadline": dict(inf),
            "lifespan": dict(inf),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(inf),
            "avoid_ros_namespace_conventions": False,
        }
    ]


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    qos: list[dict]
    type_hash: str
    count: int = 0


@dataclass
class BagWriter:
    """Write serialized (CDR) messages to `directory`/ (must not exist, or be empty)."""

    directory: Path
    chunk_size: int = 256 * 1024
    compression: str = "zstd"
    custom_data: dict[str, str] = field(default_factory=dict)
    topics: dict[str, _Topic] = field(default_factory=dict)

    def __post_init__(self) -> None:
        d = self.directory = Path(self.directory)
        if d.exists() and any(d.iterdir()):
            raise FileExistsError(f"bag directory {d} exists and is not empty")
        d.mkdir(parents=True, exist_ok=True)
        self.mcap_path = d / f"{d.name}_0.mcap"
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if self.compression not in comp:
            raise ValueError(f"compression must be one of {sorted(comp)}, got '{self.compression}'")
        # Every chunk is flushed to the OS as soon as it is made (see write), so a killed process loses
        # only the chunk still being filled.
        self._file = open(self.mcap_path, "xb")
        self._writer = Writer(self._file, chunk_size=self.chunk_size, compression=comp[self.compression])
        self._writer.start(profile="ros2", library="cephalobot ll_recording.bag")
        self._file.flush()
        self._pos = self._file.tell()
        self._schemas: dict[str, int] = {}
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.closed = False
        self.write_metadata()

    def add_topic(self, name: str, msgtype: str, qos: list[dict] | None = None) -> None:
        if name in self.topics:
            return
        text, type_hash = message_definition(msgtype)
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding="ros2msg" if text else "", data=text.encode()
            )
        qos = qos or default_qos()
        cid = self._writer.register_channel(
            topic=name,
            message_encoding="cdr",
            schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False)},
        )
        self.topics[name] = _Topic(name, msgtype, cid, qos, type_hash)

    def write(self, name: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        t = self.topics[name]
        self._writer.add_message(
            channel_id=t.channel_id,
            log_time=int(log_time_ns),
            data=bytes(data),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=t.count,
        )
        pos = self._file.tell()
        if pos != self._pos:  # the writer emitted a chunk: hand it to the OS now
            self._file.flush()
            self._pos = pos
        t.count += 1
        self.t_min = log_time_ns if self.t_min is None else min(self.t_min, log_time_ns)
        self.t_max = log_time_ns if self.t_max is None else max(self.t_max, log_time_ns)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def write_metadata(self) -> None:
        write_metadata(
            self.directory,
            self.mcap_path.name,
            [(t.name, t.msgtype, t.qos, t.type_hash, t.count) for t in self.topics.values()],
            self.t_min or 0,
            (self.t_max or 0) - (self.t_min or 0),
            self.custom_data,
        )

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._file.close()
        self.write_metadata()


def write_metadata(
    directory: Path,
    mcap_name: str,
    topics: list[tuple[str, str, list, str, int]],
    start_ns: int,
    duration_ns: int,
    custom_data: dict[str, str] | None = None,
) -> None:
    count = sum(t[4] for t in topics)
    info = {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration_ns)},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
        "message_count": int(count),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": n,
                    "type": ty,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": q,
                    "type_description_hash": h,
                },
                "message_count": int(c),
            }
            for n, ty, q, h, c in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [mcap_name],
        "files": [
            {
                "path": mcap_name,
                "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
                "duration": {"nanoseconds": int(duration_ns)},
                "message_count": int(count),
            }
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": "jazzy",
    }
    tmp = Path(directory) / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    os.replace(tmp, Path(directory) / "metadata.yaml")


def custom_data(bag: Path) -> dict[str, str]:
    """The custom_data of a bag's metadata.yaml (e.g. which controller the run used)."""
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
    return dict(meta["rosbag2_bagfile_information"].get("custom_data") or {})


def mcap_file(bag: Path) -> Path:
    bag = Path(bag)
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise FileNotFoundError(f"{bag}: expected one .mcap file, found {len(files)}")
    return files[0]


def iter_raw(bag: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, log_time_ns, cdr bytes) in file order; reads a truncated file up to its last
    complete chunk."""
    with open(mcap_file(bag), "rb") as f:
        # Streaming, record by record: needs no summary, so it reads a file cut short too.
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                yield channel.topic, schema.name if schema else "", message.log_time, message.data
        except Exception:  # end of a truncated file: stop at the last complete chunk
            return


def recover(bag: Path) -> dict[str, int]:
    """Rewrite a bag whose writer was killed: every message of every complete chunk is kept, the
    summary and metadata.yaml are made anew. Returns message counts per topic."""
    bag = Path(bag)
    src = mcap_file(bag)
    qos: dict[str, list] = {}
    types: dict[str, str] = {}
    msgs = []
    with open(src, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic not in types:
                    types[channel.topic] = schema.name if schema else ""
                    q = channel.metadata.get("offered_qos_profiles")
                    qos[channel.topic] = yaml.safe_load(q) if q else default_qos()
                msgs.append((channel.topic, message.log_time, message.publish_time, message.data))
        except Exception:
            pass
    old_meta = bag / "metadata.yaml"
    custom = {}
    if old_meta.is_file():
        try:
            custom = yaml.safe_load(old_meta.read_text())["rosbag2_bagfile_information"].get("custom_data") or {}
        except Exception:
            custom = {}
    tmp_dir = bag.parent / (bag.name + ".recovering")
    if tmp_dir.exists():
        for p in tmp_dir.iterdir():
            p.unlink()
        tmp_dir.rmdir()
    w = BagWriter(tmp_dir, custom_data=custom)
    for topic, ty in types.items():
        w.add_topic(topic, ty, qos[topic])
    for topic, lt, pt, data in msgs:
        w.write(topic, data, lt, pt)
    w.close()
    counts = {t.name: t.count for t in w.topics.values()}
    os.replace(w.mcap_path, src)
    meta = yaml.safe_load((tmp_dir / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"] = [src.name]
    info["files"][0]["path"] = src.name
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    (tmp_dir / "metadata.yaml").unlink()
    tmp_dir.rmdir()
    return counts
