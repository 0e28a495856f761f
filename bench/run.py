"""``make bench``: the benchmark suite (see ``auv_hil/bench.py``), results in bench/results.json."""

from __future__ import annotations

import sys

from auv_hil.cli import main  # importing auv_hil pins BLAS threads

if __name__ == "__main__":
    sys.exit(main(["bench", "--json", "bench/results.json", *sys.argv[1:]]))
