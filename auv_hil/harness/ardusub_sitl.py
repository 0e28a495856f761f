"""``auv-hil sitl --autopilot ardusub --ardusub-sitl PATH``: ArduSub's own SITL firmware in the
loop, with the plant as its physics and the bridge flying it.

    bridge --MANUAL_CONTROL--> relay --> ArduSub (MANUAL, mixer) --PWM--> plant (JSON physics)
    bridge <--ATTITUDE, LOCAL_POSITION_NED-- relay <-- ArduSub (EKF) <--IMU, position-- plant

Every process is started here, on 127.0.0.1, in a run directory of its own, and ended on exit
even when one dies:

* the plant, ``auv-hil plant --profile ardupilot-json`` on the firmware's JSON port
  (9002 + 10 I for instance I; the scenario's NED is the firmware's: z is depth below the sea
  surface for both), and the firmware, ``--model JSON``, pinned to one CPU together
  (lockstep hand-overs on one core cost no cross-core wake-up: the README beside the firmware
  measured 5x on two CPUs against 36-40x on one);
* the firmware with its sea-level home, ``-w``, a defaults file written here (the vehicle's
  FRAME_CONFIG, the EKF warm-up parameters ``WARMUP``, the depth sensor's noise ``SENSORS``
  and its surface ``DEPTH``, the gyro filter ``CONTROL``, then ``--ardusub-param``
  overrides), ``--serial0 udpclient:`` to the relay and its other serial ports off
  (``none``: no TCP listener on 0.0.0.0);
* the relay (a thread here): SITL's ``udpclient`` sends to a UDP address, and the bridge, a
  client, sends to one; the relay joins the two as ``mavlink-router`` does on a BlueROV2's
  companion computer, and records the firmware's link (``--tlog``);
* the bridge, ``auv-hil bridge --autopilot ardusub`` with ``--local-origin`` at the scenario's
  start (where the moored vehicle is when the EKF sets its origin), on the other CPU.

With ``controller = "ardusub-guided"`` the bridge sends the target (SET_POSITION_TARGET_LOCAL_NED)
and ArduSub's GUIDED flies, with no gate. ``navigation`` (``auv_hil.model.navigation``):
"gps" is SITL's simulated GPS; "dvl" turns it off and the plant, as the companion computer
(``--nav-out`` to a third port of the relay), sends the scenario's DVL and dock fix, with the
estimator's sources set to ExternalNav (``ardusub_firmware.nav_params``); the firmware's local
z is then the depth, and the bridge's ``--local-origin`` says so.

The run ends when the plant has run the scenario (it starts at the first thrust after arming).
The report is that of ``auv-hil sitl`` (RMSE, final error from the plant's truth) plus
``estimator_error``: ArduSub's estimate (as the bridge received it) against the truth, mean
|estimate - truth| over the last 5 s, same keys as ``final_error`` (all None when no estimate
fell there, and ``estimator_missing`` says why); ``broached``: the hull came up through the
surface while its target was under water (``offline.metrics.broached_at``, with the plant's
``broach_z``), which counts as ``diverged``; ``surface_s`` the plant's time at the surface.
Vehicle time is the JSON physics time (the firmware's clock follows our timestamps; measured
within 12 ms).
"""

from __future__ import annotations

import logging
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_hil.errors import ConfigError, ServiceError
from auv_hil.harness.ardusub_firmware import (
    HOME,
    JSON_PORT,
    InstanceLock,
    check_firmware,
    defaults_file,
    nav_params,
)
from auv_hil.harness.ardusub_procs import NotifySocket, default_cpus, end_process, log_tail, pin_to
from auv_hil.harness.ardusub_relay import Gate, JsonTap, Relay
from auv_hil.harness.ardusub_report import report
from auv_hil.harness.procs import service_cmd, service_env
from auv_hil.link.wire.ardusub import GUIDED_CONTROLLER
from auv_hil.model.scenario import load_scenario
from auv_hil.model.vehicle import load_vehicle

