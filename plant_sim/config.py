"""Plant service settings (validated once, at the edge)."""

from __future__ import annotations

from dataclasses import dataclass, field

from auv_hil.transport.impair import Impairment

CLOCKS = ("lockstep", "realtime")
# An absurd-wrench guard, not a thruster model: commands beyond it are refused, never applied.
DEFAULT_MAX_WRENCH = (2000.0, 2000.0, 2000.0, 1000.0, 1000.0, 1000.0)


@dataclass
class PlantConfig:
    """Everything ``auv-hil plant`` needs. Times in s unless the name says otherwise."""

    scenario: str
    listen: str
    clock: str = "lockstep"
    gcs: str | None = None
    tlog: str | None = None
    stats_json: str | None = None
    record: str | None = None
    sysid: int = 1
    compid: int = 1
    command_timeout: float = 0.5
    failsafe_wrench: tuple[float, ...] = (0.0,) * 6
    max_wrench: tuple[float, ...] = DEFAULT_MAX_WRENCH
    gcs_rate_hz: float = 10.0
    resend_timeout: float = 0.5
    compute_delay_ms: float = 0.0
    wait_for_controller: bool = True
    zenoh_connect: str | None = None
    impairment: Impairment = field(default_factory=Impairment)
    signing_key: str | None = None
    insecure: bool = False
    duration: float | None = None
    ready_file: str | None = None

    def validate(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        if not self.command_timeout > 0:
            raise ValueError(f"command_timeout must be > 0 s, got {self.command_timeout}")
        if len(self.failsafe_wrench) != 6 or len(self.max_wrench) != 6:
            raise ValueError("failsafe_wrench and max_wrench need 6 values [X Y Z K M N]")
        if any(v <= 0 for v in self.max_wrench):
            raise ValueError("max_wrench entries must be > 0")
        if self.compute_delay_ms < 0:
            raise ValueError("compute_delay_ms must be >= 0")
