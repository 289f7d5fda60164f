"""Several intruders at once: which intruder each boat answers (paper eq. 21-22, and ours).

One module, though long, because both rules share its input checks, the
``Assignment`` they return and ``team_velocity`` that turns either into
commands; our rule's planner (a small dynamic programme over contiguous
splits, ``_ours_core`` and its named steps) serves nothing else.

Two rules, both decentralised: every boat computes the WHOLE assignment from
the same shared inputs (all boats' arc lengths, every intruder track, the
previous assignment) with deterministic tie-breaks, so all boats agree
without talking about it. Each rule then gives every boat an along-S
velocity (``team_velocity``).

``assign_paper22`` -- the paper's decision rule (sec. 4.4, eq. 21-22)
    d_j = |x_j - P1| (intruders), l_i = |F(c_i) - P1| (boats; eq. 21).
    Boat 1 answers the intruder nearest P1, boat n the one farthest from P1,
    any other boat the intruder whose d_j is nearest its l_i (eq. 22); each
    boat then runs law (17) against its intruder.

    What the paper leaves open, and what we chose:

    * the distance in eq. 21: straight-line Euclidean distance to P1 for
      both intruders and boats (not the arc length of the boat, not the
      shortest path in R) -- DESIGN sec. 2;
    * ties (two intruders at the same distance, a boat equidistant from two
      d_j): the intruder with the smallest id wins;
    * n = 1: the single boat follows the "boat 1" rule;
    * which neighbours enter law (17): the sets H^j of the paper hold the
      H_i^{j-+} of the boats answering j, so we compute each boat's sides
      among the boats of ITS group only (the group guards all of S against
      its intruder; the group's first side starts at P1, its last ends at
      P2), with the paper's law (eq. 7/17, exact side maxima, optional
      boundary layer delta);
    * the order constraint (eq. 2) still binds the WHOLE team: a boat never
      moves into any neighbour closer than ``min_spacing_m`` whichever group
      that neighbour is in;
    * an intruder that has crossed S (intercepted or escaped) is dropped; with
      no live intruder every boat returns to the static barrier;
    * the rule can leave an intruder with no boat at all (a middle intruder
      when m >= 3 and no l_i is nearest its d_j): we keep that, it is the
      paper's rule.

``assign_ours`` -- contiguous groups on threat-point stretches
    Live intruders are ordered by their threat point a_j = a(x_j) along S
    (DESIGN sec. 3; ``guidance.certified.threat_point``). Intruder j (in that
    order) gets a contiguous group of n_j >= 1 boats and a stretch
    [t_{j-1}, t_j] of S (t_0 = 0, t_m = L). Inside its stretch the group runs
    the certified law on a sub-segment: boat r of the group (r = 1..n_j)
    holds

        c* = k a_j + (1 - k) b_r,   b_r = t_{j-1} + (2 r - 1) (t_j - t_{j-1}) / (2 n_j).

    For a point P of stretch j and ANY answered intruder j' this gives (DESIGN sec. 3
    algebra, |c(P) - a_j'| <= alpha(x_j', P))

        beta(P) - k alpha(x_j', P) <= B_j,
        B_j = (1 - k) l_j / (2 n_j) + k max(g_j(t_{j-1}), g_j(t_j)) + E_j + curv,

    where l_j = t_j - t_{j-1}; g_j(s) = |s - a_j| - min_j' |s - a_j'| >= 0
    measures how far a stretch reaches past the points that are nearer to
    another intruder's threat point (g_j is non-increasing then
    non-decreasing along S, so its max over a stretch is at an end);
    E_j = max over the group of |c_i - c_i*| is the group's formation
    error; curv is the curvature term of ``certificate`` (0 on a straight S).
    So the whole team's escape margin against every answered intruder at once is at
    most max_j B_j: that is the plan's certificate, ``bound_m``.

    The plan (group sizes and split points) minimises max_j B_j (planning
    with E_j reduced by k h_j, h_j the distance of intruder j to S: what the
    group closes while that intruder rushes straight at S; ``lookahead``): a small
    dynamic programme over the contiguous split of the sorted boats
    (O(m n^2) per split family). Split families (``splits``):

    * "proportional" (default): t_j = L times the share of boats before it,
      so every group guards L / n per boat and its sub-segment certificate
      is the single-intruder eps* = (1 - k) L / (2 n); the DP picks the group
      sizes, which places the splits between neighbouring threat points to
      the nearest multiple of L / n (the g_j term pushes them there). The
      splits move only when the sizes change, so between re-plans every
      target moves at most k |da/dt| <= V_R and the boats keep up: the
      formation error does not grow.
    * "voronoi": midpoints between neighbouring threat points (g_j = 0, the
      smallest static bound) -- but the splits then move with the intruders,
      the targets move faster than V_R and the boats lag.
    * "best": the smaller bound of the two, and of the previous plan's splits.

    "proportional" is the default although "best" has the smaller bound:
    the static bound B_j is conservative (its g_j term assumes no other group
    covers the stretch) and does not see the lag of moving splits, and in the
    multi-intruder study (``usv-intercept study multi``) "proportional"
    captures at least as many intruders. Ties: smaller max, then smaller sum
    of B_j, then the smaller left group.

    Hysteresis: the previous plan (same set of answered intruders) is kept
    unless the best plan's certificate is lower by more than
    ``hysteresis_m``; so boats do not flap between groups. Groups are
    attached to slots in threat-point order, not to intruder identities: when
    two threat points cross, the two groups swap intruders but every target
    moves continuously.

    A captured or escaped intruder (``live`` False) frees its group: the
    next plan is made for the intruders left. With more live intruders than
    boats, the n intruders nearest S (smallest distance to S, then smallest
    id) get one boat each and the rest are unanswered (no boat is free).
    With one live intruder the plan is one group on [0, L]: exactly
    ``certified_law``. With none, the boats hold the certified patrol
    formation about L / 2.

Everything here is pure numpy. The ``*_batch`` functions run B independent
scenarios at once (leading axis B) for Monte Carlo studies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ._kernels import alpha_along_s
from .certified import check_gain, curvature_term, formation_targets, threat_point
from .errors import GuidanceError, check_positive, check_speeds, speed_ratio
from .geometry import Region
from .team import TIE_TOL_M, order_constraint, sign_rule, static_barrier

__all__ = [
    "Assignment",
    "assign_paper22",
    "assign_ours",
    "assign_paper22_batch",
    "assign_ours_batch",
    "team_velocity",
    "team_velocity_batch",
    "boat_velocity",
    "RULES",
    "SPLITS",
]

#: assignment rules by name
RULES = ("paper22", "ours")
#: split-point families of ``assign_ours`` (see the module notes)
SPLITS = ("proportional", "voronoi", "best")

_TIE_M = TIE_TOL_M    # metres: equal distances / certificates within this are ties


@dataclass(frozen=True)
class Assignment:
    """Who answers whom, and (for ours) where each boat should be.

    Arrays have a leading batch axis B when made by a ``*_batch`` function,
    none otherwise. Boats are in rank order (the order of ``c``); intruders in
    the order given.

    Attributes
    ----------
    rule : str
        ``"paper22"`` or ``"ours"``.
    intruder : ndarray of int, (n,)
        Index (into the intruder array) of the intruder each boat answers;
        -1: none (no live intruder left for it).
    target_s_m : ndarray (n,)
        Ours: each boat's target arc length c* (metres). Paper-22: NaN.
    stretch_lo_m, stretch_hi_m : ndarray (n,)
        The stretch of S the boat's group guards (ours), or [0, L] for a
        paper-22 group (it guards all of S against its intruder); NaN for a
        boat with no intruder.
    group_size : ndarray of int, (m,)
        Boats answering each intruder (0 for a dead or unanswered one).
    bound_m : ndarray (m,)
        Ours: B_j, the certificate of intruder j's group (see the module
        notes; the team's certificate is the max). Paper-22: NaN.
    live : ndarray of bool, (m,)
        The live mask the assignment was made for.
    ids : ndarray of int, (m,)
        Intruder ids used for tie-breaks (default 0..m-1).
    """

    rule: str
    intruder: np.ndarray
    target_s_m: np.ndarray
    stretch_lo_m: np.ndarray
    stretch_hi_m: np.ndarray
    group_size: np.ndarray
    bound_m: np.ndarray
    live: np.ndarray
    ids: np.ndarray
    # plan state for the hysteresis of ``assign_ours`` (slot order = threat-point order;
    # matched to the next call through ``ids``)
    slot_intruder: np.ndarray = field(repr=False, default=None)   # (m,) intruder per slot, -1 unused
    slot_size: np.ndarray = field(repr=False, default=None)       # (m,) boats per slot
    slot_split_m: np.ndarray = field(repr=False, default=None)    # (m + 1,) t_0..t_q, NaN after q

    @property
    def team_bound_m(self):
        """max_j B_j (ours): the team's escape-margin certificate against all live intruders."""
        b = np.where(np.isnan(self.bound_m), -np.inf, self.bound_m)
        out = np.max(b, axis=-1) if b.shape[-1] else np.full(b.shape[:-1], -np.inf)
        return np.where(np.isfinite(out), out, np.nan)

    def row(self, b: int) -> "Assignment":
        """Scenario b of a batch assignment, as a single-scenario one."""
        def pick(a):
            return None if a is None else a[b]
        return Assignment(
            self.rule, self.intruder[b], self.target_s_m[b], self.stretch_lo_m[b],
            self.stretch_hi_m[b], self.group_size[b], self.bound_m[b], self.live[b], self.ids,
            pick(self.slot_intruder), pick(self.slot_size), pick(self.slot_split_m),
        )


