"""The ardupilot-json plant's steady loop, compiled (numba, with libc's ``recvfrom``,
``sendto`` and ``clock_gettime`` called by name): receive a servo packet, serve the frame
(``plant_sim.json_frame.serve``), send the reply, with no Python between two frames.

Python (``plant_sim.json_physics``) keeps every rule: the loop serves a frame only when it is
the plain case -- a good packet, the next frame count at the frame rate seen, the vehicle
released, before ``fc_limit`` (the frame before the next control instant to record or truth to
send) -- and otherwise hands the datagram back unserved, for the service's ``handle`` to apply
its rules to (refusal, re-send, gap, restart, mooring, records). A frame whose step is not
finite is handed back too (the state is only committed after a finite step). Why: at a speed-up
of 20 the firmware's 1200 frames a second are 24 000 hand-overs a second on one CPU, and the
interpreter's own cost per frame (its working set evicted by the firmware between two frames)
was most of the plant's share.
"""

from __future__ import annotations

import socket
import struct

import numpy as np
from numba import njit, types

from plant_sim.json_frame import OK, decode, serve

SERVED, HANDED_BACK, TIMEOUT, BATCH = 0, 1, 2, 3   # why run_frames returned
HIST_US = 4000          # the frame-time histogram's buckets (1 us each; the last: beyond)
RX_BYTES = 2048
BATCH_FRAMES = 1200     # frames served before the loop returns (stop flag, sd_notify ticks)

# libc, called by name from compiled code (pointers passed as integers: the x86-64 and arm64
# C ABIs pass both in the same registers); resolved when the kernel is loaded, so it caches
_i32, _ip = types.int32, types.intp
_recvfrom = types.ExternalFunction("recvfrom", types.intp(_i32, _ip, _ip, _i32, _ip, _ip))
_sendto = types.ExternalFunction("sendto", types.intp(_i32, _ip, _ip, _i32, _ip, types.uint32))
_clock_gettime = types.ExternalFunction("clock_gettime", _i32(_i32, _ip))
CLOCK_MONOTONIC = 1


@njit(cache=True)
def _now_ns(ts):
    _clock_gettime(CLOCK_MONOTONIC, ts.ctypes.data)
    return ts[0] * 1000000000 + ts[1]


@njit(cache=True)
def run_frames(fd, rx, addr, addrlen, ts, n_thr, lo, hi, pwm, thr, A, p, c, s, s_next,
               broach_z, home, sens, tau, text, start, buf, st, hist):
    """Serve plain frames from socket ``fd`` (module docstring) until one is not.

    ``st`` (int64) holds the loop's state in and out: [0] the last frame count, [1] the frame
    rate, [2] the release frame, [3] fc_limit, [4] frames served, [5] of them surfaced, [6] the
    last reply's length, [7] the datagram's length when handed back. The state ``s`` is
    advanced in place; each frame's time (us) is counted in ``hist``. Returns SERVED never,
    HANDED_BACK (the datagram in rx[:st[7]], its sender in ``addr``), TIMEOUT (the socket's
    receive timeout) or BATCH (``BATCH_FRAMES`` served)."""
    for _ in range(BATCH_FRAMES):
        addrlen[0] = addr.size
        n = _recvfrom(fd, rx.ctypes.data, rx.size, 0, addr.ctypes.data, addrlen.ctypes.data)
        if n < 0:
            return TIMEOUT
        t_in = _now_ns(ts)
        st[7] = n
        status, rate, fc = decode(rx[:n], n_thr, lo, hi, pwm)
        if status != OK or fc != st[0] + 1 or rate != st[1] or fc > st[3]:
            return HANDED_BACK
        t0 = (fc - st[2]) / rate - 1 * (1.0 / rate)     # as the service computes it
        done, surfaced, nb = serve(fc, rate, 1, pwm, thr, A, p, c, s, t0, broach_z, home,
                                   s_next, sens, tau, text, start, buf)
        if done != 1:
            return HANDED_BACK
        s[:] = s_next
        st[0] = fc
        st[4] += 1
        st[5] += surfaced
        st[6] = nb
        _sendto(fd, buf.ctypes.data, nb, 0, addr.ctypes.data, addrlen[0])
        us = (_now_ns(ts) - t_in) // 1000
        hist[min(us, HIST_US - 1)] += 1
    return BATCH


def prepare_socket(sock: socket.socket, timeout_s: float) -> None:
    """Blocking, with a kernel receive timeout (what libc's recvfrom in the loop sees)."""
    sock.setblocking(True)
    sec = int(timeout_s)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                    struct.pack("ll", sec, int((timeout_s - sec) * 1e6)))


def sender(addr: np.ndarray) -> tuple[str, int]:
    """(host, port) of the IPv4 ``sockaddr_in`` in ``addr``."""
    b = addr.tobytes()
    return socket.inet_ntoa(b[4:8]), int.from_bytes(b[2:4], "big")
