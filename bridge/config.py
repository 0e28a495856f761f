"""Bridge service settings (validated once, at the edge); each option of ``auv-hil bridge``
declared once, as a field of :class:`BridgeConfig` (``auv_hil.service.options``)."""

from __future__ import annotations

from dataclasses import dataclass

from auv_hil.controllers import PRESETS
from auv_hil.errors import ConfigError
from auv_hil.link.transport.base import check_exposure, parse_url
from auv_hil.link.wire.ardusub import GUIDED_CONTROLLER
from auv_hil.link.wire.signing import load_key
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.service.clocks import CLOCKS, clock_for
from auv_hil.service.flags import ServiceConfig, nonneg
from auv_hil.service.options import Parsed, Vector, check_options, option
from auv_hil.service.runtime import check_output_dirs
from bridge.autopilot import AUTOPILOTS, ArduSubOptions
from bridge.operator import Envelope


def _udp_station(url: str | None) -> None:
    if url is not None and not url.startswith("udp://"):
        raise ConfigError(f"gcs {url!r}: the ground-station link is udp://HOST:PORT")


@dataclass(kw_only=True)
class BridgeConfig(ServiceConfig):
    """Everything ``auv-hil bridge`` needs. Times in s unless the name says otherwise; wrenches
    [X Y Z K M N] in N and N m. A field with an ``option`` is a flag, a TOML key and a check."""

    controller: str = option(
        choices=sorted((*PRESETS, GUIDED_CONTROLLER)),
        help=f"one of our controllers, or {GUIDED_CONTROLLER} (with --autopilot ardusub): "
        "ArduSub's own GUIDED mode flies, given the target as SET_POSITION_TARGET_LOCAL_NED")
    connect: str = option(metavar="URL", help="udp://HOST:PORT or zenoh://HOST:PORT of the vehicle")
    scenario: str = option(help="scenario giving the vehicle model, Ts and the reference schedule")
    # None: the default for the peer, set at construction (so a config always has its clock)
    clock: str | None = option(None, choices=CLOCKS,
                               help="default lockstep (realtime with --autopilot ardusub)")
    autopilot: str = option(
        "auv-hil", choices=AUTOPILOTS,
        help="ardusub: talk to an ArduSub flight controller as a GCS (sysid 255): state from "
        "ATTITUDE + LOCAL_POSITION_NED, wrench as MANUAL_CONTROL")
    # ardusub: arm in MANUAL once it has a position; the scenario-frame NED position (m) of
    # the vehicle's EKF origin; the firmware's MANUAL_CONTROL -> thrust delay (vehicle ms)
    arm: bool = option(
        True, flag="--no-arm", switch=True, negate=True,
        help="ardusub: do not set MANUAL and arm the vehicle once it has a position (and do not "
        "disarm it on exit); wait until someone else does")
    local_origin: tuple[float, ...] = option(
        (0.0, 0.0, 0.0), type=Vector(3), metavar="X,Y,Z", unit="m",
        help="ardusub: where the vehicle's EKF origin is in the scenario's NED frame (m); added "
        "to LOCAL_POSITION_NED (default 0,0,0)")
    firmware_delay_ms: float = option(
        12.0, type=nonneg, metavar="MS", unit="ms",
        help="ardusub firmware: its delay from MANUAL_CONTROL to the thrusters in vehicle time, "
        "for the delay predictor (default 12, measured on SITL)")
    qp: str | None = option(None, choices=("daqp", "osqp"))
    target_system: int = option(1, type=int, help="MAVLink system id of the vehicle to control")
    zenoh_connect: str | None = option(None, metavar="tcp/HOST:PORT")
    record: str | None = option(
        None, metavar="NPZ",
        help="write per step t, eta, nu (as received), tau (controller) and applied (as the "
        "vehicle decodes it) on exit")
    gcs: str | None = option(
        None, metavar="udp://HOST:PORT", rule=_udp_station,
        help="operator's ground station: send it HEARTBEAT and POSITION_TARGET_LOCAL_NED, take "
        "SET_POSITION_TARGET_LOCAL_NED from it (default: the schedule)")
    operator_envelope: Envelope = option(
        Envelope(), type=Parsed(Vector((1, 2, 4)), Envelope.from_values, Envelope),
        metavar="XY[,ZMAX]",
        help="refuse operator targets outside the site: |x|, |y| <= XY m, from the sea surface "
        "down to ZMAX m (default 50,50: 100 m square, 50 m deep, any heading); or |x| <= X, "
        "|y| <= Y, |z| <= Z (m), |yaw| <= YAW (rad) in the scenario's frame")
    # fault injection, windows of vehicle time (s): (start, duration) and (start, duration, ms)
    inject_qp_failure: tuple[tuple[float, float], ...] = option(
        (), type=Vector(2), repeat=True, metavar="START,DURATION", unit="s",
        help="fault injection: every QP fails in this window of vehicle time (s)")
    inject_slow_step: tuple[tuple[float, float, float], ...] = option(
        (), type=Vector(3), repeat=True, metavar="START,DURATION,MS",
        help="fault injection: each step takes MS longer in this window (s)")
    ready_file: str | None = option(
        None, metavar="FILE",
        help="write this file once warmed up with the link open (when READY=1 is sent)")
    target_component: int = 1
    state_timeout: float = 0.5
    restart_jump: float = 1.0
    predict: str = "auto"
    max_predict: float = 0.25

    def __post_init__(self) -> None:
        if self.clock is None:
            self.clock = clock_for(None, self.autopilot == "ardusub")

    def ardusub_options(self) -> ArduSubOptions:
        """What the ArduSub link takes from these settings."""
        return ArduSubOptions(target_system=self.target_system,
                              manual_max=self.manual_max,
                              manual_max_given=self.manual_max_wrench is not None, arm=self.arm,
                              origin=self.local_origin,
                              firmware_delay_s=self.firmware_delay_ms / 1e3,
                              guided=self.controller == GUIDED_CONTROLLER)

    def validate(self) -> None:
        """ConfigError unless every option holds what it takes and the options agree."""
        check_options(self)
        if self.autopilot == "ardusub":
            clock_for(self.clock, realtime_only=True)
        elif self.controller == GUIDED_CONTROLLER:
            raise ConfigError(f"controller {GUIDED_CONTROLLER} is ArduSub's own: it needs "
                              "--autopilot ardusub")

    def check(self) -> str:
        """Everything start-up would refuse, without opening a socket (see PlantConfig.check)."""
        self.validate()
        scenario = load_scenario(self.scenario)
        load_vehicle(scenario.vehicle)
        parse_url(self.connect)
        if self.gcs:
            parse_url(self.gcs)
        check_exposure([self.connect, self.zenoh_connect, self.gcs], self.signing_key is not None,
                       self.insecure, "bridge")
        if self.signing_key:
            load_key(self.signing_key)
        check_output_dirs(self.tlog, self.stats_json, self.record, self.ready_file)
        return (f"controller {self.controller}, scenario {scenario.name} (vehicle "
                f"{scenario.vehicle}), {self.clock}, autopilot {self.autopilot}, connect "
                f"{self.connect}, {'signed' if self.signing_key else 'unsigned'}"
                + (f", operator targets from {self.gcs} within {self.operator_envelope}"
                   if self.gcs else ""))
