"""auv-hil: MAVLink hardware-in-the-loop bridge for AUV dynamic positioning.

Packages, lowest first: ``model`` (the vehicle as data and the paper's equations), ``controllers``
(MPC1/2/3 of Jimoh, Yue & Kucukdemiral 2023), ``link`` (wire format, transports, the link layer),
``service`` (service plumbing), ``offline`` (in-process tools), ``harness`` (multi-process runs)
and ``cli``. The services are the top-level packages ``plant_sim`` and ``bridge``.

Importing the package pins BLAS to one thread (before numpy is loaded by any module of ours):
the matrices here are 6x6 to 60x60, and BLAS threading multiplies the step time's p99 by ~20.
"""

import os

__version__ = "0.1.0"

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pin_blas_threads(env: "os._Environ[str] | dict[str, str]" = os.environ) -> None:
    """Set one BLAS/OpenMP thread in ``env`` (default this process), unless already set."""
    for var in BLAS_THREAD_VARS:
        env.setdefault(var, "1")


pin_blas_threads()