log = logging.getLogger("auv_hil.ardusub_sitl")
DEFAULT_SPEEDUP = 5.0
FW_EXIT_S = 20.0        # wall s to wait for a killed firmware to exit
BIND_TRIES = 3          # instances tried when the plant finds its JSON port taken


@dataclass
class ArduSubSitlOptions:
    firmware: str
    controller: str = "mpc1-robust"
    scenario: str = "bluerov2-docking"
    speedup: float = DEFAULT_SPEEDUP
    duration: float | None = None
    tlog: str | None = None
    plot: str | None = None
    kill_bridge_at: float | None = None      # scenario s: SIGKILL the bridge then ...
    restart_bridge_after: float = 3.0        # ... start a new one this long (vehicle s) after
                                             #     the firmware disarmed
    timeout: float = 600.0                   # wall s for the whole session
    extra_params: dict = field(default_factory=dict)
    keep_dir: str | None = None              # write the run directory here (else a temp dir)
    bridge_args: list[str] = field(default_factory=list)   # more flags for the bridge
    json_tap: bool = False                   # record the JSON physics link (Session.tap)
    gate_states: int | None = 0              # hold the firmware while the bridge is more than
                                             # this many states behind (None: never; the Gate)
    on_tick: Callable[[float], None] | None = None   # scenario s so far, ~20 Hz (progress)
    navigation: str | None = None            # "gps" or "dvl" (auv_hil.model.navigation);
                                             # None: the scenario's default (else gps)
    instance: int | None = None              # the first firmware -I to try (None: 1); the
                                             # session holds its I (InstanceLock)
    cpus: tuple[int, int] | None = None      # (physics', bridge's) CPU (None: default_cpus())


