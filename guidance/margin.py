"""The paper's side maxima (eq. 6) and escape margin (eq. 10), computed exactly.

Notation (DESIGN sec. 2): S is the guarded polyline, arc length s in [0, L];
boats sit at sorted arc lengths c_1 <= ... <= c_n; the intruder is at x;
k = v_r / v_i. The danger of a point F(s) of S is

    g(s) = beta(s) - k * alpha(x, F(s)),     beta(s) = min_j |c_j - s|,

the escape margin is W = max_s g(s) (eq. 10) and the side maxima are
M_i^-, M_i^+ = max of g over S_i^- = [m_{i-1}, c_i], S_i^+ = [c_i, m_i] (eq. 6),
with m_i = (c_i + c_{i+1}) / 2, m_0 = 0 and m_n = L (eq. 5). On S_i^- the
nearest boat is i, so g(s) = (c_i - s) - k alpha(s); on S_i^+ it is
(s - c_i) - k alpha(s).

How each maximum is found
-------------------------
k <= 1 (any region, convex or not).
    alpha is 1-Lipschitz along S in arc length: |alpha(s) - alpha(s')| <= |s - s'|,
    because the piece of S between F(s) and F(s') is a path in (the closure of) R,
    so the shortest path in R cannot be longer. This is what the paper's proof
    of Theorem 2 uses, and it holds for the geodesic alpha of a non-convex R as
    well as for the straight-line alpha of a convex one. Then g grows toward the
    outer end of each side (the gap midpoint, or P1 / P2), so M_i^-+ = H_i^-+ (eq. 16):
    exact, with alpha evaluated at the n + 1 outer ends only.
k > 1, convex R (alpha is the straight-line distance, eq. 11).
    On a straight edge of S, with the intruder at height h >= 0 over the foot s0
    of the edge's line, alpha(s) = sqrt((s - s0)^2 + h^2) is convex, so g is
    concave on each piece "edge intersected with side". Its stationary points are
    s0 - h / sqrt(k^2 - 1) on a minus side and s0 + h / sqrt(k^2 - 1) on a plus
    side. The maximum over a piece is at the stationary point clipped to the
    piece; that clipped point is either the stationary point clipped to the
    edge, or an edge end (a vertex of S), or a side end. We evaluate all three
    kinds of candidate, each in the side it falls in: the result is exact (no
    sampling), to floating-point rounding.
k > 1, non-convex R (geodesic alpha, no closed form here).
    We evaluate g densely: on ``dense_samples`` equally spaced arc lengths plus
    every vertex of S and every side end. g is (1 + k)-Lipschitz along S and
    every side's ends are evaluated, so the value returned is a true value of
    g (a lower bound) and under-estimates the maximum by at most

        (1 + k) * L / (2 * (dense_samples - 1))     (see ``margin_error_bound_m``).

Cost: on a convex R one call is O(K + n) numpy work (K vertices of S, n
boats), with no Python loop over boats or vertices. The single-scenario
functions take the vertices of S plus the stationary points that fall
strictly inside their edge; the ``*_batch`` variants (B intruders and B
teams at once, in row chunks that fit the cache) take, per edge and side
family, the stationary point clipped to its edge. Both candidate sets give
the same maxima (a clipped stationary point is a vertex) and the tests check
them against each other and against a brute force. Measured figures:
``benchmarks/bench_core.py``.

Validation: ``c`` must be finite, sorted, of length >= 1 and inside [0, L]
(values within 1e-9 L of the ends are clamped); ``x`` finite of shape (2,);
``v_r`` and ``v_i`` finite and > 0. Violations raise ``GuidanceError``.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from .errors import GuidanceError
from .geometry import Region

__all__ = [
    "side_maxima",
    "escape_margin",
    "side_maxima_batch",
    "escape_margin_batch",
    "margin_error_bound_m",
    "DEFAULT_DENSE_SAMPLES",
]

#: samples of S used for a non-convex R when k > 1 (see ``margin_error_bound_m``)
DEFAULT_DENSE_SAMPLES = 20001


# -- validation ---------------------------------------------------------------
def _speed_ratio(v_r, v_i) -> float:
    try:
        vr = float(v_r)
        vi = float(v_i)
    except (TypeError, ValueError):
        raise GuidanceError(f"speeds: v_r={v_r!r}, v_i={v_i!r} must be numbers") from None
    if not (math.isfinite(vr) and vr > 0):
        raise GuidanceError(f"speeds: v_r must be finite and > 0, got {v_r!r}")
    if not (math.isfinite(vi) and vi > 0):
        raise GuidanceError(f"speeds: v_i must be finite and > 0, got {v_i!r}")
    return vr / vi


def _check_region(region) -> None:
    if not isinstance(region, Region):
        raise GuidanceError(f"region: expected a guidance.Region, got {type(region).__name__}")


def _team(region: Region, c, *, batch: bool) -> np.ndarray:
    """Validated team positions, shape (B, n), clamped to [0, L] within 1e-9 L."""
    try:
        arr = np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        raise GuidanceError(f"team: positions c are not numbers: {c!r}") from None
    want = 2 if batch else 1
    if arr.ndim != want or arr.shape[-1] < 1:
        shape = "(B, n)" if batch else "(n,)"
        raise GuidanceError(f"team: positions c must have shape {shape} with n >= 1, got {arr.shape}")
    length = region.boundary.length_m
    tol = 1e-9 * length
    if not batch:
        # fast path: NaN fails every comparison, so these tests cover finite, sorted, in range
        lo, hi = arr[0], arr[-1]
        if lo >= -tol and hi <= length + tol and (arr.size == 1 or bool((arr[1:] >= arr[:-1]).all())):
            if lo < 0.0 or hi > length:
                arr = np.clip(arr, 0.0, length)
            return arr.reshape(1, -1)
    arr = arr.reshape(-1, arr.shape[-1])
    if (np.all(arr[:, 0] >= -tol) and np.all(arr[:, -1] <= length + tol)
            and np.all(arr[:, 1:] >= arr[:, :-1])):
        return np.clip(arr, 0.0, length)
    if not np.isfinite(arr).all():
        b, i = np.argwhere(~np.isfinite(arr))[0]
        raise GuidanceError(f"team: position of boat {i}{_row(b, batch)} is not finite: {arr[b, i]}")
    bad = (arr < -tol) | (arr > length + tol)
    if bad.any():
        b, i = np.argwhere(bad)[0]
        raise GuidanceError(
            f"team: position of boat {i}{_row(b, batch)} is {arr[b, i]} m, outside S = [0, {length}] m"
        )
    down = np.diff(arr, axis=1) < 0
    if down.any():
        b, i = np.argwhere(down)[0]
        raise GuidanceError(
            f"team: positions must be sorted (eq. 2): boat {i + 1}{_row(b, batch)} at "
            f"{arr[b, i + 1]} m is before boat {i} at {arr[b, i]} m"
        )
    return np.clip(arr, 0.0, length)


def _row(b, batch: bool) -> str:
    return f" of row {b}" if batch else ""


def _intruder(x, *, batch: bool, rows: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise GuidanceError(f"intruder: position x is not numbers: {x!r}") from None
    if batch:
        if arr.ndim != 2 or arr.shape[1] != 2 or (rows is not None and arr.shape[0] != rows):
            raise GuidanceError(f"intruder: x must have shape ({rows}, 2), got {arr.shape}")
    elif arr.shape != (2,):
        raise GuidanceError(f"intruder: x must have shape (2,), got {arr.shape}")
    arr = arr.reshape(-1, 2)
    if not batch and math.isfinite(arr[0, 0]) and math.isfinite(arr[0, 1]):
        return arr
    if not np.isfinite(arr).all():
        b = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise GuidanceError(f"intruder: position{_row(b, batch)} is not finite: {arr[b].tolist()}")
    return arr


def _dense_samples(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise GuidanceError(f"dense_samples must be an integer >= 2, got {n!r}")
    return int(n)


# -- the core -----------------------------------------------------------------
def _rmq(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Row-wise range maximum: max(q[b, lo[b, j]:hi[b, j]]), -inf where empty.

    q (B, N); lo, hi (B, m) integer arrays in [0, N]. One ``maximum.reduceat``
    over the flattened rows, each padded with one -inf.
    """
    rows, size = q.shape
    flat = np.empty((rows, size + 1))
    flat[:, :size] = q
    flat[:, size] = -np.inf
    off = (size + 1) * np.arange(rows)[:, None]
    idx = np.empty((rows, lo.shape[1], 2), dtype=np.intp)
    idx[..., 0] = lo + off
    idx[..., 1] = hi + off
    out = np.maximum.reduceat(flat.ravel(), idx.ravel())[0::2].reshape(lo.shape)
    out[lo >= hi] = -np.inf
    return out