# -- input checks -----------------------------------------------------------------
def _k(v_r, v_i) -> float:
    """k = min(V_R / V_I, 1) after checking both speeds."""
    return min(speed_ratio(v_r, v_i), 1.0)


def _inputs(region, c, xy, live, ids, *, batch: bool):
    if not isinstance(region, Region):
        raise GuidanceError(f"region: expected a guidance.Region, got {type(region).__name__}")
    C = np.asarray(c, dtype=float)
    X = np.asarray(xy, dtype=float)
    if not batch:
        C = C[None] if C.ndim == 1 else C
        X = X[None] if X.ndim == 2 else X
    if C.ndim != 2 or C.shape[1] < 1:
        raise GuidanceError(f"team: boat arc lengths must have shape {'(B, n)' if batch else '(n,)'}, got {np.shape(c)}")
    if X.ndim != 3 or X.shape[2] != 2 or X.shape[0] != C.shape[0]:
        raise GuidanceError(
            f"intruders: positions must have shape {'(B, m, 2)' if batch else '(m, 2)'} "
            f"matching the team, got {np.shape(xy)}"
        )
    if not np.isfinite(C).all():
        b, i = np.argwhere(~np.isfinite(C))[0]
        raise GuidanceError(f"team: arc length of boat {i} is not finite: {C[b, i]}")
    if np.any(np.diff(C, axis=1) < 0):
        b, i = np.argwhere(np.diff(C, axis=1) < 0)[0]
        raise GuidanceError(
            f"team: arc lengths must be sorted (eq. 2): boat {i + 1} at {C[b, i + 1]} m is before boat {i} at {C[b, i]} m"
        )
    L = region.boundary.length_m
    C = np.clip(C, 0.0, L)
    m = X.shape[1]
    if live is None:
        LV = np.isfinite(X).all(axis=2)
    else:
        LV = np.asarray(live, dtype=bool)
        LV = LV[None] if (not batch and LV.ndim == 1) else LV
        if LV.shape != X.shape[:2]:
            raise GuidanceError(f"live: mask must have shape {X.shape[:2] if batch else (m,)}, got {np.shape(live)}")
        LV = LV.copy()
    bad = LV & ~np.isfinite(X).all(axis=2)
    if bad.any():
        b, j = np.argwhere(bad)[0]
        raise GuidanceError(f"intruders: live intruder {j} has a non-finite position {X[b, j].tolist()}")
    if ids is None:
        I = np.arange(m)
    else:
        I = np.asarray(ids)
        if I.shape != (m,) or len(set(I.tolist())) != m:
            raise GuidanceError(f"ids: need {m} distinct intruder ids, got {ids!r}")
    X = np.where(LV[..., None], X, 0.0)
    return C, X, LV, I


