"""The plant's ``--record``: the true trajectory at each control instant, streamed to disk.

At each control instant k: the true state x_k (eta NED m / rad, nu body m/s / rad/s), the
reference eta_ref(k Ts) and the wrench tau_k held over [k, k+1) (N, N m), plus any extra columns
a plant keeps (the ardupilot-json plant: the firmware's clock). Rows go to disk as they come
(``auv_hil.link.records.RecordStream``): a plant killed with SIGKILL leaves a file that
``load_record`` reads. On a clean end the stream becomes the npz of before: ``t`` and every
column of n + 1 instants except ``tau`` (n), NaN where nothing was recorded, and ``frames``.
"""

from __future__ import annotations

import numpy as np

from auv_hil.link.records import RecordStream, save_npz_atomic


class Trajectory:
    """A plant's record (nothing is kept without a path). ``extra``: more columns by width."""

    def __init__(self, path: str | None, n: int, Ts: float,
                 extra: dict[str, int] | None = None) -> None:
        self.path, self.n, self.Ts = path, n, Ts
        self.columns = {"t": 1, "x": 12, "ref": 6, "tau": 6, **(extra or {})}
        self.stream: RecordStream | None = None
        self.restart()

    def restart(self) -> None:
        """Start the record again, empty (the plant went back to its start)."""
        if self.stream is not None:
            self.stream.close()
        self.stream = (RecordStream(self.path, self.columns, {"n_control": self.n,
                                                              "Ts": self.Ts})
                       if self.path else None)
        self._pending: tuple[int, np.ndarray, np.ndarray] | None = None
        self._written = -1   # the last instant written

    def state(self, k: int, x: np.ndarray, ref: np.ndarray) -> None:
        """The state and reference of instant k (written with its wrench)."""
        if self.stream is not None and k > self._written:
            self._pending = (k, np.array(x, float), np.asarray(ref, float))

    def wrench(self, tau: np.ndarray, *extra: float | np.ndarray) -> None:
        """The wrench held from the pending instant on (and the extra columns): its row goes
        to disk."""
        if self.stream is not None and self._pending is not None:
            k, x, ref = self._pending
            self.stream.append(k * self.Ts, x, ref, tau, *extra)
            self._written, self._pending = k, None

    def finish(self, frames: int) -> None:
        """Write the last instant (no wrench: NaN) and turn the stream into the npz."""
        if self.stream is None:
            return
        self.wrench(np.full(6, np.nan), *(np.full(w, np.nan) for name, w in
                                          self.columns.items() if name not in
                                          ("t", "x", "ref", "tau")))
        cols = self.stream.close()
        n = self.n
        k = np.rint(np.asarray(cols["t"]) / self.Ts).astype(int)
        keep = k <= n
        out = {}
        for name, w in self.columns.items():
            if name == "t":
                continue
            a = np.full((n + 1, w) if w > 1 else n + 1, np.nan)
            a[k[keep]] = np.asarray(cols[name])[keep]
            out[name] = a
        out["tau"] = out["tau"][:n]
        save_npz_atomic(self.path, t=np.arange(n + 1) * self.Ts, **out, frames=frames)
