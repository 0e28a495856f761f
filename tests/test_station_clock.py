"""The ground station's clock in the vehicle's (``bridge.station_clock``): a streamed target is
stamped when it was sent, not when the bridge's loop read it."""

from __future__ import annotations

import numpy as np

from bridge.station_clock import MAX_AGE_S, StationClock


def test_a_target_is_stamped_when_it_was_sent_whatever_the_poll_delay():
    """The station's clock runs 100 s behind the vehicle's; each target waits 0.1-20 ms for the
    bridge's poll. After a few targets the stamps are the send times to within the least wait
    of the window (under 2 ms), where the poll times were up to 20 ms late."""
    rng = np.random.default_rng(3)
    clock = StationClock()
    errors = []
    for k in range(200):
        sent_vehicle = 100.0 + 0.1 * k
        polled = sent_vehicle + rng.uniform(1e-4, 0.02)
        stamp = clock.sent_at(round((sent_vehicle - 100.0 + 5.0) * 1e3), polled)
        errors.append(stamp - sent_vehicle)
    late = np.array(errors[20:])
    assert np.all(late >= 0.0) and late.max() < 2e-3, late.max()


def test_a_station_without_a_stamp_or_with_one_that_goes_back_is_stamped_at_the_poll():
    clock = StationClock()
    assert clock.sent_at(0, 12.5) == 12.5          # time_boot_ms = 0: not a clock
    assert clock.sent_at(1000, 12.6) == 12.6       # the first stamped target: its poll
    assert abs(clock.sent_at(1100, 12.71) - 12.7) < 1e-9
    assert clock.sent_at(50, 12.8) == 12.8         # the station restarted: a new offset
    assert clock.sent_at(5, None) is None          # no vehicle clock yet
    assert np.isnan(clock.sent_at(1200, float("nan"), arrived=True))   # not a time: kept out
    assert abs(clock.sent_at(1300, 12.91, arrived=True) - 12.91) < 1e-9


def test_a_stamp_is_never_in_the_future_nor_older_than_the_limit():
    clock = StationClock()
    clock.sent_at(1000, 10.0)
    # a stamp that jumps 10 s ahead of the offset would be a target from the future
    assert clock.sent_at(20000, 10.1) == 10.1
    clock = StationClock()
    clock.sent_at(1000, 10.0)
    # a target whose stamp says it is older than MAX_AGE_S is stamped at its poll
    assert clock.sent_at(1001, 10.0 + MAX_AGE_S + 1.0) == 10.0 + MAX_AGE_S + 1.0


def test_a_constant_wait_is_a_constant_lag_without_arrival_stamps():
    """Why the bridge stamps arrivals: a 10 Hz station read by a 10 Hz loop at a constant phase
    waits the same 4 ms every time, and the least wait over the window is then a 4 ms lag."""
    clock = StationClock()
    late = [clock.sent_at(1000 + 100 * k, 50.0 + 0.1 * k + 0.004) - (50.0 + 0.1 * k)
            for k in range(100)]
    assert np.allclose(late, 0.004)


def _kernel_stamped(phase, seed=5, n=400):
    """A 20 Hz station whose time_boot_ms rounds to the nearest ms, each send at ``phase(k,
    rng)`` s past a whole ms, its transit 40-60 us, the vehicle's clock 30 s ahead: per target
    (the stamp's error, the least offset's error) (s, + late)."""
    rng = np.random.default_rng(seed)
    clock, errors, least = StationClock(), [], []
    for k in range(n):
        sent = 20.0 + 0.05 * k + phase(k, rng)
        ms = round((sent - 20.0 + 1.0) * 1e3)
        arrived = sent + 30.0 + rng.uniform(40e-6, 60e-6)
        errors.append(clock.sent_at(ms, arrived, arrived=True) - (sent + 30.0))
        least.append(ms / 1e3 + min(clock._offsets) - (sent + 30.0))
    return np.array(errors[10:]), np.array(least[10:])


