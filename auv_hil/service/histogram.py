"""Bounded statistics of durations for services that run for weeks: a streaming histogram.

A service that kept every latency sample in a list grew by a few MB an hour (issue 18). A
:class:`DurationHistogram` takes any number of samples in fixed memory: an HdrHistogram
(``hdrhistogram`` on PyPI, the Python port of Gil Tene's HdrHistogram, kept by its authors) of
integer ticks of ``RESOLUTION_S``, three significant digits, up to ``highest_s``. Its counts array
is allocated once (about 200 KB) and never grows.

What it reports keeps the meaning of the old ``numpy.median`` / ``numpy.percentile`` of the list:
the median and the 99th percentile within 0.1 % (HdrHistogram's value-equivalence range at three
digits, reported at the middle of that range) -- and, exactly, the sample count, the minimum, the
maximum and the mean, which are tracked beside the histogram.
"""

from __future__ import annotations

import math

from hdrh.histogram import HdrHistogram

RESOLUTION_S = 1e-7   # s, one tick of the histogram: 0.1 us
DIGITS = 3            # significant decimal digits kept: quantiles within 0.1 %


class DurationHistogram:
    """Durations in seconds, recorded in fixed memory.

    A negative sample (a clock estimate that ran backwards) counts as 0 s and one above
    ``highest_s`` as ``highest_s``; both are counted (``clamped``). Non-finite samples are
    refused and counted (``nonfinite``): they would say nothing about a duration.
    """

    def __init__(self, highest_s: float = 3600.0) -> None:
        self.highest_s = highest_s
        self._h = HdrHistogram(1, max(2, int(math.ceil(highest_s / RESOLUTION_S))), DIGITS)
        self.count = 0
        self.clamped = 0
        self.nonfinite = 0
        self.min_s = math.inf
        self.max_s = -math.inf
        self._sum_s = 0.0

    def __len__(self) -> int:
        return self.count

    def record(self, seconds: float) -> None:
        """Add one sample (s)."""
        if not math.isfinite(seconds):
            self.nonfinite += 1
            return
        v = min(max(seconds, 0.0), self.highest_s)
        self.clamped += v != seconds
        self._h.record_value(int(round(v / RESOLUTION_S)))
        self.count += 1
        self._sum_s += v
        self.min_s, self.max_s = min(self.min_s, v), max(self.max_s, v)

    def record_n(self, seconds: float, n: int) -> None:
        """Add ``n`` samples of the same duration (s): a histogram folded in."""
        if n <= 0:
            return
        if not math.isfinite(seconds):
            self.nonfinite += n
            return
        v = min(max(seconds, 0.0), self.highest_s)
        self.clamped += n * (v != seconds)
        self._h.record_value(int(round(v / RESOLUTION_S)), n)
        self.count += n
        self._sum_s += n * v
        self.min_s, self.max_s = min(self.min_s, v), max(self.max_s, v)

    def quantile(self, q: float) -> float | None:
        """The q-quantile (0 <= q <= 1) in seconds, within 0.1 %; None when empty."""
        if self.count == 0:
            return None
        v = self._h.get_value_at_percentile(100.0 * q)
        mid = (self._h.get_lowest_equivalent_value(v) + self._h.get_highest_equivalent_value(v)) / 2
        # the bucket's middle, but never outside what was seen (a constant stays exact)
        return min(max(mid * RESOLUTION_S, self.min_s), self.max_s)

    def summary(self, scale: float = 1e3) -> dict[str, float | int | None]:
        """median, p99, max and mean times ``scale`` (1e3: ms, 1e6: us), and the count; the
        statistics are None when nothing was recorded."""
        if self.count == 0:
            return {"median": None, "p99": None, "max": None, "mean": None, "count": 0}
        return {"median": self.quantile(0.5) * scale, "p99": self.quantile(0.99) * scale,
                "max": self.max_s * scale, "mean": self._sum_s / self.count * scale,
                "count": self.count}

    def footprint(self) -> int:
        """Counters held (a fixed number, whatever was recorded)."""
        return self._h.counts_len
