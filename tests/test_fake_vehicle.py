"""The fake vehicle's response model (plume_pilot.vehicle.fake): a first-order velocity lag
and, optionally, an acceleration limit as the SITL's kinematics have (sim.sitl.kinematics),
so the lag's effect on a mission can be studied in process. Injected clock, no wall time."""

from __future__ import annotations

import math

import pytest

from plume_pilot.vehicle.fake import FakeVehicle


def _offboard(**kw):
    v = FakeVehicle(lambda t, p: 0.0, lambda t, p: (1.0, 0.0), start_ned_m=(0.0, 0.0, -2.0), **kw)
    v.connect()
    v.wait_until(1.0, timeout_s=1.0)
    v.arm()
    v.start_offboard()
    return v


def _speeds(v, cmd, steps):
    v.set_velocity(*cmd)
    out = []
    for _ in range(steps):
        v.wait_until(v.t_s + v.dt_s, timeout_s=1.0)
        out.append(tuple(v.vel))
    return out


def test_acceleration_limit_clips_the_velocity_change_per_step():
    v = _offboard(velocity_tau_s=0.3, max_accel_m_s2=2.0)
    vel = _speeds(v, (1.0, 0.0, 0.0), 40)
    prev = (0.0, 0.0, 0.0)
    for cur in vel:
        assert math.dist(cur, prev) <= 2.0 * v.dt_s + 1e-12
        prev = cur
    # Clipped at first (2 m/s^2: 0.1 m/s per 0.05 s step), then the lag, to the command.
    assert vel[0][0] == pytest.approx(0.1)
    assert vel[-1][0] == pytest.approx(1.0, abs=1e-3)


def test_no_limit_by_default_is_the_plain_first_order_lag():
    v = _offboard(velocity_tau_s=0.3)
    assert v.max_accel is None
    vel = _speeds(v, (1.0, 0.0, 0.0), 3)
    a = v.dt_s / 0.3
    assert vel[0][0] == pytest.approx(a)
    assert vel[1][0] == pytest.approx(a + a * (1 - a))
    # A vehicle that flies its commands at once (tau = dt) reaches them in one step.
    w = _offboard(velocity_tau_s=0.05)
    assert _speeds(w, (0.7, -0.2, 0.0), 1)[0][:2] == pytest.approx((0.7, -0.2))


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_acceleration_limit_must_be_positive(bad):
    with pytest.raises(ValueError, match="max_accel_m_s2"):
        FakeVehicle(lambda t, p: 0.0, lambda t, p: None, max_accel_m_s2=bad)
