"""The kinematic simulator: crossings, outcomes, necessity, the certified guarantee, batch == single."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from guidance import GuidanceError, Region, escape_margin
from guidance.attackers import ATTACKERS
from guidance.certified import certificate
from guidance.sim import LAWS, crossing_fraction, random_start, simulate, simulate_batch

BOX = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
_X = np.linspace(0, 100, 11)
_BAY_S = np.column_stack([_X, 15 * ((_X - 50) / 50) ** 2])
BAY = Region(np.vstack([_BAY_S, [[100, 80], [0, 80]]]), _BAY_S)
WAYPOINTS = {"waypoints": [[20.0, 40.0], [70.0, 20.0], [30.0, 30.0]]}
V_R, V_I = 3.0, 4.2


def _params(name):
    return WAYPOINTS if name == "waypoints" else None


def test_counterexample_paper_law_loses_to_slide():
    """DESIGN sec. 3: W(t0) = -0.51 m <= eps = 0, yet the slide crosses 14.3 m from the boat."""
    res = simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[50.0, 50.0], attacker="slide", law="paper",
                   n=1, boats_start=[50.0], eps_m=0.0, dt_s=0.01, t_max_s=200)
    o = res.outcomes[0]
    assert o.margin_t0_m == pytest.approx(50 - V_R / V_I * math.hypot(50, 50), abs=1e-9)
    assert o.margin_t0_m < 0
    assert o.outcome == "escaped"
    assert o.miss_m == pytest.approx(14.3, abs=0.1)
    assert o.certificate_m == pytest.approx((1 - V_R / V_I) * 100 / 2)   # and no law can do better


def test_crossing_is_interpolated_inside_the_step():
    # straight down from (37, 10) at 4.2 m/s: reaches S at t = 10 / 4.2, not on a step boundary
    res = simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[37.0, 10.0], attacker="waypoints",
                   attacker_params={"waypoints": [[37.0, 0.0]]}, law="static", n=5, eps_m=5.0, dt_s=0.1)
    o = res.outcomes[0]
    assert o.t_cross_s == pytest.approx(10 / 4.2, abs=1e-9)
    assert o.s_cross_m == pytest.approx(37.0, abs=1e-9)
    assert o.miss_m == pytest.approx(7.0, abs=1e-9)          # the static boat at 30
    assert o.outcome == "escaped"
    f = crossing_fraction(BOX, [[1.0, 1.0], [5.0, 5.0]], [[1.0, -1.0], [6.0, 6.0]])
    assert f[0] == pytest.approx(0.5) and np.isnan(f[1])


def test_static_barrier_and_timeout():
    # the necessity attacker against the static barrier crosses at a gap midpoint or an end: miss L / (2n)
    b = simulate_batch(BOX, seeds=np.arange(40), v_r=V_R, v_i=V_I, attacker="straight", law="static",
                       n=5, eps_m=10.0, dt_s=0.05, t_max_s=100)
    assert np.all(b.outcome == "intercepted")
    assert np.nanmax(b.miss_m) == pytest.approx(10.0, abs=1e-6)
    res = simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[50.0, 70.0], attacker="straight", law="static",
                   n=5, dt_s=0.1, t_max_s=1.0)
    assert res.outcomes[0].outcome == "timeout" and res.outcomes[0].miss_m is None


@settings(max_examples=12, deadline=None)
@example(length=166.146484375, depth=0.5, n=1, v_r=0.5, v_i=1.0, eps=0.0, seed=0, spread=0.0)
@given(length=st.floats(20.0, 200.0), depth=st.floats(0.3, 1.5), n=st.integers(1, 6),
       v_r=st.floats(0.5, 6.0), v_i=st.floats(1.0, 6.0), eps=st.floats(0.0, 5.0), seed=st.integers(0, 10_000),
       spread=st.floats(0.0, 1.0))
def test_necessity_straight_escapes_whenever_margin_exceeds_eps(length, depth, n, v_r, v_i, eps, seed, spread):
    """DESIGN sec. 3 (Theorem 1, necessity): if W(t0) > eps + tol, the straight attacker escapes any law.

    In discrete time too, with equalities to 1e-9: the straight attacker crosses S
    at the worst point of t0 (the reported one) at t = alpha / V_I (the crossing
    is interpolated inside the step), and the boats have moved at most V_R t by
    then, so the miss is >= W(t0). Where the paper law comes within 1e-6 L of
    W(t0) it has answered at full speed all the way: the miss is W(t0). The
    @example is a grazing approach to the end s = 0 (start 0.044 m above S, 26 m
    away), where a full step ends within the crossing tolerance of S just short
    of the worst point.
    """
    region = Region([[0, 0], [length, 0], [length, depth * length], [0, depth * length]],
                    [[0, 0], [length, 0]])
    rng = np.random.default_rng(seed)
    c0 = np.sort(rng.uniform(0.5 - spread / 2, 0.5 + spread / 2, n)) * length
    seeds = np.arange(seed, seed + 16)
    tol = 1e-6
    rel = 1e-9
    for law in LAWS:
        b = simulate_batch(region, seeds=seeds, v_r=v_r, v_i=v_i, attacker="straight", law=law, n=n,
                           boats_start=c0, eps_m=eps, dt_s=0.05, t_max_s=4 * length / v_i)
        over = b.margin_t0_m > eps + tol
        assert np.all(b.outcome[over] == "escaped"), law
        s_worst = np.array([escape_margin(region, c0, x, v_r, v_i)[1] for x in b.start_xy_m[over]])
        aim = region.boundary.point_at(s_worst)
        np.testing.assert_allclose(b.s_cross_m[over], s_worst, rtol=0, atol=rel * length, err_msg=law)
        np.testing.assert_allclose(b.t_cross_s[over], np.hypot(*(aim - b.start_xy_m[over]).T) / v_i,
                                   rtol=rel, atol=rel * length / v_i, err_msg=law)
        w0 = b.margin_t0_m[over]
        assert np.all(b.miss_m[over] >= w0 - rel * np.maximum(length, np.abs(w0))), law
        if law == "paper":
            near = b.miss_m[over] < w0 + 1e-6 * length
            np.testing.assert_allclose(b.miss_m[over][near], w0[near], rtol=rel, atol=rel * length)


def test_necessity_cases_do_occur():
    """The property above is not vacuous: with the static start many random starts have W(t0) > 0."""
    b = simulate_batch(BOX, seeds=np.arange(100), v_r=V_R, v_i=V_I, attacker="straight", law="paper",
                       n=5, dt_s=0.05, t_max_s=100)
    over = b.margin_t0_m > 1e-6
    assert 10 <= over.sum() <= 90
    assert np.all(b.outcome[over] == "escaped")


@pytest.mark.parametrize("region", [BOX, BAY], ids=["straight", "curved"])
@pytest.mark.parametrize("name", ATTACKERS)
def test_certified_guarantee(region, name):
    """DESIGN sec. 3: from formation, miss <= certificate + (V_I + V_R) dt for every attacker and seed."""
    dt = 0.02
    b = simulate_batch(region, seeds=np.arange(200), v_r=V_R, v_i=V_I, attacker=name,
                       attacker_params=_params(name), law="certified", n=5, boats_start="formation",
                       eps_m=0.0, dt_s=dt, t_max_s=200)
    cert = certificate(region, 5, V_R, V_I)
    assert b.certificate_m == pytest.approx(cert)
    assert not np.any(b.outcome == "timeout")
    assert np.max(b.miss_m) <= cert + (V_I + V_R) * dt
    assert np.allclose(b.bound_m, cert)                    # in formation: no start error to add
    if name in ("straight", "greedy", "slide"):
        assert np.max(b.miss_m) >= 0.95 * cert             # the adversaries press the bound: it is tight


def test_certified_from_the_patrol_posture_reports_its_bound():
    b = simulate_batch(BOX, seeds=np.arange(100), v_r=V_R, v_i=V_I, attacker="slide", law="certified",
                       n=5, boats_start="patrol", dt_s=0.02, t_max_s=200)
    assert np.all(b.bound_m >= b.certificate_m)
    assert np.all(b.miss_m <= b.bound_m + (V_I + V_R) * 0.02)


@pytest.mark.parametrize("region", [BOX, BAY], ids=["straight", "curved"])
@pytest.mark.parametrize("law", LAWS)
def test_batch_equals_single(region, law):
    """simulate_batch row b == simulate(seed = seeds[b]) for the same seeds, every policy."""
    seeds = np.array([7, 31])
    for name in ("greedy", "slide", "feint", "random", "waypoints"):
        b = simulate_batch(region, seeds=seeds, v_r=V_R, v_i=V_I, attacker=name, attacker_params=_params(name),
                           law=law, n=4, eps_m=1.0, dt_s=0.05, t_max_s=150)
        for i, s in enumerate(seeds):
            o = simulate(region, seed=int(s), v_r=V_R, v_i=V_I, attacker=name, attacker_params=_params(name),
                         law=law, n=4, eps_m=1.0, dt_s=0.05, t_max_s=150).outcomes[0]
            assert o.outcome == b.outcome[i]
            assert o.miss_m == pytest.approx(b.miss_m[i], abs=1e-9)
            assert o.t_cross_s == pytest.approx(b.t_cross_s[i], abs=1e-9)
            assert o.s_cross_m == pytest.approx(b.s_cross_m[i], abs=1e-9)
            assert o.margin_t0_m == pytest.approx(b.margin_t0_m[i], abs=1e-9)


def test_margin_t0_uses_the_reference_margin():
    b = simulate_batch(BAY, seeds=np.arange(10), v_r=V_R, v_i=V_I, attacker="greedy", law="paper", n=5,
                       dt_s=0.05, t_max_s=0.1)
    c0 = (2 * np.arange(1, 6) - 1) * BAY.boundary.length_m / 10
    ref = [escape_margin(BAY, c0, x, V_R, V_I)[0] for x in b.start_xy_m]
    assert np.allclose(b.margin_t0_m, ref, atol=1e-9)
    assert np.array_equal(b.start_xy_m, random_start(BAY, np.arange(10)))
    assert BAY.contains(b.start_xy_m).all()


def test_several_intruders_with_an_assign_callable():
    def split(region, c, X):           # left half of the team answers intruder 0, right half the other
        return np.where(np.arange(c.size) < c.size // 2, 0, 1)[: c.size] if X.shape[0] == 2 else np.zeros(c.size, int)

    res = simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[[20.0, 30.0], [80.0, 60.0]], attacker="straight",
                   law="certified", n=4, dt_s=0.05, t_max_s=100, assign=split)
    o1, o2 = res.outcomes
    assert o1.outcome != "timeout" and o2.outcome != "timeout"
    assert o1.t_cross_s < o2.t_cross_s
    # once intruder 0 has crossed it stays at its crossing point
    after = res.t_s > o1.t_cross_s
    assert np.allclose(res.intruders_xy_m[after, 0], o1.x_cross_m)
    with pytest.raises(GuidanceError, match="assign"):
        simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[[20.0, 30.0], [80.0, 60.0]], attacker="straight", n=4)


def test_bad_arguments_are_named():
    with pytest.raises(GuidanceError, match="law: unknown 'fast'"):
        simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[50, 50], law="fast", n=2)
    with pytest.raises(GuidanceError, match="outside R"):
        simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[50, 500], n=2)
    with pytest.raises(GuidanceError, match="v_i"):
        simulate_batch(BOX, seeds=[1], v_r=V_R, v_i=-1.0, n=2)
    with pytest.raises(GuidanceError, match="team.start"):
        simulate(BOX, v_r=V_R, v_i=V_I, intruder_start=[50, 50], boats_start=[60.0, 20.0])
