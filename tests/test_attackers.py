"""The adversary suite: speed <= V_I, stays in R, ends on S; each policy does what it says."""

import numpy as np
import pytest

from guidance import GuidanceError, Region, escape_margin
from guidance.attackers import ATTACKERS, attacker_parameters, make_attacker
from guidance.sim import simulate

BOX = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
_X = np.linspace(0, 100, 11)
_BAY_S = np.column_stack([_X, 15 * ((_X - 50) / 50) ** 2])
BAY = Region(np.vstack([_BAY_S, [[100, 80], [0, 80]]]), _BAY_S)
# non-convex: a breakwater juts into the water from the left side
NOTCH = Region([[0, 0], [100, 0], [100, 80], [0, 80], [0, 50], [60, 50], [60, 45], [0, 45]], [[0, 0], [100, 0]])
WAYPOINTS = {"waypoints": [[20.0, 40.0], [70.0, 20.0], [30.0, 10.0]]}


def _params(name):
    return WAYPOINTS if name == "waypoints" else {}


@pytest.mark.parametrize("region,start", [(BOX, [50.0, 60.0]), (BAY, [30.0, 70.0]), (NOTCH, [30.0, 70.0])],
                         ids=["straight", "bay", "nonconvex"])
@pytest.mark.parametrize("name", ATTACKERS)
def test_policy_is_admissible_and_reaches_s(region, start, name):
    """Every policy: |v| <= V_I, every step inside R, and the run ends on S."""
    dt = 0.02
    params = _params(name)
    if region is NOTCH and name == "waypoints":
        params = {"waypoints": [[80.0, 60.0], [30.0, 20.0]]}
    res = simulate(region, v_r=3.0, v_i=4.2, intruder_start=start, attacker=name, attacker_params=params,
                   law="certified", n=5, dt_s=dt, t_max_s=150, seed=3)
    xy = res.intruders_xy_m[:, 0, :]
    step = np.hypot(*np.diff(xy, axis=0).T)
    assert step.max() <= 4.2 * dt + 1e-9
    assert region.contains(xy).all()
    assert region.segments_inside(xy[:-1], xy[1:]).all()              # the path itself stays in R
    o = res.outcomes[0]
    assert o.outcome in ("intercepted", "escaped")
    assert region.boundary.project(np.array([o.x_cross_m]))[1][0] <= 1e-6


def test_one_step_api_matches_batch_rows():
    """velocity(t, x, c) of seed s equals row s of velocity_batch: the mock can drive any policy."""
    seeds = np.array([4, 9, 17])
    X = np.array([[20.0, 30.0], [50.0, 60.0], [80.0, 10.0]])
    C = np.array([[10.0, 30.0, 50.0, 70.0, 90.0]] * 3)
    for name in ATTACKERS:
        batch = make_attacker(name, BOX, 4.2, 0.0, seeds, v_r=3.0, dt_s=0.1, **_params(name))
        singles = [make_attacker(name, BOX, 4.2, 0.0, int(s), v_r=3.0, dt_s=0.1, **_params(name)) for s in seeds]
        for t in (0.0, 0.1, 0.2, 1.5):
            V = batch.velocity_batch(t, X, C)
            for i, a in enumerate(singles):
                v = a.velocity(t, X[i], C[i])
                assert isinstance(v, tuple) and len(v) == 2 and all(isinstance(q, float) for q in v)
                assert np.allclose(v, V[i], atol=1e-12)
                assert np.hypot(*v) <= 4.2 + 1e-12


def test_without_dt_the_step_is_inferred_from_call_times():
    a = make_attacker("straight", BOX, 4.2, 0.0, 1, v_r=3.0)
    x = np.array([50.0, 0.1])
    v0 = a.velocity(0.0, x, [10.0, 90.0])
    assert np.hypot(*v0) == pytest.approx(4.2)                         # first call: full speed
    v1 = a.velocity(0.5, x, [10.0, 90.0])
    assert np.hypot(*v1) <= 4.2 + 1e-12


def test_unknown_name_and_parameter_are_refused():
    with pytest.raises(GuidanceError, match="unknown name 'sneaky'"):
        make_attacker("sneaky", BOX, 4.2, 0.0, 1, v_r=3.0)
    with pytest.raises(GuidanceError, match="unknown parameter 'standof_m'"):
        make_attacker("slide", BOX, 4.2, 0.0, 1, v_r=3.0, standof_m=1.0)
    with pytest.raises(GuidanceError, match="standoff_m must be > 0"):
        make_attacker("slide", BOX, 4.2, 0.0, 1, v_r=3.0, standoff_m=0.0)
    with pytest.raises(GuidanceError, match="waypoint 1 .* outside R"):
        make_attacker("waypoints", BOX, 4.2, 0.0, 1, v_r=3.0, waypoints=[[10, 10], [10, 99]])
    with pytest.raises(GuidanceError, match="needs waypoints"):
        make_attacker("waypoints", BOX, 4.2, 0.0, 1, v_r=3.0)
    with pytest.raises(GuidanceError, match="v_i"):
        make_attacker("greedy", BOX, 0.0, 0.0, 1, v_r=3.0)
    assert attacker_parameters("slide") == {"standoff_m": 0.05}


