"""Batch helpers shared by the margin, the certified law, the attackers, the assignment and the simulators.

Private module. alpha for a batch of B scenarios at once (rows of a leading
axis B), as arc lengths of S, on top of the one shortest-path implementation
``Region.path_lengths``; alpha along all of S at once for a non-convex R
(``s_pieces``, ``alpha_pieces``, ``alpha_along_s``); and the counter-based
random numbers that let the batch and single simulators agree seed by seed.
The margin kernel itself is in ``margin.py``.

Notation as in DESIGN sec. 2: intruders at X (B, 2), alpha(x, P) the length
of the shortest path from x to P inside R.

alpha along S in a non-convex R (visibility pieces)
----------------------------------------------------
A shortest path from x to F(s) in R is straight from its last bend, a reflex
vertex v of R (a node of ``Region``'s visibility graph), or from x itself:

    alpha(x, F(s)) = min over viewpoints p that see F(s) of d(x, p) + |p - F(s)|,

with d(x, x) = 0 and d(x, v) the shortest path from x to node v. (Every such
sum is the length of a path in R, so none is shorter than alpha; the last
leg of the shortest path gives equality.) Where a viewpoint p sees S is a
union of closed intervals of arc length, its *pieces*, each on one edge of S.
Seen from p, a point of S that moves along an edge changes from seen to
hidden only where the segment p -> F(s) passes a vertex of the region in
which ``Region.segments_inside`` tests segments (R grown by its tolerance,
``Region._cover``): the rays from p through those vertices cut each edge of S
into sub-intervals of constant visibility, and one test at the middle of each
decides it. So the pieces are those of the very predicate ``path_lengths``
uses, and ``alpha_pieces`` equals ``Region.path_lengths`` on S, to rounding,
everywhere but at the ends of pieces. There the pieces are closed: a piece is
taken to reach ``PIECE_SLACK * L`` beyond each end, so that a point exactly at
a shadow boundary is not lost to rounding (alpha found there is low by at
most twice that slack: |p - F(s)| is 1-Lipschitz in s), and at a shadow
boundary itself the straight leg is taken where ``path_lengths`` may already
go round the corner. The grown region lets a segment pass a corner of R by
at most ``cover_offset_m`` (its largest vertex offset from R's), so the two
differ there by at most twice that: alpha_pieces >= path_lengths -
2 (PIECE_SLACK L + cover_offset_m) everywhere, and alpha_pieces <= path_lengths.

The nodes' pieces do not depend on x: they are computed once per region and
cached. Per call the work is one ``segments_inside`` call for B rows: the
segments from x to every node (for d(x, v)) and one per sub-interval of x's
own pieces (at most (W + 1) E of them, W vertices of the grown region, E
edges of S; ``piece_work`` counts them); the rest is numpy on (B, P, J)
arrays (P pieces, J points of S).
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np

__all__ = [
    "alpha_many",
    "alpha_ends",
    "alpha_along_s",
    "s_pieces",
    "alpha_pieces",
    "Pieces",
    "piece_work",
    "cover_offset_m",
    "PIECE_SLACK",
    "u01",
]

#: a visibility piece is taken to reach this fraction of L beyond each end (see the module notes)
PIECE_SLACK = 1e-9


def alpha_many(region, X, S_m):
    """alpha(x_b, F(s_bk)) for a batch: X (B, 2), S_m (B, K) -> (B, K).

    Straight-line distance for a convex R (eq. 11); for a non-convex R the exact
    shortest path through R's reflex vertices (``Region.path_lengths``).
    """
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    return region.path_lengths(X, region.boundary.point_at(np.asarray(S_m, dtype=float)))


def alpha_ends(region, X):
    """(alpha(x, P1), alpha(x, P2)) for a batch X (B, 2) -> two arrays (B,)."""
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    L = region.boundary.length_m
    ends = np.broadcast_to(np.array([0.0, L]), (X.shape[0], 2))
    a = alpha_many(region, X, ends)
    return a[:, 0], a[:, 1]


# -- alpha along S in a non-convex R: visibility pieces -------------------------------------
class Pieces(NamedTuple):
    """Where each viewpoint sees S, for B intruders: (B, P) arrays, rows padded with empty pieces.

    Piece j of row b is the closed arc-length interval [lo_m, hi_m] of edge ``edge`` of S seen
    from the viewpoint (px, py), reached from the intruder by a path of length d_m (0 for the
    intruder itself, inf for a node it cannot reach). Padding: lo_m = inf, hi_m = -inf.
    """

    lo_m: np.ndarray
    hi_m: np.ndarray
    edge: np.ndarray
    px: np.ndarray
    py: np.ndarray
    d_m: np.ndarray


_NODE_PIECES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_COVER_OFFSET: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _s_edges(region):
    b = region.boundary
    return b.vertices[:-1], b.edge_units, b.edge_lengths_m, b.vertex_s_m[:-1]


_RAY_VERTICES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _ray_vertices(region) -> np.ndarray:
    """Vertices of every ring of the grown region ``segments_inside`` tests against, (W, 2) (cached)."""
    got = _RAY_VERTICES.get(region)
    if got is None:
        cover = region._cover
        polys = getattr(cover, "geoms", [cover])
        rings = [np.asarray(r.coords)[:-1] for p in polys for r in (p.exterior, *p.interiors)]
        got = _RAY_VERTICES[region] = np.concatenate(rings)
    return got


def _rows(a: np.ndarray, B: int) -> np.ndarray:
    """``a`` (P,) as B equal rows (B, P)."""
    return a[None] if B == 1 else np.repeat(a[None], B, axis=0)


def cover_offset_m(region) -> float:
    """How far a corner of the grown region ``segments_inside`` tests in lies from R's nearest vertex (m).

    The largest, over the grown region's vertices, of the distance to the nearest vertex of R: a
    segment that the grown region holds passes a corner of R by at most this. 0.0 for a convex R.
    """
    if region.is_convex:
        return 0.0
    got = _COVER_OFFSET.get(region)
    if got is None:
        W = _ray_vertices(region)
        poly = region.polygon
        V = np.concatenate([np.asarray(r.coords)[:-1] for r in (poly.exterior, *poly.interiors)])
        best = np.full(W.shape[0], np.inf)
        for lo in range(0, V.shape[0], 256):                   # (W, 256) blocks
            part = V[lo : lo + 256]
            np.minimum(best, np.hypot(W[:, None, 0] - part[None, :, 0], W[:, None, 1] - part[None, :, 1]).min(axis=1),
                       out=best)
        got = _COVER_OFFSET[region] = float(best.max())
    return got


def _sub_intervals(region, V: np.ndarray, W: np.ndarray):
    """Sub-intervals of constant visibility from each viewpoint V[q] on each edge of S.

    The rays from V[q] through every vertex in W cut edge e at t in (0, len_e); with the edge
    ends these split it. Returns (q, e, t0, t1, mid (N, 2)), sorted by (q, e, t0); t along the
    edge, mid the middle point of each sub-interval.
    """
    A, U, lens, _ = _s_edges(region)
    Q, E = V.shape[0], A.shape[0]
    d = W[None, :, :] - V[:, None, :]                                    # (Q, W, 2) ray directions
    rel = V[:, None, :] - A[None, :, :]                                  # (Q, E, 2)
    denom = U[None, None, :, 0] * d[:, :, None, 1] - U[None, None, :, 1] * d[:, :, None, 0]   # (Q, W, E)
    num_t = rel[:, None, :, 0] * d[:, :, None, 1] - rel[:, None, :, 1] * d[:, :, None, 0]
    num_l = rel[:, :, 0] * U[None, :, 1] - rel[:, :, 1] * U[None, :, 0]                     # (Q, E)
    scale = np.hypot(d[..., 0], d[..., 1])[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = np.abs(denom) > 1e-12 * scale
        t = np.where(ok, num_t / denom, np.nan)
        lam = np.where(ok, num_l[:, None, :] / denom, np.nan)
    hit = ok & (lam > 0.0) & (t > 0.0) & (t < lens[None, None, :])
    qi, _, ei = np.nonzero(hit)
    th = t[hit]
    qe = np.repeat(np.arange(Q), E)
    ee = np.tile(np.arange(E), Q)
    key = np.concatenate([qi * E + ei, qe * E + ee, qe * E + ee])
    tt = np.concatenate([th, np.zeros(Q * E), lens[ee]])
    order = np.lexsort((tt, key))
    key, tt = key[order], tt[order]
    same = key[1:] == key[:-1]
    keep = same & (tt[1:] > tt[:-1])
    k0 = key[:-1][keep]
    t0, t1 = tt[:-1][keep], tt[1:][keep]
    q, e = np.divmod(k0, E)
    mid = A[e] + (0.5 * (t0 + t1))[:, None] * U[e]
    return q, e, t0, t1, mid


def _merge(q, e, t0, t1, seen):
    """Runs of seen sub-intervals (same viewpoint and edge, touching) as (q, e, t_lo, t_hi)."""
    if not seen.any():
        z = np.zeros(0, dtype=np.intp)
        return z, z, np.zeros(0), np.zeros(0)
    q, e, t0, t1 = q[seen], e[seen], t0[seen], t1[seen]
    start = np.ones(q.size, dtype=bool)
    start[1:] = (q[1:] != q[:-1]) | (e[1:] != e[:-1]) | (t0[1:] != t1[:-1])
    at = np.flatnonzero(start)
    return q[at], e[at], t0[at], np.maximum.reduceat(t1, at)


def _node_pieces(region):
    """The nodes' pieces (x-independent), cached per region: (node, edge, lo_m, hi_m) flat arrays."""
    got = _NODE_PIECES.get(region)
    if got is None:
        nodes = region._nodes
        if nodes.shape[0] == 0:
            z = np.zeros(0, dtype=np.intp)
            got = (z, z, np.zeros(0), np.zeros(0))
        else:
            q, e, t0, t1, mid = _sub_intervals(region, nodes, _ray_vertices(region))
            seen = region.segments_inside(nodes[q], mid)
            q, e, lo, hi = _merge(q, e, t0, t1, seen)
            s_e = _s_edges(region)[3]
            got = (q, e, s_e[e] + lo, s_e[e] + hi)
        _NODE_PIECES[region] = got
    return got


