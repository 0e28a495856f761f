"""Terminal weights from the discrete algebraic Riccati equation (scipy).

P solves  P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q  for the model frozen at the current
operating point (the "state-dependent DARE" of Table 1): the cost-to-go of the unconstrained
infinite-horizon LQR of that frozen model, the classical terminal cost that makes the finite
horizon approximate the infinite one.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from auv_hil.errors import NumericalError


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilising solution P of the DARE, symmetrised.

    Raises :class:`NumericalError` for non-finite matrices (which scipy would refuse with a
    plain ValueError) and ``numpy.linalg.LinAlgError`` (scipy's) when the pair has no
    stabilising solution; a controller step counts both as a numerical failure."""
    if not all(np.all(np.isfinite(m)) for m in (A, B, Q, R)):
        raise NumericalError("DARE of non-finite matrices: the model evaluation overflowed")
    P = solve_discrete_are(A, B, Q, R)
    return 0.5 * (P + P.T)
