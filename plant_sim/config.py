"""Plant service settings (validated once, at the edge); each option of ``auv-hil plant``
declared once, as a field of :class:`PlantConfig` (``auv_hil.service.options``)."""

from __future__ import annotations

from dataclasses import dataclass

from auv_hil.errors import ConfigError
from auv_hil.link.transport.base import check_exposure, parse_url
from auv_hil.link.wire.signing import load_key
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle, require_thrusters
from auv_hil.service.clocks import CLOCKS, clock_for
from auv_hil.service.flags import ServiceConfig, nonneg, positive
from auv_hil.service.options import Vector, check_options, option
from auv_hil.service.runtime import check_output_dirs

PROFILES = ("auv-hil", "ardusub", "ardupilot-json")
RELEASES = ("thrust", "start", "never")   # ardupilot-json: when the moored vehicle is let go
# An absurd-wrench guard, not a thruster model: commands beyond it are refused, never applied.
DEFAULT_MAX_WRENCH = (2000.0, 2000.0, 2000.0, 1000.0, 1000.0, 1000.0)
MAX_HOME_DEPTH = 1000.0   # m: deeper than any site this plant stands for


def _home_depth_ok(depth: float) -> None:
    if depth > MAX_HOME_DEPTH:
        raise ConfigError(f"home_depth must be in [0, {MAX_HOME_DEPTH:g}] m, got {depth}")


def _positive_entries(w: tuple[float, ...]) -> None:
    if any(v <= 0 for v in w):
        raise ConfigError("max_wrench entries must be > 0")


