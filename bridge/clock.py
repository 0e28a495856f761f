"""The vehicle's clock as the controller sees it, from MAVLink TIMESYNC (#111).

The controller asks with ``tc1 = 0, ts1 = its monotonic time (ns)``; the vehicle answers with
``tc1 = its clock (ns), ts1`` echoed. With the round trip ``rtt`` measured on the controller, the
vehicle clock at the reply's arrival is ``tc1 + rtt / 2``, so ``offset = tc1 - (ts1 + rtt / 2)``
maps the controller's monotonic clock onto the vehicle's. Of the last ``window`` exchanges the
one with the smallest round trip is used: its midpoint assumption is the least wrong.
"""

from __future__ import annotations

import time

from auv_hil.link.wire import dialect as d

MAX_RTT_S = 5.0


class VehicleClock:
    """TIMESYNC requests at ``period`` s and the minimum-RTT estimate of the vehicle's clock."""

    def __init__(self, period: float = 1.0, window: int = 10) -> None:
        self.period, self.window = period, window
        self.samples: list[tuple[float, float]] = []   # (rtt_s, offset_s), oldest first
        self.best: tuple[float, float] | None = None   # the minimum-RTT sample of the window
        self.replies = 0
        self._asked = -1e9

    def request(self) -> d.MAVLink_timesync_message | None:
        """A TIMESYNC request if one is due (every ``period`` s), else None."""
        now = time.monotonic()
        if now - self._asked < self.period:
            return None
        self._asked = now
        return d.MAVLink_timesync_message(0, time.monotonic_ns())

    def on_timesync(self, m) -> bool:
        """Take a TIMESYNC reply (a request, tc1 = 0, is not ours to answer); True if used."""
        if m.tc1 == 0:
            return False
        rtt = (time.monotonic_ns() - m.ts1) / 1e9
        if not (0 <= rtt < MAX_RTT_S):
            return False
        self.samples = [*self.samples[-(self.window - 1):], (rtt, m.tc1 / 1e9 - (m.ts1 / 1e9
                                                                                 + rtt / 2))]
        self.best = min(self.samples)
        self.replies += 1
        return True

    @property
    def rtt(self) -> float | None:
        """The round trip (s) of the sample in use."""
        return None if self.best is None else self.best[0]

    def now(self) -> float | None:
        """The vehicle's clock now (s), or None before the first reply."""
        return None if self.best is None else time.monotonic() + self.best[1]
