"""Keep numba's on-disk cache of the controllers' kernels honest.

numba checks a cached kernel against the file of its own source only. The controllers' kernels
(``auv_hil.controllers.compiled``) compile the model's kernels (``auv_hil.model.compiled``) into
themselves, so an edit of the model's file (a ``git pull``, say) would leave them running the old
model code. :func:`drop_stale` removes the controllers' cache files that are older than the
model's source, wherever numba keeps them (next to the sources, or below ``NUMBA_CACHE_DIR``),
and numba compiles them afresh. It is called when the controllers' kernels are imported.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_MODEL_SOURCE = _HERE.parent / "model" / "compiled.py"


def cache_dirs() -> list[Path]:
    """Where numba keeps the cache of ``auv_hil/controllers/compiled.py``: ``__pycache__`` next
    to it, and the subdirectory numba derives from its path below ``NUMBA_CACHE_DIR``."""
    dirs = [_HERE / "__pycache__"]
    if root := os.environ.get("NUMBA_CACHE_DIR"):
        sub = str(_HERE)
        dirs.append(Path(root) / f"{_HERE.name}_{hashlib.sha1(sub.encode()).hexdigest()}")
    return dirs


def drop_stale(dirs: list[Path] | None = None) -> int:
    """Delete the controllers' cached kernels (in ``dirs``, default :func:`cache_dirs`) older
    than the model's kernel source; how many files went. Never raises: a cache it cannot clean
    (read-only) is left to numba."""
    try:
        newest_source = _MODEL_SOURCE.stat().st_mtime
    except OSError:
        return 0
    dropped = 0
    for d in cache_dirs() if dirs is None else dirs:
        try:
            files = list(d.glob("compiled.*.nb[ic]"))
        except OSError:
            continue
        for f in files:
            try:
                if f.stat().st_mtime < newest_source:
                    f.unlink()
                    dropped += 1
            except OSError:
                pass
    return dropped
