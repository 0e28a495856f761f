"""The operator's target over ``bridge --gcs``: SET_POSITION_TARGET_LOCAL_NED per type_mask,
refused and counted when not finite, outside the envelope, for another system or frame, from a
second station, faster than the rate limit, or unsigned on a signed link; the offset and body
frames and the velocity fields. The live run over the real-time services (a streamed target
followed and docked, a NaN target refused) is tests/test_stream.py."""

from __future__ import annotations

import math
import os
import socket
import time

import numpy as np
import pytest

from auv_hil.errors import ConfigError
from auv_hil.harness.procs import free_port
from auv_hil.link.endpoint import EndpointSpec
from auv_hil.link.wire import dialect as d
from auv_hil.link.wire import messages as M
from auv_hil.link.wire.codec import Codec
from auv_hil.link.wire.signing import load_key
from bridge.operator import (
    BURST,
    MAX_RATE_HZ,
    Envelope,
    Operator,
    TargetRefused,
    target_and_velocity,
    target_from,
)

POS_YAW = (d.POSITION_TARGET_TYPEMASK_VX_IGNORE | d.POSITION_TARGET_TYPEMASK_VY_IGNORE
           | d.POSITION_TARGET_TYPEMASK_VZ_IGNORE | d.POSITION_TARGET_TYPEMASK_AX_IGNORE
           | d.POSITION_TARGET_TYPEMASK_AY_IGNORE | d.POSITION_TARGET_TYPEMASK_AZ_IGNORE
           | d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
NAN = float("nan")


def _set(x, y, z, yaw, mask=POS_YAW, system=1, component=0, frame=d.MAV_FRAME_LOCAL_NED,
         vel=(NAN, NAN, NAN), yaw_rate=NAN):
    return d.MAVLink_set_position_target_local_ned_message(
        0, system, component, frame, mask, x, y, z, *vel, NAN, NAN, NAN, yaw, yaw_rate)


CURRENT = np.array([0.1, 0.2, 0.3, 0.01, 0.02, 0.4])
# the box these cases are written against, given explicitly (the default is a site's, 50 m)
BOX = Envelope.from_values([3.0, 3.0, 1.0, math.pi / 2])


def test_position_and_yaw_are_taken_per_type_mask():
    assert np.allclose(target_from(_set(1.0, -1.0, 0.5, 0.3), CURRENT, 1, 191, BOX),
                       [1.0, -1.0, 0.5, 0.01, 0.02, 0.3])      # roll, pitch kept
    only_z = POS_YAW | d.POSITION_TARGET_TYPEMASK_X_IGNORE | d.POSITION_TARGET_TYPEMASK_Y_IGNORE \
        | d.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    # the ignored fields may hold anything, NaN included (QGC and ArduPilot send NaN there)
    assert np.allclose(target_from(_set(NAN, 9e9, -0.8, NAN, only_z), CURRENT, 1, 191, BOX),
                       [0.1, 0.2, -0.8, 0.01, 0.02, 0.4])
    assert np.allclose(target_from(_set(1.0, 1.0, 1.0, 1.0, component=191), CURRENT, 1, 191, BOX)
                       [[0, 5]], [1.0, 1.0])


def test_offset_and_body_frames_are_taken_from_the_pose_at_arrival():
    """LOCAL_OFFSET_NED: an offset along NED, yaw absolute; BODY_NED and BODY_OFFSET_NED: an
    offset along the heading (x forward, y right), yaw relative to it (ArduPilot's reading)."""
    pose = np.array([1.0, 2.0, 0.5, 0.0, 0.0, math.pi / 2])     # facing east
    site = Envelope()
    t = target_from(_set(1.0, 0.5, 0.2, 0.3, frame=d.MAV_FRAME_LOCAL_OFFSET_NED), CURRENT, 1,
                    191, site, pose)
    assert np.allclose(t[[0, 1, 2, 5]], [2.0, 2.5, 0.7, 0.3])
    for frame in (d.MAV_FRAME_BODY_NED, d.MAV_FRAME_BODY_OFFSET_NED):
        t = target_from(_set(1.0, 0.5, 0.2, 0.3, frame=frame), CURRENT, 1, 191, site, pose)
        # 1 m forward is 1 m east, 0.5 m right is 0.5 m south
        assert np.allclose(t[[0, 1, 2, 5]], [0.5, 3.0, 0.7, math.pi / 2 + 0.3])
    # a body-frame yaw across +-pi comes back wrapped
    back = np.array([0, 0, 1.0, 0, 0, 3.0])
    t = target_from(_set(0.0, 0.0, 0.0, 0.5, frame=d.MAV_FRAME_BODY_NED), CURRENT, 1, 191,
                    site, back)
    assert t[5] == pytest.approx(math.remainder(3.5, 2 * math.pi))


def test_mavproxys_setpos_is_an_offset_along_the_heading():
    """MAVProxy's ``setpos 1 0.5 0.2 30`` sends BODY_OFFSET_NED, type_mask 0b1111101111111000
    (x, y, z, yaw), z = -dZ and yaw in radians: 1 m ahead, 0.5 m right, 0.2 m up, 30 deg right."""
    m = _set(1.0, 0.5, -0.2, math.radians(30), mask=0b1111101111111000,
             frame=d.MAV_FRAME_BODY_OFFSET_NED)
    pose = np.array([2.0, 0.0, 3.0, 0.0, 0.0, 0.0])              # facing north
    t = target_from(m, CURRENT, 1, 191, Envelope(), pose)
    assert np.allclose(t[[0, 1, 2, 5]], [3.0, 0.5, 2.8, math.radians(30)])


def test_the_velocity_fields_are_the_targets_velocity_when_the_mask_uses_them():
    use_vel = POS_YAW & ~(d.POSITION_TARGET_TYPEMASK_VX_IGNORE
                          | d.POSITION_TARGET_TYPEMASK_VY_IGNORE
                          | d.POSITION_TARGET_TYPEMASK_VZ_IGNORE
                          | d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    m = _set(1.0, 1.0, 1.0, 0.0, mask=use_vel, vel=(0.2, -0.1, 0.05), yaw_rate=0.02)
    target, vel = target_and_velocity(m, CURRENT, 1, 191, Envelope())
    assert np.allclose(vel, [0.2, -0.1, 0.05, 0, 0, 0.02])
    assert target_and_velocity(_set(1.0, 1.0, 1.0, 0.0), CURRENT, 1, 191, Envelope())[1] is None
    facing_east = np.array([0, 0, 1.0, 0, 0, math.pi / 2])
    m = _set(0.0, 0.0, 0.0, 0.0, mask=use_vel, vel=(0.2, 0.0, 0.0), yaw_rate=0.0,
             frame=d.MAV_FRAME_BODY_OFFSET_NED)
    assert np.allclose(target_and_velocity(m, CURRENT, 1, 191, Envelope(), facing_east)[1][:2],
                       [0.0, 0.2], atol=1e-12)
    with pytest.raises(TargetRefused, match="vx"):
        target_and_velocity(_set(1.0, 1.0, 1.0, 0.0, mask=use_vel, vel=(NAN, 0, 0),
                                 yaw_rate=0.0), CURRENT, 1, 191, Envelope())


class _FromStation:
    """A decoded message as it arrives: with the station's system and component ids."""

    def __init__(self, m, sysid: int, compid: int = 190):
        self._m, self._src = m, (sysid, compid)

    def __getattr__(self, name):
        return getattr(self._m, name)

    def get_srcSystem(self):
        return self._src[0]

    def get_srcComponent(self):
        return self._src[1]


def test_a_flood_is_rate_limited_and_a_second_station_refused(tmp_path):
    """1 kHz of targets from the owner for 1 s: at most MAX_RATE_HZ (and the first BURST at
    once) taken, the rest counted as
    rate_limited; another station's targets are refused while the owner is alive, taken once it
    has been silent for OWNER_TIMEOUT_S."""
    from bridge.operator import OWNER_TIMEOUT_S

    op = Operator(EndpointSpec(name="operator", url=f"udp://127.0.0.1:{free_port()}",
                               side="controller", sysid=1, compid=191, topic_sysid=1),
                  Envelope())
    try:
        sched = np.zeros(6)
        taken = sum(op.offer(_FromStation(_set(0.001 * k, 0, 1.0, 0), 255), sched, k * 1e-3)
                    for k in range(1000))
        assert taken == pytest.approx(MAX_RATE_HZ + BURST, abs=1)  # a second's rate + a burst
        assert op.stats.refused_by_reason["rate_limited"] == 1000 - taken
        assert not op.offer(_FromStation(_set(2.0, 0, 1.0, 0), 254), sched, 1.5)
        assert op.stats.refused_by_reason["second_operator"] == 1
        assert op.target[0] < 1.0                                # the owner's target kept
        assert op.offer(_FromStation(_set(2.0, 0, 1.0, 0), 254), sched, 1.0 + OWNER_TIMEOUT_S)
        assert op.owner == (254, 190) and op.target[0] == 2.0
    finally:
        op.close()


@pytest.mark.parametrize("m, reason", [
    (_set(NAN, 0.0, 0.0, 0.0), "non_finite"),
    (_set(0.0, 0.0, 0.0, math.inf), "non_finite"),
    (_set(3.5, 0.0, 0.0, 0.0), "out_of_envelope"),
    (_set(0.0, 0.0, -1.2, 0.0), "out_of_envelope"),
    (_set(0.0, 0.0, 0.0, 2.0), "out_of_envelope"),
    (_set(0.0, 0.0, 0.0, 0.0, system=2), "wrong_target"),
    (_set(0.0, 0.0, 0.0, 0.0, system=0), "wrong_target"),     # broadcast: not for the vehicle
    (_set(0.0, 0.0, 0.0, 0.0, component=1), "wrong_component"),
    (_set(0.0, 0.0, 0.0, 0.0, frame=d.MAV_FRAME_GLOBAL), "frame"),
    (_set(0.0, 0.0, 0.0, 0.0, frame=d.MAV_FRAME_BODY_FRD), "frame"),
    (_set(1000.0, 0.0, 0.0, 0.0), "out_of_envelope"),          # a jump of a kilometre
    (_set(0.0, 0.0, 0.0, 0.0, mask=0x0DFF), "nothing_to_set"),
])
def test_bad_targets_are_refused_with_their_reason(m, reason):
    with pytest.raises(TargetRefused) as exc:
        target_from(m, CURRENT, 1, 191, BOX)
    assert exc.value.reason == reason


def test_the_default_envelope_is_a_site_from_the_surface_down():
    site = Envelope()
    at = CURRENT.copy()
    for x, y, z in ((40.0, -45.0, 30.0), (-50.0, 50.0, 0.0), (0.0, 0.0, 50.0)):
        assert np.allclose(target_from(_set(x, y, z, 1.0), at, 1, 191, site)[:3], [x, y, z])
    # any heading: facing south across +-pi is a target like any other
    assert target_from(_set(1.0, 1.0, 1.0, -3.1), at, 1, 191, site)[5] == pytest.approx(-3.1)
    for x, y, z, yaw in ((50.5, 0.0, 1.0, 0.0), (0.0, -51.0, 1.0, 0.0), (0.0, 0.0, -0.1, 0.0),
                         (0.0, 0.0, 50.5, 0.0)):
        with pytest.raises(TargetRefused, match="outside the envelope") as exc:
            target_from(_set(x, y, z, yaw), at, 1, 191, site)
        assert exc.value.reason == "out_of_envelope"


@pytest.mark.parametrize("values, want", [
    ([20.0], Envelope(x=20.0, y=20.0)),
    ([100.0, 30.0], Envelope(x=100.0, y=100.0, z_max=30.0)),
    ([3.0, 2.0, 1.0, 1.5], Envelope(x=3.0, y=2.0, z_min=-1.0, z_max=1.0, yaw=1.5,
                                    depth=False)),
])
def test_envelope_forms(values, want):
    assert Envelope.from_values(values) == want


def test_the_sites_depths_are_below_the_surface_wherever_the_origin_is():
    """A scenario's origin 10 m down (the Naminow-D's): the default site runs from the surface,
    z = -10 m in its frame, to 50 m deep, z = 40 m. A target 3 cm above the origin is taken, one
    above the surface refused; a box given in the frame stays as given."""
    site = Envelope().in_frame(-10.0)
    assert (site.z_min, site.z_max) == (-10.0, 40.0) and not site.depth
    at = CURRENT.copy()
    assert target_from(_set(1.0, 1.0, -0.03, 0.0), at, 1, 191, site)[2] == pytest.approx(-0.03)
    with pytest.raises(TargetRefused, match="outside the envelope"):
        target_from(_set(1.0, 1.0, -10.2, 0.0), at, 1, 191, site)
    with pytest.raises(TargetRefused, match="outside the envelope"):
        target_from(_set(1.0, 1.0, -0.03, 0.0), at, 1, 191, Envelope())   # origin at the surface
    box = Envelope.from_values([3.0, 3.0, 1.0, 1.5])
    assert box.in_frame(-10.0) is box
    assert Envelope.from_values([100.0, 30.0]).in_frame(-10.0).z_max == 20.0
    assert "0 to 50 m deep" in str(Envelope()) and "-10 <= z <= 40 m" in str(site)


@pytest.mark.parametrize("values", [[0.0], [-5.0], [10.0, 0.0], [10.0, -1.0], [1, 2, 3],
                                    [3.0, 3.0, 1.0, 0.0], [math.inf]])
def test_bad_envelopes_are_refused(values):
    with pytest.raises(ConfigError, match="operator envelope"):
        Envelope.from_values(values)


def _gcs_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def _poll_until(op, scheduled, n, what):
    for _ in range(200):
        op.poll(scheduled)
        if what(op) >= n:
            return
        time.sleep(0.005)


def test_signed_operator_link_refuses_unsigned_targets(tmp_path):
    key = tmp_path / "link.key"
    key.write_text(os.urandom(32).hex() + "\n")
    key.chmod(0o600)
    gcs = _gcs_socket()
    op = Operator(EndpointSpec(name="operator", url=f"udp://127.0.0.1:{gcs.getsockname()[1]}",
                               side="controller", sysid=254, compid=191, topic_sysid=1,
                               signing_key=str(key)))
    try:
        scheduled = np.zeros(6)
        op.publish(lambda: M.heartbeat(d.MAV_TYPE_ONBOARD_CONTROLLER), 1500, scheduled)
        signed = Codec(255, 190)
        signed.setup_signing(load_key(key))
        got = []
        for _ in range(2):      # the heartbeat and the target in force, both signed
            data, bridge_addr = gcs.recvfrom(65535)
            assert data[2] & 0x01
            got += [m.get_type() for m in signed.parse(data)]
        assert sorted(got) == ["HEARTBEAT", "POSITION_TARGET_LOCAL_NED"]
        gcs.sendto(Codec(255, 190).pack(_set(1.0, 0.5, 0.2, 0.1)), bridge_addr)   # unsigned
        _poll_until(op, scheduled, 1, lambda o: o.endpoint.bad_signature)
        assert op.endpoint.bad_signature == 1 and op.target is None
        gcs.sendto(signed.pack(_set(1.0, 0.5, 0.2, 0.1)), bridge_addr)
        _poll_until(op, scheduled, 1, lambda o: o.stats.targets_accepted)
        assert np.allclose(op.reference(scheduled), [1.0, 0.5, 0.2, 0.0, 0.0, 0.1])
        # the new target goes out at once, not a second later
        op.publish(lambda: M.heartbeat(d.MAV_TYPE_ONBOARD_CONTROLLER), 1600,
                   op.reference(scheduled))
        m = signed.parse(gcs.recvfrom(65535)[0])[0]
        assert m.get_type() == "POSITION_TARGET_LOCAL_NED"
        assert (m.x, m.y, m.z) == pytest.approx((1.0, 0.5, 0.2)) and m.time_boot_ms == 1600
    finally:
        op.close()
        gcs.close()