# -- the paper's rule (eq. 21-22) -----------------------------------------------------
def _paper22_core(region, C, X, LV, ids):
    B, n = C.shape
    p1 = region.boundary.p1
    d = np.hypot(X[..., 0] - p1[0], X[..., 1] - p1[1])                  # (B, m) eq. 21
    boats_xy = region.boundary.point_at(C)
    l = np.hypot(boats_xy[..., 0] - p1[0], boats_xy[..., 1] - p1[1])   # (B, n) eq. 21
    by_id = np.argsort(ids, kind="stable")                              # ties -> smallest id
    d_id = d[:, by_id]
    live_id = LV[:, by_id]
    near = np.where(live_id, d_id, np.inf)
    far = np.where(live_id, d_id, -np.inf)
    diff = np.abs(l[:, :, None] - d_id[:, None, :])                    # (B, n, m)
    diff = np.where(live_id[:, None, :], diff, np.inf)
    # exact-tie tolerance: quantise so near-equal distances fall to the smaller id
    pick = np.argmin(_quantise(diff), axis=2)                           # 1 < i < n
    pick[:, 0] = np.argmin(_quantise(near), axis=1)                     # boat 1
    if n > 1:
        pick[:, -1] = np.argmax(-_quantise(-far), axis=1)               # boat n
    intr = by_id[pick]
    anyl = LV.any(axis=1)
    intr = np.where(anyl[:, None], intr, -1)
    return intr


def _quantise(a):
    """Round to the tie tolerance so distances equal within _TIE_M compare equal."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(a), np.round(a / _TIE_M) * _TIE_M, a)


def assign_paper22_batch(region, c, intruder_xy, *, live=None, ids=None) -> Assignment:
    """``assign_paper22`` for B scenarios: c (B, n), intruder_xy (B, m, 2), live (B, m)."""
    C, X, LV, I = _inputs(region, c, intruder_xy, live, ids, batch=True)
    return _paper22_assignment(region, C, LV, I, _paper22_core(region, C, X, LV, I))


def _paper22_assignment(region, C, LV, I, intr):
    B, n = C.shape
    m = LV.shape[1]
    L = region.boundary.length_m
    has = intr >= 0
    sizes = np.zeros((B, m), dtype=int)
    for j in range(m):
        sizes[:, j] = np.sum(intr == j, axis=1)
    nan = np.full((B, n), np.nan)
    return Assignment(
        "paper22", intr, nan, np.where(has, 0.0, np.nan), np.where(has, L, np.nan),
        sizes, np.full((B, m), np.nan), LV, I,
    )


def assign_paper22(region, c, intruder_xy, *, live=None, ids=None) -> Assignment:
    """The paper's decision rule (eq. 21-22): which intruder each boat answers.

    Parameters
    ----------
    region : Region
    c : array_like (n,)
        Boats' arc lengths (m), sorted (boat 1 nearest P1).
    intruder_xy : array_like (m, 2)
        Intruder positions (local metres); rows of a dead intruder may be NaN.
    live : array_like of bool (m,), optional
        Intruders still to be answered (default: the rows with finite
        positions). An intercepted or escaped intruder is not live.
    ids : array_like of int (m,), optional
        Stable intruder ids (e.g. MMSI) for tie-breaks, so boats that list the
        tracks in different orders still agree. Default 0..m-1.

    Returns
    -------
    Assignment
        ``rule="paper22"``; ``intruder[i]`` per boat; targets NaN. See the
        module notes for what the paper leaves open and what we chose.

    Examples
    --------
    Boat 1 takes the intruder nearest P1 even when another is nearer its own
    distance (eq. 22, i = 1):

    >>> from guidance import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> a = assign_paper22(r, [10, 30, 50, 70, 90], [[20, 60], [60, 10]])
    >>> a.intruder.tolist()
    [1, 1, 1, 0, 0]
    """
    C, X, LV, I = _inputs(region, c, intruder_xy, live, ids, batch=False)
    return _paper22_assignment(region, C, LV, I, _paper22_core(region, C, X, LV, I)).row(0)


# -- ours --------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def _pairs(n: int):
    """All contiguous boat ranges [s, e), 0 <= s < e <= n, with each boat's rank in them."""
    s_idx, e_idx = np.triu_indices(n + 1, k=1)
    size = (e_idx - s_idx).astype(float)
    i = np.arange(n)
    rank = i[None, :] - s_idx[:, None] + 1                              # (P, n)
    mask = (i[None, :] >= s_idx[:, None]) & (i[None, :] < e_idx[:, None])
    return s_idx, e_idx, size, rank.astype(float), mask


def _g(s, own_a, A):
    """g_j(s) = |s - a_j| - min_j' |s - a_j'| (>= 0): s (R, V), own_a (R, V), sorted A (R, q)."""
    own = np.abs(s - own_a)
    near = np.min(np.abs(s[..., None] - A[:, None, :]), axis=-1)
    return np.maximum(own - near, 0.0)