def test_a_stamp_rounded_the_other_way_does_not_put_the_next_targets_early():
    """time_boot_ms counts whole ms. The station sends 0.1-0.2 ms after each whole ms, and once
    0.6 ms after, so that stamp is rounded up. The least offset alone then put the next 64
    targets 0.5 ms early (a lead of 0.15 mm at 0.3 m/s); with arrival stamps every target is
    taken as sent no earlier than it was and no later than its transit."""
    e, naive = _kernel_stamped(lambda k, rng: 0.6e-3 if k == 100 else rng.uniform(1e-4, 2e-4))
    assert e.min() >= 0.0 and e.max() < 1e-4, (e.min(), e.max())
    assert naive[95:150].mean() < -4e-4           # what the least alone did after the rounding


def test_a_station_sending_anywhere_in_its_ms_is_not_taken_as_sent_early():
    """Sends at any point within the station's ms: the least offset alone put targets up to
    one ms early (half a ms on average); the arrival bound keeps them at the transit."""
    e, naive = _kernel_stamped(lambda k, rng: rng.uniform(0.0, 1e-3))
    assert e.min() >= 0.0 and e.max() < 1e-4, (e.min(), e.max())
    assert naive.mean() < -3e-4 and naive.min() < -8e-4


def test_a_transit_that_jitters_is_capped_by_the_stamp():
    """Kernel-stamped, but the transit jitters by 0.1-20 ms: a target is taken as sent no later
    than its stamp allows, one ms past the least transit of the window (itself under 1 ms
    here), where its arrival was up to 20 ms late."""
    rng = np.random.default_rng(11)
    clock, late = StationClock(), []
    for k in range(300):
        sent = 50.0 + 0.1 * k + 3e-4                 # 0.3 ms past a whole ms, every time
        arrived = sent + rng.uniform(1e-4, 0.02)
        late.append(clock.sent_at(round((sent - 50.0) * 1e3) + 7000, arrived, arrived=True)
                    - sent)
    late = np.array(late[20:])
    assert late.min() >= 0.0 and late.max() < 2e-3, late.max()


def _station_and_operator():
    import socket

    from auv_hil.link.endpoint import EndpointSpec
    from bridge.operator import Operator

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(2.0)
    op = Operator(EndpointSpec(name="operator", url=f"udp://127.0.0.1:{gcs.getsockname()[1]}",
                               side="controller", sysid=254, compid=191, topic_sysid=1,
                               insecure=True))
    return gcs, op


def test_udp_stamps_each_datagram_when_it_arrived_not_when_it_was_read():
    """Two datagrams 0.2 s apart, both read 0.2 s after the second: their stamps are 0.2 s
    apart and before the read (read times would be together). Only lower bounds: a loaded
    machine can only stretch the gaps."""
    import socket
    import time

    import pytest

    from auv_hil.link.transport.udp import UdpTransport

    rx = UdpTransport("127.0.0.1", 0, listen=True)
    if not rx.stamp_arrivals():
        rx.close()
        pytest.skip("no kernel receive stamps on this platform")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # Linux turns receive stamping on for the machine a moment after the first socket asks
        # (a deferred static key); a datagram before that is stamped when read. Warm up first.
        tx.sendto(b"w", ("127.0.0.1", rx.local_port))
        time.sleep(0.05)
        rx.recv_many(0.5, 10)
        before = time.time()
        tx.sendto(b"a", ("127.0.0.1", rx.local_port))
        time.sleep(0.2)
        tx.sendto(b"b", ("127.0.0.1", rx.local_port))
        time.sleep(0.2)
        got = rx.recv_many(0.5, 10)
        read = time.time()
        assert [g[0] for g in got] == [b"a", b"b"] and len(rx.arrivals) == 2
        first, second = rx.arrivals
        assert before - 1e-3 <= first and second - first >= 0.19 and read - second >= 0.19
        assert rx.recv_many(0.0, 10) == [] and rx.arrivals == []
    finally:
        tx.close()
        rx.close()


