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
  it. We do: a boat whose neighbour is at most ``min_spacing_m`` (+ 1e-9 m)
  away does not move toward that neighbour, and a boat at P1 (s = 0) or at
  P2 (s = L) does not move off S. The law only zeroes such commands; an
  integrator taking a finite step should still clamp positions so a step of
  v_r * dt does not overshoot (the law does not know dt).
* Two boats at the same point that both want to move the same way: the one
  moving away from the other moves, the other waits (it is "at its
  neighbour"); they separate on the next step.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import GuidanceError
from .margin import DEFAULT_DENSE_SAMPLES, side_maxima_batch, side_maxima_with_team

__all__ = ["paper_law", "paper_law_batch", "static_barrier", "TIE_TOL_M"]

#: side maxima closer than this (metres) are a tie in eq. 7; also the contact tolerance
TIE_TOL_M = 1e-9


def _nonneg(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GuidanceError(f"paper_law: {name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise GuidanceError(f"paper_law: {name} must be finite and >= 0, got {value!r}")
    return v


def _law(c: np.ndarray, m_minus: np.ndarray, m_plus: np.ndarray, v_r: float,
         delta_m: float, min_spacing_m: float, length_m: float) -> np.ndarray:
    """Eq. 7 with tie tolerance, boundary layer and order constraint; arrays (..., n)."""
    diff = m_plus - m_minus
    if delta_m > 0.0:
        with np.errstate(over="ignore"):                 # a tiny delta_m: the ratio may be +-inf
            u = np.clip(diff / delta_m, -1.0, 1.0)
        u *= v_r
    else:
        u = np.sign(diff)
        u *= v_r
    u[np.abs(diff) <= TIE_TOL_M] = 0.0
    # order constraint (eq. 2) and the ends of S. stuck[..., i] is True when there is
    # no room between place i - 1 and place i (place -1 = P1, place n = P2), so boat
    # i may not move up if stuck[..., i + 1] and may not move down if stuck[..., i].
    shape = c.shape[:-1] + (c.shape[-1] + 1,)
    stuck = np.empty(shape, dtype=bool)
    stuck[..., 0] = c[..., 0] <= TIE_TOL_M
    np.less_equal(np.diff(c, axis=-1), min_spacing_m + TIE_TOL_M, out=stuck[..., 1:-1])
    stuck[..., -1] = c[..., -1] >= length_m - TIE_TOL_M
    u[np.where(u > 0.0, stuck[..., 1:], stuck[..., :-1])] = 0.0
    return u


def paper_law(region, c, x, v_r, v_i, *, delta_m: float = 0.0, min_spacing_m: float = 0.0,
              dense_samples: int = DEFAULT_DENSE_SAMPLES):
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
    dense_samples : int, keyword-only
        Passed to ``side_maxima`` (non-convex R with k > 1 only).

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
    delta = _nonneg(delta_m, "delta_m")
    spacing = _nonneg(min_spacing_m, "min_spacing_m")
    cc, m_minus, m_plus = side_maxima_with_team(region, c, x, v_r, v_i, dense_samples=dense_samples)
    return _law(cc, m_minus, m_plus, float(v_r), delta, spacing, region.boundary.length_m)


def paper_law_batch(region, c, x, v_r, v_i, *, delta_m: float = 0.0, min_spacing_m: float = 0.0,
                    dense_samples: int = DEFAULT_DENSE_SAMPLES):
    """``paper_law`` for B scenarios at once: c (B, n), x (B, 2) -> u (B, n). Same semantics."""
    delta = _nonneg(delta_m, "delta_m")
    spacing = _nonneg(min_spacing_m, "min_spacing_m")
    m_minus, m_plus = side_maxima_batch(region, c, x, v_r, v_i, dense_samples=dense_samples)
    cc = np.clip(np.asarray(c, dtype=float), 0.0, region.boundary.length_m)
    return _law(cc, m_minus, m_plus, float(v_r), delta, spacing, region.boundary.length_m)


def static_barrier(length_m, n):
    """The static barrier of sec. 4.3: c_i = (2i - 1) L / (2n), i = 1..n.

    It intercepts iff L / (2n) <= eps (the largest gap to any point of S).

    >>> static_barrier(100.0, 5).tolist()
    [10.0, 30.0, 50.0, 70.0, 90.0]
    """
    try:
        length = float(length_m)
    except (TypeError, ValueError):
        raise GuidanceError(f"static_barrier: length_m must be a number, got {length_m!r}") from None
    if not (math.isfinite(length) and length > 0.0):
        raise GuidanceError(f"static_barrier: length_m must be finite and > 0, got {length_m!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise GuidanceError(f"static_barrier: n must be an integer >= 1, got {n!r}")
    i = np.arange(1, int(n) + 1)
    return (2 * i - 1) * length / (2 * int(n))
