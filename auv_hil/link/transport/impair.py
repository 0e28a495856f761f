"""Seeded link impairment on the send path: latency, jitter, loss and reordering.

Each datagram is dropped with probability ``loss``; otherwise it leaves after latency + jitter *
N(0, 1) (clipped at 0) milliseconds, and with probability ``reorder`` it is held an extra 2 *
(latency + jitter) + 5 ms so that later datagrams overtake it. During an outage (start, duration in
s after the link's first datagram) everything is dropped: link loss. Every MAVLink message id draws
from its own random stream (seeded from ``seed`` and the id), so the fate of the n-th command does
not depend on how many heartbeats happened to go out before it. A single timer thread with a heap
sends at the due times; nothing spins.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from dataclasses import dataclass

import numpy as np

from auv_hil.link.transport.base import Transport


@dataclass
class Impairment:
    """Settings of the impairment on what one service sends."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    reorder: float = 0.0
    seed: int = 0
    outages: tuple[tuple[float, float], ...] = ()

    @property
    def active(self) -> bool:
        return any((self.latency_ms, self.jitter_ms, self.loss, self.reorder, self.outages))

    def wrap(self, inner: Transport) -> Transport:
        """``inner`` itself when nothing is impaired, else an :class:`Impaired` around it."""
        if not self.active:
            return inner
        return Impaired(inner, self)


class Impaired(Transport):
    """``inner`` behind the seeded impairment ``imp`` (see the module)."""

    def __init__(self, inner: Transport, imp: Impairment) -> None:
        for name, v, hi in (("latency_ms", imp.latency_ms, 1e4),
                            ("jitter_ms", imp.jitter_ms, 1e4), ("loss", imp.loss, 1.0),
                            ("reorder", imp.reorder, 1.0)):
            if not (0.0 <= v <= hi):
                raise ValueError(f"{name} must be in [0, {hi:g}], got {v}")
        self.inner, self.url = inner, inner.url
        self.latency, self.jitter = imp.latency_ms / 1e3, imp.jitter_ms / 1e3
        self.loss, self.reorder = imp.loss, imp.reorder
        self.seed = imp.seed
        self._rngs: dict[int, np.random.Generator] = {}
        self.sent = self.dropped = self.reordered = self.outage_dropped = 0
        self.outages = tuple(imp.outages)   # (start, duration) s after the first datagram
        self._t_first: float | None = None
        self._heap: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="impair", daemon=True)
        self._thread.start()

    @property
    def has_peer(self) -> bool:
        return self.inner.has_peer

    def _rng(self, data: bytes) -> np.random.Generator:
        msgid = (data[7] | data[8] << 8 | data[9] << 16) if len(data) > 9 and data[0] == 0xFD \
            else -1
        rng = self._rngs.get(msgid)
        if rng is None:
            rng = self._rngs[msgid] = np.random.default_rng([self.seed, msgid + 1])
        return rng

    def send(self, data: bytes) -> bool:
        self.sent += 1
        now = time.monotonic()
        if self._t_first is None:
            self._t_first = now
        t = now - self._t_first
        if any(a <= t < a + dur for a, dur in self.outages):
            self.outage_dropped += 1
            return True
        rng = self._rng(data)
        if rng.random() < self.loss:
            self.dropped += 1
            return True
        delay = max(0.0, self.latency + self.jitter * rng.standard_normal())
        if rng.random() < self.reorder:
            delay += 2 * (self.latency + self.jitter) + 0.005
            self.reordered += 1
        if delay <= 0.0:
            return self.inner.send(data)
        with self._cv:
            heapq.heappush(self._heap, (time.monotonic() + delay, next(self._seq), data))
            self._cv.notify()
        return True

    def _run(self) -> None:
        with self._cv:
            while not self._stop:
                if not self._heap:
                    self._cv.wait()
                    continue
                due = self._heap[0][0]
                now = time.monotonic()
                if due > now:
                    self._cv.wait(due - now)
                    continue
                _, _, data = heapq.heappop(self._heap)
                self.inner.send(data)

    def recv(self, timeout: float | None) -> bytes | None:
        return self.inner.recv(timeout)

    def recv_many(self, timeout: float | None, limit: int,
                  spin: float = 0.0) -> list[tuple[bytes, object]]:
        return self.inner.recv_many(timeout, limit, spin)

    def confirm_peer(self, source: object) -> None:
        self.inner.confirm_peer(source)

    def is_peer(self, source: object) -> bool:
        return self.inner.is_peer(source)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=1.0)
        self.inner.close()
