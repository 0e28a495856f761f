"""The ground station's clock, read in the vehicle's: when a streamed target was *sent*.

A target is taken when the bridge next polls its station socket, up to one loop iteration
(tens of ms) after it arrived; a moving target stamped then is stamped late, and a dock
followed at 0.2 m/s trails by 2-4 mm for it. SET_POSITION_TARGET_LOCAL_NED carries the
sender's ``time_boot_ms`` (ms since the station booted, MAVLink common.xml), and the least of
(vehicle time at arrival - time_boot_ms) over the last ``WINDOW`` targets is the offset
between that clock and the vehicle's plus the least transit. A station clock that drifts
against the vehicle's (ppm) or restarts is followed.

How a target's send time is taken depends on what "arrival" is:

* **The kernel's receive stamp** (UDP on Linux: ``Transport.stamp_arrivals``): the arrival is
  itself a bound on the send time, late only by the transit. time_boot_ms counts whole ms, so
  each (arrival - time_boot_ms) is also off by the stamp's rounding, within one ``QUANTUM``
  (1 ms); the send was therefore no later than time_boot_ms + the least + one QUANTUM. The
  target is taken as sent at the earlier of the two bounds: never early, late by about the
  transit on one machine, and by at most one ms past the least transit when the transit
  jitters by more. Until 2026-12-23 it was time_boot_ms + the least, which picks the most
  extreme rounding: on the live stream a single stamp rounded the other way (a send late by
  over half a ms, rounded up) made the least 0.5 ms lower for the whole window, and every
  target of the next 3.2 s (64 at 20 Hz) was taken as sent 0.5 ms early, a lead of 0.16 mm at
  0.29 m/s; a station whose sends fall anywhere in its ms is up to one ms early that way.
* **The poll's time**, where the transport has no stamp: each target's wait for the bridge's
  loop (up to tens of ms) is far more than the rounding, and the target is taken as sent at
  time_boot_ms + the least: late by the least wait. The least is biased by the phase between
  the station's sends and the bridge's polls, which stays put for seconds when both run at
  commensurate rates from one machine's clock (10 Hz into a 10 Hz loop): every target then
  waits about as long, and is taken as sent that much later than it was. Measured on the live
  stream (``harness.stream``, a dock at 0.22 m/s): with the poll's time the vehicle followed
  0.64 mm behind at 10 Hz and 1.28 mm behind at 50 Hz (1.27 and 1.82 mm RMS); with the
  kernel's stamp, 0.07 mm (0.10 mm RMS).

A station that sends time_boot_ms = 0 (many do), or a stamp that goes backwards, or one that
would put the target in the future or more than ``MAX_AGE_S`` in the past, is stamped at its
arrival (or poll), as is a non-finite time.
"""

from __future__ import annotations

import math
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

    def sent_at(self, time_boot_ms: int, polled: float | None,
                arrived: bool = False) -> float | None:
        """The vehicle time (s) a target stamped ``time_boot_ms`` was sent, given the vehicle
        time ``polled`` (s) it arrived (``arrived`` True: the kernel's stamp) or was taken at
        (False: the poll's time); ``polled`` itself where the stamp cannot be used, None when
        neither is known."""
        if polled is None or not math.isfinite(polled):
            return polled
        ms = int(time_boot_ms)
        if ms <= 0 or (self._last_ms is not None and ms < self._last_ms):
            self.reset()                     # no stamp, or a station that restarted
            if ms <= 0:
                return polled
        self._last_ms = ms
        self._offsets.append(polled - ms / 1e3)
        least = ms / 1e3 + min(self._offsets)
        sent = min(polled, least + QUANTUM) if arrived else least
        return sent if polled - MAX_AGE_S <= sent <= polled else polled
