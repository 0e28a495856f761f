"""The ground station's clock in the vehicle's (``bridge.station_clock``): a streamed target is
stamped when it was sent, not when the bridge's loop read it."""

from __future__ import annotations

import numpy as np

from bridge.station_clock import MAX_AGE_S, StationClock


def test_a_target_is_stamped_when_it_was_sent_whatever_the_poll_delay():
    """The station's clock runs 100 s behind the vehicle's; each target waits 0.1-20 ms for the
    bridge's poll. After a few targets the stamps are the send times to within the least
    wait (0.1 ms), where the poll times were up to 20 ms late."""
    rng = np.random.default_rng(3)
    clock = StationClock()
    errors = []
    for k in range(200):
        sent_vehicle = 100.0 + 0.1 * k
        polled = sent_vehicle + rng.uniform(1e-4, 0.02)
        stamp = clock.sent_at(round((sent_vehicle - 100.0 + 5.0) * 1e3), polled)
        errors.append(stamp - sent_vehicle)
    late = np.array(errors[20:])
    assert np.all(late >= 0.0) and late.max() < 2e-3, late.max()


def test_a_station_without_a_stamp_or_with_one_that_goes_back_is_stamped_at_the_poll():
    clock = StationClock()
    assert clock.sent_at(0, 12.5) == 12.5          # time_boot_ms = 0: not a clock
    assert clock.sent_at(1000, 12.6) == 12.6       # the first stamped target: its poll
    assert abs(clock.sent_at(1100, 12.71) - 12.7) < 1e-9
    assert clock.sent_at(50, 12.8) == 12.8         # the station restarted: a new offset
    assert clock.sent_at(5, None) is None          # no vehicle clock yet


def test_a_stamp_is_never_in_the_future_nor_older_than_the_limit():
    clock = StationClock()
    clock.sent_at(1000, 10.0)
    # a stamp that jumps 10 s ahead of the offset would be a target from the future
    assert clock.sent_at(20000, 10.1) == 10.1
    clock = StationClock()
    clock.sent_at(1000, 10.0)
    # a target whose stamp says it is older than MAX_AGE_S is stamped at its poll
    assert clock.sent_at(1001, 10.0 + MAX_AGE_S + 1.0) == 10.0 + MAX_AGE_S + 1.0
