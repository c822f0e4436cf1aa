"""Reading a damaged .mcap record by record, keeping every intact chunk (pure: no ROS).

An MCAP file is the magic, then records: opcode (1 byte), length (uint64), content. Our writer
(ll_recording.bag) repeats the schema and channel records in every chunk, so each intact chunk
can be read alone. `scan` walks the records; a chunk that does not decompress or fails its CRC is
skipped by its length and counted lost (with its messages per channel, from the message index
records that follow it, where those are intact); where a length is broken it resynchronises on the
next chunk that validates. Bytes that belong to no record (a cut-off tail, a stretch between two
chunks) are counted too. Nothing is written here."""

from __future__ import annotations

import io
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message, MessageIndex, Schema
from mcap.stream_reader import breakup_chunk

MAGIC = b"\x89MCAP0\r\n"
SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, FOOTER = 0x03, 0x04, 0x05, 0x06, 0x07, 0x02
KNOWN = set(range(0x01, 0x10))


class NotMcap(ValueError):
    """The file is not an MCAP file (no magic): nothing to recover, and nothing is touched."""


@dataclass
class LostChunk:
    index: int  # its place among the file's chunks (0-based)
    offset: int  # byte offset of the record
    reason: str
    start_ns: int | None = None
    end_ns: int | None = None
    messages: Counter = field(default_factory=Counter)  # channel id -> messages (from the message index)


@dataclass
class Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)  # of intact chunks, in file order
    chunks: int = 0
    lost_chunks: list[LostChunk] = field(default_factory=list)
    unreadable_bytes: int = 0  # bytes in no record: a cut tail, a resynchronised stretch
    closed: bool = False  # the file ends with its footer and magic
    orphans: int = 0  # messages whose channel no intact record defines

    @property
    def damaged(self) -> bool:
        return bool(self.lost_chunks or self.unreadable_bytes or self.orphans)

    def topic(self, channel_id: int) -> str:
        ch = self.channels.get(channel_id)
        return ch.topic if ch else f"<channel {channel_id}>"

    def lost_per_topic(self) -> Counter:
        out: Counter = Counter()
        for lc in self.lost_chunks:
            for cid, n in lc.messages.items():
                out[self.topic(cid)] += n
        return out


def _chunk(body: bytes) -> Chunk:
    return Chunk.read(ReadDataStream(io.BytesIO(body)))


def _try_chunk(body: bytes) -> tuple[Chunk | None, list | None, str]:
    try:
        chunk = _chunk(body)
    except Exception as exc:  # a header that does not parse
        return None, None, f"chunk header unreadable ({type(exc).__name__})"
    try:
        return chunk, breakup_chunk(chunk, validate_crc=True), ""
    except Exception as exc:  # zstd/lz4 error, CRC mismatch, records that do not parse
        return chunk, None, f"{type(exc).__name__}: {str(exc)[:80]}"


def _resync(data: bytes, start: int) -> int | None:
    """The offset of the next chunk record that validates, searching from start."""
    pos = data.find(bytes([CHUNK]), start)
    while pos != -1 and pos + 9 <= len(data):
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end <= len(data):
            _, records, _ = _try_chunk(data[pos + 9 : end])
            if records is not None:
                return pos
        pos = data.find(bytes([CHUNK]), pos + 1)
    return None


def scan(path: str | Path) -> Scan:
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise NotMcap(f"{path}: not an MCAP file (no MCAP magic at the start)")
    out = Scan()
    pos = len(MAGIC)
    last_lost: LostChunk | None = None
    while pos < len(data):
        if len(data) - pos < 9:
            out.closed = data[pos:] == MAGIC[: len(data) - pos] and out.closed
            if data[pos:] != MAGIC[: len(data) - pos]:
                out.unreadable_bytes += len(data) - pos
            break
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if op not in KNOWN or end > len(data):
            nxt = _resync(data, pos + 1)
            if nxt is None:
                # A cut-off tail: a chunk begun but not finished counts as one lost chunk.
                if op == CHUNK:
                    out.chunks += 1
                    out.lost_chunks.append(LostChunk(out.chunks - 1, pos, "cut off (file truncated)"))
                out.unreadable_bytes += len(data) - pos
                break
            if op == CHUNK:  # a chunk whose length field is broken: lost, up to the next chunk that validates
                out.chunks += 1
                last_lost = LostChunk(out.chunks - 1, pos, "record length broken")
                out.lost_chunks.append(last_lost)
            else:
                out.unreadable_bytes += nxt - pos
            pos = nxt
            continue
        body = data[pos + 9 : end]
        if op == CHUNK:
            out.chunks += 1
            chunk, records, why = _try_chunk(body)
            if records is None:
                last_lost = LostChunk(
                    out.chunks - 1,
                    pos,
                    why,
                    chunk.message_start_time if chunk else None,
                    chunk.message_end_time if chunk else None,
                )
                out.lost_chunks.append(last_lost)
            else:
                last_lost = None
                for r in records:
                    if isinstance(r, Schema):
                        out.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        out.channels[r.id] = r
                    elif isinstance(r, Message):
                        out.messages.append(r)
        elif op == MESSAGE_INDEX:
            if last_lost is not None:
                try:
                    mi = MessageIndex.read(ReadDataStream(io.BytesIO(body)))
                    last_lost.messages[mi.channel_id] += len(mi.records)
                except Exception:
                    pass
        elif op in (SCHEMA, CHANNEL):
            try:
                rec = (Schema if op == SCHEMA else Channel).read(ReadDataStream(io.BytesIO(body)))
                (out.schemas if op == SCHEMA else out.channels)[rec.id] = rec
            except Exception:
                out.unreadable_bytes += end - pos
        elif op == MESSAGE:  # a message outside chunks (not ours, but valid MCAP)
            try:
                out.messages.append(Message.read(ReadDataStream(io.BytesIO(body)), length))
            except Exception:
                out.unreadable_bytes += end - pos
        elif op == FOOTER:
            out.closed = data[end:] == MAGIC
            if not out.closed:
                out.unreadable_bytes += len(data) - end
            break
        pos = end
    known = set(out.channels)
    out.orphans = sum(1 for m in out.messages if m.channel_id not in known)
    return out
