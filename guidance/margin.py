"""The paper's side maxima (eq. 6) and escape margin (eq. 10), computed exactly.

One module because it is one computation: the input checks, the kernel and
the public functions share the kernel's layout of sides and candidates, and
every public function is a thin front to that kernel.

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
Non-convex R (geodesic alpha): visibility pieces, exact.
    The last leg of a shortest path from x to F(s) is straight, from x itself
    or from a reflex vertex p of R reached at path length d_p, so

        alpha(s) = min over viewpoints p that see F(s) of d_p + |p - F(s)|,
        g(s) = max over those p of  +-(s - c_i) - k (d_p + |p - F(s)|).

    Where p sees S is a union of closed intervals, one edge of S each (its
    pieces: ``guidance._kernels.s_pieces``, the same visibility predicate as
    ``Region.path_lengths``). On a piece the term of p is the convex-R case
    shifted by d_p: concave in s for k > 1, with its maximum over piece
    intersected with side at the stationary point s0 -+ h / sqrt(k^2 - 1) (foot
    s0 and height h of p over the edge) clipped to that interval. Such a
    clipped point is a side end or the stationary point clipped to the piece.
    So the side ends (valued with the exact alpha, the min over the pieces
    that hold them) and, for k > 1, every piece's two stationary points
    clipped to the piece, each valued in the side it falls in, give every M
    exactly. The cost does not depend on L or on any sampling: one
    ``Region.segments_inside`` call of at most m + (W + 1) E segments per
    scenario (m reflex vertices, W vertices of R's rings as grown by its
    tolerance, E edges of S; the nodes' own pieces are computed once per
    region) and numpy on (pieces x side ends) arrays
    (``guidance._kernels.piece_work``). Stated error, against g computed with
    ``Region.alpha`` point by point: never below it anywhere, and above its
    maximum by at most ``margin_error_bound_m`` = 2 k (PIECE_SLACK L + delta).
    The pieces are closed and reach ``PIECE_SLACK`` L beyond their ends (a side
    end exactly at a shadow boundary is not lost to rounding), and at a shadow
    boundary the straight leg is taken where ``Region.alpha`` may already go
    round the corner: its segments are tested in R grown by its tolerance, so
    it jumps there by up to 2 delta, delta = ``guidance._kernels.cover_offset_m``
    (0.032 m on harbour-breakwater). Between those ends the worst point's
    danger is W to rounding.

One kernel
----------
Every caller (``side_maxima``, ``escape_margin``, their ``*_batch`` forms, the
paper law through ``side_maxima_with_team``, and the attackers' aim through
``escape_margin_batch``) runs the same kernel on B rows (B = 1 for a single
scenario): side ends for every k, and for k > 1 the vertices of S plus the
stationary points strictly inside their edge (convex R) or the pieces'
clipped stationary points (non-convex R). On a convex R a call is O(K + n)
numpy work per row (K vertices of S, n boats), with no Python loop over
boats, vertices or rows; large batches run in row chunks that fit the cache.
Timings: ``benchmarks/bench_core.py``; the daemon's step on the shipped
sites: ``benchmarks/bench_decide.py``.

Validation: ``c`` must be finite, sorted, of length >= 1 and inside [0, L]
(values within 1e-9 L of the ends are clamped); ``x`` finite of shape (2,);
``v_r`` and ``v_i`` finite and > 0. Violations raise ``GuidanceError``.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from ._kernels import PIECE_SLACK, Pieces, alpha_pieces, cover_offset_m, piece_work, s_pieces
from .errors import GuidanceError, speed_ratio
from .geometry import Region

__all__ = [
    "side_maxima",
    "side_maxima_with_team",
    "escape_margin",
    "side_maxima_batch",
    "escape_margin_batch",
    "margin_error_bound_m",
    "piece_work",
    "PIECE_SLACK",
]


# -- validation ---------------------------------------------------------------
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


# -- the kernel -----------------------------------------------------------------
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


_SIGNED_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _signed_vertex_s(boundary) -> np.ndarray:
    """(2, K + 1): [-s_0 .. -s_K, -inf], [s_0 .. s_K, -inf] for a Boundary (cached)."""
    svs = _SIGNED_CACHE.get(boundary)
    if svs is None:
        svs = _SIGNED_CACHE[boundary] = _signed(boundary.vertex_s_m)
    return svs


def _signed(s_t: np.ndarray) -> np.ndarray:
    """(2, N + 1): the candidates' sign * s for both side families, each row padded with -inf."""
    out = np.empty((2, s_t.size + 1))
    out[:, : s_t.size] = _SIGN * s_t
    out[:, s_t.size] = -np.inf
    return out