_EDGE_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _edges(boundary):
    """Contiguous per-edge arrays of S, computed once per Boundary (pure cache)."""
    arrs = _EDGE_CACHE.get(boundary)
    if arrs is None:
        v = boundary.vertices
        u = boundary.edge_units
        arrs = (
            np.ascontiguousarray(v[:-1, 0]), np.ascontiguousarray(v[:-1, 1]),
            np.ascontiguousarray(u[:, 0]), np.ascontiguousarray(u[:, 1]),
            boundary.edge_lengths_m, boundary.vertex_s_m[:-1].copy(), boundary.vertex_s_m,
            np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]),
        )
        _EDGE_CACHE[boundary] = arrs
    return arrs


_SIGN = np.array([-1.0, 1.0])[:, None]      # family 0: minus sides, family 1: plus sides


_SGN_CACHE: dict[int, np.ndarray] = {}


def _side_signs(n: int) -> np.ndarray:
    """-1, +1, -1, +1, ... (2n): the sign of (s - c_i) in beta on side j."""
    sg = _SGN_CACHE.get(n)
    if sg is None:
        sg = _SGN_CACHE[n] = np.tile([-1.0, 1.0], n)
    return sg


def _one_convex(boundary, c: np.ndarray, x0: float, x1: float, k: float, want_worst: bool):
    """``_sides`` for one scenario on a convex R, with as few numpy calls as possible.

    The same candidates as the batch path, organised differently for speed on
    1-D arrays: the vertices of S (shared by both side families, so alpha is
    computed once per vertex) plus the stationary points that fall strictly
    inside their edge (usually few). A stationary point clipped to its edge is
    a vertex, so the candidate set is the same; the tests compare both paths
    and both against a brute force. Side j = [bp[j], bp[j + 1]].
    """
    vx, vy, ux, uy, lengths, vs0, vs, vxa, vya = _edges(boundary)
    n_edges = vs0.size
    n = c.size
    bp = np.empty(2 * n + 1)
    bp[0] = 0.0
    bp[-1] = boundary.length_m
    bp[1::2] = c
    bp[2:-1:2] = 0.5 * (c[:-1] + c[1:])
    e_right = vs.searchsorted(bp, side="right")
    e = e_right - 1
    np.minimum(e, n_edges - 1, out=e)
    tb = bp - vs0[e]
    px = tb * ux[e]
    px += vx[e]
    px -= x0
    py = tb * uy[e]
    py += vy[e]
    py -= x1
    px *= px
    py *= py
    px += py
    k_a = np.sqrt(px, out=px)
    k_a *= k
    sgn = _side_signs(n)
    cj = np.repeat(c, 2)
    g_start = bp[:-1] - cj
    g_start *= sgn
    g_start -= k_a[:-1]
    g_end = bp[1:] - cj
    g_end *= sgn
    g_end -= k_a[1:]
    best = np.maximum(g_start, g_end)
    q = None
    if k > 1.0 and k * k - 1.0 > 0.0:
        n_v = n_edges + 1
        dx = x0 - vxa
        dy = x1 - vya
        ka_v = np.empty(n_v + 1)                      # k alpha at each vertex, then a 0 pad
        ka_v[n_v] = 0.0
        kv = ka_v[:n_v]
        np.multiply(dx, dx, out=kv)
        kv += dy * dy
        np.sqrt(kv, out=kv)
        kv *= k
        # vertex candidates, both families, each row padded: [minus (K), -inf, plus (K), -inf]
        q = np.subtract(_signed_vertex_s(boundary, vs), ka_v).ravel()
        lo = vs.searchsorted(bp[:-1], side="left")
        hi = e_right[1:]
        fam_off = _fam_offsets(n, n_v + 1)
        idx = np.empty(4 * n, dtype=np.intp)
        idx[0::2] = lo + fam_off
        idx[1::2] = hi + fam_off
        seg = np.maximum.reduceat(q, idx)[0::2]
        seg[lo >= hi] = -np.inf
        seg -= sgn * cj
        np.maximum(best, seg, out=best)
        # stationary points s0 -+ h / sqrt(k^2 - 1) strictly inside their edge; there
        # alpha = sqrt(d^2 + h^2) = k d exactly, with d = |h| / sqrt(k^2 - 1)
        dxe = dx[:-1]
        dye = dy[:-1]
        along = dxe * ux
        along += dye * uy
        h = dxe * uy
        h -= dye * ux
        d = np.abs(h, out=h)
        d *= 1.0 / math.sqrt(k * k - 1.0)
        t2 = _SIGN * d
        t2 += along                                   # (2, E): minus and plus families
        pos = np.flatnonzero((t2 > 0.0) & (t2 < lengths))
        s_c = side = g_c = None
        if pos.size:
            e_c = pos % n_edges
            s_c = t2.ravel()[pos]
            s_c += vs0[e_c]
            side = bp.searchsorted(s_c, side="right")
            side -= 1
            np.minimum(side, 2 * n - 1, out=side)
            g_c = s_c - cj[side]
            g_c *= sgn[side]
            g_c -= (k * k) * d[e_c]
            np.maximum.at(best, side, g_c)   # any point of S, valued in its own side
        q = (q, lo, hi, fam_off, s_c, side, g_c)
    j = int(best.argmax())
    w = float(best[j])
    if not want_worst:
        return best[0::2], best[1::2], w, None
    s_worst = float(bp[j]) if g_start[j] == w else math.inf
    if q is not None:
        qq, lo, hi, fam_off, s_c, side, g_c = q
        a, b = int(lo[j]), int(hi[j])
        if b > a:
            off = int(fam_off[j])
            hit = np.flatnonzero(qq[off + a : off + b] - sgn[j] * cj[j] == w)
            if hit.size:
                s_worst = min(s_worst, float(vs[a + hit[0]]))
        if s_c is not None:
            hit = (side == j) & (g_c == w)
            if hit.any():
                s_worst = min(s_worst, float(s_c[hit].min()))
    if s_worst == math.inf:
        s_worst = float(bp[j + 1])
    return best[0::2], best[1::2], w, s_worst


