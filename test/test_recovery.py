"""recover_bag never loses what it was given: a flipped byte in chunk k of n costs chunk k only, a
truncation costs only what follows the last complete chunk, the original stays until the mended
copy is verified (and is kept), and a file that is not MCAP is refused and left alone. The chunks
a test expects are read with the mcap library's own reader, not with the code under test."""

from __future__ import annotations

import random
import struct
import subprocess

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk

from ll_experiment.graph_runner import executable
from ll_recording.bag import BagWriter, DamagedBag, iter_raw, mcap_file, recover

TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/odom": "nav_msgs/msg/Odometry",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def payload(ns: int, extra: int) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<iI", ns // 10**9, ns % 10**9) + bytes(random.Random(ns).randbytes(extra))


def make_bag(path, n=3000):
    """A closed bag of about 14 chunks: three topics at different rates."""
    w = BagWriter(path, chunk_size=16384, custom_data={"controller": "rise_ll"})
    for t, ty in TOPICS.items():
        w.add_topic(t, ty)
    for k in range(n):
        ns = k * 10_000_000
        w.write("/clock", payload(ns, 8), ns)
        w.write("/odom", payload(ns, 64), ns)
        if k % 50 == 0:
            w.write("/diagnostics", payload(ns, 200), ns)
    w.close()
    return path


