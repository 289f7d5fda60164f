"""The pieces every law and simulator shares: static barrier, eq. 7 sign rule, eq. 2, checks, the step."""

import doctest
import importlib

import numpy as np
import pytest

from guidance import GuidanceError, Region
from guidance.errors import check_nonneg, check_positive, check_speeds, speed_ratio
from guidance.kinematics import crossings_at_start, step
from guidance.team import TIE_TOL_M, order_constraint, sign_rule, static_barrier, team_size

SEG100 = Region([(0, 0), (100, 0), (100, 100), (0, 100)], [(0, 0), (100, 0)])


def test_one_static_barrier_everywhere():
    import guidance
    from guidance import certified
    assert guidance.static_barrier is static_barrier
    assert importlib.import_module("guidance.paper_law").static_barrier is static_barrier
    assert certified.barrier_points is static_barrier
    assert static_barrier(123.4, 7).tolist() == ((2.0 * np.arange(1, 8) - 1.0) * 123.4 / 14.0).tolist()
    assert team_size(3.0) == 3
    for bad in (0, 2.5, True, None, "x"):
        with pytest.raises(GuidanceError, match="n: the team size n must be an integer >= 1"):
            team_size(bad)


def test_sign_rule_ties_and_boundary_layer():
    m_minus = np.array([[0.0, 1.0, 2.0, 0.0]])
    m_plus = np.array([[1.0, 1.0 + 0.5 * TIE_TOL_M, 0.0, 0.25]])
    assert sign_rule(m_minus, m_plus, 3.0).tolist() == [[3.0, 0.0, -3.0, 3.0]]
    assert sign_rule(m_minus, m_plus, 3.0, 0.5).tolist() == [[3.0, 0.0, -3.0, 1.5]]
    assert sign_rule(np.array([0.0]), np.array([1.0]), 2.0, 1e-320).tolist() == [2.0]   # inf ratio: clipped


def test_order_constraint_zeroes_only_blocked_moves():
    c = np.array([[0.0, 40.0, 41.0, 100.0]])
    u = np.array([[-3.0, 3.0, -3.0, 3.0]])
    assert order_constraint(c, u.copy(), 0.0, 100.0).tolist() == [[0.0, 3.0, -3.0, 0.0]]
    assert order_constraint(c, u.copy(), 1.0, 100.0).tolist() == [[0.0, 0.0, 0.0, 0.0]]
    u2 = np.array([[3.0, -3.0, 3.0, -3.0]])
    assert order_constraint(c, u2.copy(), 1.0, 100.0).tolist() == [[3.0, -3.0, 3.0, -3.0]]


def test_checks_name_the_value():
    assert check_speeds(3, 4.2) == (3.0, 4.2)
    assert speed_ratio(3.0, 6.0) == 0.5
    assert check_positive("2", "dt", "run") == 2.0
    assert check_nonneg(0, "eps", "run") == 0.0
    with pytest.raises(GuidanceError, match="where: v_r must be finite and > 0, got 0"):
        check_speeds(0, 1, "where")
    with pytest.raises(GuidanceError, match="speeds: v_i must be finite and > 0, got nan"):
        check_speeds(1, float("nan"))
    with pytest.raises(GuidanceError, match="must be numbers"):
        check_speeds("fast", 1)
    with pytest.raises(GuidanceError, match="run: dt must be finite and > 0, got inf"):
        check_positive(float("inf"), "dt", "run")
    with pytest.raises(GuidanceError, match="run: eps must be finite and >= 0, got -1"):
        check_nonneg(-1, "eps", "run")
    with pytest.raises(GuidanceError, match="run: eps must be a number"):
        check_nonneg("wide", "eps", "run")


def test_step_moves_clamps_and_interpolates_the_crossing():
    """Two scenarios, two intruders: one crosses S half-way through the step, one does not."""
    C = np.array([[10.0, 50.0], [0.0, 99.0]])
    U = np.array([[2.0, -2.0], [-3.0, 3.0]])              # row 1: both pushed off S, clamped
    X = np.array([[[30.0, 1.0], [60.0, 50.0]], [[20.0, 20.0], [70.0, 10.0]]])
    V = np.array([[[0.0, -4.0], [0.0, -4.0]], [[1.0, 0.0], [0.0, 0.0]]])
    live = np.array([[True, True], [True, False]])
    Cn, Xn, cross = step(SEG100, C, U, X, V, live, 3.0, 0.5)
    assert Cn.tolist() == [[11.0, 49.0], [0.0, 100.0]]
    assert Xn[0, 1].tolist() == [60.0, 48.0] and Xn[1].tolist() == [[20.5, 20.0], [70.0, 10.0]]
    assert cross.row.tolist() == [0] and cross.col.tolist() == [0]
    assert Xn[0, 0].tolist() == [30.0, 0.0] and cross.xy_m.tolist() == [[30.0, 0.0]]
    assert cross.t_s.tolist() == [3.25] and cross.s_m.tolist() == [30.0]
    assert cross.miss_m.tolist() == [30.0 - 10.5] and cross.nearest.tolist() == [0]
    _, _, none = step(SEG100, C, U, X, np.zeros_like(V), live, 0.0, 0.5)
    assert none.row.size == 0
    start = crossings_at_start(SEG100, C, np.array([[[5.0, 0.0], [5.0, 5.0]]] * 2), live)
    assert start.row.tolist() == [0, 1] and start.col.tolist() == [0, 0]
    assert start.t_s.tolist() == [0.0, 0.0] and start.miss_m.tolist() == [5.0, 5.0]


@pytest.mark.parametrize("name", ["guidance.team", "guidance.errors", "guidance.kinematics"])
def test_docstring_examples(name):
    failed, _ = doctest.testmod(importlib.import_module(name))
    assert failed == 0