_SVS_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _signed_vertex_s(boundary, vs: np.ndarray) -> np.ndarray:
    """(2, K + 1): [-s_0 .. -s_K, -inf], [s_0 .. s_K, -inf] for a Boundary (cached)."""
    svs = _SVS_CACHE.get(boundary)
    if svs is None:
        svs = np.empty((2, vs.size + 1))
        svs[:, : vs.size] = _SIGN * vs
        svs[:, vs.size] = -np.inf
        _SVS_CACHE[boundary] = svs
    return svs


_FAM_CACHE: dict[tuple[int, int], np.ndarray] = {}


def _fam_offsets(n: int, stride: int) -> np.ndarray:
    """0, stride, 0, stride, ... (2n): where side j's family row starts in a flattened (2, stride)."""
    key = (n, stride)
    off = _FAM_CACHE.get(key)
    if off is None:
        if len(_FAM_CACHE) > 256:
            _FAM_CACHE.clear()
        off = _FAM_CACHE[key] = np.tile(np.array([0, stride], dtype=np.intp), n)
    return off


def _sides(region: Region, c: np.ndarray, x: np.ndarray, k: float, samples: int, want_worst: bool):
    """Side maxima for rows of teams c (B, n) and intruders x (B, 2).

    Returns (m_minus (B, n), m_plus (B, n), w (B,), s_worst (B,) or None).
    Side j (0 <= j < 2n) is [bp[j], bp[j + 1]] with bp = 0, c1, m1, c2, ...,
    m_{n-1}, cn, L; even j are minus sides, odd j plus sides, of boat j // 2.
    """
    boundary = region.boundary
    vx, vy, ux, uy, lengths, vs0, vs, _, _ = _edges(boundary)
    n_edges = vs0.size
    rows, n = c.shape
    bp = np.empty((rows, 2 * n + 1))
    bp[:, 0] = 0.0
    bp[:, -1] = boundary.length_m
    bp[:, 1::2] = c
    bp[:, 2:-1:2] = 0.5 * (c[:, :-1] + c[:, 1:])
    # edge holding each side end: bp in [vs[e], vs[e + 1]]
    e_bp = np.searchsorted(vs, bp, side="right") - 1
    np.minimum(e_bp, n_edges - 1, out=e_bp)
    if region.is_convex:
        tb = bp - vs0[e_bp]
        dx = vx[e_bp] + tb * ux[e_bp] - x[:, 0:1]
        dy = vy[e_bp] + tb * uy[e_bp] - x[:, 1:2]
        k_a = k * np.sqrt(dx * dx + dy * dy)
    else:
        k_a = k * np.stack([region.alpha(xi, bi) for xi, bi in zip(x, bp)])  # row by row
    # danger at each side's ends; as (B, n, 2): [..., 0] minus side, [..., 1] plus side
    starts = bp[:, :-1].reshape(rows, n, 2)
    ends = bp[:, 1:].reshape(rows, n, 2)
    c3 = c[:, :, None]
    sgn = _SIGN[:, 0]
    g_start = sgn * (starts - c3) - k_a[:, :-1].reshape(rows, n, 2)
    g_end = sgn * (ends - c3) - k_a[:, 1:].reshape(rows, n, 2)
    best = np.maximum(g_start, g_end)
    fam = None
    if k > 1.0 and k * k - 1.0 > 0.0:
        lo_e = e_bp[:, :-1].reshape(rows, n, 2).transpose(0, 2, 1)      # (B, 2, n)
        hi_e = e_bp[:, 1:].reshape(rows, n, 2).transpose(0, 2, 1)
        lo_v = starts.transpose(0, 2, 1)
        hi_v = ends.transpose(0, 2, 1)
        if region.is_convex:
            # per edge and family: the stationary point s0 -+ h / sqrt(k^2 - 1) (relative
            # to the edge start: along -+ d), clipped to the edge; sorted along each row
            dx = x[:, 0:1] - vx
            dy = x[:, 1:2] - vy
            along = dx * ux
            along += dy * uy                           # foot of x on the edge's line
            h = dx * uy
            h -= dy * ux                               # signed height of x over it
            h2 = h * h
            d = np.abs(h)
            d *= 1.0 / math.sqrt(k * k - 1.0)
            t = _SIGN * d[:, None, :]
            t += along[:, None, :]                     # (B, 2, E)
            np.maximum(t, 0.0, out=t)
            np.minimum(t, lengths, out=t)
            r = t - along[:, None, :]
            r *= r
            r += h2[:, None, :]
            np.sqrt(r, out=r)
            r *= k
            s_t = t
            s_t += vs0                                 # candidate arc lengths
            q = _SIGN * s_t
            q -= r                                     # sign * s - k alpha
            # rank of a side end among its edge-ordered candidates: every candidate
            # of the earlier edges, plus its own edge's one if not beyond it
            flat = s_t.reshape(-1)
            off = (n_edges * np.arange(2 * rows)).reshape(rows, 2, 1)
            lo = lo_e + (flat[lo_e + off] < lo_v)
            hi = hi_e + (flat[hi_e + off] <= hi_v)
        else:
            # no closed form for a geodesic alpha: dense samples shared by all rows
            s_t = np.union1d(np.linspace(0.0, boundary.length_m, samples), vs)
            a_t = np.stack([region.alpha(xi, s_t) for xi in x])             # row by row
            q = _SIGN * s_t - k * a_t[:, None, :]
            lo = np.searchsorted(s_t, lo_v, side="left")
            hi = np.searchsorted(s_t, hi_v, side="right")
        m = _rmq(q.reshape(2 * rows, -1), lo.reshape(2 * rows, n), hi.reshape(2 * rows, n))
        m = m.reshape(rows, 2, n).transpose(0, 2, 1)                        # (B, n, 2)
        m -= sgn * c3
        np.maximum(best, m, out=best)
        fam = (s_t, q, lo, hi)
    w = best.reshape(rows, -1).max(axis=1)
    s_worst = _worst_point(best, w, g_start, g_end, starts, ends, c, fam) if want_worst else None
    return best[:, :, 0], best[:, :, 1], w, s_worst


