"""Several intruders: the paper's rule (eq. 21-22) and ours (guidance.assign)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance import GuidanceError, Region
from guidance.assign import (assign_ours, assign_ours_batch, assign_paper22, assign_paper22_batch,
                             boat_velocity, team_velocity)
from guidance.certified import certified_law, certified_targets
from guidance.coordinated import make_team_attacker
from guidance.margin import escape_margin
from guidance.paper_law import paper_law

STRAIGHT = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
TENT = Region([[0, 0], [50, -15], [100, 0], [100, 80], [0, 80]], [[0, 0], [50, -15], [100, 0]])
REGIONS = {"straight": STRAIGHT, "tent": TENT}


@st.composite
def states(draw, *, min_m=1, max_m=3):
    """A random team (sorted arc lengths, with possible exact ties), intruders in R, a live mask."""
    region = REGIONS[draw(st.sampled_from(sorted(REGIONS)))]
    L = region.boundary.length_m
    n = draw(st.integers(1, 8))
    m = draw(st.integers(min_m, max_m))
    c = np.sort(np.array(draw(st.lists(st.floats(0, L), min_size=n, max_size=n))))
    if n > 1 and draw(st.booleans()):
        c[1] = c[0]                                      # two boats at the same point
    xs = draw(st.lists(st.tuples(st.floats(0.5, 99.5), st.floats(0.5, 79.5)), min_size=m, max_size=m))
    X = np.array(xs, dtype=float)
    if m > 1 and draw(st.booleans()):
        X[1] = X[0]                                      # two intruders at the same point: a tie
    live = np.array(draw(st.lists(st.booleans(), min_size=m, max_size=m)))
    k_speed = draw(st.sampled_from([(3.0, 4.2), (1.0, 4.0), (4.0, 3.0)]))
    return region, c, X, live, k_speed


def _by_id(a, perm):
    """Assignment of a permuted call mapped back to the original intruder numbering."""
    intr = np.where(a.intruder >= 0, perm[np.clip(a.intruder, 0, None)], -1)
    size = np.zeros_like(a.group_size)
    size[perm] = a.group_size
    return intr, size


@settings(max_examples=150, deadline=None)
@given(states(), st.randoms(use_true_random=False))
def test_every_boat_computes_the_same_assignment(state, rnd):
    """DESIGN sec. 4 / issue 8: decentralised - each boat hears the tracks in its own order
    (and ids break ties), yet every boat computes the same assignment, for both rules."""
    region, c, X, live, (v_r, v_i) = state
    m = X.shape[0]
    ids = np.arange(100, 100 + m)
    ref_p = assign_paper22(region, c, X, live=live, ids=ids)
    ref_o = assign_ours(region, c, X, v_r, v_i, live=live, ids=ids)
    ref_o2 = assign_ours(region, c, X, v_r, v_i, live=live, ids=ids, previous=ref_o)
    for _boat in range(c.size):
        perm = np.array(rnd.sample(range(m), m))         # this boat's order of the tracks
        p = assign_paper22(region, c, X[perm], live=live[perm], ids=ids[perm])
        o = assign_ours(region, c, X[perm], v_r, v_i, live=live[perm], ids=ids[perm])
        o2 = assign_ours(region, c, X[perm], v_r, v_i, live=live[perm], ids=ids[perm], previous=o)
        for got, ref in ((p, ref_p), (o, ref_o), (o2, ref_o2)):
            intr, size = _by_id(got, perm)
            assert intr.tolist() == ref.intruder.tolist()
            assert size.tolist() == ref.group_size.tolist()
            np.testing.assert_array_equal(got.target_s_m, ref.target_s_m)


@settings(max_examples=150, deadline=None)
@given(states())
def test_no_live_intruder_unanswered_while_a_boat_is_free(state):
    """Issue 8: if a live intruder has no boat, then no boat is free; ours answers every live
    intruder whenever there are at least as many boats, and no boat answers a dead one."""
    region, c, X, live, (v_r, v_i) = state
    n = c.size
    for a in (assign_paper22(region, c, X, live=live), assign_ours(region, c, X, v_r, v_i, live=live)):
        free = a.intruder < 0
        unanswered = live & (a.group_size == 0)
        assert not (unanswered.any() and free.any())
        assert np.all(live[a.intruder[~free]])           # nobody chases an intruder that has crossed
        assert free.all() == (not live.any())
    o = assign_ours(region, c, X, v_r, v_i, live=live)
    q = int(live.sum())
    if 1 <= q <= n:
        assert np.all(o.group_size[live] >= 1)
        assert np.all(np.diff(o.target_s_m) >= -1e-9)    # targets ordered: eq. 2 kept
    elif q > n:
        assert np.sum(o.group_size >= 1) == n


@settings(max_examples=150, deadline=None)
@given(states(min_m=1), st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30)), min_size=3, max_size=3),
       st.sampled_from([None, 1e6]))
def test_ours_bound_holds_against_every_live_intruder(state, moves, hysteresis_m):
    """Module notes of guidance.assign: with every live intruder answered, the team's escape
    margin (eq. 10, exact) against EACH live intruder is at most the plan's certificate max_j B_j.
    Checked in formation for an older plan (E = 0) after the intruders moved, with the old plan
    kept (huge hysteresis: stale split points, the cross-coverage term matters) or re-planned."""
    region, c, X, live, (v_r, v_i) = state
    if not live.any() or live.sum() > c.size:
        return
    X_old = np.clip(X + np.array(moves)[: X.shape[0]], [0.5, 0.5], [99.5, 79.5])
    a0 = assign_ours(region, c, X_old, v_r, v_i, live=live)
    for boats, prev in ((c, None), (np.maximum.accumulate(a0.target_s_m), a0)):
        a = assign_ours(region, boats, X, v_r, v_i, live=live, previous=prev, hysteresis_m=hysteresis_m)
        bound = float(a.team_bound_m)
        for j in np.flatnonzero(live):
            w, _ = escape_margin(region, boats, X[j], v_r, v_i)
            assert w <= bound + 1e-7, (j, w, bound, a.bound_m)


def test_ours_bound_is_tight_for_one_intruder_in_formation():
    """From formation, ours' certificate is the certified law's eps* = (1 - k) L / (2n)."""
    x = np.array([37.0, 22.0])
    c = certified_targets(STRAIGHT, 5, x, 3.0, 4.2)
    a = assign_ours(STRAIGHT, c, [x], 3.0, 4.2)
    assert a.team_bound_m == pytest.approx((1 - 3 / 4.2) * 100 / 10, abs=1e-9)


@settings(max_examples=80, deadline=None)
@given(states(min_m=1, max_m=1), st.sampled_from([0.0, 0.5]), st.sampled_from([0.0, 2.0]))
def test_one_intruder_reduces_to_the_single_laws(state, delta_m, spacing):
    """Issue 8: with m = 1 the paper's rule is law (17) (``paper_law``) and ours is the certified law."""
    region, c, X, live, (v_r, v_i) = state
    x = X[0]
    p = assign_paper22(region, c, X)
    assert p.intruder.tolist() == [0] * c.size
    u_p = team_velocity(region, c, X, v_r, v_i, p, dt=0.05, delta_m=delta_m, min_spacing_m=spacing)
    np.testing.assert_allclose(u_p, paper_law(region, c, x, v_r, v_i, delta_m=delta_m,
                                              min_spacing_m=spacing), atol=1e-9)
    o = assign_ours(region, c, X, v_r, v_i)
    assert o.intruder.tolist() == [0] * c.size
    np.testing.assert_allclose(o.target_s_m, certified_targets(region, c.size, x, v_r, v_i), atol=1e-9)
    np.testing.assert_allclose(team_velocity(region, c, X, v_r, v_i, o, dt=0.05),
                               certified_law(region, c, x, v_r, v_i, dt=0.05), atol=1e-9)
    assert boat_velocity(region, c, X, v_r, v_i, o, c.size - 1, dt=0.05) == pytest.approx(
        certified_law(region, c, x, v_r, v_i, dt=0.05)[-1], abs=1e-9)


