"""``make bench``: the benchmark suite (see ``auv_hil/bench.py``), results in bench/results.json."""

from __future__ import annotations

import os
import sys

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

from auv_hil.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench", "--json", "bench/results.json", *sys.argv[1:]]))