def _worst_point(best, w, g_start, g_end, starts, ends, c, fam) -> np.ndarray:
    """Smallest arc length where the danger equals w, in the first side reaching w.

    Every value compared is recomputed with the very same floating-point
    operations that produced ``best``, so the equality test is exact.
    """
    rows, n, _ = best.shape
    ar = np.arange(rows)
    j = np.argmax(best.reshape(rows, -1), axis=1)     # first side (in s order) reaching w
    i, f = j // 2, j % 2                               # boat, family (0 minus, 1 plus)
    s = np.where(g_start[ar, i, f] == w, starts[ar, i, f], np.inf)
    if fam is not None:
        s_t, q, lo, hi = fam
        if rows == 1:                                  # one row: slice the best side's range
            f0, i0 = int(f[0]), int(i[0])
            a, b = int(lo[0, f0, i0]), int(hi[0, f0, i0])
            g = q[0, f0, a:b] - (2.0 * f0 - 1.0) * c[0, i0]
            hit = np.flatnonzero(g == w[0])
            if hit.size:
                st = s_t[0, f0] if s_t.ndim == 3 else s_t
                s = np.minimum(s, st[a + hit[0]])
            s_end = np.where(g_end[ar, i, f] == w, ends[ar, i, f], np.inf)
            return np.minimum(s, s_end)
        sign = 2.0 * f - 1.0
        qf = q[ar, f]                                  # (B, N) the family of the best side
        g = qf - (sign * c[ar, i])[:, None]
        idx = np.arange(qf.shape[1])
        hit = (idx >= lo[ar, f, i][:, None]) & (idx < hi[ar, f, i][:, None]) & (g == w[:, None])
        st = s_t[ar, f] if s_t.ndim == 3 else s_t
        s = np.minimum(s, np.min(np.where(hit, st, np.inf), axis=1))
    s_end = np.where(g_end[ar, i, f] == w, ends[ar, i, f], np.inf)
    return np.minimum(s, s_end)


