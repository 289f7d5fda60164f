"""Vectorised kernels shared by the certified law, the attackers and the batch simulator.

Private module: every function works on a batch of B independent scenarios at
once (arrays with a leading axis B) so that Monte Carlo studies need no Python
loop over scenarios. The single-scenario reference implementations live in
``margin.py`` / ``paper_law.py`` (exact, one scenario); the tests check that
these kernels agree with them.

Notation as in DESIGN sec. 2: boats at arc lengths C (B, n), intruders at
X (B, 2), k = V_R / V_I, g(P) = beta(P) - k * alpha(x, P).
"""

from __future__ import annotations

import numpy as np

from .errors import GuidanceError

__all__ = [
    "alpha_many",
    "alpha_ends",
    "margin_many",
    "u01",
]


def alpha_many(region, X, S_m):
    """alpha(x_b, F(s_bk)) for a batch: X (B, 2), S_m (B, K) -> (B, K).

    Straight-line distance for a convex R (eq. 11). For a non-convex R the exact
    shortest path through R's reflex vertices, on the visibility graph that
    ``Region`` built once (all segment tests are vectorised shapely calls).
    """
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    S_m = np.asarray(S_m, dtype=float)
    P = region.boundary.point_at(S_m)                                   # (B, K, 2)
    straight = np.hypot(P[..., 0] - X[:, None, 0], P[..., 1] - X[:, None, 1])
    if region.is_convex:
        return straight
    B, K = S_m.shape
    flatP = P.reshape(-1, 2)
    flatX = np.repeat(X, K, axis=0)
    direct = region.segments_inside(flatX, flatP).reshape(B, K)
    if direct.all():
        return straight
    nodes = region._nodes                                               # (m, 2)
    m = nodes.shape[0]
    if m == 0:
        return np.where(direct, straight, np.inf)
    # x -> every node: straight where visible, then along the graph
    vis_x = region.segments_inside(np.repeat(X, m, axis=0), np.tile(nodes, (B, 1))).reshape(B, m)
    dx = np.where(vis_x, np.hypot(nodes[None, :, 0] - X[:, None, 0], nodes[None, :, 1] - X[:, None, 1]), np.inf)
    via = np.min(dx[:, :, None] + region._node_dist[None, :, :], axis=1)   # (B, m)
    out = straight.copy()
    rows, cols = np.nonzero(~direct)
    tgt = P[rows, cols]                                                  # (Q, 2)
    seen = region.segments_inside(np.repeat(tgt, m, axis=0), np.tile(nodes, (tgt.shape[0], 1)))
    seen = seen.reshape(-1, m)
    leg = np.hypot(nodes[None, :, 0] - tgt[:, None, 0], nodes[None, :, 1] - tgt[:, None, 1])
    out[rows, cols] = np.min(np.where(seen, via[rows] + leg, np.inf), axis=1)
    return out


def alpha_ends(region, X):
    """(alpha(x, P1), alpha(x, P2)) for a batch X (B, 2) -> two arrays (B,)."""
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    L = region.boundary.length_m
    ends = np.broadcast_to(np.array([0.0, L]), (X.shape[0], 2))
    a = alpha_many(region, X, ends)
    return a[:, 0], a[:, 1]


def _candidates(region, C, X, k):
    """Arc lengths where g can reach its maximum over S (exact candidate set).

    With k <= 1, g is non-decreasing on every piece where beta rises (slope +1)
    and non-increasing where it falls, because alpha(x, F(s)) is 1-Lipschitz in
    s: its maximum sits at 0, L or a gap midpoint (eq. 16). With k > 1 and a
    convex R, g is concave on each piece between boats, midpoints and vertices
    of S (linear minus a Euclidean distance along a straight edge), so the
    maximum is at a piece end or at a stationary point
    s0 +- h / sqrt(k^2 - 1) of an edge (foot s0, height h): all are included.
    Extra candidates are harmless (g is evaluated at true points of S).
    """
    B, n = C.shape
    L = region.boundary.length_m
    parts = [np.zeros((B, 1)), 0.5 * (C[:, :-1] + C[:, 1:]), np.full((B, 1), L)]
    if k > 1.0:
        if not region.is_convex:
            raise GuidanceError(
                "batch escape margin with V_R > V_I needs a convex region "
                f"(got k = {k:.6g} and a non-convex R); use the single-scenario margin"
            )
        bd = region.boundary
        a = bd.vertices[:-1]                                             # (E, 2)
        rel = X[:, None, :] - a[None]                                    # (B, E, 2)
        along = np.einsum("bek,ek->be", rel, bd.edge_units)
        h = np.abs(rel[..., 0] * bd.edge_units[None, :, 1] - rel[..., 1] * bd.edge_units[None, :, 0])
        s0 = bd.vertex_s_m[None, :-1] + along
        off = h / np.sqrt(k * k - 1.0)
        lo = bd.vertex_s_m[None, :-1]
        hi = bd.vertex_s_m[None, 1:]
        parts += [C, np.broadcast_to(bd.vertex_s_m, (B, bd.vertex_s_m.size)),
                  np.clip(s0 - off, lo, hi), np.clip(s0 + off, lo, hi)]
    return np.concatenate(parts, axis=1)


def beta_many(C, S_m):
    """beta(P) = min_j |c_j - c(P)| for a batch: C (B, n), S_m (B, K) -> (B, K)."""
    return np.min(np.abs(S_m[:, :, None] - C[:, None, :]), axis=2)


def margin_many(region, C, X, k):
    """Escape margin W (eq. 10) and worst arc length for a batch, exact.

    Parameters
    ----------
    region : Region
    C : ndarray (B, n)
        Boat arc lengths, sorted along each row.
    X : ndarray (B, 2)
        Intruder positions.
    k : float
        V_R / V_I.

    Returns
    -------
    W_m, s_worst_m : ndarray (B,)
        Ties go to the smallest candidate index (P1 side first).
    """
    C = np.asarray(C, dtype=float)
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    S = _candidates(region, C, X, k)
    g = beta_many(C, S) - k * alpha_many(region, X, S)
    j = np.argmax(g, axis=1)
    rows = np.arange(S.shape[0])
    return g[rows, j], S[rows, j]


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
