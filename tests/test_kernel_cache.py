"""The controllers' cached kernels are dropped when the model's kernel source is newer."""

from __future__ import annotations

import os
import time

from auv_hil.controllers import kernel_cache


def test_stale_controller_kernels_are_dropped(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    d = [p for p in kernel_cache.cache_dirs() if str(p).startswith(str(tmp_path))][0]
    d.mkdir(parents=True)
    old, new, other = d / "compiled.f-1.py311.nbi", d / "compiled.f-1.py311.1.nbc", d / "x.nbi"
    for f in (old, new, other):
        f.write_bytes(b"")
    src = kernel_cache._MODEL_SOURCE.stat().st_mtime
    os.utime(old, (src - 10, src - 10))        # compiled before the model's last edit
    os.utime(new, (time.time() + 10,) * 2)    # compiled after it
    assert kernel_cache.drop_stale([d]) == 1
    assert not old.exists() and new.exists() and other.exists()
    assert kernel_cache.drop_stale([d]) == 0
