"""The paper's navigation law (eq. 7, which is eq. 17 when k <= 1) and the static barrier.

Each boat compares the largest danger on its two sides (``side_maxima``,
eq. 6) and runs at full speed toward the more dangerous one:

    u_i = +v_r if M_i^- < M_i^+,   -v_r if M_i^- > M_i^+,   0 if M_i^- = M_i^+.   (eq. 7)

What the paper leaves open, and what we chose
---------------------------------------------
* Equality in eq. 7 is meaningless in floating point: sides whose maxima
  differ by at most ``TIE_TOL_M`` = 1e-9 m count as tied and give u_i = 0.
* When k <= 1 eq. 7 and eq. 17 (the H_i^-+ form) are the same law, because
  M_i^-+ = H_i^-+ (eq. 16, see ``guidance.margin``). When k > 1 the paper's
  eq. 17 is NOT eq. 7; we always implement eq. 7 with the exact side maxima.
* Discrete time: the sign law chatters. With ``delta_m > 0`` we use the
  boundary layer of DESIGN sec. 2, u_i = v_r clip((M_i^+ - M_i^-) / delta_m, -1, 1);
  ``delta_m = 0`` is the paper.
* Order constraint (eq. 2): the paper states it but its law does not enforce
  it. We do (``guidance.team.order_constraint``): a boat whose neighbour is at
  most ``min_spacing_m`` (+ 1e-9 m) away does not move toward that neighbour,
  and a boat at P1 (s = 0) or at P2 (s = L) does not move off S.

The sign rule with its ties and boundary layer, the order constraint and the
static barrier live in ``guidance.team``, shared with ``guidance.assign``;
``static_barrier`` and ``TIE_TOL_M`` are re-exported here.
"""

from __future__ import annotations

import numpy as np

from .errors import check_nonneg
from .margin import side_maxima_batch, side_maxima_with_team
from .team import TIE_TOL_M, order_constraint, sign_rule, static_barrier

__all__ = ["paper_law", "paper_law_batch", "static_barrier", "TIE_TOL_M"]


def paper_law(region, c, x, v_r, v_i, *, delta_m: float = 0.0, min_spacing_m: float = 0.0):
    """Each boat's along-S speed command u_i (m/s, + toward P2) by eq. 7.

    Parameters
    ----------
    region : Region
        Water region R with the guarded line S.
    c : array_like, shape (n,)
        Boats' arc lengths (m), sorted (eq. 2).
    x : array_like, shape (2,)
        Intruder position (m).
    v_r, v_i : float
        Maximum speeds (m/s) of our boats and of the intruder.
    delta_m : float, keyword-only
        Boundary layer width (m); 0 is the paper's sign law.
    min_spacing_m : float, keyword-only
        A boat this close (or closer) to a neighbour does not move toward it.

    Returns
    -------
    u : ndarray, shape (n,)
        In [-v_r, v_r]; exactly +-v_r or 0 when ``delta_m == 0``.

    Examples
    --------
    One boat in the middle, intruder straight above it: both sides are equally
    dangerous, a tie (u = 0); an intruder to the right sends it right.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [100, 0], [100, 100], [0, 100]], [[0, 0], [100, 0]])
    >>> paper_law(r, [50.0], [50.0, 50.0], 3.0, 4.2).tolist()
    [0.0]
    >>> paper_law(r, [50.0], [70.0, 50.0], 3.0, 4.2).tolist()
    [3.0]
    """
    delta = check_nonneg(delta_m, "delta_m", "paper_law")
    spacing = check_nonneg(min_spacing_m, "min_spacing_m", "paper_law")
    cc, m_minus, m_plus = side_maxima_with_team(region, c, x, v_r, v_i)
    return order_constraint(cc, sign_rule(m_minus, m_plus, float(v_r), delta), spacing,
                            region.boundary.length_m)


def paper_law_batch(region, c, x, v_r, v_i, *, delta_m: float = 0.0, min_spacing_m: float = 0.0):
    """``paper_law`` for B scenarios at once: c (B, n), x (B, 2) -> u (B, n). Same semantics."""
    delta = check_nonneg(delta_m, "delta_m", "paper_law")
    spacing = check_nonneg(min_spacing_m, "min_spacing_m", "paper_law")
    m_minus, m_plus = side_maxima_batch(region, c, x, v_r, v_i)
    cc = np.clip(np.asarray(c, dtype=float), 0.0, region.boundary.length_m)
    return order_constraint(cc, sign_rule(m_minus, m_plus, float(v_r), delta), spacing,
                            region.boundary.length_m)
