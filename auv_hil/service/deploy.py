"""Install the systemd units and example configurations (``make install-systemd``), and fill
each unit's compiled-kernel cache.

The units in ``systemd/`` name ``/opt/auv-hil`` (the virtual environment holding the
``auv-hil`` script) and ``/etc/auv-hil`` (the configuration directory). Installing renders them
for the chosen prefix and configuration directory, copies the example configurations unless a
file is already there (an operator's edits are never overwritten), and creates the shared
signing key (32 random bytes, mode 0600) if there is none.

Usage (from the source tree): ``python -m auv_hil.service.deploy --prefix /opt/auv-hil --config-dir
/etc/auv-hil --unit-dir /etc/systemd/system --source systemd``.
"""

from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
from pathlib import Path

from auv_hil.errors import ConfigError

UNITS = ("auv-hil-plant.service", "auv-hil-bridge.service")
CONFIGS = ("plant.toml", "bridge.toml")
DEFAULT_PREFIX, DEFAULT_CONFIG_DIR = "/opt/auv-hil", "/etc/auv-hil"
SOURCE = Path(__file__).resolve().parents[2] / "systemd"   # the source tree's systemd/


def render_unit(text: str, prefix: str, config_dir: str) -> str:
    """A unit's text with the install prefix and configuration directory substituted."""
    return (text.replace(DEFAULT_PREFIX + "/", prefix.rstrip("/") + "/")
            .replace(DEFAULT_CONFIG_DIR + "/", config_dir.rstrip("/") + "/"))


def install(prefix: str, config_dir: str, unit_dir: str, source: Path = SOURCE) -> list[str]:
    """Write units and (missing) configs and key; returns what was written."""
    exe = Path(prefix) / "bin" / "auv-hil"
    if not os.access(exe, os.X_OK):
        raise ConfigError(f"install-systemd: {exe} is not an executable: install the project "
                         f"into {prefix} first (python3.11 -m venv {prefix} && "
                         f"{prefix}/bin/pip install .)")
    done = []
    Path(unit_dir).mkdir(parents=True, exist_ok=True)
    for name in UNITS:
        dst = Path(unit_dir) / name
        dst.write_text(render_unit((source / name).read_text(), prefix, config_dir))
        dst.chmod(0o644)
        done.append(str(dst))
    cdir = Path(config_dir)
    cdir.mkdir(parents=True, exist_ok=True)
    for name in CONFIGS:
        dst = cdir / name
        if not dst.exists():
            dst.write_text((source / name).read_text())
            dst.chmod(0o644)
            done.append(str(dst))
    key = cdir / "signing.key"
    if not key.exists():
        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(32) + "\n")
        done.append(str(key))
    return done


def unit_cache_dir(unit_text: str, cache_root: str = "/var/cache") -> Path | None:
    """Where a unit's ``CacheDirectory=`` lives before its first start: below ``private/``
    for a ``DynamicUser=yes`` unit (systemd links it into place and hands it to the dynamic
    user at start), else directly below ``cache_root``; None if the unit has none."""
    name, dynamic = None, False
    for line in unit_text.splitlines():
        key, _, value = line.strip().partition("=")
        if key == "CacheDirectory" and value.strip():
            name = value.split()[0]
        elif key == "DynamicUser":
            dynamic = value.strip().lower() in ("yes", "true", "1", "on")
    if name is None:
        return None
    return Path(cache_root) / "private" / name if dynamic else Path(cache_root) / name


def warm_unit_caches(prefix: str, unit_dir: str, cache_root: str = "/var/cache") -> list[str]:
    """Fill each installed unit's compiled-kernel cache with the installed interpreter
    (``auv-hil warm-cache`` with ``NUMBA_CACHE_DIR`` set as the unit sets it), so that the
    first start of a fresh install loads kernels instead of compiling them."""
    done = []
    for name in UNITS:
        cache = unit_cache_dir((Path(unit_dir) / name).read_text(), cache_root)
        if cache is None:
            continue
        cache.parent.mkdir(mode=0o700 if cache.parent.name == "private" else 0o755,
                           parents=True, exist_ok=True)
        cache.mkdir(mode=0o700, exist_ok=True)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        r = subprocess.run([str(Path(prefix) / "bin" / "auv-hil"), "warm-cache"], env=env,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise ConfigError(f"install-systemd: warming {cache} failed: {r.stderr.strip()}")
        done.append(f"{cache}: {r.stdout.strip()}")
    return done


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m auv_hil.service.deploy", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("--prefix", default=DEFAULT_PREFIX)
    p.add_argument("--config-dir", default=DEFAULT_CONFIG_DIR)
    p.add_argument("--unit-dir", default="/etc/systemd/system")
    p.add_argument("--source", default=str(SOURCE), help="the units and example configs")
    p.add_argument("--cache-root", default="/var/cache",
                   help="where the units' CacheDirectory= lives (warmed at install)")
    p.add_argument("--no-warm", action="store_true", help="do not fill the kernel caches")
    a = p.parse_args(argv)
    try:
        done = install(a.prefix, a.config_dir, a.unit_dir, Path(a.source))
        if not a.no_warm:
            done += warm_unit_caches(a.prefix, a.unit_dir, a.cache_root)
    except (ConfigError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for f in done:
        print(f"installed {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