def piece_work(region) -> dict:
    """What one call of ``s_pieces`` for one intruder costs at most, in segment tests, and its pieces.

    ``segments``: segments tested in R (x to each node, plus one per sub-interval of x's own
    pieces: every ray through a vertex of the grown region may cut every edge of S);
    ``pieces``: the most pieces a row can have (the nodes' pieces plus x's sub-intervals);
    ``nodes``: R's reflex vertices m. All 0 for a convex R, which needs no pieces.
    """
    if region.is_convex:
        return {"segments": 0, "pieces": 0, "nodes": 0}
    E = region.boundary.edge_lengths_m.size
    W = _ray_vertices(region).shape[0]
    m = region._nodes.shape[0]
    n_node_pieces = _node_pieces(region)[0].size
    return {"segments": m + (W + 1) * E, "pieces": n_node_pieces + (W + 1) * E, "nodes": m}


def s_pieces(region, X) -> Pieces:
    """The visibility pieces of S for intruders X (B, 2) in a non-convex R (module notes).

    One ``segments_inside`` call for all B rows: x to each node and the middle of every
    sub-interval of x's own visibility.
    """
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    B = X.shape[0]
    nodes = region._nodes
    m = nodes.shape[0]
    A, U, lens, s_e = _s_edges(region)
    q, e, t0, t1, mid = _sub_intervals(region, X, _ray_vertices(region))
    a = np.concatenate([np.repeat(X, m, axis=0), X[q]])
    b = np.concatenate([np.tile(nodes, (B, 1)), mid])
    seen = region.segments_inside(a, b)
    if m:
        leg = np.where(seen[: B * m].reshape(B, m),
                       np.hypot(nodes[None, :, 0] - X[:, None, 0], nodes[None, :, 1] - X[:, None, 1]), np.inf)
        d_node = np.min(leg[:, :, None] + region._node_dist[None, :, :], axis=1)        # (B, m)
    else:
        d_node = np.zeros((B, 0))
    xq, xe, xlo, xhi = _merge(q, e, t0, t1, seen[B * m:])
    count = np.bincount(xq, minlength=B)
    px_max = int(count.max()) if B else 0
    slot = np.arange(xq.size) - np.repeat(np.cumsum(count) - count, count)
    x_lo = np.full((B, px_max), np.inf)
    x_hi = np.full((B, px_max), -np.inf)
    x_edge = np.zeros((B, px_max), dtype=np.intp)
    x_lo[xq, slot] = s_e[xe] + xlo
    x_hi[xq, slot] = s_e[xe] + xhi
    x_edge[xq, slot] = xe
    nq, ne, nlo, nhi = _node_pieces(region)
    lo = np.concatenate([_rows(nlo, B), x_lo], axis=1)
    hi = np.concatenate([_rows(nhi, B), x_hi], axis=1)
    edge = np.concatenate([_rows(ne, B), x_edge], axis=1)
    px = np.concatenate([_rows(nodes[nq, 0], B), np.repeat(X[:, :1], px_max, axis=1)], axis=1)
    py = np.concatenate([_rows(nodes[nq, 1], B), np.repeat(X[:, 1:], px_max, axis=1)], axis=1)
    d = np.concatenate([d_node[:, nq], np.zeros((B, px_max))], axis=1)
    return Pieces(lo, hi, edge, px, py, d)


