"""rosbag2 directories (metadata.yaml + one .mcap) written without ROS: what `ros2 bag info`,
rosbags' AnyReader, Foxglove and the mcap library's ROS 2 decoder all read.

The .mcap is chunked and zstd-compressed, and every chunk repeats the schema and channel records of
every topic so far (MCAP allows identical repeats), so each chunk can be read alone: a recording
whose writer is killed keeps every chunk written so far, and a chunk damaged on disk costs only its
own messages. `recover()` (the `recover_bag` command) writes a mended copy beside the original,
verifies it and only then puts it in place, keeping the original as `<name>.mcap.damaged`.
Not a core (it does I/O with the mcap, rosbags and yaml libraries); it imports no rclpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import yaml
from mcap.reader import NonSeekingReader
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer

from .recovery import Scan, scan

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


def leading_stamp_ns(data: bytes | memoryview, at: int = 4) -> int | None:
    """The Time at the start of a CDR payload (after the 4-byte encapsulation header), or at byte
    `at` of it (a MarkerArray's first marker's, after the markers' count: 8)."""
    if len(data) < at + 8 or data[1] not in (0, 1):
        return None
    order = "little" if data[1] == 1 else "big"
    sec = int.from_bytes(bytes(data[at : at + 4]), order, signed=True)
    nsec = int.from_bytes(bytes(data[at + 4 : at + 8]), order, signed=False)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


@lru_cache(maxsize=1)
def typestore():
    """rosbags' Jazzy type store, made once a process (it generates its readers per store)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def message_definition(msgtype: str) -> tuple[str, str]:
    """(concatenated .msg definition, RIHS01 type hash) from rosbags' Jazzy type store."""
    store = typestore()
    try:
        return store.generate_msgdef(msgtype, ros_version=2)[0], store.hash_rihs01(msgtype)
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
        self._records: list[Schema | Channel] = []
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.closed = False
        self.write_metadata()

    def add_topic(self, name: str, msgtype: str, qos: list[dict] | None = None) -> None:
        if name in self.topics:
            return
        text, type_hash = message_definition(msgtype)
        encoding = "ros2msg" if text else ""
        if msgtype not in self._schemas:
            sid = self._writer.register_schema(name=msgtype, encoding=encoding, data=text.encode())
            self._schemas[msgtype] = sid
            self._records.append(Schema(id=sid, name=msgtype, encoding=encoding, data=text.encode()))
        qos = qos or default_qos()
        metadata = {"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False)}
        cid = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[msgtype], metadata=metadata
        )
        self._records.append(
            Channel(id=cid, topic=name, message_encoding="cdr", schema_id=self._schemas[msgtype], metadata=metadata)
        )
        self.topics[name] = _Topic(name, msgtype, cid, qos, type_hash)

    def _repeat_definitions(self) -> None:
        """Open the new chunk with every schema and channel so far: each chunk reads alone."""
        builder = self._writer._Writer__chunk_builder  # mcap==1.6.0 (pinned): the chunk being filled
        for rec in self._records:
            (builder.add_schema if isinstance(rec, Schema) else builder.add_channel)(rec)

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
            self._repeat_definitions()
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


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # the C one where PyYAML was built with libyaml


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
    # libyaml's emitter (PyYAML's C binding, the same text): the pure-Python one took 13 ms a call
    # here, and the lockstep's recorder rewrites this file every 0.2 s.
    text = yaml.dump({"rosbag2_bagfile_information": info}, Dumper=_DUMPER, sort_keys=False)
    tmp.write_text(text)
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


class DamagedBag(ValueError):
    """A bag whose .mcap has unreadable chunks or bytes; the message says which (recover_bag mends it)."""


def describe_damage(sc: Scan) -> str:
    parts = []
    if sc.lost_chunks:
        parts.append(
            f"{len(sc.lost_chunks)} of {sc.chunks} chunks unreadable ("
            + ", ".join(f"chunk {c.index}: {c.reason}" for c in sc.lost_chunks[:3])
            + (", ..." if len(sc.lost_chunks) > 3 else "")
            + ")"
        )
    if sc.unreadable_bytes:
        parts.append(f"{sc.unreadable_bytes} bytes in no record")
    if sc.orphans:
        parts.append(f"{sc.orphans} messages of unknown channels")
    return "; ".join(parts) or "intact"


def iter_raw(bag: Path, allow_partial: bool = False) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, log_time_ns, cdr bytes) in file order. A damaged file (a chunk that fails or
    is cut off, bytes in no record) raises DamagedBag naming the damage, unless allow_partial. A
    killed recorder's file, whose last chunk is complete but which has no summary, is intact."""
    sc = scan(mcap_file(bag))
    if sc.damaged and not allow_partial:
        raise DamagedBag(f"{bag}: damaged: {describe_damage(sc)}; run recover_bag to keep the intact part")
    for m in sc.messages:
        ch = sc.channels.get(m.channel_id)
        if ch is None:
            continue
        schema = sc.schemas.get(ch.schema_id)
        yield ch.topic, schema.name if schema else "", m.log_time, m.data