@lru_cache(maxsize=256)
def _valid(n: int, q: int):
    """(slot, pair) combinations that can occur when n boats form q contiguous groups >= 1.

    Slot j's range [s, e) needs s >= j and e <= n - (q - 1 - j); slot 0 starts
    at 0 and slot q - 1 ends at n. Returns (vj (V,), vp (V,), lookup (q, P))
    with lookup[j, p] the combination index (-1: impossible).
    """
    s_idx, e_idx, _, _, _ = _pairs(n)
    vj, vp = [], []
    for j in range(q):
        ok = (s_idx >= j) & (e_idx <= n - (q - 1 - j))
        if j == 0:
            ok &= s_idx == 0
        if j == q - 1:
            ok &= e_idx == n
        for p in np.flatnonzero(ok):
            vj.append(j)
            vp.append(int(p))
    lookup = np.full((q, s_idx.size), -1)
    lookup[vj, vp] = np.arange(len(vj))
    return np.array(vj), np.array(vp), lookup


def _costs(C, A, lo, hi, k, curv, reach=None):
    """Certificate B_j of every possible (slot j, boat range) for one split family.

    C (R, n) boats; A (R, q) sorted threat points; lo, hi broadcastable to
    (R, q, P): the stretch of slot j when it takes pair p. Returns
    (cost (R, q, P) with inf where impossible, targets (R, V, n) on the
    combinations of ``_valid``).
    """
    R, n = C.shape
    q = A.shape[1]
    _, _, size, rank, mask = _pairs(n)
    P = size.size
    vj, vp, _ = _valid(n, q)
    lo_v = np.broadcast_to(lo, (R, q, P))[:, vj, vp]                   # (R, V)
    hi_v = np.broadcast_to(hi, (R, q, P))[:, vj, vp]
    size_v = size[vp]
    width = hi_v - lo_v
    a_v = A[:, vj]
    T = (k * a_v + (1.0 - k) * lo_v)[..., None] + \
        ((1.0 - k) * width / (2.0 * size_v))[..., None] * (2.0 * rank[vp] - 1.0)   # (R, V, n)
    err = (np.abs(C[:, None, :] - T) * mask[vp]).max(axis=-1)                      # E_j
    if reach is not None:
        err = np.maximum(err - reach[:, vj], 0.0)
    pen = k * np.maximum(_g(lo_v, a_v, A), _g(hi_v, a_v, A))
    cost_v = (1.0 - k) * width / (2.0 * size_v) + pen + err + curv
    cost = np.full((R, q, P), np.inf)
    cost[:, vj, vp] = np.where(np.isnan(cost_v), np.inf, cost_v)
    return cost, T


def _dp(cost, n):
    """min over contiguous splits of max_j cost[j, pair]; ties -> smaller sum, smaller left group.

    cost (R, q, P). Returns (value (R,), key (R,), ends (R, q) : e_j of each slot).
    """
    R, q, P = cost.shape
    s_idx, e_idx, _, _, _ = _pairs(n)
    full = np.full((R, q, n + 1, n + 1), np.inf)
    full[:, :, s_idx, e_idx] = cost
    fmax = full[:, 0, 0, :]                                               # (R, n+1)
    fsum = np.where(np.isfinite(fmax), fmax, np.inf)
    back = []
    for j in range(1, q):
        mx = np.maximum(fmax[:, :, None], full[:, j])                      # (R, s, e)
        sm = fsum[:, :, None] + full[:, j]
        key = _quantise(mx) + 1e-6 * np.where(np.isfinite(sm), sm, 0.0)
        key = np.where(np.isfinite(mx), key, np.inf)
        arg = np.argmin(key, axis=1)                                       # (R, e): first = smaller s
        fmax = np.take_along_axis(mx, arg[:, None, :], axis=1)[:, 0]
        fsum = np.take_along_axis(sm, arg[:, None, :], axis=1)[:, 0]
        back.append(arg)
    ends = np.empty((R, q), dtype=int)
    e = np.full(R, n)
    ends[:, q - 1] = e
    rows = np.arange(R)
    for j in range(q - 1, 0, -1):
        e = back[j - 1][rows, e]
        ends[:, j - 1] = e
    return fmax[:, n], fsum[:, n], ends


def _pair_index(n, s, e):
    """Index into _pairs(n) of the range [s, e)."""
    # triu_indices(n+1, 1) enumerates rows s in order; row s holds e = s+1..n
    return s * (n + 1) - s * (s + 1) // 2 + (e - s - 1)


class _Slots(NamedTuple):
    """The q answered intruders of R rows, in slot (threat-point) order."""

    order: np.ndarray            # (R, q) intruder index of each slot
    a_m: np.ndarray              # (R, q) their threat points, sorted
    reach_m: np.ndarray | None   # (R, q) k h_j, the look-ahead reduction of E_j; None: off


class _SplitFamily(NamedTuple):
    """One family of split points: the stretch [lo, hi] of slot j when it takes boat range p."""

    kind: str                    # "held" (the previous plan's splits), "voronoi" or "proportional"
    lo_m: np.ndarray             # broadcastable to (R, q, P)
    hi_m: np.ndarray


class _Priced(NamedTuple):
    """A split family with the certificate of every (slot, boat range) it allows."""

    cost: np.ndarray             # (R, q, P), inf where impossible
    targets: np.ndarray          # (R, V, n) targets on the combinations of ``_valid``
    lo_m: np.ndarray             # (R, q, P)
    hi_m: np.ndarray             # (R, q, P)


class _Plan(NamedTuple):
    """A chosen contiguous split: the boat range of every slot and the family it came from."""

    value: np.ndarray            # (R,) max_j B_j (planning costs)
    total: np.ndarray            # (R,) sum_j B_j (the tie-break)
    ends: np.ndarray             # (R, q) e_j: slot j holds boats [e_{j-1}, e_j)
    priced: _Priced