_RANGE_CACHE: dict[tuple, tuple] = {}


def _range_layout(lead: tuple, n: int, stride: int):
    """How the 2n side ranges are laid out for one ``maximum.reduceat``, family by family.

    Returns (pick, off, back): ``take(concat(lo, hi), pick) + off`` lists, for
    each row, family and boat, [start, end) in the flattened (*lead, 2, stride)
    candidate table (minus sides first, then plus sides, so that the ranges
    reduced in between stay short); ``take(result, back)`` puts the maxima
    back in side order.
    """
    key = (lead, n, stride)
    got = _RANGE_CACHE.get(key)
    if got is None:
        if len(_RANGE_CACHE) > 256:
            _RANGE_CACHE.clear()
        fam, boat = np.divmod(np.arange(2 * n), n)               # family-major order
        side = 2 * boat + fam
        pick = np.column_stack([side, 2 * n + side]).ravel()       # lo of the side, then its hi
        rows = lead[0] if lead else 1
        off = (2 * stride * np.arange(rows)[:, None] + stride * np.repeat(fam, 2)[None, :]).astype(np.intp)
        back = np.argsort(side)
        got = _RANGE_CACHE[key] = (pick, off.reshape(lead + (4 * n,)), back)
    return got


def _sides(region: Region, c: np.ndarray, x: np.ndarray, k: float, want_worst: bool):
    """Side maxima of one scenario, c (n,) and x (2,), or of a batch, c (B, n) and x (B, 2).

    The one kernel. Returns (m_minus (..., n), m_plus (..., n), w (...),
    s_worst (...) or None). Side j (0 <= j < 2n) is [bp[j], bp[j + 1]] with
    bp = 0, c1, m1, c2, ..., m_{n-1}, cn, L; even j are minus sides, odd j plus
    sides, of boat j // 2.

    Every side is valued at its two ends (alpha straight on a convex R, from the
    visibility pieces on a non-convex one). For k > 1 also at candidate points:
    on a convex R the vertices of S, shared by all sides (a side's maximum over
    them is one range maximum, ``maximum.reduceat``), plus the stationary
    points s0 -+ h / sqrt(k^2 - 1) that fall strictly inside their edge (a
    stationary point clipped to its edge is a vertex, so this is the exact
    candidate set of the module notes); on a non-convex R each piece's two
    stationary points clipped to the piece. One scenario runs on 1-D arrays, a
    batch on rows; the arithmetic is the same, element by element.
    """
    boundary = region.boundary
    vx, vy, ux, uy, lengths, vs0, vs, vxa, vya = _edges(boundary)
    convex = region.is_convex
    n_edges = vs0.size
    lead = c.shape[:-1]                               # () for one scenario, (B,) for a batch
    n = c.shape[-1]
    x0, x1 = (x[:, 0:1], x[:, 1:2]) if lead else (x[0], x[1])
    bp = np.empty(lead + (2 * n + 1,))
    bp[..., 0] = 0.0
    bp[..., -1] = boundary.length_m
    bp[..., 1::2] = c
    bp[..., 2:-1:2] = 0.5 * (c[..., :-1] + c[..., 1:])
    e_right = vs.searchsorted(bp, side="right")
    if convex:
        e = e_right - 1                               # edge holding each side end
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
    else:
        pieces = s_pieces(region, x)                   # (B, P) rows; B = 1 for one scenario
        k_a = alpha_pieces(region, pieces, bp.reshape(-1, bp.shape[-1])).reshape(bp.shape)
    k_a *= k
    sgn = _side_signs(n)
    cj = c.repeat(2, axis=-1)
    g_start = bp[..., :-1] - cj
    g_start *= sgn
    g_start -= k_a[..., :-1]
    g_end = bp[..., 1:] - cj
    g_end *= sgn
    g_end -= k_a[..., 1:]
    best = np.maximum(g_start, g_end)
    table = inner = None
    if k > 1.0 and k * k - 1.0 > 0.0 and not convex:
        inner = _piece_stationary(region, pieces, bp, cj, sgn, k, best)
    elif k > 1.0 and k * k - 1.0 > 0.0:
        # shared candidates s_t (the vertices of S), k alpha there (then a 0 pad), q = sign * s - k alpha
        s_t = vs
        n_t = s_t.size
        dx = x0 - vxa
        dy = x1 - vya
        ka_t = np.empty(lead + (n_t + 1,))
        kv = ka_t[..., :n_t]
        np.multiply(dx, dx, out=kv)
        kv += dy * dy
        np.sqrt(kv, out=kv)
        signed = _signed_vertex_s(boundary)
        hi = e_right[..., 1:]
        kv *= k
        ka_t[..., n_t] = 0.0
        q = np.subtract(signed, ka_t[..., None, :])   # (..., 2, n_t + 1)
        lo = s_t.searchsorted(bp[..., :-1], side="left")
        pick, off, back = _range_layout(lead, n, n_t + 1)
        idx = np.concatenate((lo, hi), axis=-1).take(pick, axis=-1)
        idx += off
        seg = np.maximum.reduceat(q.ravel(), idx.ravel())[0::2]
        seg = seg.reshape(lead + (2 * n,)).take(back, axis=-1)
        seg[lo >= hi] = -np.inf
        seg -= sgn * cj
        np.maximum(best, seg, out=best)
        table = (s_t, q, lo, hi)
        inner = _inner_stationary(bp, cj, sgn, dx[..., :-1], dy[..., :-1], ux, uy, lengths, vs0, k, best)
    j = best.argmax(axis=-1)                          # first side (in s order) reaching w
    if lead:
        w = best[np.arange(j.size), j]
        s_worst = _worst_point(j, w, bp, g_start, cj, sgn, table, inner) if want_worst else None
        return best[:, 0::2], best[:, 1::2], w, s_worst
    w = best[j]
    s_worst = _worst_point_one(int(j), w, bp, g_start, cj, sgn, table, inner) if want_worst else None
    return best[0::2], best[1::2], w, s_worst


