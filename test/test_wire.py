"""The module bus wire format and its decoder: faults are counted, dropped, and survived."""

import numpy as np
import pytest

from ll_description.core.vehicle import VehicleConfigError
from ll_sensors.core.calibration import load_calibration
from ll_sensors.core.wire import FrameDecoder, crc16, crc16_ccitt, encode, frame_size
from ll_sim.module_bus import BusEmulator, Faults

RNG = np.random.default_rng(3)


def frames(n=200):
    return [(k * 10_000, RNG.integers(1638, 14746, 18), np.zeros(18, bool)) for k in range(n)]


def test_crc_and_layout():
    assert crc16_ccitt(b"123456789") == 0x29B1 == crc16(b"123456789")  # CRC-16/CCITT-FALSE check value
    f = encode(7, 123456, np.arange(18), np.eye(18, dtype=bool)[3])
    assert len(f) == frame_size(18) == 58 and f[:2] == b"\xa5\x5a"
    (out,) = FrameDecoder(18).feed(f)
    assert out.seq == 7 and out.t_us == 123456 and list(out.raw) == list(range(18))
    assert list(np.flatnonzero(out.invalid)) == [3]


@pytest.mark.parametrize("split", [1, 3, 57, 1000])
def test_any_read_boundaries(split):
    data = b"".join(encode(k + 1, t, r, i) for k, (t, r, i) in enumerate(frames(50)))
    dec = FrameDecoder(18)
    got = []
    for i in range(0, len(data), split):
        got += dec.feed(data[i : i + split])
    assert [f.seq for f in got] == list(range(1, 51)) and dec.stats.noise_bytes == 0


def test_faults_are_counted_dropped_and_survived(tmp_path):
    emu = BusEmulator(tmp_path / "tty", Faults(bad_crc=7, truncate=11, duplicate=5, reorder=13, noise=3))
    try:
        data = b"".join(emu.frames(frames(300)))
    finally:
        emu.close()
    dec = FrameDecoder(18)
    got = dec.feed(data)
    seqs = [f.seq for f in got]
    assert seqs == sorted(set(seqs))  # in order, no duplicates delivered
    s = dec.stats
    broken = {k for k in range(1, 301) if k % 7 == 0 or k % 11 == 0}
    reordered = {k for k in range(1, 301) if k % 13 == 0}
    duplicated = {k for k in range(1, 301) if k % 5 == 0} - broken - reordered
    assert s.bad_crc >= len(broken) and s.duplicates == len(duplicated) and s.noise_bytes > 0
    # a held-back frame comes after its successor: out of order, unless that successor was broken
    assert s.out_of_order == len({k for k in reordered - broken if k + 1 not in broken})
    expected = set(range(1, 301)) - broken
    # a held-back (reordered) frame arrives after its successor and is dropped as out of order
    assert expected - reordered <= set(seqs) <= expected
    assert s.lost == len(set(range(1, max(seqs) + 1)) - set(seqs))


def test_garbage_only_yields_nothing():
    dec = FrameDecoder(18)
    assert dec.feed(RNG.integers(0, 256, 5000, dtype=np.uint8).tobytes()) == []
    assert dec.stats.frames == 0


def test_calibration(vehicle, tmp_path):
    cal = load_calibration(None, vehicle)
    p = np.linspace(-2000, 2000, 18)
    back = cal.to_pascal(cal.to_counts(p))
    assert np.abs(back - p).max() <= cal.resolution.max() / 2 + 1e-9
    bad = tmp_path / "cal.yaml"
    text = (
        __import__("pathlib").Path(__file__).parents[1] / "src" / "ll_sensors" / "config" / "modules_calibration.yaml"
    ).read_text()
    bad.write_text(text.replace("{module_id: 5, port: [0.35, 300.0]}", "{module_id: 5, port: [0.30, 300.0]}"))
    with pytest.raises(VehicleConfigError, match="module 5 port"):
        load_calibration(bad, vehicle)
    bad.write_text(text.replace("{module_id: 17, port: [-0.175, 180.0]}", "{module_id: 16, port: [-0.175, 0.0]}"))
    with pytest.raises(VehicleConfigError, match="exactly one channel"):
        load_calibration(bad, vehicle)


def _frames(seqs, t0_us=0):
    raw = np.arange(18, dtype=np.uint16)
    return b"".join(encode(s, t0_us + 10_000 * i, raw) for i, s in enumerate(seqs))


def test_a_module_reset_is_followed_within_two_frames():
    """The bus restarts (sequence and time from 0, port still open): the decoder follows the new
    sequence at its second frame instead of dropping every frame for as long as the bus had run."""
    d = FrameDecoder(18)
    before = d.feed(_frames(range(5000, 5100)))
    after = d.feed(_frames(range(0, 50), t0_us=0))
    assert len(before) == 100 and [f.seq for f in after] == list(range(50))
    assert after[0].resync and not any(f.resync for f in after[1:])
    assert (d.stats.resyncs, d.stats.out_of_order, d.stats.lost, d.stats.wild) == (1, 0, 0, 0)


def test_one_wild_sequence_number_is_dropped_and_counted_not_lost():
    """A valid-CRC frame with a wild sequence number between good ones: dropped as wild; it no
    longer makes lost 2147482538 and stalls the stream."""
    d = FrameDecoder(18)
    got = d.feed(_frames(list(range(100)) + [2_000_000_000] + list(range(100, 200))))
    assert [f.seq for f in got] == list(range(200))
    assert (d.stats.wild, d.stats.lost, d.stats.resyncs, d.stats.out_of_order) == (1, 0, 0, 0)
    # a jump within max_gap is loss, counted as before
    d2 = FrameDecoder(18)
    d2.feed(_frames([0, 1, 2, 500, 501]))
    assert d2.stats.lost == 497 and d2.stats.resyncs == 0


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_bad_crc_counts_each_corrupted_frame_once(tmp_path, seed):
    """2000 frames, every 50th with a flipped byte and every 70th cut in half (5 are both): 63
    corrupted frames, so bad_crc is 63, not more (a sync word inside a broken frame's bytes is
    not another broken frame)."""
    rng = np.random.default_rng(seed)
    samples = [(k * 10_000, rng.integers(0, 65536, 18), np.zeros(18, bool)) for k in range(2000)]
    emu = BusEmulator(tmp_path / "tty", Faults(bad_crc=50, truncate=70))
    try:
        data = b"".join(emu.frames(samples))
    finally:
        emu.close()
    dec = FrameDecoder(18)
    got = dec.feed(data)
    corrupted = {k for k in range(1, 2001) if k % 50 == 0 or k % 70 == 0}
    assert len(corrupted) == 63
    assert dec.stats.bad_crc + dec.stats.bad_header == 63, dec.stats
    assert [f.seq for f in got] == sorted(set(range(1, 2001)) - corrupted)
