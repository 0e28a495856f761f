"""ArduSub's SITL firmware as this project runs it: where it is, the defaults file our runs give
it, and a free instance (its ports).

The parameters below are ours, each for a reason measured with the firmware
(docs/operations.md).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from auv_hil.errors import ConfigError, ServiceError

ENV = "AUV_HIL_ARDUSUB_SITL"
HOME = "33.810313,-118.393867,0,0"     # sea level: SITL's default home is 584 m up
WARMUP = {"EK3_YAW_M_NSE": 0.05, "EK3_NOAID_M_NSE": 0.5, "GPS_AUTO_CONFIG": 0}
# the simulated depth sensor's noise: SITL's default (0.2 m) is an air barometer's; ArduPilot's
# own Sub SITL defaults (Tools/autotest/default_params/sub.parm) set 0.02 m, nearer a Bar30
SENSORS = {"SIM_BARO_RND": 0.02}
# the depth sensor's zero is the sea surface: ArduSub means depth from the surface ("Always use
# absolute altitude for ROV", ArduSub/AP_Arming_Sub.cpp), but an unset ground pressure is taken
# from the first sample (libraries/AP_Baro/AP_Baro.cpp, AP_Baro::update) -- the start depth, for
# a vehicle that boots moored there -- and is re-zeroed whenever the depth reads above it
# (ArduSub/sensors.cpp, read_barometer: "if we are reading a positive altitude, the sensor needs
# calibration"), so every rise above the boot depth read as no rise (issue 19). We state the
# surface's pressure, as a surface calibration stores it (MAV_CMD_PREFLIGHT_CALIBRATION), and
# the water SITL's sensor is in: sea water of 1024 kg/m^3 (AP_Baro::SimpleUnderWaterAtmosphere)
# for BARO_SPEC_GRAV (1.0, fresh water, read depths 2.5 % deep). docs/operations.md
SEA_LEVEL_PA = 101325.0     # SITL's atmosphere at the surface (SSL_AIR_PRESSURE)
DEPTH = {"BARO1_GND_PRESS": SEA_LEVEL_PA, "BARO2_GND_PRESS": SEA_LEVEL_PA,
         "BARO3_GND_PRESS": SEA_LEVEL_PA, "BARO_SPEC_GRAV": 1.024}
# the body rates ArduSub reports (ATTITUDE) pass its gyro low-pass, 20 Hz by default: its phase
# lag at a light vehicle's pitch dynamics makes mpc1-robust limit-cycle on the BlueROV2 (60 mrad
# of pitch; reproduced in-process with two 20 Hz stages, gone at 120 Hz): docs/operations.md
CONTROL = {"INS_GYRO_FILTER": 120}
JSON_PORT, RCIN_PORT, SERIAL0_TCP = 9002, 5501, 5760   # + 10 x instance


VERR_FLOOR = 1e-4
"""m/s: the least EK3_VIS_VERR_MIN given, for a scenario whose DVL has no noise (sigma 0 would
fuse its velocity with R_VEL = 0)."""


def nav_params(navigation: str, nav=None) -> dict:
    """The parameters of a navigation set-up (``auv_hil.model.navigation``): none for "gps"
    (SITL's simulated GPS); for "dvl" what a BlueROV2 with a DVL on BlueOS is given -- no GPS
    (GPS1_TYPE 0), the visual-odometry library fed over MAVLink (VISO_TYPE 1), EKF3's
    horizontal position and velocity from ExternalNav (EK3_SRC1_POSXY 6, EK3_SRC1_VELXY 6:
    VISION_POSITION_ESTIMATE and VISION_POSITION_DELTA), depth from the pressure sensor
    (EK3_SRC1_POSZ 1), no vertical velocity source (EK3_SRC1_VELZ 0) and the heading from the
    dock fix (EK3_SRC1_YAW 6: the marker is the dock's frame) -- and the sensors' own figures
    as the estimator's noise (``nav``, a Navigation: VISO_POS_M_NSE, VISO_YAW_M_NSE from the
    fix; EK3_VIS_VERR_MIN the DVL's: the velocity noise EKF3 gives a delta of full confidence,
    R_VEL = VERR_MIN^2 in its body-velocity fusion. The parameter's documented range starts at
    0.05 m/s, but neither the parameter store nor NavEKF3_core::writeBodyFrameOdom clamps it)."""
    if navigation == "gps":
        return {}
    if navigation != "dvl":
        raise ConfigError(f"navigation must be gps or dvl, got {navigation!r}")
    if nav is None:
        raise ConfigError("navigation dvl: the scenario has no [navigation] table")
    return {"GPS1_TYPE": 0, "VISO_TYPE": 1, "EK3_SRC1_POSXY": 6, "EK3_SRC1_VELXY": 6,
            "EK3_SRC1_POSZ": 1, "EK3_SRC1_VELZ": 0, "EK3_SRC1_YAW": 6,
            "VISO_POS_M_NSE": nav.fix.sigma.value, "VISO_YAW_M_NSE": nav.fix.sigma_yaw.value,
            "EK3_VIS_VERR_MIN": max(nav.dvl.sigma.value, VERR_FLOOR)}

def firmware_path(flag: str | None) -> str | None:
    """The firmware given by ``--ardusub-sitl`` or ``$AUV_HIL_ARDUSUB_SITL`` (None: neither)."""
    return flag or os.environ.get(ENV) or None


def check_firmware(path: str) -> Path:
    """The firmware's path if it is an executable file, else ConfigError saying how to get one."""
    p = Path(path).expanduser()
    if not p.is_file() or not os.access(p, os.X_OK):
        raise ConfigError(f"ArduSub SITL firmware {path!r}: not an executable file. Build it in "
                          "ArduPilot with ./waf configure --board sitl && ./waf sub "
                          "(build/sitl/bin/ardusub)")
    return p.resolve()


def firmware_params(frame_config: int, extra: dict | None = None,
                    nav: dict | None = None) -> dict:
    """The parameters our runs give the firmware: the frame, the EKF warm-up, the depth sensor's
    noise and its surface, the gyro filter, the navigation set-up's (``nav``,
    :func:`nav_params`), then ``extra`` (which wins)."""
    return {"FRAME_CONFIG": frame_config, **WARMUP, **SENSORS, **DEPTH, **CONTROL,
            **(nav or {}), **(extra or {})}


def defaults_file(run_dir: Path, frame_config: int, extra: dict | None = None,
                  nav: dict | None = None) -> Path:
    """The firmware's defaults file: :func:`firmware_params` as ``NAME VALUE`` lines."""
    params = firmware_params(frame_config, extra, nav)
    path = run_dir / "defaults.parm"
    path.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
    return path


def _port_free(port: int, kind: int, host: str) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


class InstanceLock:
    """An instance number held for a session's lifetime across processes: an exclusive
    ``flock`` on ``$TMPDIR/auv-hil-ardusub-I.lock``. A port check alone leaves a window (the
    firmware binds its ports only once started) in which two sessions pick the same I, and two
    firmwares then send their servo packets to one plant (issue 21)."""

    def __init__(self, first: int = 1, last: int = 200) -> None:
        import fcntl
        import tempfile
        for i in range(first, last):
            fh = open(Path(tempfile.gettempdir()) / f"auv-hil-ardusub-{i}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            if free_instance(i, i + 1, raise_=False) == i:
                self.instance, self._fh = i, fh
                return
            fh.close()
        raise ServiceError("ardusub sitl: no free SITL instance (ports 9002/5501/5760 + 10 I)")

    def release(self) -> None:
        self._fh.close()


def free_instance(first: int = 1, last: int = 200, raise_: bool = True) -> int | None:
    """An instance number I whose firmware ports (JSON 9002 + 10 I, RC in 5501 + 10 I,
    SERIAL0 5760 + 10 I) are free now."""
    for i in range(first, last):
        if (_port_free(JSON_PORT + 10 * i, socket.SOCK_DGRAM, "127.0.0.1")
                and _port_free(RCIN_PORT + 10 * i, socket.SOCK_DGRAM, "0.0.0.0")
                and _port_free(SERIAL0_TCP + 10 * i, socket.SOCK_STREAM, "127.0.0.1")):
            return i
    if not raise_:
        return None
    raise ServiceError("ardusub sitl: no free SITL instance (ports 9002/5501/5760 + 10 I)")