def alpha_pieces(region, pieces: Pieces, s_m) -> np.ndarray:
    """alpha(x_b, F(s_bj)) from the pieces of row b: s_m (B, J) -> (B, J); inf where no viewpoint sees.

    min over the pieces of the row that hold s (within ``PIECE_SLACK * L``) of d + |p - F(s)|.
    """
    s = np.asarray(s_m, dtype=float)
    slack = PIECE_SLACK * region.boundary.length_m
    F = region.boundary.point_at(s)                                     # (B, J, 2)
    inside = (pieces.lo_m[:, :, None] - slack <= s[:, None, :]) & (s[:, None, :] <= pieces.hi_m[:, :, None] + slack)
    dist = np.hypot(F[:, None, :, 0] - pieces.px[:, :, None], F[:, None, :, 1] - pieces.py[:, :, None])
    dist += pieces.d_m[:, :, None]
    return np.min(np.where(inside, dist, np.inf), axis=1, initial=np.inf)


def alpha_along_s(region, X, S_m) -> np.ndarray:
    """``alpha_many`` for many points of S per intruder: X (B, 2), S_m (B, K) -> (B, K).

    A convex R: straight lines. A non-convex R: the visibility pieces of each distinct row of X
    (rows that repeat an intruder share its pieces), so the cost in segment tests does not grow
    with K (``piece_work``).
    """
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    S = np.asarray(S_m, dtype=float).reshape(X.shape[0], -1)
    if region.is_convex:
        return alpha_many(region, X, S)
    ux, inv = np.unique(X, axis=0, return_inverse=True)
    pc = s_pieces(region, ux)
    inv = inv.reshape(-1)
    rows = Pieces(*(a[inv] for a in pc))
    return alpha_pieces(region, rows, S)


_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def u01(seed, stream: int, counter):
    """Counter-based uniform numbers in [0, 1): a pure function of (seed, stream, counter).

    SplitMix64 finaliser over the three integers, vectorised and broadcast.
    Scenario ``seed`` gets the same numbers whatever batch it is run in, which
    is what lets the batch and single simulators agree seed by seed.
    """
    seed = np.asarray(seed, dtype=np.int64).astype(np.uint64)
    counter = np.asarray(counter, dtype=np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        z = seed * _M1 + np.uint64(stream) * _M2 + counter * _M3 + _M1
        z = (z ^ (z >> np.uint64(30))) * _M2
        z = (z ^ (z >> np.uint64(27))) * _M3
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