def test_paper_rule_follows_eq_22():
    """Boat 1 -> nearest P1, boat n -> farthest, others -> nearest distance (eq. 22); the rule
    uses straight-line distances to P1, so an intruder far out is answered by the far boats."""
    c = [10, 30, 50, 70, 90]
    a = assign_paper22(STRAIGHT, c, [[20, 60], [60, 10]])   # d = 63.2, 60.8
    assert a.intruder.tolist() == [1, 1, 1, 0, 0]
    assert a.group_size.tolist() == [2, 3]
    o = assign_ours(STRAIGHT, c, [[20, 60], [60, 10]], 3.0, 4.2)
    assert o.intruder.tolist()[:1] == [0] and o.intruder.tolist()[-1] == 1   # ours: by threat point


def test_paper_rule_can_leave_a_middle_intruder_without_boats():
    """The paper's rule as written can leave an intruder with no boat (we keep it faithful)."""
    a = assign_paper22(STRAIGHT, [1, 2, 3, 97, 98, 99], [[2, 1], [50, 40], [98, 1]])
    assert a.group_size[1] == 0 and np.all(a.intruder >= 0)
    o = assign_ours(STRAIGHT, [1, 2, 3, 97, 98, 99], [[2, 1], [50, 40], [98, 1]], 3.0, 4.2)
    assert np.all(o.group_size >= 1)


