"""Plant service settings (validated once, at the edge)."""

from __future__ import annotations

from dataclasses import dataclass, field

from auv_hil.errors import ConfigError
from auv_hil.link.endpoint import MAX_BUSY_POLL_US
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.wire import ardusub
from auv_hil.service.flags import KERNELS

CLOCKS = ("lockstep", "realtime")
PROFILES = ("auv-hil", "ardusub", "ardupilot-json")
RELEASES = ("thrust", "start", "never")   # ardupilot-json: when the moored vehicle is let go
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
    profile: str = "auv-hil"
    busy_poll_us: float = 0.0   # poll the link without sleeping this long per wait (0: off)
    kernels: str = "compiled"   # "numpy": the numpy reference, numba never loaded
    manual_max_wrench: tuple[float, ...] = ardusub.DEFAULT_MANUAL_MAX
    release: str = "thrust"     # ardupilot-json: "thrust" (first thruster outside its dead
                                # band), "start" (at once) or "never" (a bench test)
    home_depth: float = 0.0     # ardupilot-json: depth (m) of the scenario's z = 0 below the
                                # firmware's home (the sea surface)

    def validate(self) -> None:
        if self.kernels not in KERNELS:
            raise ConfigError(f"kernels must be one of {KERNELS}, got {self.kernels!r}")
        if not 0 <= self.busy_poll_us <= MAX_BUSY_POLL_US:
            raise ConfigError(f"busy_poll_us must be in [0, {MAX_BUSY_POLL_US}] us, got "
                              f"{self.busy_poll_us}")
        if self.profile not in PROFILES:
            raise ConfigError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        if self.profile == "ardusub":
            ardusub.require_realtime(self.clock)
        if self.profile == "ardupilot-json":
            if self.clock != "lockstep":
                raise ConfigError("ardupilot-json is lockstep on the firmware's frame counter: "
                                  "leave clock unset (or lockstep)")
            if not self.listen.startswith("udp://"):
                raise ConfigError(f"ardupilot-json listens on udp://HOST:PORT (SITL's JSON "
                                  f"physics port, 9002 + 10 x instance), got {self.listen}")
        if not (0.0 <= self.home_depth <= 1000.0):
            raise ConfigError(f"home_depth must be in [0, 1000] m, got {self.home_depth}")
        if self.release not in RELEASES:
            raise ConfigError(f"release must be one of {RELEASES}, got {self.release!r}")
        ardusub.check_scale(self.manual_max_wrench)
        if self.clock not in CLOCKS:
            raise ConfigError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        if not self.command_timeout > 0:
            raise ConfigError(f"command_timeout must be > 0 s, got {self.command_timeout}")
        if len(self.failsafe_wrench) != 6 or len(self.max_wrench) != 6:
            raise ConfigError("failsafe_wrench and max_wrench need 6 values [X Y Z K M N]")
        if any(v <= 0 for v in self.max_wrench):
            raise ConfigError("max_wrench entries must be > 0")
        if self.compute_delay_ms < 0:
            raise ConfigError("compute_delay_ms must be >= 0")

    def run_scenario(self):
        """The scenario this plant runs: the file's, with ``duration`` (s) in place of its own
        when one is given."""
        from auv_hil.model.scenario import load_scenario
        sc = load_scenario(self.scenario)
        return sc if self.duration is None else sc.with_(duration_s=float(self.duration))

    def check(self) -> str:
        """Everything start-up would refuse, without opening a socket: the settings, the
        scenario and its vehicle, the addresses (and their exposure), the signing key, the
        output paths' directories. Returns a one-line summary; raises ConfigError."""
        from auv_hil.link.transport.base import check_exposure, parse_url
        from auv_hil.link.wire.signing import load_key
        from auv_hil.model.scenario import load_scenario
        from auv_hil.model.vehicle import load_vehicle
        from auv_hil.service.runtime import check_output_dirs
        self.validate()
        sc = load_scenario(self.scenario)
        load_vehicle(sc.vehicle)
        if self.profile == "ardupilot-json":
            from auv_hil.model.vehicle import require_thrusters
            require_thrusters(sc.vehicle)
        for url in (self.listen, self.gcs):
            if url:
                parse_url(url)
        check_exposure([self.listen, self.gcs, self.zenoh_connect], self.signing_key is not None,
                       self.insecure, "plant")
        if self.signing_key:
            load_key(self.signing_key)
        check_output_dirs(self.tlog, self.stats_json, self.record, self.ready_file)
        return (f"scenario {sc.name} (vehicle {sc.vehicle}), {self.clock}, profile "
                f"{self.profile}, listen {self.listen}, "
                f"{'signed' if self.signing_key else 'unsigned'}")

