"""The ground station's clock, read in the vehicle's: when a streamed target was *sent*.

A target is taken when the bridge next polls its station socket, up to one loop iteration
(tens of ms) after it arrived; a moving target stamped then is stamped late, and a dock
followed at 0.2 m/s trails by 2-4 mm for it. SET_POSITION_TARGET_LOCAL_NED carries the
sender's ``time_boot_ms`` (ms since the station booted, MAVLink common.xml). The offset
between that clock and the vehicle's comes from the least of (vehicle time at arrival -
time_boot_ms) over recent targets (below: with the stamp's rounding averaged out); the
target's time is then its time_boot_ms plus that offset, late only by about the least
transit.

The arrival is the kernel's receive stamp where the transport has one (UDP on Linux:
``Transport.stamp_arrivals``), else the poll's time. With the poll's time the least is biased
by the phase between the station's sends and the bridge's polls, which stays put for seconds
when both run at commensurate rates from one machine's clock (10 Hz into a 10 Hz loop): every
target then waits about as long, the least wait is that phase, and the target is taken as sent
that much later than it was. Measured on the live stream (``harness.stream``, a dock at
0.22 m/s): with the poll's time the vehicle followed 0.64 mm behind at 10 Hz and 1.28 mm behind
at 50 Hz (1.27 and 1.82 mm RMS); with the kernel's stamp, 0.07 mm (0.10 mm RMS).

time_boot_ms counts whole milliseconds, so each (arrival - time_boot_ms) is the offset plus
the transit (>= 0) plus the stamp's rounding (within one ms). The least of them picks the most
extreme rounding, not only the least transit: on the live stream a single stamp rounded the
other way (a send late by over half a ms, rounded up) made the least 0.5 ms lower for the
whole window, and every target of the next 3.2 s (64 at 20 Hz) was taken as sent 0.5 ms early,
a lead of 0.16 mm at 0.29 m/s. The offset is therefore the mean of the offsets within one
``QUANTUM`` (1 ms) of the least: the rounding averages out, one stamp rounded the other way
moves it by 1/64 of a ms, and it is late only by the transit's spread inside that ms (tens of
us on one machine), where the least alone could be up to a whole ms early.

The window is the last ``WINDOW`` targets, so a station clock that drifts against the
vehicle's (ppm) or restarts is followed. A station that sends time_boot_ms = 0
(many do), or a stamp that goes backwards, or one that would put the target in the future or
more than ``MAX_AGE_S`` in the past, is stamped at its poll, as before.
"""

from __future__ import annotations

from collections import deque

WINDOW = 64
MAX_AGE_S = 0.5
QUANTUM = 1e-3      # s, time_boot_ms's resolution


class StationClock:
    """Maps a station's time_boot_ms to the vehicle's clock (see the module docstring)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._offsets: deque[float] = deque(maxlen=WINDOW)
        self._last_ms: int | None = None

    def sent_at(self, time_boot_ms: int, polled: float | None) -> float | None:
        """The vehicle time (s) a target stamped ``time_boot_ms`` was sent, given the vehicle
        time ``polled`` (s) it arrived (or was taken) at; ``polled`` itself where the stamp
        cannot be used, None when neither is known."""
        if polled is None:
            return None
        ms = int(time_boot_ms)
        if ms <= 0 or (self._last_ms is not None and ms < self._last_ms):
            self.reset()                     # no stamp, or a station that restarted
            if ms <= 0:
                return polled
        self._last_ms = ms
        self._offsets.append(polled - ms / 1e3)
        sent = ms / 1e3 + self._offset()
        return sent if polled - MAX_AGE_S <= sent <= polled else polled

    def _offset(self) -> float:
        """The mean of the window's offsets within one QUANTUM of the least (s)."""
        least = min(self._offsets)
        near = [o for o in self._offsets if o < least + QUANTUM]
        return sum(near) / len(near)
