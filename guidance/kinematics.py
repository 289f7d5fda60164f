"""The simulators' kinematic model: one step, the crossing of S, the starts (DESIGN sec. 2-3).

``guidance.sim`` (one scenario; a batch of scenarios) and ``guidance.multisim``
(several intruders per scenario) all advance the world with ``step`` and
score it with the ``Crossings`` it returns, so the three cannot drift apart.

Model. Fixed step dt. Boats move only along S: c_i <- clip(c_i + u_i dt, 0, L)
with |u_i| <= V_R from the law, evaluated at the start of the step (the laws
keep the boats' order, eq. 2; a running maximum repairs rounding-level
inversions of coincident boats). Each intruder moves x <- x + v dt with
|v| <= V_I from its policy, also at the start of the step (both sides see the
same state, act simultaneously). An intruder stops when its straight path
within the step reaches S: the crossing fraction f in [0, 1] of the step is
found exactly (segment against the polyline S), and the crossing time
t + f dt, point, arc length and the boats' positions at that instant
(c + f u dt) are interpolated. The miss is the curvilinear distance from the
crossing point to the nearest boat.

Shapes: B scenarios, n boats, m intruders; boats ``C`` (B, n) arc lengths in
metres, intruders ``X`` (B, m, 2) local metres, ``live`` (B, m) the intruders
that have not crossed yet.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._kernels import u01
from .errors import GuidanceError, check_nonneg, check_positive, check_speeds

__all__ = ["Crossings", "step", "crossings_at_start", "crossing_fraction", "random_start",
           "check_run", "step_count"]

_STREAM_START = 21


class Crossings(NamedTuple):
    """The intruders that reached S, flattened over (scenario, intruder): arrays of length K."""

    row: np.ndarray          #: scenario index b
    col: np.ndarray          #: intruder index j
    t_s: np.ndarray          #: crossing time
    xy_m: np.ndarray         #: (K, 2) crossing point
    s_m: np.ndarray          #: its arc length c(x)
    miss_m: np.ndarray       #: curvilinear distance to the nearest boat at that instant
    nearest: np.ndarray      #: 0-based rank of that boat


_EMPTY_I = np.zeros(0, dtype=np.intp)
_EMPTY_F = np.zeros(0)
_EMPTY_F.flags.writeable = False
_EMPTY_I.flags.writeable = False
#: no crossing in this step
_NONE = Crossings(_EMPTY_I, _EMPTY_I, _EMPTY_F, np.zeros((0, 2)), _EMPTY_F, _EMPTY_F, _EMPTY_I)


def _crossings(region, row, col, t_s, xy, boats) -> Crossings:
    s = region.boundary.arclength_of(xy)
    d = np.abs(boats - s[:, None])
    return Crossings(row, col, t_s, xy, s, np.min(d, axis=1), np.argmin(d, axis=1))


def crossings_at_start(region, C, X, live) -> Crossings:
    """The live intruders that start on S (crossing at t = 0 against the boats at ``C``)."""
    f = np.full(live.shape, np.nan)
    if live.any():
        f[live] = crossing_fraction(region, X[live], X[live])
    b, j = np.nonzero(np.isfinite(f))
    return _crossings(region, b, j, np.zeros(b.size), X[b, j], C[b])


def step(region, C, U, X, V, live, t_s: float, dt_s: float):
    """Advance boats and intruders by one step of ``dt_s`` from time ``t_s``.

    ``U`` (B, n) the boats' commands (m/s along S), ``V`` (B, m, 2) the
    intruders' velocities (ignored where not ``live``). Returns
    ``(C_next, X_next, crossings)``: an intruder that reached S within the
    step stands at its crossing point in ``X_next``; the caller marks it not
    live.
    """
    L = region.boundary.length_m
    Xn = X + np.where(live[..., None], V, 0.0) * dt_s
    Cn = np.maximum.accumulate(np.clip(C + U * dt_s, 0.0, L), axis=-1)   # eq. 2 against rounding
    f = np.full(live.shape, np.nan)
    if live.any():
        f[live] = crossing_fraction(region, X[live], Xn[live])
    b, j = np.nonzero(np.isfinite(f))
    if b.size == 0:
        return Cn, Xn, _NONE
    fr = f[b, j]
    Xn[b, j] = X[b, j] + fr[:, None] * (Xn[b, j] - X[b, j])
    boats = C[b] + fr[:, None] * (Cn[b] - C[b])
    return Cn, Xn, _crossings(region, b, j, t_s + fr * dt_s, Xn[b, j], boats)


def check_run(v_r, v_i, dt_s, t_max_s, eps_m):
    """(v_r, v_i, dt_s, t_max_s, eps_m) as floats: speeds, step and horizon > 0, eps >= 0."""
    v_r, v_i = check_speeds(v_r, v_i)
    dt_s = check_positive(dt_s, "dt", "run")
    t_max_s = check_positive(t_max_s, "t_max", "run")
    return v_r, v_i, dt_s, t_max_s, check_nonneg(eps_m, "eps", "run")


def step_count(t_max_s: float, dt_s: float) -> int:
    """Steps of ``dt_s`` that cover ``t_max_s`` (a rounding-level excess does not add one)."""
    return int(math.ceil(t_max_s / dt_s - 1e-9))


def crossing_fraction(region, X0, X1):
    """First fraction f in [0, 1] of each step X0 -> X1 at which the path meets S; NaN if none.

    X0, X1 (B, 2). Exact segment/polyline intersection; an end point within
    1e-9 of R's size of S counts as on S.
    """
    X0 = np.asarray(X0, dtype=float).reshape(-1, 2)
    X1 = np.asarray(X1, dtype=float).reshape(-1, 2)
    bd = region.boundary
    A = bd.vertices[:-1]
    E = bd.edge_vectors
    r = X1 - X0                                                     # (B, 2)
    qp = A[None] - X0[:, None, :]                                   # (B, E, 2)
    denom = r[:, None, 0] * E[None, :, 1] - r[:, None, 1] * E[None, :, 0]
    num_t = qp[..., 0] * E[None, :, 1] - qp[..., 1] * E[None, :, 0]
    num_u = qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t / denom
        u = num_u / denom
    tiny = 1e-12
    hit = (np.abs(denom) > 0) & (t >= -tiny) & (t <= 1 + tiny) & (u >= -tiny) & (u <= 1 + tiny)
    f = np.min(np.where(hit, np.clip(t, 0.0, 1.0), np.inf), axis=1)
    tol = 1e-9 * max(1.0, region.size_m)
    d0 = bd.project(X0)[1]
    d1 = bd.project(X1)[1]
    f = np.where(d1 <= tol, np.minimum(f, 1.0), f)
    f = np.where(d0 <= tol, 0.0, f)
    return np.where(np.isfinite(f), f, np.nan)


def random_start(region, seeds, *, min_distance_m=0.0, attempts=256):
    """Intruder starts drawn uniformly in R from each seed, shape (B, 2).

    Rejection sampling in R's bounding box with counter-based random numbers
    (a pure function of the seed). Points closer than ``min_distance_m`` to S
    (and points on S) are rejected.
    """
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    minx, miny, maxx, maxy = region.polygon.bounds
    out = np.full((seeds.size, 2), np.nan)
    todo = np.ones(seeds.size, dtype=bool)
    tol = 1e-9 * max(1.0, region.size_m)
    for j in range(attempts):
        if not todo.any():
            break
        ux = u01(seeds[todo], _STREAM_START, np.full(todo.sum(), 2 * j))
        uy = u01(seeds[todo], _STREAM_START, np.full(todo.sum(), 2 * j + 1))
        P = np.column_stack([minx + ux * (maxx - minx), miny + uy * (maxy - miny)])
        ok = region.contains(P) & (region.boundary.project(P)[1] > max(min_distance_m, tol))
        idx = np.flatnonzero(todo)[ok]
        out[idx] = P[ok]
        todo[idx] = False
    if todo.any():
        raise GuidanceError(f"random_start: no start found in R for seed {int(seeds[todo][0])} "
                            f"after {attempts} draws")
    return out