class Session:
    """The processes of one run and their ends."""

    def __init__(self, opt: ArduSubSitlOptions, run_dir: Path) -> None:
        self.opt, self.dir = opt, run_dir
        self.sc = load_scenario(opt.scenario)
        if opt.duration is not None:
            self.sc = self.sc.with_(duration_s=float(opt.duration))
        self.veh = load_vehicle(self.sc.vehicle)
        if self.veh.thrusters is None:
            raise ConfigError(f"vehicle {self.veh.name} has no [thrusters] table: ArduSub's "
                              "PWM cannot be mapped to a wrench")
        self.fw_path = check_firmware(opt.firmware)
        nav = self.sc.navigation
        self.navigation = opt.navigation or (nav.default if nav is not None else "gps")
        self.nav_params = nav_params(self.navigation, nav)
        self.physics_cpu, self.bridge_cpu = opt.cpus or default_cpus()
        self.procs: dict[str, subprocess.Popen] = {}
        self.relay: Relay | None = None
        self.tap: JsonTap | None = None
        self.notify = NotifySocket(run_dir / "notify.sock")
        self.notify.start()
        self.failsafe: dict = {}
        self.instance_lock: InstanceLock | None = None

    def _spawn(self, name: str, cmd: list[str], cpu: int, cwd: Path | None = None,
               notify: bool = False) -> subprocess.Popen:
        env = service_env()
        if notify:
            env["NOTIFY_SOCKET"] = str(self.dir / "notify.sock")
        log_path = self.dir / f"{name}.log"
        with open(log_path, "wb") as fh:
            p = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT,
                                 preexec_fn=pin_to(cpu))
        p.log_path = log_path   # type: ignore[attr-defined]
        self.procs[name] = p
        return p

    def local_origin(self) -> np.ndarray:
        """Where the firmware's local NED frame starts, in the scenario's frame (m): with GPS
        the EKF sets its origin where the moored vehicle is (the scenario's start); with the
        DVL set-up the companion sets it (SET_GPS_GLOBAL_ORIGIN at sea level) and the fix is
        relative to the start, so x, y start there and z is the depth from the surface."""
        o = np.array(self.sc.eta0[:3], float)
        if self.navigation == "dvl":
            o[2] = self.sc.surface_z
        return o

    def start_bridge(self, tag: str) -> subprocess.Popen:
        origin = self.local_origin()
        p = self._spawn(tag, service_cmd(
            "bridge", "--autopilot", "ardusub", "--controller", self.opt.controller,
            "--scenario", self.opt.scenario, "--connect",
            f"udp://127.0.0.1:{self.relay.bridge_port}", "--stats-json",
            str(self.dir / f"{tag}.json"), "--record", str(self.dir / f"{tag}.npz"),
            "--local-origin", ",".join(f"{v:g}" for v in origin), "-v",
            *self.opt.bridge_args),
            self.bridge_cpu, notify=True)
        self.notify.wait_ready(p, tag, 180)
        if self.relay.gate is not None:
            self.relay.gate.bridge_pid = p.pid
        return p

    def start(self) -> None:
        opt, sc = self.opt, self.sc
        # no gate when ArduSub's GUIDED flies: the bridge only sends targets, and its own
        # time costs the vehicle nothing
        gate = opt.gate_states is not None and opt.controller != GUIDED_CONTROLLER
        self.relay = Relay(opt.tlog, Gate(opt.gate_states) if gate else None)
        self.relay.start()
        lat, lon = HOME.split(",")[:2]
        nav = (["--nav-out", f"udp://127.0.0.1:{self.relay.nav_port}", "--nav-origin",
                f"{lat},{lon},0"] if self.navigation == "dvl" else [])
        first = opt.instance or 1
        for attempt in range(BIND_TRIES):   # a process outside our locks may take a free
            self.instance_lock = InstanceLock(first)   # instance's port while our plant
            inst = self.instance_lock.instance         # starts (seconds): try the next
            json_port = JSON_PORT + 10 * inst
            if opt.json_tap:
                from auv_hil.harness.procs import free_port
                plant_port = free_port()
                self.tap = JsonTap(json_port, plant_port)
                self.tap.start()
            plant = self._spawn("plant", service_cmd(
                "plant", "--profile", "ardupilot-json", "--scenario", opt.scenario, "--listen",
                f"udp://127.0.0.1:{plant_port if opt.json_tap else json_port}", "--stats-json",
                str(self.dir / "plant.json"), "--record", str(self.dir / "rec.npz"),
                "--duration", str(sc.duration_s), *nav, "-v"),
                self.physics_cpu, notify=True)
            try:
                self.notify.wait_ready(plant, "plant", 180)
                break
            except ServiceError as exc:
                if "cannot bind" not in str(exc) or opt.json_tap or attempt == BIND_TRIES - 1:
                    raise
                self.instance_lock.release()   # held until close() once the plant is up
                first = inst + 1
        self.start_bridge("bridge")
        defaults = defaults_file(self.dir, self.veh.thrusters.frame_config, opt.extra_params,
                                 self.nav_params)
        fw = self._spawn("firmware", [
            str(self.fw_path), "--model", "JSON:127.0.0.1", "--speedup", f"{opt.speedup:g}",
            "--home", HOME, "--defaults", str(defaults), "-I", str(inst), "-w", "--serial0",
            f"udpclient:127.0.0.1:{self.relay.fw_port}", "--serial1", "none", "--serial2",
            "none"], self.physics_cpu, cwd=self.dir)
        if self.relay.gate is not None:
            self.relay.gate.pid = fw.pid

    def supervise(self) -> None:
        """Until the plant has run the scenario; the bridge kill and restart when asked."""
        opt, relay = self.opt, self.relay
        t_end = time.monotonic() + opt.timeout
        bridge: str | None = "bridge"        # the bridge that must be running (None: killed)
        while self.procs["plant"].poll() is None:
            if time.monotonic() > t_end:
                raise ServiceError(f"ardusub sitl: the scenario did not finish within "
                                   f"{opt.timeout:.0f} s ({self._status()})")
            for name in ("firmware", bridge):
                if name is not None and (p := self.procs[name]).poll() is not None:
                    raise ServiceError(f"ardusub sitl: the {name} exited early "
                                       f"({p.returncode}): {log_tail(p)}")
            fs = self.failsafe
            if (opt.kill_bridge_at is not None and not fs and relay.first_manual_s is not None
                    and relay.vehicle_s >= relay.first_manual_s + opt.kill_bridge_at):
                self.procs["bridge"].kill()           # no disarm, no goodbye
                self.procs["bridge"].wait()
                relay.open_gate()                     # the firmware runs on alone
                bridge = None
                fs["killed_at_vehicle_s"] = relay.vehicle_s
            if bridge is None:
                if not relay.armed and "disarmed_at_vehicle_s" not in fs:
                    fs["disarmed_at_vehicle_s"] = relay.vehicle_s
                dis = fs.get("disarmed_at_vehicle_s")
                if dis is not None and relay.vehicle_s >= dis + opt.restart_bridge_after:
                    fs["restarted_at_vehicle_s"] = relay.vehicle_s
                    bridge = "bridge2"
                    w0 = time.monotonic()
                    relay.hold_firmware()       # its start-up (imports, kernels) is no vehicle
                    try:                        # time: on a busy machine it took ~10 s of wall
                        self.start_bridge(bridge)
                    finally:
                        relay.open_gate()
                    fs["bridge_ready_wall_s"] = time.monotonic() - w0
                    fs["bridge_ready_at_vehicle_s"] = relay.vehicle_s
            if opt.on_tick is not None and relay.first_manual_s is not None:
                opt.on_tick(relay.vehicle_s - relay.first_manual_s)
            time.sleep(0.05)
        if self.procs["plant"].returncode != 0:
            raise ServiceError(f"ardusub sitl: the plant exited with "
                               f"{self.procs['plant'].returncode}: {log_tail(self.procs['plant'])}")
        self.final_bridge = bridge or "bridge"
        if self.failsafe:
            k = self.failsafe["killed_at_vehicle_s"]
            self.failsafe["events"] = [(round(t, 3), e) for t, e in relay.events if t >= k]

    def _status(self) -> str:
        r = self.relay
        return (f"vehicle t {r.vehicle_s:.1f} s, armed {r.armed}, MANUAL_CONTROL "
                f"{r.counts['manual_control']}, last events "
                f"{[e for _, e in r.events[-4:]]}")

    def close(self) -> None:
        if self.relay is not None:
            self.relay.disable_gate()            # a held firmware would not see its SIGTERM
        for name in ("bridge2", "bridge"):       # the bridge first: it disarms on exit
            end_process(self.procs.get(name), 20.0)
        fw = self.procs.get("firmware")
        if fw is not None and fw.poll() is None:  # SIGKILL: it has nothing to save (its eeprom
            fw.kill()                             # is wiped at the next start), and SIGTERM
            try:                                  # took it 3-5 s
                fw.wait(timeout=FW_EXIT_S)
            except subprocess.TimeoutExpired:     # seen at load 10: not the run's failure
                log.warning("ardusub sitl: the firmware (pid %d) had not exited %g s after "
                            "SIGKILL", fw.pid, FW_EXIT_S)
        end_process(self.procs.get("plant"), 5.0)
        if self.relay is not None:
            self.relay.close()
        if self.tap is not None:
            self.tap.close()
        self.notify.close()
        if self.instance_lock is not None:
            self.instance_lock.release()


def run_ardusub_sitl(opt: ArduSubSitlOptions) -> dict:
    """Run one session (see the module docstring); the report dict."""
    t0 = time.monotonic()
    tmp = None if opt.keep_dir else tempfile.TemporaryDirectory(prefix="auv-hil-ardusub-")
    run_dir = Path(opt.keep_dir or tmp.name)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        s = Session(opt, run_dir)
        try:
            s.start()
            s.supervise()
        finally:
            s.close()
        out = report(s, time.monotonic() - t0)
        if s.tap is not None:
            out["json_exchanges"] = s.tap.exchanges
        return out
    finally:
        if tmp is not None:
            tmp.cleanup()
