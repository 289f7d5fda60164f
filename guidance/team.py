"""What every law shares about the team on S: the static barrier, eq. 7's sign rule, eq. 2.

One home for the three rules that the paper law (``guidance.paper_law``), the
certified law (``guidance.certified``) and the several-intruder rules
(``guidance.assign``) all apply, so they cannot drift apart:

* ``static_barrier``: the boats fixed at c_i = (2i - 1) L / (2n) (paper sec. 4.3),
  the paper law's patrol posture and the b_i of the certified formation;
* ``sign_rule``: eq. 7, u_i = v_r sign(M_i^+ - M_i^-), with maxima closer than
  ``TIE_TOL_M`` counted as a tie (u_i = 0; equality is meaningless in floating
  point) and an optional boundary layer u_i = v_r clip((M_i^+ - M_i^-) / delta, -1, 1)
  (DESIGN sec. 2; delta = 0 is the paper);
* ``order_constraint``: eq. 2, a boat never moves into a neighbour at most
  ``min_spacing_m`` (+ ``TIE_TOL_M``) away, nor off S at P1 (s = 0) or P2 (s = L).
  It only zeroes commands: an integrator taking a finite step still clamps
  positions (the rule does not know dt).

All three work on arrays (..., n): one team or a batch of teams.
"""

from __future__ import annotations

import numpy as np

from .errors import GuidanceError, check_positive

__all__ = ["static_barrier", "team_size", "sign_rule", "order_constraint", "TIE_TOL_M"]

#: side maxima closer than this (metres) are a tie in eq. 7; also the contact tolerance of eq. 2
TIE_TOL_M = 1e-9


def team_size(n, where: str = "team") -> int:
    """``n`` as an int >= 1 (an integral float is accepted, a bool is not); else GuidanceError.

    >>> team_size(5.0)
    5
    """
    try:
        ok = not isinstance(n, bool) and int(n) == n and int(n) >= 1
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise GuidanceError(f"{where}: n: the team size n must be an integer >= 1, got {n!r}")
    return int(n)


def static_barrier(length_m, n) -> np.ndarray:
    """The static barrier of sec. 4.3: c_i = (2i - 1) L / (2n), i = 1..n (metres along S).

    It intercepts iff L / (2n) <= eps (the largest gap to any point of S). The
    certified formation c_i* = k a + (1 - k) b_i is built on these b_i.

    >>> static_barrier(100.0, 5).tolist()
    [10.0, 30.0, 50.0, 70.0, 90.0]
    >>> static_barrier(100.0, 4).tolist()
    [12.5, 37.5, 62.5, 87.5]
    """
    length = check_positive(length_m, "length_m", "static_barrier")
    n = team_size(n, "static_barrier")
    return (2.0 * np.arange(1, n + 1) - 1.0) * length / (2.0 * n)


def sign_rule(m_minus, m_plus, v_r: float, delta_m: float = 0.0) -> np.ndarray:
    """Eq. 7 with the tie tolerance and the optional boundary layer: u (..., n) in m/s.

    ``m_minus``, ``m_plus``: the largest danger on each side of each boat
    (M_i^-+ of eq. 6, or a group's H_i^-+ of eq. 16), arrays of the same
    shape. ``delta_m`` >= 0 (checked by the callers); 0 is the paper's sign law.
    The order constraint is separate (``order_constraint``).

    >>> sign_rule(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0 + 1e-10, 0.0]), 3.0).tolist()
    [3.0, 0.0, -3.0]
    >>> sign_rule(np.array([0.0]), np.array([0.5]), 3.0, delta_m=1.0).tolist()
    [1.5]
    """
    diff = m_plus - m_minus
    if delta_m > 0.0:
        with np.errstate(over="ignore"):                 # a tiny delta_m: the ratio may be +-inf
            u = np.clip(diff / delta_m, -1.0, 1.0)
    else:
        u = np.sign(diff)
    u *= v_r
    u[np.abs(diff) <= TIE_TOL_M] = 0.0
    return u


def order_constraint(c, u, min_spacing_m: float, length_m: float) -> np.ndarray:
    """Eq. 2 and the ends of S: zero (in place) every command u that moves a boat where it may not; returns u.

    ``c`` (..., n): the boats' arc lengths in rank order; ``u`` (..., n) their
    commands (float, modified in place). Boat i may not move up when there is
    no room between it and boat i + 1 (or P2), nor down when there is none
    between it and boat i - 1 (or P1): no room means a gap of at most
    ``min_spacing_m`` + ``TIE_TOL_M``. Two boats at the same point that both
    want to move the same way: the one moving away from the other moves, the
    other waits; they separate on the next step.

    >>> order_constraint(np.array([0.0, 40.0, 40.0]), np.array([-3.0, 3.0, 3.0]), 0.0, 100.0).tolist()
    [0.0, 0.0, 3.0]
    """
    # stuck[..., i] is True when there is no room between place i - 1 and place i
    # (place -1 = P1, place n = P2)
    shape = c.shape[:-1] + (c.shape[-1] + 1,)
    stuck = np.empty(shape, dtype=bool)
    stuck[..., 0] = c[..., 0] <= TIE_TOL_M
    np.less_equal(np.diff(c, axis=-1), min_spacing_m + TIE_TOL_M, out=stuck[..., 1:-1])
    stuck[..., -1] = c[..., -1] >= length_m - TIE_TOL_M
    u[np.where(u > 0.0, stuck[..., 1:], stuck[..., :-1])] = 0.0
    return u
