"""The relay between the ArduSub firmware and the bridge (mavlink-router's job: SITL can only send
to a UDP address, and the bridge's client side cannot listen), the run's gate, and a tap on the
JSON physics link (to record an exchange). The relay and the tap count what passes by MAVLink
frame.

The gate (:class:`Gate`): the bridge flies in real time against the vehicle's clock, so at a
speed-up of 5 a bridge starved of its CPU for 10 ms acts 50 ms of vehicle time late, and one that
cannot keep up with the datagrams works through an ever older queue of states (its estimates then
end seconds before the plant does: issue 19). The bridge answers each state (one per
LOCAL_POSITION_NED, which ArduSub streams at about 37 Hz when asked for 50: slower than the
control period) with one MANUAL_CONTROL; once it commands, the gate counts the states passed to
it against the commands received, and when the bridge is more than ``states`` behind (0 by
default: each state waits for its answer) it stops the firmware (SIGSTOP: its lockstep physics
waits with it). The bridge then works off its queue; the firmware goes on (SIGCONT) when the
bridge is no more than ``states`` behind, or when the bridge sleeps with states unanswered
(Linux's /proc/PID/stat says "S" after ``GATE_QUIET_S``: it skipped them, as it skips a state
that comes within a control period of the last one, or it is not commanding; the count starts
again). A bridge that is runnable but starved keeps the firmware held. So a run holds at the
speed the machine reaches, and the bridge's own time costs the loop no vehicle time: at 0 it is
a lockstep through the relay. Without the bridge's pid, quiet for ``GATE_QUIET_NO_PID_S``
since its last command stands for asleep. A hold longer than
``GATE_MAX_HOLD_S`` lets go until the next command (a bridge that stopped commanding must not
freeze the vehicle).
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time

from auv_hil.link.wire import dialect as d


def split_frames(data: bytes) -> list[bytes]:
    """The MAVLink 1 or 2 frames of one datagram, by their length fields (what is left over
    after a frame that does not fit is dropped)."""
    out, i, n = [], 0, len(data)
    while i + 3 <= n:
        if data[i] == 0xFD:
            end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif data[i] == 0xFE:
            end = i + 8 + data[i + 1]
        else:
            break
        if end > n:
            break
        out.append(data[i:end])
        i = end
    return out


def _msgid(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == 0xFD else frame[5]


def _sysid(frame: bytes) -> int:
    return frame[5] if frame[0] == 0xFD else frame[3]


# what the bridge answers a state with: the sticks (its own controllers), or the target
# (ardusub-guided: ArduSub's GUIDED flies)
COMMAND_IDS = (d.MAVLINK_MSG_ID_MANUAL_CONTROL, d.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
GATE_MAX_HOLD_S = 2.0      # wall s: a hold this long lets the firmware go (under the bridge's
                           # 3 s heartbeat timeout)
GATE_QUIET_S = 0.003       # wall s: a hold this old asks whether the bridge sleeps
GATE_QUIET_NO_PID_S = 0.03  # wall s: without its pid, a bridge this long quiet sleeps


class Gate:
    """Holds the firmware (``pid``) while the bridge is more than ``states`` states behind
    (module docstring). Not thread-safe: the relay calls it under its lock."""

    def __init__(self, states: int = 0) -> None:
        if not states >= 0:
            raise ValueError(f"gate: states must be >= 0, got {states}")
        self.states = states
        self.pid: int | None = None
        self.bridge_pid: int | None = None   # the bridge flying now (to see it sleep)
        self.armed = False             # counting (a command came since the gate was opened)
        self._states = 0               # states passed to the bridge since the count's start
        self._cmds = 0                 # commands since then
        self.held_at: float | None = None   # wall s of the current hold
        self._answered = False         # a command came during this hold
        self._last_cmd_wall = 0.0
        self.pinned = False            # held by the session (hold()), not by the count
        self.counts = {"gate_holds": 0, "gate_held_wall_s": 0.0, "gate_timeouts": 0}

    def lag(self) -> int:
        """States passed to the bridge and not answered yet."""
        return self._states - self._cmds

    def _restart_count(self) -> None:
        self._states = self._cmds = 0

    def on_state(self) -> None:
        """A LOCAL_POSITION_NED went to the bridge."""
        self._states += 1
        if self.armed and self.held_at is None and self.lag() > self.states:
            self._signal(signal.SIGSTOP)
            self.held_at, self._answered = time.monotonic(), False
            self.counts["gate_holds"] += 1

    def on_command(self) -> None:
        if self.pid is None:
            return
        if not self.armed:
            self.armed = True
            self._restart_count()
        else:
            self._cmds = min(self._cmds + 1, self._states)
        self._answered, self._last_cmd_wall = True, time.monotonic()

    def hold(self) -> None:
        """Stop the firmware now and keep it stopped until :meth:`open` (e.g. while a new
        bridge loads: its start-up is no vehicle time)."""
        self.armed = False
        if self.held_at is None:
            self._signal(signal.SIGSTOP)
            self.held_at = time.monotonic()
            self.counts["gate_holds"] += 1
        self.pinned = True

    def poll(self) -> str | None:
        """Release a hold that is done; a message when one had to let go."""
        if self.held_at is None or self.pinned:
            return None
        now = time.monotonic()
        if self.lag() <= self.states:
            self._release()
        elif now - self.held_at >= GATE_QUIET_S and self._bridge_asleep(now):
            self._restart_count()
            self._release()
        elif now - self.held_at > GATE_MAX_HOLD_S:
            self.counts["gate_timeouts"] += 1
            self.open()
            return f"gate let go: no command for {GATE_MAX_HOLD_S:g} s of wall time"
        return None

    def open(self) -> None:
        """Let the firmware run free until the next command."""
        self.armed = self.pinned = False
        self._release()

    def disable(self) -> None:
        """Let the firmware run free for good (the run is ending)."""
        self.open()
        self.pid = None

    def _release(self) -> None:
        if self.held_at is not None:
            self._signal(signal.SIGCONT)
            self.counts["gate_held_wall_s"] += time.monotonic() - self.held_at
            self.held_at = None

    def _bridge_asleep(self, now: float) -> bool:
        if self.bridge_pid is None:
            return now - self._last_cmd_wall > GATE_QUIET_NO_PID_S
        try:
            with open(f"/proc/{self.bridge_pid}/stat", "rb") as fh:
                state = fh.read().rsplit(b")", 1)[1].split()[0]
        except (OSError, IndexError):
            return True                 # gone: nothing will answer
        return state in (b"S", b"I")

    def _signal(self, sig: int) -> None:
        try:
            os.kill(self.pid, sig)
        except (ProcessLookupError, TypeError):
            pass


class Relay(threading.Thread):
    """UDP between the firmware (``udpclient`` to ``fw_port``) and the bridge (``--connect`` to
    ``bridge_port``), both on 127.0.0.1, and from the companion computer's drivers
    (``nav_port``) to the firmware; records a tlog of both directions and watches the
    vehicle's heartbeat, clock and messages, and who sends MANUAL_CONTROL; with a ``gate``
    (whose ``pid`` the session sets once the firmware runs) it holds a lagging bridge's vehicle."""

    WATCH_FW = (d.MAVLINK_MSG_ID_HEARTBEAT, d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_STATUSTEXT,
                d.MAVLINK_MSG_ID_LOCAL_POSITION_NED)

    def __init__(self, tlog: str | None, gate: Gate | None = None) -> None:
        self.gate = gate
        super().__init__(daemon=True, name="ardusub-relay")
        self.fw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fw.bind(("127.0.0.1", 0))
        self.br = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.br.bind(("127.0.0.1", 0))
        for s in (self.fw, self.br):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.fw_port, self.bridge_port = self.fw.getsockname()[1], self.br.getsockname()[1]
        self.tlog = open(tlog, "wb") if tlog else None
        self.parser = d.MAVLink(None)
        self.parser.robust_parsing = True
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.fw_addr = self.br_addr = None
        # the companion computer's side (the plant's --nav-out: DVL, dock fix), to the firmware
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind(("127.0.0.1", 0))
        self.nav_port = self.nav.getsockname()[1]
        self.counts = {"to_bridge": 0, "to_firmware": 0, "from_companion": 0,
                       "manual_control": 0, "manual_control_sysids": {}, "position_targets": 0}
        self.vehicle_s = 0.0
        self.armed = False
        self.first_manual_s: float | None = None
        self.events: list[tuple[float, str]] = []     # (vehicle s, STATUSTEXT or arm change)

    def _watch(self, frame: bytes, from_fw: bool) -> None:
        mid = _msgid(frame)
        if from_fw and mid in self.WATCH_FW:
            for m in self.parser.parse_buffer(frame) or []:
                kind = m.get_type()
                if kind == "ATTITUDE":
                    self.vehicle_s = m.time_boot_ms / 1e3
                elif kind == "LOCAL_POSITION_NED" and self.gate is not None:
                    self.gate.on_state()
                elif kind == "HEARTBEAT" and m.type == d.MAV_TYPE_SUBMARINE:
                    armed = bool(m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
                    if armed != self.armed:
                        self.events.append((self.vehicle_s, "ARMED" if armed else "DISARMED"))
                    self.armed = armed
                elif kind == "STATUSTEXT":
                    text = m.text if isinstance(m.text, str) else m.text.decode("replace")
                    self.events.append((self.vehicle_s, text.rstrip("\x00")))
        elif not from_fw and mid in COMMAND_IDS:
            c = self.counts
            if mid == d.MAVLINK_MSG_ID_MANUAL_CONTROL:
                sid = _sysid(frame)
                c["manual_control"] += 1
                c["manual_control_sysids"][sid] = c["manual_control_sysids"].get(sid, 0) + 1
            else:
                c["position_targets"] += 1
            if self.first_manual_s is None:
                self.first_manual_s = self.vehicle_s
            if self.gate is not None:
                self.gate.on_command()

    def hold_firmware(self) -> None:
        """Stop the firmware until :meth:`open_gate` (no gate: nothing)."""
        if self.gate is not None:
            with self.lock:
                self.gate.hold()

    def open_gate(self) -> None:
        """Let the firmware run free until the next MANUAL_CONTROL (the bridge was killed on
        purpose, or the run ends)."""
        if self.gate is not None:
            with self.lock:
                self.gate.open()

    def run(self) -> None:
        import select
        while not self.stop.is_set():
            held = self.gate is not None and self.gate.held_at is not None
            ready, _, _ = select.select([self.fw, self.br, self.nav], [], [],
                                        GATE_QUIET_S / 3 if held else 0.2)
            if held:
                with self.lock:
                    if (why := self.gate.poll()) is not None:
                        self.events.append((self.vehicle_s, why))
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.nav:
                    self._companion(data)
                    continue
                from_fw = s is self.fw
                if from_fw:
                    self.fw_addr, dest, out = addr, self.br_addr, self.br
                else:
                    self.br_addr, dest, out = addr, self.fw_addr, self.fw
                with self.lock:
                    stamp = int(time.time() * 1e6).to_bytes(8, "big")
                    for frame in split_frames(data):
                        if self.tlog is not None:
                            self.tlog.write(stamp + frame)
                        self._watch(frame, from_fw)
                if dest is not None:
                    try:
                        out.sendto(data, dest)
                        self.counts["to_bridge" if from_fw else "to_firmware"] += 1
                    except OSError:
                        pass
            if ready and self.gate is not None and self.gate.held_at is not None:
                with self.lock:      # a command that ends a hold lets go at once, not at the
                    self.gate.poll()  # next select's timeout

    def _companion(self, data: bytes) -> None:
        """A datagram of the companion computer's drivers: to the firmware (once it has
        spoken), into the tlog."""
        with self.lock:
            if self.tlog is not None:
                stamp = int(time.time() * 1e6).to_bytes(8, "big")
                for frame in split_frames(data):
                    self.tlog.write(stamp + frame)
        if self.fw_addr is not None:
            try:
                self.fw.sendto(data, self.fw_addr)
                self.counts["from_companion"] += 1
            except OSError:
                pass

    def disable_gate(self) -> None:
        """Let the firmware run free for good (the run is ending: it must see its SIGTERM)."""
        if self.gate is not None:
            with self.lock:
                self.gate.disable()

    def close(self) -> None:
        self.disable_gate()
        self.stop.set()
        self.join(timeout=2)
        self.fw.close()
        self.br.close()
        self.nav.close()
        if self.tlog is not None:
            self.tlog.close()


class JsonTap(threading.Thread):
    """A recorder between the firmware and the plant on the JSON physics link: binds the
    firmware's JSON port, forwards both ways to the plant at ``plant_port`` and keeps every
    (firmware frame count, servo packet, reply) for :meth:`write` (for fixtures and diagnosis;
    it costs the lockstep loop two extra hops per frame)."""

    def __init__(self, port: int, plant_port: int, limit: int = 2_000_000) -> None:
        super().__init__(daemon=True, name="json-tap")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.up.connect(("127.0.0.1", plant_port))
        self.stop = threading.Event()
        self.exchanges: list[tuple[bytes, bytes]] = []
        self.limit = limit

    def run(self) -> None:
        import select
        fw, pending = None, None
        while not self.stop.is_set():
            ready, _, _ = select.select([self.sock, self.up], [], [], 0.2)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.sock:
                    fw, pending = addr, data
                    self.up.send(data)
                elif fw is not None:
                    self.sock.sendto(data, fw)
                    if pending is not None and len(self.exchanges) < self.limit:
                        self.exchanges.append((pending, data))

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self.sock.close()
        self.up.close()