class _HeldPlan(NamedTuple):
    """The previous plan, where it was made for the same answered intruders."""

    ok: np.ndarray               # (R,) the previous plan applies to this row
    split_m: np.ndarray          # (R, q + 1) its split points (NaN where not ok)
    size: np.ndarray             # (R, m_prev) its boats per slot


def _empty_ours(B: int, n: int, m: int, live, ids) -> Assignment:
    """An "ours" Assignment of B rows with no boat assigned yet; ``_write_plan`` fills its arrays."""
    return Assignment("ours", np.full((B, n), -1), np.full((B, n), np.nan), np.full((B, n), np.nan),
                      np.full((B, n), np.nan), np.zeros((B, m), dtype=int), np.full((B, m), np.nan),
                      live, ids, np.full((B, m), -1), np.zeros((B, m), dtype=int),
                      np.full((B, m + 1), np.nan))


def _ours_core(region, C, X, LV, ids, k, curv, previous, hysteresis_m, lookahead=True,
               splits="proportional"):
    """Assign B rows: rows with the same number q of answered intruders are planned together."""
    B, n = C.shape
    m = X.shape[1]
    L = region.boundary.length_m
    a_all = np.where(LV, threat_point(region, X), np.nan)             # (B, m)
    answered = _answered(region, X, LV, ids, n)
    q_row = answered.sum(axis=1)
    out = _empty_ours(B, n, m, LV, ids)
    # no live intruder: the certified patrol formation about L / 2
    out.target_s_m[q_row == 0] = formation_targets(L, n, k, 0.5 * L)
    rank_id = np.empty(m, dtype=int)
    rank_id[np.argsort(ids, kind="stable")] = np.arange(m)
    prev = _previous_slots(previous, B)
    for q in range(1, min(m, n) + 1):
        rows = np.flatnonzero(q_row == q)
        if rows.size == 0:
            continue
        slots = _slots(region, X[rows], a_all[rows], answered[rows], rank_id, q, k, lookahead)
        held = _held_plan(prev, rows, slots.order, ids, q)
        families = _split_families(slots.a_m, held, n, L)
        plan, held_priced = _best_plan(C[rows], slots, families, k, curv, n, splits)
        if held is not None and held.ok.any():
            plan = _keep_held(plan, held, held_priced, n, q, hysteresis_m)
        _write_plan(out, rows, C[rows], slots, plan, k, curv, n, q)
    return out


def _answered(region, X, LV, ids, n):
    """(B, m) live intruders that get boats: all, or with more than n the n nearest S (then smallest id)."""
    answered = LV.copy()
    over = LV.sum(axis=1) > n
    if over.any():
        dist = region.boundary.project(X)[1]
        by_id = np.argsort(ids, kind="stable")
        for b in np.flatnonzero(over):
            live_j = [j for j in by_id if LV[b, j]]
            live_j.sort(key=lambda j: (_quantise(dist[b, j]), int(np.flatnonzero(by_id == j)[0])))
            answered[b] = False
            answered[b, live_j[:n]] = True
    return answered


def _slots(region, X, a_all, answered, rank_id, q, k, lookahead) -> _Slots:
    """Slot order of R rows with q answered intruders each: threat point, then id."""
    key_a = np.where(answered, _quantise(a_all), np.inf)
    order = np.lexsort((np.broadcast_to(rank_id, key_a.shape), key_a), axis=1)[:, :q]   # (R, q)
    a_sorted = np.take_along_axis(a_all, order, axis=1)
    reach = None
    if lookahead:
        hgt = region.boundary.project(np.take_along_axis(X, order[..., None], axis=1))[1]
        reach = k * hgt
    return _Slots(order, a_sorted, reach)


def _previous_slots(previous, B):
    """The previous plan's (ids, split points, slot intruders, slot sizes) per row; None if none."""
    if previous is None or previous.rule != "ours" or previous.slot_split_m is None:
        return None
    # matched by intruder ids, so a track list that changed order or length between steps is fine
    pids = np.asarray(previous.ids, dtype=float).reshape(-1)
    mp = pids.size
    ps = np.asarray(previous.slot_split_m, dtype=float).reshape(-1, mp + 1)
    pi = np.asarray(previous.slot_intruder).reshape(-1, mp)
    pz = np.asarray(previous.slot_size).reshape(-1, mp)
    if ps.shape[0] == 1 and B > 1:
        ps, pi, pz = (np.repeat(v, B, axis=0) for v in (ps, pi, pz))
    if ps.shape[0] != B:
        return None
    return pids, ps, pi, pz


def _held_plan(prev, rows, order, ids, q) -> _HeldPlan | None:
    """The previous plan for these rows, valid where it answered the same set of intruders."""
    if prev is None:
        return None
    pids, ps, pi, pz = prev
    if pids.size < q:
        return None
    ps, pi, pz = ps[rows], pi[rows], pz[rows]
    pid = np.sort(np.where(pi >= 0, pids[np.clip(pi, 0, None)], np.inf), axis=1)[:, :q]
    cid = np.sort(np.asarray(ids, dtype=float)[order], axis=1)
    ok = (np.sum(pi >= 0, axis=1) == q) & np.all(pid == cid, axis=1)
    return _HeldPlan(ok, np.where(ok[:, None], ps[:, : q + 1], np.nan), pz)


def _split_families(a_sorted, held, n, L) -> list:
    """The split families a plan may use, in tie-break priority: held, voronoi, proportional."""
    R, q = a_sorted.shape
    s_idx, e_idx, _, _, _ = _pairs(n)
    families = []
    if held is not None:
        families.append(_SplitFamily("held", held.split_m[:, :q, None], held.split_m[:, 1:, None]))
    mid = 0.5 * (a_sorted[:, :-1] + a_sorted[:, 1:])
    vsplit = np.concatenate([np.zeros((R, 1)), mid, np.full((R, 1), L)], axis=1)
    families.append(_SplitFamily("voronoi", vsplit[:, :q, None], vsplit[:, 1:, None]))
    families.append(_SplitFamily("proportional", (L * s_idx / n)[None, None, :],
                                 (L * e_idx / n)[None, None, :]))
    return families


