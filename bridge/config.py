"""Bridge service settings (validated once, at the edge)."""

from __future__ import annotations

from dataclasses import dataclass, field

from auv_hil.errors import ConfigError
from auv_hil.link.endpoint import MAX_BUSY_POLL_US
from auv_hil.link.transport.base import check_exposure
from auv_hil.link.transport.impair import Impairment
from auv_hil.link.wire import ardusub
from auv_hil.link.wire.signing import load_key
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle
from auv_hil.service.flags import KERNELS
from bridge.autopilot import AUTOPILOTS
from bridge.operator import DEFAULT_ENVELOPE


@dataclass
class BridgeConfig:
    """Everything ``auv-hil bridge`` needs. Times in s unless the name says otherwise; wrenches
    [X Y Z K M N] in N and N m."""

    controller: str
    connect: str
    scenario: str
    clock: str = "lockstep"
    stats_json: str | None = None
    tlog: str | None = None
    record: str | None = None
    qp: str | None = None
    autopilot: str = "auv-hil"
    manual_max_wrench: tuple[float, ...] = ardusub.DEFAULT_MANUAL_MAX
    target_system: int = 1
    target_component: int = 1
    state_timeout: float = 0.5
    restart_jump: float = 1.0
    predict: str = "auto"
    max_predict: float = 0.25
    zenoh_connect: str | None = None
    impairment: Impairment = field(default_factory=Impairment)
    # fault injection, windows of vehicle time (s): (start, duration) and (start, duration, ms)
    inject_qp_failure: tuple[tuple[float, float], ...] = ()
    inject_slow_step: tuple[tuple[float, float, float], ...] = ()
    signing_key: str | None = None
    insecure: bool = False
    busy_poll_us: float = 0.0   # poll the link without sleeping this long per wait (0: off)
    kernels: str = "compiled"   # "numpy": the numpy reference, numba never loaded
    ready_file: str | None = None   # written once warmed up and linked (as READY=1)
    gcs: str | None = None      # udp://HOST:PORT of the operator's ground station (bridge.operator)
    operator_envelope: tuple[float, ...] = DEFAULT_ENVELOPE   # |x| |y| |z| (m) |yaw| (rad) at most
    # ardusub: manual_max_wrench given by the user (else the scale comes from the thrusters and
    # the vehicle's joystick gain when it reports one); arm in MANUAL once it has a position;
    # the scenario-frame NED position (m) of the vehicle's EKF origin
    manual_max_given: bool = False
    arm: bool = True
    local_origin: tuple[float, ...] = (0.0, 0.0, 0.0)
    firmware_delay_ms: float = 12.0   # ardusub firmware: MANUAL_CONTROL -> thrust (vehicle ms)

    def validate(self) -> None:
        if self.kernels not in KERNELS:
            raise ConfigError(f"kernels must be one of {KERNELS}, got {self.kernels!r}")
        if not 0 <= self.busy_poll_us <= MAX_BUSY_POLL_US:
            raise ConfigError(f"busy_poll_us must be in [0, {MAX_BUSY_POLL_US}] us, got "
                              f"{self.busy_poll_us}")
        if self.autopilot not in AUTOPILOTS:
            raise ConfigError(f"autopilot must be one of {AUTOPILOTS}, got {self.autopilot!r}")
        if self.autopilot == "ardusub":
            ardusub.require_realtime(self.clock)
        ardusub.check_scale(self.manual_max_wrench)
        if self.gcs is not None and not self.gcs.startswith("udp://"):
            raise ConfigError(f"gcs {self.gcs!r}: the ground-station link is udp://HOST:PORT")
        env = self.operator_envelope
        if len(env) != 4 or not all(v > 0 and v < float("inf") for v in env):
            raise ConfigError(f"operator_envelope must be 4 positive finite numbers (|x| |y| |z| "
                              f"in m, |yaw| in rad), got {env!r}")
        if len(self.local_origin) != 3:
            raise ConfigError(f"local_origin needs 3 values [x y z] (m), got "
                              f"{self.local_origin}")

    def check(self) -> str:
        """Everything start-up would refuse, without opening a socket (see PlantConfig.check)."""
        from auv_hil.link.transport.base import parse_url
        from auv_hil.service.runtime import check_output_dirs
        self.validate()
        sc = load_scenario(self.scenario)
        load_vehicle(sc.vehicle)
        parse_url(self.connect)
        if self.gcs:
            parse_url(self.gcs)
        check_exposure([self.connect, self.zenoh_connect, self.gcs], self.signing_key is not None,
                       self.insecure, "bridge")
        if self.signing_key:
            load_key(self.signing_key)
        check_output_dirs(self.tlog, self.stats_json, self.record, self.ready_file)
        return (f"controller {self.controller}, scenario {sc.name} (vehicle {sc.vehicle}), "
                f"{self.clock}, autopilot {self.autopilot}, connect {self.connect}, "
                f"{'signed' if self.signing_key else 'unsigned'}"
                + (f", operator targets from {self.gcs}" if self.gcs else ""))
