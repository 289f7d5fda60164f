"""The mock's intruder actor obeys the team file's threat limits (issue 15): with a turn limit and a
speed-change limit it never turns or changes speed faster than they allow; a kinematic threat moves it
exactly as before. Sans-IO: the actor is stepped by hand on the 200 m x 150 m test patch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.hull import Threat
from sitl_mock.intruder import IntruderActor, IntruderSpec

from mock_site import MMSI, R, S, to_local, to_lonlat


def _velocities(attacker, threat, *, seconds=20.0, start=(30.0, 120.0), params=None):
    spec = IntruderSpec(MMSI, to_lonlat(*start), attacker, params=dict(params or {}), seed=3)
    actor = IntruderActor([spec], region=R, boundary=S,
                          to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=1.0,
                          true_boats=lambda: {"b1": to_lonlat(100.0, 0.0), "b2": to_lonlat(170.0, 0.0)},
                          boat_sysids={1: "b1", 2: "b2"}, knows="true", threat=threat)
    it = actor.intruders[0]
    vs, xs = [], []
    t = 0.0
    for _ in range(int(round(seconds / actor.step_s))):
        t += actor.step_s
        actor.update(t, actor.step_s, moving=True)
        if it.outcome is not None:
            break
        vs.append(it.v.copy())
        xs.append(it.x.copy())
    return actor, np.array(vs), np.array(xs)


#: a path with two right-angle corners: the policy wants to turn at once, the limited intruder cannot
CORNERS = {"waypoints": [[30.0, 60.0], [160.0, 60.0], [160.0, 20.0]]}


@pytest.mark.parametrize("attacker, params", [("greedy", None), ("slide", None), ("feint", None),
                                              ("waypoints", CORNERS)])
def test_limited_intruder_never_exceeds_its_turn_and_speed_change_limits(attacker, params):
    lat_a, acc = 4.0, 2.0
    actor, v, _ = _velocities(attacker, Threat(10.0, lat_accel_m_s2=lat_a, accel_m_s2=acc), params=params)
    dt = actor.step_s
    assert len(v) > 40
    sp = np.hypot(v[:, 0], v[:, 1])
    assert sp.max() <= 10.0 + 1e-9
    dsp = np.diff(sp)
    assert np.abs(dsp).max() <= acc * dt + 1e-9                      # speed changes at most at accel_m_s2
    h = np.arctan2(v[:, 1], v[:, 0])
    turn = np.abs((np.diff(h) + math.pi) % (2 * math.pi) - math.pi)
    moving = (sp[:-1] > 0.5) & (sp[1:] > 0.5)
    mean_sp = 0.5 * (sp[:-1] + sp[1:])
    # the heading turns at most lat_accel / v per second (a radius of at least v^2 / lat_accel)
    assert np.all(turn[moving] <= lat_a * dt / mean_sp[moving] + 1e-9)
    if params is CORNERS:       # it did have to turn, at its limit
        assert turn[moving].max() >= 0.99 * lat_a * dt / mean_sp[moving][np.argmax(turn[moving])]


def test_kinematic_threat_moves_the_intruder_as_before():
    """No limits: the policy's velocity (capped at v_i) is taken as it is, with or without a Threat."""
    _, v_none, x_none = _velocities("slide", None)
    _, v_kin, x_kin = _velocities("slide", Threat(10.0))
    assert np.array_equal(v_none, v_kin) and np.array_equal(x_none, x_kin)
    _, v_lim, _ = _velocities("slide", Threat(10.0, lat_accel_m_s2=4.0, accel_m_s2=2.0))
    assert not np.array_equal(v_none[: len(v_lim)], v_lim[: len(v_none)])
    # a kinematic intruder starts at full speed in one step; the limited one needs v_i / accel = 5 s
    assert np.hypot(*v_none[0]) == pytest.approx(10.0)
    assert np.hypot(*v_lim[0]) == pytest.approx(2.0 * 0.05)