def test_hysteresis_keeps_the_plan_under_small_changes():
    """Boats do not flap: a tiny move of an intruder keeps the previous group sizes and splits."""
    c = np.array([10, 30, 50, 70, 90.0])
    X = np.array([[30.0, 40.0], [70.0, 40.0]])
    a = assign_ours(STRAIGHT, c, X, 3.0, 4.2)
    changed = 0
    prev = a
    rng = np.random.default_rng(3)
    X0 = X.copy()
    for _ in range(50):
        X = X0 + rng.normal(0, 0.05, X.shape)            # track jitter around a fixed state
        b = assign_ours(STRAIGHT, c, X, 3.0, 4.2, previous=prev)
        changed += int(b.group_size.tolist() != prev.group_size.tolist())
        prev = b
    assert changed == 0
    # without the previous plan an exact tie may go either way, but the answer is still one of them
    assert a.group_size.sum() == 5


def test_a_captured_intruder_frees_its_group():
    c = np.array([10, 30, 50, 70, 90.0])
    X = np.array([[20.0, 30.0], [80.0, 30.0]])
    a = assign_ours(STRAIGHT, c, X, 3.0, 4.2)
    assert set(a.intruder.tolist()) == {0, 1}
    b = assign_ours(STRAIGHT, c, X, 3.0, 4.2, live=[False, True], previous=a)
    assert b.intruder.tolist() == [1] * 5 and b.group_size.tolist() == [0, 5]
    p = assign_paper22(STRAIGHT, c, X, live=[False, True])
    assert p.intruder.tolist() == [1] * 5
    none = assign_ours(STRAIGHT, c, X, 3.0, 4.2, live=[False, False])
    assert none.intruder.tolist() == [-1] * 5 and np.isfinite(none.target_s_m).all()


def test_batch_equals_single():
    rng = np.random.default_rng(5)
    B, n, m = 12, 6, 3
    C = np.sort(rng.uniform(0, 100, (B, n)), axis=1)
    X = np.column_stack([rng.uniform(1, 99, B * m), rng.uniform(1, 79, B * m)]).reshape(B, m, 2)
    live = rng.random((B, m)) < 0.8
    ob = assign_ours_batch(STRAIGHT, C, X, 3.0, 4.2, live=live)
    pb = assign_paper22_batch(STRAIGHT, C, X, live=live)
    for b in range(B):
        o = assign_ours(STRAIGHT, C[b], X[b], 3.0, 4.2, live=live[b])
        p = assign_paper22(STRAIGHT, C[b], X[b], live=live[b])
        assert ob.row(b).intruder.tolist() == o.intruder.tolist()
        np.testing.assert_allclose(ob.row(b).target_s_m, o.target_s_m)
        assert pb.row(b).intruder.tolist() == p.intruder.tolist()


def test_bad_inputs_name_the_problem():
    with pytest.raises(GuidanceError, match="sorted"):
        assign_ours(STRAIGHT, [30, 10], [[5, 5]], 3.0, 4.2)
    with pytest.raises(GuidanceError, match="intruders"):
        assign_paper22(STRAIGHT, [10, 30], [5, 5])
    with pytest.raises(GuidanceError, match="v_r"):
        assign_ours(STRAIGHT, [10, 30], [[5, 5]], -3.0, 4.2)
    with pytest.raises(GuidanceError, match="ids"):
        assign_ours(STRAIGHT, [10, 30], [[5, 5], [6, 6]], 3.0, 4.2, ids=[1, 1])
    with pytest.raises(GuidanceError, match="unknown parameter"):
        make_team_attacker("spread", STRAIGHT, 4.2, 0.0, [1], 2, v_r=3.0, dt_s=0.1, spred=1)


