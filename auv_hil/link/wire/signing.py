"""MAVLink 2 signing keys (pymavlink does the signing): loading a key file safely.

A key file holds the 32-byte secret, raw or as 64 hexadecimal characters. It must not be readable
by group or others (like an SSH private key): otherwise it is refused with a message saying so.
"""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

from auv_hil.errors import ConfigError

# MAVLink signing timestamps count 10 us units since 2015-01-01 00:00 UTC
EPOCH_2015 = 1420070400


def now_timestamp() -> int:
    """The current MAVLink signing timestamp."""
    return int((time.time() - EPOCH_2015) * 100_000)


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret in ``path``; ConfigError if missing, too open or malformed."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"signing key {p}: cannot read: {exc.strerror}") from None
    if os.name == "posix" and st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"signing key {p}: readable by group/others (mode "
                          f"{stat.S_IMODE(st.st_mode):04o}); run chmod 600 {p}")
    if len(data) == 32:
        return data
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise ConfigError(f"signing key {p}: expected 32 raw bytes or 64 hex characters, got "
                          f"{len(data)} bytes")
    return key