_CHUNK_ELEMENTS = 1 << 17      # batch rows are processed in chunks of about this many candidates


def _sides_chunked(region: Region, c: np.ndarray, x: np.ndarray, k: float, samples: int,
                   want_worst: bool):
    """``_sides`` over row chunks small enough for the temporaries to stay in cache."""
    rows = c.shape[0]
    per_row = 2 * region.boundary.vertex_s_m.size + 2 * c.shape[1] + 2
    chunk = max(1, _CHUNK_ELEMENTS // per_row)
    if rows <= chunk:
        return _sides(region, c, x, k, samples, want_worst)
    parts = [_sides(region, c[i : i + chunk], x[i : i + chunk], k, samples, want_worst)
             for i in range(0, rows, chunk)]
    mm = np.concatenate([p[0] for p in parts])
    mp = np.concatenate([p[1] for p in parts])
    w = np.concatenate([p[2] for p in parts])
    s_worst = np.concatenate([p[3] for p in parts]) if want_worst else None
    return mm, mp, w, s_worst


def _side_maxima_one(region, c, x, v_r, v_i, dense_samples):
    """Validated (c as a 1-D array clamped to [0, L], m_minus, m_plus) for one scenario."""
    _check_region(region)
    k = _speed_ratio(v_r, v_i)
    cc = _team(region, c, batch=False)
    xx = _intruder(x, batch=False)
    samples = _dense_samples(dense_samples)
    if region.is_convex:
        mm, mp, _, _ = _one_convex(region.boundary, cc[0], xx[0, 0], xx[0, 1], k, False)
        return cc[0], mm, mp
    mm, mp, _, _ = _sides(region, cc, xx, k, samples, False)
    return cc[0], mm[0], mp[0]


# -- public API -----------------------------------------------------------------
def side_maxima(region, c, x, v_r, v_i, *, dense_samples: int = DEFAULT_DENSE_SAMPLES):
    """M_i^- and M_i^+ of eq. 6: the largest danger on each side of each boat.

    Parameters
    ----------
    region : Region
        The water region R with its guarded line S.
    c : array_like, shape (n,)
        Boats' arc lengths on S, metres, sorted (eq. 2), n >= 1.
    x : array_like, shape (2,)
        Intruder position, metres, in the local frame of ``region``.
    v_r, v_i : float
        Maximum speeds (m/s) of our boats and of the intruder; k = v_r / v_i.
    dense_samples : int, keyword-only
        Only for a non-convex R with k > 1: samples of S (see the module notes).

    Returns
    -------
    m_minus, m_plus : ndarray, shape (n,)
        Metres. M_i^- is the max of g over S_i^- = [m_{i-1}, c_i] (from P1 for
        i = 1), M_i^+ over S_i^+ = [c_i, m_i] (to P2 for i = n). For k <= 1 these
        are the paper's H_i^-+ of eq. 16.

    Notes
    -----
    Exact for k <= 1 on any R, and for k > 1 on a convex R (closed-form
    interior candidates s0 -+ h / sqrt(k^2 - 1) per edge, DESIGN sec. 2). For
    k > 1 on a non-convex R the result under-estimates by at most
    ``margin_error_bound_m(region, v_r, v_i)``. Where two boats coincide, the
    side between them is the single point c_i and its value is -k alpha(c_i).

    Examples
    --------
    A boat at P1 of S = [0, 10]: its minus side is the single point P1.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [10, 0], [10, 10], [0, 10]], [[0, 0], [10, 0]])
    >>> m_minus, m_plus = side_maxima(r, [0.0], [0.0, 4.0], 2.0, 4.0)
    >>> m_minus.tolist(), m_plus.round(4).tolist()
    ([-2.0], [4.6148])
    """
    _, m_minus, m_plus = _side_maxima_one(region, c, x, v_r, v_i, dense_samples)
    return m_minus, m_plus


def escape_margin(region, c, x, v_r, v_i, *, dense_samples: int = DEFAULT_DENSE_SAMPLES):
    """The escape margin W of eq. 10 and its worst point.

    W = max over P in S of beta(P) - k alpha(x, P). If W > eps the intruder
    escapes by driving straight at the worst point (the necessity half of the
    paper's Theorem 1, which is right). W <= eps is NOT a guarantee of
    interception: the sufficiency half of Theorem 1 is false (DESIGN sec. 3).

    Parameters are those of ``side_maxima``.

    Returns
    -------
    w : float
        Metres; equal to max_i max(M_i^-, M_i^+).
    s_worst : float
        Arc length (m) of a point of S where the maximum is reached; among
        exact ties, the smallest such s.

    Examples
    --------
    DESIGN sec. 3: S = [0, 100], one boat at 50, intruder at (50, 50),
    V_R = 3, V_I = 4.2: W = 50 - (3 / 4.2) sqrt(5000) = -0.51 m at the ends.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [100, 0], [100, 100], [0, 100]], [[0, 0], [100, 0]])
    >>> w, s = escape_margin(r, [50.0], [50.0, 50.0], 3.0, 4.2)
    >>> round(w, 2), s
    (-0.51, 0.0)
    """
    _check_region(region)
    k = _speed_ratio(v_r, v_i)
    cc = _team(region, c, batch=False)
    xx = _intruder(x, batch=False)
    samples = _dense_samples(dense_samples)
    if region.is_convex:
        _, _, w, s = _one_convex(region.boundary, cc[0], xx[0, 0], xx[0, 1], k, True)
        return w, s
    _, _, w, s = _sides(region, cc, xx, k, samples, True)
    return float(w[0]), float(s[0])


def side_maxima_batch(region, c, x, v_r, v_i, *, dense_samples: int = DEFAULT_DENSE_SAMPLES):
    """``side_maxima`` for B scenarios at once: c (B, n), x (B, 2) -> two (B, n) arrays.

    Same exact semantics, row by row. Vectorised for a convex R; a non-convex R
    works too but evaluates alpha row by row (slow).
    """
    _check_region(region)
    k = _speed_ratio(v_r, v_i)
    cc = _team(region, c, batch=True)
    xx = _intruder(x, batch=True, rows=cc.shape[0])
    mm, mp, _, _ = _sides_chunked(region, cc, xx, k, _dense_samples(dense_samples), False)
    return mm, mp


def escape_margin_batch(region, c, x, v_r, v_i, *, dense_samples: int = DEFAULT_DENSE_SAMPLES):
    """``escape_margin`` for B scenarios at once: c (B, n), x (B, 2) -> (w (B,), s_worst (B,)).

    Same exact semantics, row by row. Vectorised for a convex R; a non-convex R
    works too but evaluates alpha row by row (slow).
    """
    _check_region(region)
    k = _speed_ratio(v_r, v_i)
    cc = _team(region, c, batch=True)
    xx = _intruder(x, batch=True, rows=cc.shape[0])
    _, _, w, s = _sides_chunked(region, cc, xx, k, _dense_samples(dense_samples), True)
    return w, s


def margin_error_bound_m(region, v_r, v_i, *, dense_samples: int = DEFAULT_DENSE_SAMPLES) -> float:
    """Largest amount by which ``side_maxima`` / ``escape_margin`` can under-estimate.

    0.0 when the computation is exact (k <= 1, or a convex R); otherwise, for
    a non-convex R with k > 1, (1 + k) L / (2 (dense_samples - 1)): g is
    (1 + k)-Lipschitz along S and evaluated points are at most
    L / (dense_samples - 1) apart on every side, side ends included.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [10, 0], [10, 10], [0, 10]], [[0, 0], [10, 0]])
    >>> margin_error_bound_m(r, 6.0, 4.0)
    0.0
    """
    _check_region(region)
    k = _speed_ratio(v_r, v_i)
    samples = _dense_samples(dense_samples)
    if k <= 1.0 or region.is_convex:
        return 0.0
    return (1.0 + k) * region.boundary.length_m / (2.0 * (samples - 1))
