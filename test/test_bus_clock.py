"""The module bus's clock on the node's (ll_sensors.core.bus_clock, module_driver stamp:=bus_offset):
the least-delayed frame's offset, slewed down, in order, following a drifting bus clock."""

import numpy as np
import pytest

from ll_sensors.core.bus_clock import BusClock

MS = 1_000_000
PERIOD = 10 * MS


def test_a_backlog_at_start_up_is_forgotten_and_the_stamps_stay_in_order():
    """The first 6 frames are read together 53 ms after the first was sent (the driver started
    late); then every frame takes 0.3 ms. The estimate slews down from 53 ms (no faster than the
    slew), but no stamp is later than its frame's receipt: the burst is stamped at its receipt, 1 ns
    apart, and every frame after it at bus + 0.3 ms exactly; the stamps never go back."""
    clock = BusClock(window=10.0, slew=0.1)
    offset = 1_797_000_000 * 10**9  # node clock minus bus clock
    stamps, receipts, offsets = [], [], []
    for k in range(300):
        bus = k * PERIOD
        receipt = int(offset + (53 * MS if k < 6 else bus + 300_000))  # sent 0..50 ms, read at 53
        stamps.append(clock.stamp(bus, receipt))
        receipts.append(receipt)
        offsets.append(clock.offset_ns)
    stamps, receipts = np.array(stamps), np.array(receipts)
    assert np.diff(stamps).min() >= 1
    np.testing.assert_array_equal(stamps[:6], receipts[0] + np.arange(6))  # the burst: its receipt, 1 ns apart
    err = stamps - (offset + np.arange(300) * PERIOD)
    assert err[0] == 53 * MS  # the first frame knows no better
    assert np.all(err[6:] == 300_000)  # the receipt while the estimate is ahead, then the least delay
    assert np.all(stamps[6:] <= receipts[6:])
    converged = int(np.argmax(np.array(offsets) == offset + 300_000))  # the estimate itself: slewed
    assert 40 <= converged <= 70  # 52.7 ms at 1 ms per frame: no faster (the slew), no slower


@pytest.mark.parametrize("ppm", [-200.0, 200.0])
def test_a_drifting_bus_clock_is_followed_in_either_direction(ppm):
    """The bus clock runs 200 ppm slow or fast against the node's; each frame is delayed 0.2 to
    2 ms at random. Over 5 minutes the stamp stays within the window's drift (200 ppm of 10 s:
    2 ms) of the least delay (0.2 ms): a constant offset would be 60 ms off by then."""
    rng = np.random.default_rng(4)
    clock = BusClock(window=10.0, slew=0.1)
    errs = []
    for k in range(30_000):
        true = k * PERIOD  # node clock when the frame was sent
        bus = int(true * (1 + ppm * 1e-6))
        receipt = true + int(rng.uniform(0.2, 2.0) * MS)
        errs.append(clock.stamp(bus, receipt) - true)
    errs = np.array(errs[1000:]) / MS  # after the first 10 s window
    if ppm > 0:  # the newest frames have the least offset: the recent least delay
        assert 0.2 <= errs.min() and errs.max() <= 0.2 + 0.5
    else:  # the window's oldest: ahead of the truth by up to the drift over the window
        assert 0.2 - 2.0 - 0.01 <= errs.min() and errs.max() <= 0.2


def test_settings_are_checked():
    with pytest.raises(ValueError, match="window"):
        BusClock(window=0.0)
    with pytest.raises(ValueError, match="slew"):
        BusClock(slew=1.0)