def _best_plan(C, slots, families, k, curv, n, splits):
    """The plan of least max_j B_j over the allowed families; also the held family priced (or None).

    A family later in ``families`` replaces an earlier one only where it is
    strictly better (smaller max, then smaller sum). The held family enters
    the contest only with ``splits="best"``; otherwise it is priced for the
    hysteresis alone.
    """
    R, q = slots.a_m.shape
    P = _pairs(n)[0].size
    best = None
    held_priced = None
    for fam in families:
        if fam.kind != "held" and splits != "best" and fam.kind != splits:
            continue
        cost, T = _costs(C, slots.a_m, fam.lo_m, fam.hi_m, k, curv, slots.reach_m)
        priced = _Priced(np.where(np.isnan(cost), np.inf, cost), T,
                         np.broadcast_to(fam.lo_m, (R, q, P)), np.broadcast_to(fam.hi_m, (R, q, P)))
        if fam.kind == "held":
            held_priced = priced
            if splits != "best":
                continue
        val, tot, ends = _dp(priced.cost, n)
        cand = _Plan(val, tot, ends, priced)
        best = cand if best is None else _better_of(best, cand)
    return best, held_priced


def _better_of(best: _Plan, cand: _Plan) -> _Plan:
    """Row by row, ``cand`` where it is strictly better than ``best`` (max, then sum), else ``best``."""
    better = (_quantise(cand.value) < _quantise(best.value)) | (
        (_quantise(cand.value) == _quantise(best.value)) & (cand.total < best.total - 1e-6))

    def pick(cv, bv):
        return np.where(better.reshape((-1,) + (1,) * (bv.ndim - 1)), cv, bv)

    return _Plan(pick(cand.value, best.value), pick(cand.total, best.total), pick(cand.ends, best.ends),
                 _Priced(*(pick(cv, bv) for cv, bv in zip(cand.priced, best.priced))))


def _keep_held(plan: _Plan, held: _HeldPlan, held_priced: _Priced, n, q, hysteresis_m) -> _Plan:
    """Hysteresis: keep the previous sizes on the held splits unless the best plan is clearly better."""
    pz_q = held.size[:, :q]
    pends = np.cumsum(pz_q, axis=1)
    pstarts = pends - pz_q
    ok_sizes = held.ok & (pends[:, -1] == n) & np.all(pz_q >= 1, axis=1)
    pends_c = np.where(ok_sizes[:, None], pends, np.arange(1, q + 1)[None, :])
    pstarts_c = np.where(ok_sizes[:, None], pstarts, np.arange(q)[None, :])
    pidx = _pair_index(n, pstarts_c, pends_c)                        # (R, q)
    pval = np.max(np.take_along_axis(held_priced.cost, pidx[:, :, None], axis=2)[:, :, 0], axis=1)
    keep = ok_sizes & ~(plan.value < pval - hysteresis_m)
    if not keep.any():
        return plan
    k2, k3 = keep[:, None], keep[:, None, None]
    hp, bp = held_priced, plan.priced
    return _Plan(plan.value, plan.total, np.where(k2, pends_c, plan.ends),
                 _Priced(np.where(k3, hp.cost, bp.cost), np.where(k3, hp.targets, bp.targets),
                         np.where(k3, hp.lo_m, bp.lo_m), np.where(k3, hp.hi_m, bp.hi_m)))


def _write_plan(out: Assignment, rows, C, slots: _Slots, plan: _Plan, k, curv, n, q) -> None:
    """Each boat's intruder, target and stretch, and each slot's certificate (without the look-ahead)."""
    R = rows.size
    m = out.bound_m.shape[1]
    ends = plan.ends
    starts = np.concatenate([np.zeros((R, 1), dtype=int), ends[:, :-1]], axis=1)
    pidx = _pair_index(n, starts, ends)                                 # (R, q)
    rr = np.arange(R)[:, None]
    jj = np.arange(q)[None, :]
    slot_lo = plan.priced.lo_m[rr, jj, pidx]
    slot_hi = plan.priced.hi_m[rr, jj, pidx]
    slot_T = plan.priced.targets[rr, _valid(n, q)[2][jj, pidx]]         # (R, q, n)
    boat = np.arange(n)[None, None, :]
    member = (boat >= starts[:, :, None]) & (boat < ends[:, :, None])   # (R, q, n)
    a_sorted = slots.a_m
    err = np.where(member, np.abs(C[:, None, :] - slot_T), 0.0).max(axis=-1)
    pen = k * np.maximum(_g(slot_lo, a_sorted, a_sorted), _g(slot_hi, a_sorted, a_sorted))
    slot_cost = (1.0 - k) * (slot_hi - slot_lo) / (2.0 * (ends - starts)) + pen + err + curv
    slot_of_boat = np.argmax(member, axis=1)                            # (R, n)
    out.intruder[rows] = slots.order[rr, slot_of_boat]
    out.target_s_m[rows] = slot_T[rr, slot_of_boat, np.arange(n)[None, :]]
    out.stretch_lo_m[rows] = slot_lo[rr, slot_of_boat]
    out.stretch_hi_m[rows] = slot_hi[rr, slot_of_boat]
    bsub = np.full((R, m), np.nan)
    zsub = np.zeros((R, m), dtype=int)
    np.put_along_axis(bsub, slots.order, slot_cost, axis=1)
    np.put_along_axis(zsub, slots.order, ends - starts, axis=1)
    out.bound_m[rows] = bsub
    out.group_size[rows] = zsub
    out.slot_intruder[rows, :q] = slots.order
    out.slot_size[rows, :q] = ends - starts
    out.slot_split_m[rows, : q + 1] = np.concatenate([slot_lo, slot_hi[:, -1:]], axis=1)


