"""Dense QP backends for the predictive controllers.

    minimise 1/2 z^T H z + f^T z   subject to   lo <= A z <= hi

Both backends keep the problem's shape fixed for the controller's life:

* ``daqp``: DAQP, an exact dense dual active-set solver; warm-started from the last active set.
* ``osqp``: OSQP 1.x (ADMM), set up once with a dense sparsity pattern and then updated in place
  each step with ``update(Px=..., Ax=..., q=..., l=..., u=...)``, warm-started, with tight
  tolerances and polishing so that its answer matches an exact solve to about 1e-6 relative.

A solver never raises on a numerical failure: it returns a :class:`QPResult` with ``ok = False``
and a status string, and the controller takes its documented fallback.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from auv_hil.errors import ConfigError

BACKENDS = ("daqp", "osqp")
_INF = 1e30
_F64 = np.dtype(np.float64)


@dataclass(slots=True)
class QPResult:
    """Solution z (or None), status text, iteration count, ok flag."""

    z: np.ndarray | None
    status: str
    iterations: int
    ok: bool


def _bounds_conflict(lo: np.ndarray, hi: np.ndarray) -> QPResult | None:
    """Rows with lo > hi make the QP infeasible before any solver runs."""
    if np.any(np.asarray(lo) > np.asarray(hi) + 1e-12):
        return QPResult(None, "infeasible (lower bound above upper bound)", 0, False)
    return None


class DaqpQP:
    """DAQP backend (exact, dense). ``n`` variables, ``m`` general constraint rows.

    The wrapper's own work per solve is kept to a few array operations (the QP itself takes a
    few microseconds): float64 C-ordered inputs are passed through as they are (DAQP takes
    infinite bounds as they are), and the warm-start working set is updated in place."""

    name = "daqp"
    _FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
              -5: "non-convex", -6: "initial working set infeasible"}

    def __init__(self, n: int, m: int) -> None:
        import daqp

        self._daqp_solve = daqp.solve
        self.n, self.m = n, m
        self._sense = np.zeros(m, dtype=np.int32)   # active set of the last solution
        self._work = np.zeros(m, dtype=np.int32)    # handed to DAQP, which writes into it
        self._gap = np.empty(m)

    def solve(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> QPResult:
        lo, hi = _f64(lo), _f64(hi)
        np.subtract(hi, lo, out=self._gap)
        if not self._gap.min() >= -1e-12 and (lo > hi + 1e-12).any():  # NaN: the slow check
            return QPResult(None, "infeasible (lower bound above upper bound)", 0, False)
        np.copyto(self._work, self._sense)
        z, _fval, flag, info = self._daqp_solve(_f64(H), _f64(f), _f64(A), hi, lo, self._work)
        it = info["iterations"]
        if flag in (1, 2) and math.isfinite(z.sum()):
            lam = info.get("lam")
            if lam is not None and len(lam) == self.m:
                np.not_equal(lam, 0.0, out=self._sense, casting="unsafe")
            return QPResult(z, "solved", it, True)
        self._sense[:] = 0
        return QPResult(None, self._FLAGS.get(flag, f"flag {flag}"), int(it), False)


def _f64(a: np.ndarray) -> np.ndarray:
    """``a`` itself when it is a float64 C-contiguous array, else such a copy."""
    if type(a) is np.ndarray and a.dtype is _F64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)


class OsqpQP:
    """OSQP 1.x backend: one setup, in-place updates, warm start, tight tolerances."""

    name = "osqp"

    def __init__(self, n: int, m: int, eps: float = 1e-7, max_iter: int = 20000) -> None:
        import osqp
        import scipy.sparse as sp

        self.n, self.m = n, m
        self._triu = np.triu_indices(n)
        # CSC order of the upper triangle: column-major, i.e. sort by (col, row)
        order = np.lexsort((self._triu[0], self._triu[1]))
        self._triu = (self._triu[0][order], self._triu[1][order])
        P = sp.csc_matrix((np.ones(len(self._triu[0])), self._triu), shape=(n, n))
        A = sp.csc_matrix(np.ones((m, n)))
        self._solver = osqp.OSQP()
        with _quiet():
            self._solver.setup(P, np.zeros(n), A, -np.inf * np.ones(m), np.inf * np.ones(m),
                               verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                               polishing=True, warm_starting=True, adaptive_rho=True,
                               check_termination=5)
        self._setup_P = True

    def solve(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> QPResult:
        if (bad := _bounds_conflict(lo, hi)) is not None:
            return bad
        lo = np.where(np.asarray(lo) <= -_INF, -np.inf, lo)
        hi = np.where(np.asarray(hi) >= _INF, np.inf, hi)
        with _quiet():
            self._solver.update(Px=H[self._triu], Ax=np.asarray(A, float).ravel(order="F"),
                                q=np.asarray(f, float), l=lo, u=hi)
            res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        it = int(res.info.iter)
        if status in ("solved",) and np.all(np.isfinite(res.x)):
            return QPResult(np.array(res.x, float), status, it, True)
        return QPResult(None, status, it, False)


@contextlib.contextmanager
def _quiet():
    """Silence OSQP's C-level prints (polishing prints a line per solve, osqp#785)."""
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(io.StringIO()):
            sys.stdout.flush()
            os.dup2(devnull.fileno(), 1)
            try:
                yield
            finally:
                os.dup2(fd, 1)
    finally:
        os.close(fd)


def make_qp(backend: str, n: int, m: int) -> DaqpQP | OsqpQP:
    """A QP backend by name (``daqp`` or ``osqp``)."""
    if backend == "daqp":
        return DaqpQP(n, m)
    if backend == "osqp":
        return OsqpQP(n, m)
    raise ConfigError(f"unknown QP backend {backend!r}; choose one of {', '.join(BACKENDS)}")
