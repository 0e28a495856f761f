"""The clock rules of a service: which clocks there are, which one runs by default, and who
may not step.

Lockstep: one physics step per command frame (the plant waits for the controller). Real time:
the wall clock paces both. A peer that carries no frame stamp to step on (ArduSub's
MANUAL_CONTROL) runs in real time only; ArduPilot's JSON physics is lockstep on the firmware's
frame counter only (``plant_sim.config``).
"""

from __future__ import annotations

from auv_hil.errors import ConfigError

CLOCKS = ("lockstep", "realtime")


def require_realtime(clock: str) -> None:
    """ConfigError unless ``clock`` is realtime: MANUAL_CONTROL has no frame stamp to step on."""
    if clock != "realtime":
        raise ConfigError("ardusub runs in real time only: MANUAL_CONTROL carries no frame "
                          "stamp to step on (use clock realtime, or leave it unset)")


def clock_for(clock: str | None, realtime_only: bool) -> str:
    """The clock a service runs: ``clock`` if given, else lockstep (real time for a peer that
    cannot step, ``realtime_only``); ConfigError for lockstep with such a peer."""
    if clock is None:
        return "realtime" if realtime_only else "lockstep"
    if realtime_only:
        require_realtime(clock)
    return clock