def chunks_of(path):
    """[(offset, length, [(topic, log_time, data), ...])] per chunk, from the summary's chunk index."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        data = open(path, "rb").read()
    out = []
    channels = {cid: ch.topic for cid, ch in summary.channels.items()}
    for ci in summary.chunk_indexes:
        body = data[ci.chunk_start_offset + 9 : ci.chunk_start_offset + ci.chunk_length]
        chunk = Chunk.read(ReadDataStream(__import__("io").BytesIO(body)))
        msgs = [
            (channels[r.channel_id], r.log_time, r.data) for r in breakup_chunk(chunk, True) if isinstance(r, Message)
        ]
        out.append((ci.chunk_start_offset, ci.chunk_length, msgs))
    return out


def all_messages(bag):
    with open(mcap_file(bag), "rb") as f:
        return [
            (ch.topic, m.log_time, m.data)
            for _, ch, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)
        ]


def test_every_chunk_repeats_the_schemas_and_channels(tmp_path):
    f = mcap_file(make_bag(tmp_path / "b"))
    data = f.read_bytes()
    chunks = chunks_of(f)
    assert len(chunks) >= 10
    for off, length, _ in chunks:
        recs = breakup_chunk(Chunk.read(ReadDataStream(__import__("io").BytesIO(data[off + 9 : off + length]))), True)
        assert {r.topic for r in recs if isinstance(r, Channel)} == set(TOPICS)


@pytest.mark.parametrize("where", ["first", "middle", "last", "header"])
def test_a_flipped_byte_in_chunk_k_costs_chunk_k_only(tmp_path, where):
    bag = make_bag(tmp_path / "b")
    f = mcap_file(bag)
    chunks = chunks_of(f)
    k = {"first": 0, "middle": len(chunks) // 2, "last": len(chunks) - 1, "header": 3}[where]
    off, length, lost = chunks[k]
    data = bytearray(f.read_bytes())
    # in the compressed data, or (header) in the chunk's length field, which breaks the record walk
    pos = off + 1 + 3 if where == "header" else off + length - 40
    data[pos] ^= 0x5A
    f.write_bytes(bytes(data))
    corrupt = bytes(data)
    expected = [m for i, (_, _, msgs) in enumerate(chunks) if i != k for m in msgs]
    with pytest.raises(DamagedBag, match="unreadable"):
        list(iter_raw(bag))
    r = subprocess.run([str(executable("ll_recording", "recover_bag")), str(bag)], capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "could not keep: 1 unreadable chunk" in r.stderr
    assert all_messages(bag) == expected  # every message of the other n-1 chunks
    damaged = f.with_name(f.name + ".damaged")
    assert damaged.read_bytes() == corrupt  # the original, as it was given
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as rd:
        assert sum(c.msgcount for c in rd.connections) == len(expected)
    if where != "header":  # the message index after the chunk says what it held
        assert f"lost {sum(1 for m in lost if m[0] == '/odom')}" in r.stdout


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_truncation_keeps_every_chunk_before_the_cut(tmp_path, seed):
    bag = make_bag(tmp_path / "b")
    f = mcap_file(bag)
    chunks = chunks_of(f)
    data = f.read_bytes()
    cut = random.Random(seed).randrange(chunks[1][0], len(data) - 100)
    f.write_bytes(data[:cut])
    expected = [m for off, length, msgs in chunks if off + length <= cut for m in msgs]
    r = recover(bag)
    assert all_messages(bag) == expected
    assert sum(r.kept.values()) == len(expected)
    assert not r.complete or cut >= chunks[-1][0] + chunks[-1][1]


def test_an_intact_bag_is_left_as_it_is(tmp_path):
    bag = make_bag(tmp_path / "b")
    before = mcap_file(bag).read_bytes()
    r = recover(bag)
    assert r.complete and r.damaged_copy is None and r.lost == {}
    assert mcap_file(bag).read_bytes() == before
    assert sum(r.kept.values()) == len(all_messages(bag))


def test_a_file_that_is_not_mcap_is_refused_and_left_alone(tmp_path):
    d = tmp_path / "notabag"
    d.mkdir()
    f = d / "notabag_0.mcap"
    f.write_bytes(b"this is not an mcap file\n" * 100)
    r = subprocess.run([str(executable("ll_recording", "recover_bag")), str(d)], capture_output=True, text=True)
    assert r.returncode == 2 and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr
    assert f.read_bytes() == b"this is not an mcap file\n" * 100 and sorted(p.name for p in d.iterdir()) == [
        "notabag_0.mcap"
    ]


@pytest.mark.parametrize("cut", ["the last 8 bytes", "at a chunk boundary"])
def test_a_killed_recorders_bag_is_a_clear_error_for_the_report_until_recover_bag_closes_it(tmp_path, cut):
    """A file without its footer (the recorder killed) is named as such by the report's check, with
    the command that mends it, not an AnyReaderError traceback; after recover_bag it reads."""
    from ll_experiment.bag_series import BagError, check_bag, topic_counts

    bag = make_bag(tmp_path / "b")
    f = mcap_file(bag)
    data = f.read_bytes()
    if cut == "the last 8 bytes":
        f.write_bytes(data[:-8])
    else:
        off, length, _ = chunks_of(f)[5]
        f.write_bytes(data[: off + length])
    with pytest.raises(BagError, match="recover_bag"):
        check_bag(bag)
    r = subprocess.run([str(executable("ll_recording", "recover_bag")), str(bag)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    check_bag(bag)
    assert topic_counts(bag)["/clock"] > 0


@pytest.mark.parametrize("meta", ["missing", "binary"])
def test_recover_bag_writes_a_missing_or_unreadable_metadata_yaml(tmp_path, meta):
    from ll_experiment.bag_series import BagError, check_bag, topic_counts

    bag = make_bag(tmp_path / "b")
    counts = topic_counts(bag)
    if meta == "missing":
        (bag / "metadata.yaml").unlink()
    else:
        (bag / "metadata.yaml").write_bytes(bytes(range(256)))
    with pytest.raises(BagError, match="metadata.yaml"):
        check_bag(bag)
    r = subprocess.run([str(executable("ll_recording", "recover_bag")), str(bag)], capture_output=True, text=True)
    assert r.returncode == 0 and "metadata.yaml" in r.stdout, r.stdout + r.stderr
    check_bag(bag)
    assert topic_counts(bag) == counts
    assert (bag / "metadata.yaml.damaged").is_file() == (meta == "binary")