@dataclass(kw_only=True)
class PlantConfig(ServiceConfig):
    """Everything ``auv-hil plant`` needs. Times in s unless the name says otherwise; wrenches
    [X Y Z K M N] in N and N m. A field with an ``option`` is a flag, a TOML key and a check."""

    scenario: str = option(help="built-in scenario or TOML path")
    # None: the default for the peer, set at construction (so a config always has its clock)
    clock: str | None = option(None, choices=CLOCKS,
                               help="default lockstep (realtime with --profile ardusub)")
    profile: str = option(
        "auv-hil", choices=PROFILES,
        help="ardusub: behave like an ArduSub flight controller (ATTITUDE + LOCAL_POSITION_NED "
        "out, MANUAL_CONTROL in; real time). ardupilot-json: be ArduPilot SITL's external "
        "physics (--model JSON): servo PWM in, IMU and position out, lockstep on the "
        "firmware's frames; --listen its JSON port (udp://127.0.0.1:9002)")
    release: str = option(
        "thrust", choices=RELEASES,
        help="ardupilot-json: hold the vehicle still at the scenario's start until a thruster "
        "first runs (thrust, the default), not at all (start) or for good (never: a bench "
        "test); the scenario's clock starts at the release")
    home_depth: float = option(
        0.0, type=nonneg, metavar="M", unit="m", rule=_home_depth_ok,
        help="ardupilot-json: the scenario's z = 0 is this far below the firmware's home, the "
        "sea surface (default 0)")
    nav_out: str | None = option(
        None, metavar="udp://HOST:PORT",
        help="ardupilot-json: also be the companion computer's navigation drivers: send the "
        "scenario's DVL (VISION_POSITION_DELTA) and dock fix (VISION_POSITION_ESTIMATE) to the "
        "firmware's MAVLink link there (the scenario needs a [navigation] table)")
    nav_origin: tuple[float, ...] = option(
        (33.810313, -118.393867, 0.0), type=Vector(3), metavar="LAT,LON,ALT", unit="deg, m",
        help="with --nav-out: the estimator origin sent (SET_GPS_GLOBAL_ORIGIN; default the "
        "harness's sea-level home)")
    listen: str = option(metavar="URL",
                         help="udp://HOST:PORT or zenoh://HOST:PORT to serve the controller on")
    gcs: str | None = option(None, metavar="udp://HOST:PORT",
                             help="also stream to a ground station")
    zenoh_connect: str | None = option(None, metavar="tcp/HOST:PORT",
                                       help="join an existing Zenoh router instead of listening")
    record: str | None = option(None, metavar="NPZ", help="write the true trajectory on exit")
    command_timeout: float = option(
        0.5, type=positive, metavar="S", unit="s",
        help="failsafe after this long without a valid command (default 0.5 s)")
    failsafe_wrench: tuple[float, ...] = option(
        (0.0,) * 6, type=Vector(6), metavar="X,Y,Z,K,M,N", unit="N, N m",
        help="wrench applied in failsafe (default zero: the buoyant hull rises)")
    max_wrench: tuple[float, ...] = option(
        DEFAULT_MAX_WRENCH, type=Vector(6), metavar="X,Y,Z,K,M,N", unit="N, N m",
        rule=_positive_entries,
        help="refuse commands beyond these magnitudes (default 2000 N, 1000 N m)")
    compute_delay_ms: float = option(
        0.0, type=nonneg, unit="ms",
        help="lockstep: controller compute delay modelled in simulated time")
    wait_for_controller: bool = option(
        True, flag="--no-wait", switch=True, negate=True,
        help="realtime: start the clock at once instead of at the first command")
    sysid: int = option(1, type=int, help="MAVLink system id of the vehicle")
    duration: float | None = option(None, type=positive, metavar="S", unit="s",
                                    help="run this long instead of the scenario's duration")
    ready_file: str | None = option(None, metavar="FILE",
                                    help="realtime: write this file when the clock starts")
    compid: int = 1
    gcs_rate_hz: float = 10.0
    resend_timeout: float = 0.5

    def __post_init__(self) -> None:
        if self.clock is None:
            self.clock = clock_for(None, self.profile == "ardusub")

    def validate(self) -> None:
        """ConfigError unless every option holds what it takes and the options agree."""
        check_options(self)
        if self.profile == "ardusub":
            clock_for(self.clock, realtime_only=True)
        if self.profile == "ardupilot-json":
            if self.clock != "lockstep":
                raise ConfigError("ardupilot-json is lockstep on the firmware's frame counter: "
                                  "leave clock unset (or lockstep)")
            if self.nav_out is not None and self.run_scenario().navigation is None:
                raise ConfigError(f"nav_out: scenario {self.scenario!r} has no [navigation] "
                                  "table (the DVL's and the fix's figures)")
            if not self.listen.startswith("udp://"):
                raise ConfigError(f"ardupilot-json listens on udp://HOST:PORT (SITL's JSON "
                                  f"physics port, 9002 + 10 x instance), got {self.listen}")

    def run_scenario(self):
        """The scenario this plant runs: the file's, with ``duration`` (s) in place of its own
        when one is given."""
        sc = load_scenario(self.scenario)
        return sc if self.duration is None else sc.with_(duration_s=float(self.duration))

    def check(self) -> str:
        """Everything start-up would refuse, without opening a socket: the settings, the
        scenario and its vehicle, the addresses (and their exposure), the signing key, the
        output paths' directories. Returns a one-line summary; raises ConfigError."""
        self.validate()
        scenario = load_scenario(self.scenario)
        load_vehicle(scenario.vehicle)
        if self.profile == "ardupilot-json":
            require_thrusters(scenario.vehicle)
        for url in (self.listen, self.gcs, self.nav_out):
            if url:
                parse_url(url)
        check_exposure([self.listen, self.gcs, self.zenoh_connect], self.signing_key is not None,
                       self.insecure, "plant")
        if self.signing_key:
            load_key(self.signing_key)
        check_output_dirs(self.tlog, self.stats_json, self.record, self.ready_file)
        return (f"scenario {scenario.name} (vehicle {scenario.vehicle}), {self.clock}, profile "
                f"{self.profile}, listen {self.listen}, "
                f"{'signed' if self.signing_key else 'unsigned'}")