def test_slide_hugs_s_then_crosses_at_an_end_in_the_counterexample():
    res = simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[50.0, 50.0], attacker="slide", law="paper",
                   n=1, boats_start=[50.0], dt_s=0.01, t_max_s=100)
    xy = res.intruders_xy_m[:, 0, :]
    # it comes down to the standoff height above its foot before doing anything else
    arrive = int(np.argmax(xy[:, 1] <= 0.05 + 1e-9))
    assert xy[arrive, 0] == pytest.approx(50.0) and xy[arrive, 1] == pytest.approx(0.05)
    o = res.outcomes[0]
    assert o.s_cross_m in (pytest.approx(0.0, abs=1e-6), pytest.approx(100.0, abs=1e-6))
    assert o.outcome == "escaped"


def test_slide_runs_away_from_the_way_the_nearest_boat_heads():
    for before, sign in ((41.0, +1.0), (39.0, -1.0)):
        a = make_attacker("slide", BOX, 4.2, 1e9, 1, v_r=3.0, dt_s=0.1, standoff_m=0.05)  # eps huge: never cross early
        a.velocity(0.0, [50.0, 1.0], [before, 60.0])          # on the way down
        v = a.velocity(0.1, [50.0, 0.05], [40.0, 60.0])       # arrived; the boat at 40 came from `before`
        assert np.sign(v[0]) == sign and abs(v[1]) < 1e-9
        assert np.hypot(*v) == pytest.approx(4.2)


def test_feint_ends_at_the_other_end():
    for first, end in (("p1", 100.0), ("p2", 0.0)):
        res = simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[50.0, 60.0], attacker="feint",
                       attacker_params={"first": first}, law="static", n=5, dt_s=0.02, t_max_s=150)
        assert res.outcomes[0].s_cross_m == pytest.approx(end, abs=1e-6)
    res = simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[50.0, 60.0], attacker="feint",
                   attacker_params={"first": "p1", "switch_t_s": 2.0}, law="static", n=5, dt_s=0.02)
    xy = res.intruders_xy_m[:, 0, :]
    t = res.t_s
    assert np.all(np.diff(xy[t <= 2.0, 0]) < 0)          # heading for P1 first
    assert np.all(np.diff(xy[t >= 2.1, 0]) > 0)          # then for P2


def test_waypoints_visits_each_point_and_crosses_at_the_last():
    res = simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[50.0, 60.0], attacker="waypoints",
                   attacker_params=WAYPOINTS, law="paper", n=5, dt_s=0.02)
    xy = res.intruders_xy_m[:, 0, :]
    for p in WAYPOINTS["waypoints"]:
        assert np.min(np.hypot(*(xy - p).T)) <= 1e-9
    assert res.outcomes[0].s_cross_m == pytest.approx(30.0, abs=1e-6)   # projection of the last waypoint


def test_random_is_seeded():
    def path(seed):
        return simulate(BOX, v_r=3.0, v_i=4.2, intruder_start=[50.0, 60.0], attacker="random", law="static",
                        n=5, dt_s=0.05, t_max_s=150, seed=seed).intruders_xy_m[:, 0, :]
    a, b, c = path(5), path(5), path(6)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)


def test_straight_and_greedy_aim_at_the_worst_point():
    from guidance import escape_margin
    c = [10.0, 30.0, 50.0, 70.0, 90.0]
    x = np.array([35.0, 20.0])
    w, s = escape_margin(BOX, c, x, 3.0, 4.2)
    for name in ("straight", "greedy"):
        v = np.array(make_attacker(name, BOX, 4.2, 0.0, 1, v_r=3.0).velocity(0.0, x, c))
        aim = BOX.boundary.point_at(s)
        assert np.allclose(v / np.hypot(*v), (aim - x) / np.hypot(*(aim - x)), atol=1e-9)


def test_straight_crosses_at_the_worst_point_on_a_grazing_approach():
    """Start 0.044 m above S, 26 m from the worst point (the end s = 0): a full step ends just
    short of it within the simulator's crossing tolerance of S. The attacker steps clear of S
    instead and crosses at s = 0 exactly, at every dt, so the paper law's miss equals W(t0)."""
    length = 166.146484375
    region = Region([[0, 0], [length, 0], [length, 0.5 * length], [0, 0.5 * length]], [[0, 0], [length, 0]])
    x0 = [26.000067200766612, 0.043714860582959106]
    c0 = [0.5 * length]
    w0, s0 = escape_margin(region, c0, x0, 0.5, 1.0)
    assert s0 == 0.0
    for dt in (0.01, 0.05, 0.2):
        res = simulate(region, v_r=0.5, v_i=1.0, intruder_start=x0, attacker="straight", law="paper", n=1,
                       boats_start=c0, dt_s=dt, t_max_s=200)
        o = res.outcomes[0]
        assert o.s_cross_m == pytest.approx(0.0, abs=1e-12)
        assert o.t_cross_s == pytest.approx(np.hypot(*x0) / 1.0, rel=1e-9)   # the step clear of S costs ~1e-10 s
        assert o.miss_m == pytest.approx(w0, rel=1e-9)
        xy = res.intruders_xy_m[:, 0, :]
        assert np.hypot(*np.diff(xy, axis=0).T).max() <= 1.0 * dt + 1e-12     # never faster than V_I
        assert region.contains(xy).all()