def _hysteresis(region, n, k, hysteresis_m):
    if hysteresis_m is None:
        return 0.25 * (1.0 - k) * region.boundary.length_m / (2.0 * n) + 1e-6
    h = float(hysteresis_m)
    if not (math.isfinite(h) and h >= 0):
        raise GuidanceError(f"hysteresis_m: must be finite and >= 0, got {hysteresis_m!r}")
    return h


def _plan_gain(v_r, v_i, gain) -> float:
    """The groups' gain: k' in [0, k] (the dynamic certificate's, ``guidance.certified``), or k."""
    return check_gain(v_r, v_i, gain)


def _with_lag(out: Assignment, lag_m) -> Assignment:
    """Each group's certificate B_j plus the hull's tracking lag (a constant: it does not size groups)."""
    lag_m = float(lag_m)
    if not (math.isfinite(lag_m) and lag_m >= 0):
        raise GuidanceError(f"lag_m: must be finite and >= 0 (got {lag_m!r})")
    if lag_m:
        out.bound_m[...] = out.bound_m + lag_m
    return out


def assign_ours_batch(region, c, intruder_xy, v_r, v_i, *, live=None, ids=None,
                      previous=None, hysteresis_m=None, lookahead=True,
                      splits="proportional", gain=None, lag_m=0.0) -> Assignment:
    """``assign_ours`` for B scenarios: c (B, n), intruder_xy (B, m, 2), live (B, m)."""
    k = _plan_gain(v_r, v_i, gain)
    _check_splits(splits)
    C, X, LV, I = _inputs(region, c, intruder_xy, live, ids, batch=True)
    h = _hysteresis(region, C.shape[1], k, hysteresis_m)
    return _with_lag(_ours_core(region, C, X, LV, I, k, curvature_term(region, k), previous, h, lookahead,
                                splits), lag_m)


def _check_splits(splits):
    if splits not in SPLITS:
        raise GuidanceError(f"splits: unknown {splits!r} (choose from {', '.join(SPLITS)})")


def assign_ours(region, c, intruder_xy, v_r, v_i, *, live=None, ids=None,
                previous=None, hysteresis_m=None, lookahead=True,
                splits="proportional", gain=None, lag_m=0.0) -> Assignment:
    """Our assignment: contiguous groups on threat-point stretches (module notes).

    Parameters
    ----------
    region : Region
    c : array_like (n,)
        Boats' arc lengths (m), sorted.
    intruder_xy : array_like (m, 2)
        Intruder positions (local metres); rows of a dead intruder may be NaN.
    v_r, v_i : float
        Maximum speeds (m/s); k = min(v_r / v_i, 1).
    live : array_like of bool (m,), optional
        Intruders still to be answered (default: rows with finite positions).
    ids : array_like of int (m,), optional
        Stable intruder ids for tie-breaks (default 0..m-1).
    previous : Assignment, optional
        What this function returned at the last step (for the hysteresis).
    hysteresis_m : float, optional
        Keep the previous plan unless the best one's certificate is lower by
        more than this (metres). Default 25 % of (1 - k) L / (2 n): jitter of a
        track then does not flip between two near-equal plans.
    lookahead : bool
        Plan with each group's formation error E_j reduced by k h_j (h_j:
        intruder j's distance to S), what the group closes while intruder j
        rushes straight at S; ``bound_m`` never uses it. Default True.
    splits : {"proportional", "voronoi", "best"}
        Split-point family the plan may use (module notes). Default
        "proportional": it keeps the stretches still (module notes).
    gain : float, optional
        k' of the tuned family for every group (``guidance.certified.
        gains_by_team_size``: the hull's dynamic certificate); None: k.
    lag_m : float
        The hull's tracking lag and latency at that gain, added to every B_j:
        a constant, so it does not change the plan, only its certificate.

    Returns
    -------
    Assignment
        ``rule="ours"``: per boat its intruder, target c* and stretch; per
        intruder its group size and certificate B_j.

    Examples
    --------
    One intruder: one group on [0, L], the certified formation.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
    >>> a = assign_ours(r, [10, 30, 50, 70, 90], [[50, 40]], 3.0, 6.0)
    >>> a.target_s_m.tolist(), a.intruder.tolist()
    ([30.0, 40.0, 50.0, 60.0, 70.0], [0, 0, 0, 0, 0])
    """
    k = _plan_gain(v_r, v_i, gain)
    C, X, LV, I = _inputs(region, c, intruder_xy, live, ids, batch=False)
    h = _hysteresis(region, C.shape[1], k, hysteresis_m)
    _check_splits(splits)
    return _with_lag(_ours_core(region, C, X, LV, I, k, curvature_term(region, k), previous, h,
                                lookahead, splits), lag_m).row(0)