def _inner_stationary(bp, cj, sgn, dxe, dye, ux, uy, lengths, vs0, k, best):
    """Raise ``best`` to the danger at the stationary points strictly inside their edge.

    On an edge with the intruder at height h over the foot s0 (offset ``along``
    from the edge start) they are s0 -+ d, d = |h| / sqrt(k^2 - 1), and there
    alpha = sqrt(d^2 + h^2) = k d exactly. Each point is valued in the side it
    falls in. Returns (row or None for one scenario, side, s, g) of those points, or
    None if there are none.
    """
    n_sides = cj.shape[-1]
    n_edges = vs0.size
    along = dxe * ux
    along += dye * uy
    h = dxe * uy
    h -= dye * ux
    d = np.abs(h, out=h)
    d *= 1.0 / math.sqrt(k * k - 1.0)
    t2 = _SIGN * d[..., None, :]
    t2 += along[..., None, :]                         # (..., 2, E): minus and plus families
    pos = np.flatnonzero((t2 > 0.0) & (t2 < lengths))
    if not pos.size:
        return None
    e_c = pos % n_edges
    s_c = t2.ravel()[pos]
    s_c += vs0[e_c]
    if bp.ndim == 1:
        r_c = None
        side = bp.searchsorted(s_c, side="right")
    else:
        r_c = pos // (2 * n_edges)
        side = np.count_nonzero(bp[r_c] <= s_c[:, None], axis=1)
        e_c += r_c * n_edges                          # into d flattened
    side -= 1
    np.minimum(side, n_sides - 1, out=side)
    at = side if r_c is None else side + r_c * n_sides
    g_c = s_c - cj.ravel()[at]
    g_c *= sgn[side]
    g_c -= (k * k) * d.ravel()[e_c]
    np.maximum.at(best.reshape(-1), at, g_c)     # any point of S, valued in its own side
    return r_c, side, s_c, g_c


