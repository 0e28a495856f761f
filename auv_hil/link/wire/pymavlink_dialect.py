"""Our dialect for pymavlink's own tools (``mavlogdump.py``, MAVExplorer, ``mavutil``).

pymavlink picks its dialect by name: ``mavutil`` imports ``pymavlink.dialects.v20.<name>``
(with ``MAVLINK20=1``), the module of that name in the ``dialects/v20`` folder of the installed
pymavlink, where pymavlink also writes the dialects it generates on the fly. The name comes from
``MAVLINK_DIALECT`` for ``mavutil`` and MAVExplorer, and from ``--dialect`` for ``mavlogdump.py``
(whose default, ardupilotmega, wins over the environment). :func:`install` puts our generated
module (``auv_hil/link/wire/dialect.py``, self-contained) and its XML there as ``auv_hil``;
``make install`` runs it. Then a tlog of either service shows ``AUV_WRENCH`` by name instead of
``UNKNOWN_50000``::

    .venv/bin/python -m auv_hil.link.wire.pymavlink_dialect        # once per venv
    .venv/bin/mavlogdump.py --dialect auv_hil plant.tlog
    MAVLINK20=1 MAVLINK_DIALECT=auv_hil .venv/bin/MAVExplorer.py plant.tlog

Nothing in this project reads the environment: the services import ``dialect.py`` directly.
"""

from __future__ import annotations

import filecmp
import shutil
import sys
from pathlib import Path

NAME = "auv_hil"   # MAVLINK_DIALECT's value
HERE = Path(__file__).resolve().parent


def dialects_dir() -> Path:
    """pymavlink's folder of MAVLink 2 dialect modules (``pymavlink/dialects/v20``)."""
    import pymavlink
    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def install(target: Path | None = None) -> Path:
    """Copy our generated module and XML into pymavlink's dialect folder (or ``target``) as
    ``auv_hil.py`` / ``auv_hil.xml``, unless they are there already; the module's path."""
    target = target or dialects_dir()
    for src, dst in ((HERE / "dialect.py", target / f"{NAME}.py"),
                     (HERE / "auv_hil.xml", target / f"{NAME}.xml")):
        if not (dst.exists() and filecmp.cmp(src, dst, shallow=False)):
            shutil.copyfile(src, dst)
    return target / f"{NAME}.py"


def main() -> int:
    """``python -m auv_hil.link.wire.pymavlink_dialect``: install, and say how to use it."""
    try:
        path = install()
    except OSError as exc:
        print(f"cannot install the dialect into pymavlink: {exc}", file=sys.stderr)
        return 1
    print(f"installed {path}\nuse: mavlogdump.py --dialect {NAME} FILE.tlog, or "
          f"MAVLINK20=1 MAVLINK_DIALECT={NAME} for mavutil and MAVExplorer")
    return 0


if __name__ == "__main__":
    sys.exit(main())