# -- velocities ---------------------------------------------------------------------------
def _group_sides(region, C, X, intr, k):
    """H_i^- and H_i^+ (eq. 16) of each boat among the boats of its own group (k <= 1)."""
    B, n = C.shape
    L = region.boundary.length_m
    idx = np.arange(n)
    lo = np.zeros((B, n))
    hi = np.full((B, n), L)
    for j in np.unique(intr[intr >= 0]):
        mem = intr == j
        prev = np.maximum.accumulate(np.where(mem, idx, -1), axis=1)
        prev = np.concatenate([np.full((B, 1), -1), prev[:, :-1]], axis=1)
        nxt = np.minimum.accumulate(np.where(mem, idx, n)[:, ::-1], axis=1)[:, ::-1]
        nxt = np.concatenate([nxt[:, 1:], np.full((B, 1), n)], axis=1)
        c_prev = np.take_along_axis(C, np.clip(prev, 0, n - 1), axis=1)
        c_next = np.take_along_axis(C, np.clip(nxt, 0, n - 1), axis=1)
        lo = np.where(mem, np.where(prev >= 0, 0.5 * (c_prev + C), 0.0), lo)
        hi = np.where(mem, np.where(nxt < n, 0.5 * (c_next + C), L), hi)
    xj = np.take_along_axis(X, np.clip(intr, 0, None)[..., None], axis=1)   # (B, n, 2)
    pts = region.boundary.point_at(np.stack([lo, hi], axis=-1))             # (B, n, 2, 2)
    if region.is_convex:
        al = np.hypot(pts[..., 0] - xj[:, :, None, 0], pts[..., 1] - xj[:, :, None, 1])
    else:
        al = alpha_along_s(region, xj.reshape(-1, 2), np.stack([lo, hi], axis=-1).reshape(-1, 2)).reshape(B, n, 2)
    h_minus = (C - lo) - k * al[..., 0]
    h_plus = (hi - C) - k * al[..., 1]
    return h_minus, h_plus


def _paper_group_velocity(region, C, X, intr, v_r, v_i, delta_m):
    k = v_r / v_i
    B, n = C.shape
    if k <= 1.0:
        h_minus, h_plus = _group_sides(region, C, X, intr, k)
    else:   # exact side maxima of the paper's own code, group by group (slow path)
        from .margin import side_maxima
        h_minus = np.zeros((B, n))
        h_plus = np.zeros((B, n))
        for b in range(B):
            for j in np.unique(intr[b][intr[b] >= 0]):
                mem = np.flatnonzero(intr[b] == j)
                mm, mp = side_maxima(region, C[b, mem], X[b, j], v_r, v_i)
                h_minus[b, mem] = mm
                h_plus[b, mem] = mp
    return sign_rule(h_minus, h_plus, v_r, delta_m)


def team_velocity_batch(region, c, intruder_xy, v_r, v_i, assignment, *, dt,
                        delta_m=0.0, min_spacing_m=0.0):
    """``team_velocity`` for B scenarios at once: c (B, n), intruder_xy (B, m, 2) -> (B, n)."""
    vr, _ = check_speeds(v_r, v_i)
    dt = check_positive(dt, "dt", "team_velocity")
    C = np.asarray(c, dtype=float)
    X = np.nan_to_num(np.asarray(intruder_xy, dtype=float))
    L = region.boundary.length_m
    n = C.shape[1]
    intr = np.asarray(assignment.intruder).reshape(C.shape)
    if assignment.rule == "ours":
        T = np.asarray(assignment.target_s_m).reshape(C.shape)
        u = np.clip((T - C) / dt, -vr, vr)
        # targets are ordered and the step is monotone: no crossing; spacing only if asked
        return order_constraint(C, u, float(min_spacing_m), L) if min_spacing_m > 0 else u
    elif assignment.rule == "paper22":
        u = _paper_group_velocity(region, C, X, intr, vr, float(v_i), float(delta_m))
        # no intruder: back to the static barrier (the paper law's patrol posture)
        u = np.where(intr >= 0, u, np.clip((static_barrier(L, n) - C) / dt, -vr, vr))
    else:
        raise GuidanceError(f"assignment.rule: unknown rule {assignment.rule!r} (choose from {', '.join(RULES)})")
    return order_constraint(C, u, float(min_spacing_m), L)


def team_velocity(region, c, intruder_xy, v_r, v_i, assignment, *, dt,
                  delta_m=0.0, min_spacing_m=0.0):
    """Along-S velocity (m/s) of every boat under an assignment.

    Ours: each boat moves toward its target c* at most V_R, reaching it within
    the step when it can (the certified law on its group's stretch). Paper-22:
    law (17) against the boat's intruder with sides among its group (boundary
    layer ``delta_m``, 0 = the paper's sign law); a boat with no intruder
    returns to the static barrier; the order constraint (eq. 2) of
    ``paper_law`` over the whole team. Ours never crosses boats (ordered
    targets, monotone step); with ``min_spacing_m > 0`` it gets the same
    spacing rule. With one intruder these are exactly ``paper_law`` and
    ``certified_law``.

    Parameters
    ----------
    region : Region
    c : array_like (n,)
    intruder_xy : array_like (m, 2)
    v_r, v_i : float
    assignment : Assignment
        From ``assign_ours`` or ``assign_paper22`` for the same inputs.
    dt : float
        Control step (s).

    Returns
    -------
    ndarray (n,), |u_i| <= v_r.
    """
    C = np.asarray(c, dtype=float)[None]
    X = np.asarray(intruder_xy, dtype=float)[None]
    a = assignment
    one = Assignment(a.rule, np.asarray(a.intruder)[None], np.asarray(a.target_s_m)[None],
                     a.stretch_lo_m, a.stretch_hi_m, a.group_size, a.bound_m, a.live, a.ids)
    return team_velocity_batch(region, C, X, v_r, v_i, one, dt=dt, delta_m=delta_m,
                               min_spacing_m=min_spacing_m)[0]


def boat_velocity(region, c, intruder_xy, v_r, v_i, assignment, rank, *, dt,
                  delta_m=0.0, min_spacing_m=0.0) -> float:
    """One boat's along-S velocity (for the per-boat daemon): ``team_velocity(...)[rank]``.

    ``rank`` is the boat's 0-based index in the sorted ``c``.
    """
    n = np.asarray(c).shape[0]
    if not (0 <= int(rank) < n):
        raise GuidanceError(f"rank: must be in 0..{n - 1}, got {rank!r}")
    return float(team_velocity(region, c, intruder_xy, v_r, v_i, assignment, dt=dt,
                               delta_m=delta_m, min_spacing_m=min_spacing_m)[int(rank)])