def _piece_stationary(region: Region, pieces: Pieces, bp, cj, sgn, k, best):
    """Raise ``best`` to the danger at each piece's two stationary points clipped to the piece.

    On a piece of edge e seen from p (foot s0 of p on the edge's line, height h)
    the term +-(s - c_i) - k (d_p + |p - F(s)|) is concave with its maximum at
    s0 -+ h / sqrt(k^2 - 1); clipped to the piece that point is a candidate of
    the module notes, valued in the side it falls in with p's own path length
    (a true path, so never above g there). Returns (row or None for one
    scenario, side, s, g) of the candidates, as ``_inner_stationary`` does.
    """
    vx, vy, ux, uy, _, vs0, _, _, _ = _edges(region.boundary)
    e = pieces.edge
    rx = pieces.px - vx[e]
    ry = pieces.py - vy[e]
    ex, ey = ux[e], uy[e]
    s0 = vs0[e] + (rx * ex + ry * ey)
    off = np.abs(rx * ey - ry * ex) * (1.0 / math.sqrt(k * k - 1.0))
    s_c = np.stack([s0 - off, s0 + off], axis=-1)                      # (B, P, 2)
    np.clip(s_c, pieces.lo_m[..., None], pieces.hi_m[..., None], out=s_c)
    fx = vx[e][..., None] + (s_c - vs0[e][..., None]) * ex[..., None]
    fy = vy[e][..., None] + (s_c - vs0[e][..., None]) * ey[..., None]
    alpha_c = np.hypot(fx - pieces.px[..., None], fy - pieces.py[..., None]) + pieces.d_m[..., None]
    ok = (pieces.lo_m <= pieces.hi_m) & np.isfinite(pieces.d_m)
    r_c, p_c = np.nonzero(ok)
    r_c, p_c = np.repeat(r_c, 2), np.repeat(p_c, 2)
    f_c = np.tile([0, 1], r_c.size // 2)
    s_c = s_c[r_c, p_c, f_c]
    a_c = alpha_c[r_c, p_c, f_c]
    n_sides = cj.shape[-1]
    bpr = bp.reshape(-1, bp.shape[-1])
    side = np.count_nonzero(bpr[r_c] <= s_c[:, None], axis=1) - 1
    np.clip(side, 0, n_sides - 1, out=side)
    at = side + r_c * n_sides
    g_c = s_c - cj.reshape(-1)[at]
    g_c *= sgn[side]
    g_c -= k * a_c
    np.maximum.at(best.reshape(-1), at, g_c)
    return (None if bp.ndim == 1 else r_c), side, s_c, g_c


def _worst_point_one(j, w, bp, g_start, cj, sgn, table, inner) -> float:
    """Smallest arc length where the danger equals w, in side j, the first reaching w (one scenario).

    Every value compared is recomputed with the very same floating-point
    operations that produced ``best``, so the equality tests are exact.
    """
    s = float(bp[j]) if g_start[j] == w else math.inf
    if table is not None:
        s_t, q, lo, hi = table
        a, b = int(lo[j]), int(hi[j])
        if b > a:
            hit = np.flatnonzero(q[j % 2, a:b] - sgn[j] * cj[j] == w)
            if hit.size:
                s = min(s, float(s_t[a + hit[0]]))
    if inner is not None:
        _, side, s_c, g_c = inner
        hit = (side == j) & (g_c == w)
        if hit.any():
            s = min(s, float(s_c[hit].min()))
    return float(bp[j + 1]) if s == math.inf else s


def _worst_point(j, w, bp, g_start, cj, sgn, table, inner) -> np.ndarray:
    """``_worst_point_one`` for every row of a batch (j: each row's first side reaching w)."""
    ar = np.arange(j.size)
    s = np.where(g_start[ar, j] == w, bp[ar, j], np.inf)
    if table is not None:
        s_t, q, lo, hi = table
        g = q[ar, j % 2, :-1] - (sgn[j] * cj[ar, j])[:, None]
        at = np.arange(s_t.size)
        hit = (at >= lo[ar, j][:, None]) & (at < hi[ar, j][:, None]) & (g == w[:, None])
        s = np.minimum(s, np.min(np.where(hit, s_t, np.inf), axis=1))
    if inner is not None:
        r_c, side, s_c, g_c = inner
        hit = (side == j[r_c]) & (g_c == w[r_c])
        np.minimum.at(s, r_c[hit], s_c[hit])
    return np.where(s == np.inf, bp[ar, j + 1], s)


_CHUNK_ELEMENTS = 1 << 17      # batch rows are processed in chunks of about this many candidates


def _sides_chunked(region: Region, c: np.ndarray, x: np.ndarray, k: float, want_worst: bool):
    """``_sides`` over row chunks small enough for the temporaries to stay in cache."""
    rows = c.shape[0]
    per_row = 2 * region.boundary.vertex_s_m.size + 2 * c.shape[1] + 2
    if not region.is_convex:                          # (pieces x side ends) temporaries
        per_row += piece_work(region)["pieces"] * (2 * c.shape[1] + 3)
    chunk = max(1, _CHUNK_ELEMENTS // per_row)
    if rows <= chunk:
        return _sides(region, c, x, k, want_worst)
    parts = [_sides(region, c[i : i + chunk], x[i : i + chunk], k, want_worst)
             for i in range(0, rows, chunk)]
    mm = np.concatenate([p[0] for p in parts])
    mp = np.concatenate([p[1] for p in parts])
    w = np.concatenate([p[2] for p in parts])
    s_worst = np.concatenate([p[3] for p in parts]) if want_worst else None
    return mm, mp, w, s_worst


def _validated(region, c, x, v_r, v_i, *, batch: bool):
    """(c (B, n) clamped to [0, L], x (B, 2), k) after the module's validation."""
    _check_region(region)
    k = speed_ratio(v_r, v_i)
    cc = _team(region, c, batch=batch)
    xx = _intruder(x, batch=batch, rows=cc.shape[0] if batch else None)
    return cc, xx, k


# -- public API -----------------------------------------------------------------
def side_maxima(region, c, x, v_r, v_i):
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

    Returns
    -------
    m_minus, m_plus : ndarray, shape (n,)
        Metres. M_i^- is the max of g over S_i^- = [m_{i-1}, c_i] (from P1 for
        i = 1), M_i^+ over S_i^+ = [c_i, m_i] (to P2 for i = n). For k <= 1 these
        are the paper's H_i^-+ of eq. 16.

    Notes
    -----
    Exact for k <= 1 on any R (eq. 16), and for k > 1 (closed-form interior
    candidates s0 -+ h / sqrt(k^2 - 1) per edge of S, DESIGN sec. 2; on a
    non-convex R per visibility piece, see the module notes). On a non-convex
    R the result may be high by at most ``margin_error_bound_m(region, v_r,
    v_i)``, the pieces' slack. Where two boats coincide, the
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
    _, m_minus, m_plus = side_maxima_with_team(region, c, x, v_r, v_i)
    return m_minus, m_plus


def side_maxima_with_team(region, c, x, v_r, v_i):
    """``side_maxima`` that also returns the validated team: (c, m_minus, m_plus).

    ``c`` is the input as a float array of shape (n,), clamped to [0, L]
    (positions within 1e-9 L outside S count as its ends): the positions the
    maxima were computed for, which a law applied to them must use too.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [10, 0], [10, 10], [0, 10]], [[0, 0], [10, 0]])
    >>> side_maxima_with_team(r, [-1e-12], [0.0, 4.0], 2.0, 4.0)[0].tolist()
    [0.0]
    """
    cc, xx, k = _validated(region, c, x, v_r, v_i, batch=False)
    mm, mp, _, _ = _sides(region, cc[0], xx[0], k, False)
    return cc[0], mm, mp


def escape_margin(region, c, x, v_r, v_i):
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
    cc, xx, k = _validated(region, c, x, v_r, v_i, batch=False)
    _, _, w, s = _sides(region, cc[0], xx[0], k, True)
    return float(w), s


def side_maxima_batch(region, c, x, v_r, v_i):
    """``side_maxima`` for B scenarios at once: c (B, n), x (B, 2) -> two (B, n) arrays.

    Same kernel and semantics, row by row. Vectorised over the rows; on a
    non-convex R the visibility tests of each row's pieces dominate the cost.
    """
    cc, xx, k = _validated(region, c, x, v_r, v_i, batch=True)
    mm, mp, _, _ = _sides_chunked(region, cc, xx, k, False)
    return mm, mp


def escape_margin_batch(region, c, x, v_r, v_i):
    """``escape_margin`` for B scenarios at once: c (B, n), x (B, 2) -> (w (B,), s_worst (B,)).

    Same kernel and semantics (ties: the smallest s), row by row. Vectorised
    over the rows; on a non-convex R the visibility tests of each row's pieces dominate the cost.
    """
    cc, xx, k = _validated(region, c, x, v_r, v_i, batch=True)
    _, _, w, s = _sides_chunked(region, cc, xx, k, True)
    return w, s


def margin_error_bound_m(region, v_r, v_i) -> float:
    """Largest amount (m) by which ``side_maxima`` / ``escape_margin`` can exceed g evaluated point by point.

    0.0 on a convex R (closed forms). On a non-convex R, 2 k (PIECE_SLACK L +
    delta), delta = ``guidance._kernels.cover_offset_m(region)``: the pieces are
    closed and reach PIECE_SLACK L beyond their ends, and at a shadow boundary
    ``Region.alpha`` (segments tested in R grown by its tolerance) jumps by up
    to 2 delta (module notes). Never below: every value is the danger along a
    true path of the grown region.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [10, 0], [10, 10], [0, 10]], [[0, 0], [10, 0]])
    >>> margin_error_bound_m(r, 6.0, 4.0)
    0.0
    >>> l_shape = Region([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], [[0, 0], [10, 0]])
    >>> f"{margin_error_bound_m(l_shape, 6.0, 4.0):.2g}"      # k 1.5, L 10 m, delta 2e-4 m
    '0.0006'
    """
    _check_region(region)
    k = speed_ratio(v_r, v_i)
    if region.is_convex:
        return 0.0
    return 2.0 * k * (PIECE_SLACK * region.boundary.length_m + cover_offset_m(region))