def test_a_target_that_waited_in_the_socket_is_stamped_when_it_arrived():
    """Each target waits 50 ms in the bridge's socket before the poll; the station sends no
    time_boot_ms, so the target's time is its arrival: between the send's start and end (in
    the vehicle's clock), not the poll's, 50 ms later."""
    import time

    import pytest

    from auv_hil.link.wire import dialect as d
    from auv_hil.link.wire.codec import Codec

    gcs, op = _station_and_operator()
    try:
        scheduled = np.zeros(6)
        op.publish(lambda: d.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), 1000, scheduled)
        bridge_addr = gcs.recvfrom(65535)[1]
        if not op.endpoint.transport.stamp_arrivals():
            pytest.skip("no kernel receive stamps on this platform: targets timed at the poll")
        codec = Codec(255, 190)
        gcs.sendto(codec.pack(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), bridge_addr)
        time.sleep(0.05)                                  # receive stamping on (see above)
        op.poll(scheduled, None)
        w0 = time.time()

        def vehicle(wall: float) -> float:               # the vehicle's clock: 200 s ahead
            return 200.0 + wall - w0

        for k in range(5):
            start = time.time()
            gcs.sendto(codec.pack(d.MAVLink_set_position_target_local_ned_message(
                0, 1, 0, d.MAV_FRAME_LOCAL_NED, 2552, 0.1 * k, 0.0, 0.0,
                0, 0, 0, 0, 0, 0, 0.0, 0.0)), bridge_addr)
            end = time.time()
            time.sleep(0.05)
            polled = vehicle(time.time())
            op.poll(scheduled, polled)
            assert vehicle(start) - 0.02 <= op.target_time <= vehicle(end) + 5e-3
            assert polled - op.target_time >= 0.045
        assert op.stats.targets_accepted == 5
        # lockstep: the vehicle time is the simulation's, which a wall-clock age does not
        # measure; the target is timed at the poll
        gcs.sendto(codec.pack(d.MAVLink_set_position_target_local_ned_message(
            0, 1, 0, d.MAV_FRAME_LOCAL_NED, 2552, 0.6, 0.0, 0.0,
            0, 0, 0, 0, 0, 0, 0.0, 0.0)), bridge_addr)
        time.sleep(0.05)
        op.poll(scheduled, 12.5, realtime=False)
        assert op.stats.targets_accepted == 6 and op.target_time == 12.5
    finally:
        op.close()
        gcs.close()


def test_the_plant_answers_timesync_with_its_clock_when_it_answers():
    """A TIMESYNC request arriving 40 ms into the plant's wait is answered with the simulation
    time at the answer, not at the wait's start (which would put the bridge's estimate of the
    vehicle clock up to the wait behind)."""
    import socket
    import threading
    import time

    from auv_hil.harness.procs import free_port
    from auv_hil.link.wire import dialect as d
    from auv_hil.link.wire.codec import Codec
    from plant_sim.config import PlantConfig
    from plant_sim.link import PlantLink

    port = free_port()
    link = PlantLink(PlantConfig(scenario="no-current", listen=f"udp://127.0.0.1:{port}",
                                 insecure=True), np.full(12, 1e-4))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.settimeout(2.0)
    try:
        t0 = time.monotonic()
        request = Codec(254, 191).pack(d.MAVLink_timesync_message(0, 123456789))
        threading.Timer(0.04, tx.sendto, (request, ("127.0.0.1", port))).start()
        link.poll(2.0, lambda: time.monotonic() - t0)      # the clock: seconds since t0
        reply = Codec(254, 191).parse(tx.recvfrom(65535)[0])[0]
        assert reply.get_type() == "TIMESYNC" and reply.ts1 == 123456789
        assert 0.035 < reply.tc1 / 1e9 < 2.0, reply.tc1     # answered at ~40 ms, not at 0
        assert link.stats.timesync_replies == 1
    finally:
        tx.close()
        link.close()