@dataclass
class Recovery:
    kept: dict[str, int]  # topic -> messages in the recovered bag
    lost: dict[str, int]  # topic -> messages of unreadable chunks (from their message index)
    lost_chunks: int
    chunks: int
    unreadable_bytes: int
    orphans: int
    damaged_copy: Path | None  # where the original now is (None: it was intact and stays)
    metadata_written: bool = False  # metadata.yaml was missing or unreadable and is written anew

    @property
    def complete(self) -> bool:
        return not (self.lost_chunks or self.unreadable_bytes or self.orphans)


def recover(bag: Path) -> Recovery:
    """Mend a bag: keep every message of every intact chunk, skip the damaged ones. The mended file
    is written beside the original (`<bag>.recovering/`), read back with CRC validation and
    compared message by message; only then does it take the original's place, and the original
    is kept as `<name>.mcap.damaged` (a file that needed no mending is left as it was). Raises
    NotMcap for a file that is not MCAP, leaving it alone."""
    bag = Path(bag)
    src = mcap_file(bag)
    directory = src.parent
    sc = scan(src)
    custom = {}
    old_meta = directory / "metadata.yaml"
    meta_ok = False
    try:
        info = yaml.safe_load(old_meta.read_text())["rosbag2_bagfile_information"]
        custom, meta_ok = info.get("custom_data") or {}, isinstance(info["topics_with_message_count"], list)
    except (OSError, ValueError, yaml.YAMLError, KeyError, TypeError):  # missing, binary, not rosbag2's
        custom = {}
    tmp_dir = directory.parent / (directory.name + ".recovering")
    if tmp_dir.exists():
        for p in tmp_dir.iterdir():
            p.unlink()
        tmp_dir.rmdir()
    w = BagWriter(tmp_dir, custom_data=custom)
    for cid in sorted({m.channel_id for m in sc.messages} & set(sc.channels)):
        ch = sc.channels[cid]
        schema = sc.schemas.get(ch.schema_id)
        q = ch.metadata.get("offered_qos_profiles")
        w.add_topic(ch.topic, schema.name if schema else "", yaml.safe_load(q) if q else default_qos())
    kept = [m for m in sc.messages if m.channel_id in sc.channels]
    for m in kept:
        w.write(sc.channels[m.channel_id].topic, m.data, m.log_time, m.publish_time)
    w.close()
    # Verify: the mended file reads back, CRCs and all, with exactly the messages kept.
    back = list(NonSeekingReader(open(w.mcap_path, "rb"), validate_crcs=True).iter_messages(log_time_order=False))
    if len(back) != len(kept) or any(b[2].data != m.data for b, m in zip(back, kept)):
        raise RuntimeError(f"recover: the mended copy in {tmp_dir} does not read back; the original is untouched")
    kept_counts = {t.name: t.count for t in w.topics.values()}
    damaged_copy = None
    mend_file = sc.damaged or not sc.closed
    if mend_file:
        damaged_copy = src.with_name(src.name + ".damaged")
        os.replace(src, damaged_copy)
        os.replace(w.mcap_path, src)
    else:
        w.mcap_path.unlink()
    if mend_file or not meta_ok:  # the metadata of what the file holds now
        if not meta_ok and old_meta.exists():
            os.replace(old_meta, directory / "metadata.yaml.damaged")
        meta = yaml.safe_load((tmp_dir / "metadata.yaml").read_text())
        info = meta["rosbag2_bagfile_information"]
        info["relative_file_paths"] = [src.name]
        info["files"][0]["path"] = src.name
        (directory / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    (tmp_dir / "metadata.yaml").unlink()
    tmp_dir.rmdir()
    return Recovery(
        kept_counts,
        dict(sc.lost_per_topic()),
        len(sc.lost_chunks),
        sc.chunks,
        sc.unreadable_bytes,
        sc.orphans,
        damaged_copy,
        not meta_ok,
    )