def test_coordinated_attackers_move_at_v_i_and_spread_takes_distinct_gaps():
    X = np.array([[[40.0, 30.0], [45.0, 30.0], [60.0, 30.0]]])
    C = np.array([[10, 30, 50, 70, 90.0]])
    live = np.ones((1, 3), dtype=bool)
    sp = make_team_attacker("spread", STRAIGHT, 4.2, 0.0, [1], 3, v_r=3.0, dt_s=0.1)
    V = sp.velocity_batch(0.0, X, live, C)
    np.testing.assert_allclose(np.hypot(V[..., 0], V[..., 1]), 4.2)
    hit = X[0, :, 0] - X[0, :, 1] * V[0, :, 0] / V[0, :, 1]             # where each heading meets S
    assert len(set(np.round(hit, 6).tolist())) == 3
    gaps = [0.0, 20.0, 40.0, 60.0, 80.0, 100.0]
    assert all(min(abs(h - g) for g in gaps) < 1e-6 for h in hit)
    cs = make_team_attacker("converge_split", STRAIGHT, 4.2, 0.0, [1], 3, v_r=3.0, dt_s=0.1)
    V = cs.velocity_batch(0.0, X, live, C)
    assert np.all(np.hypot(V[..., 0], V[..., 1]) <= 4.2 + 1e-9)


def test_previous_plan_survives_a_reordered_or_longer_track_list():
    """The daemon's track list may change order or gain a track between steps: the hysteresis
    matches the previous plan by intruder id, and a new live track forces a new plan."""
    c = np.array([10, 30, 50, 70, 90.0])
    X = np.array([[30.0, 40.0], [70.0, 40.0]])
    a = assign_ours(STRAIGHT, c, X, 3.0, 4.2, ids=[7, 9])
    b = assign_ours(STRAIGHT, c, X[::-1], 3.0, 4.2, ids=[9, 7], previous=a)
    assert b.intruder.tolist() == [1 - j for j in a.intruder.tolist()]
    np.testing.assert_array_equal(b.target_s_m, a.target_s_m)
    X3 = np.array([[70.0, 40.0], [50.0, 60.0], [30.0, 40.0]])
    d = assign_ours(STRAIGHT, c, X3, 3.0, 4.2, ids=[9, 4, 7], previous=a)
    assert np.all(d.group_size >= 1)
    e = assign_ours(STRAIGHT, c, X3, 3.0, 4.2, ids=[9, 4, 7], live=[True, False, True], previous=a)
    assert e.group_size[1] == 0 and e.intruder.tolist() == [2 if j == 0 else 0 for j in a.intruder.tolist()]


def test_simulate_runs_either_rule_through_its_assign_hook():
    """guidance.simulate with several intruders: the hook may return our Assignment (targets on
    group stretches, with the previous plan fed back for hysteresis) or per-boat indices. Two
    sliding intruders against 5 boats: ours answers both within eps = 5 m; the paper's rule lets
    one escape (its group of law-17 boats is beaten by the slide, DESIGN sec. 3)."""
    import numpy as np

    from guidance import Boundary, Region
    from guidance.assign import assign_ours, assign_paper22
    from guidance.sim import simulate

    b = Boundary([[0, 0], [100, 0]])
    r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], b)
    seen_previous = []

    def ours(reg, c, X, previous=None):
        seen_previous.append(previous is not None)
        return assign_ours(reg, c, X, 3.0, 4.2, previous=previous)

    kw = dict(n=5, v_r=3.0, v_i=4.2, intruder_start=[[25, 40], [75, 40]], attacker="slide",
              eps_m=5.0, dt_s=0.02, t_max_s=120, seed=2)
    mine = simulate(r, law="certified", assign=ours, **kw)
    paper = simulate(r, law="paper", assign=lambda reg, c, X: assign_paper22(reg, c, X), **kw)
    print([(o.outcome, o.miss_m) for o in mine.outcomes], [(o.outcome, o.miss_m) for o in paper.outcomes])
    assert [o.outcome for o in mine.outcomes] == ["intercepted", "intercepted"]
    assert "escaped" in [o.outcome for o in paper.outcomes]
    assert any(seen_previous) and not seen_previous[0]          # the plan is fed back after the first step
    assert np.all(np.diff(mine.boats_s_m, axis=1) >= -1e-9)      # eq. 2: boats never pass each other
    assert np.abs(mine.boats_u_m_s).max() <= 3.0 + 1e-12
