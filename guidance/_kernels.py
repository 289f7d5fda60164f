"""Batch helpers shared by the certified law, the attackers, the coordinated attackers and the simulators.

Private module. alpha for a batch of B scenarios at once (rows of a leading
axis B), as arc lengths of S, on top of the one shortest-path implementation
``Region.path_lengths``; and the counter-based random numbers that let the
batch and single simulators agree seed by seed. The margin kernel itself is
in ``margin.py``.

Notation as in DESIGN sec. 2: intruders at X (B, 2), alpha(x, P) the length
of the shortest path from x to P inside R.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "alpha_many",
    "alpha_ends",
    "u01",
]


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
