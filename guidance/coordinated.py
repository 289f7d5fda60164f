"""Attackers for several intruders at once (batched): the single suite, and coordinated teams.

A team attacker moves m intruders in each of B scenarios:

    velocity_batch(t_s, X, live, C) -> V

with X (B, m, 2) intruder positions, live (B, m) (an intruder that has
crossed S is no longer live: its velocity is ignored), C (B, n) the boats'
arc lengths, V (B, m, 2) m/s. Every intruder moves at most V_I and, in a
convex R, stays in R (it aims at points of S or of R).

``make_team_attacker(name, region, v_i, eps_m, seeds, m, *, v_r, dt_s, **params)``:

independent suite: "straight", "greedy", "slide", "feint", "waypoints", "random"
    Each intruder runs the single-intruder policy of ``guidance.attackers``
    against the whole team, unaware of the others (intruder j of scenario b
    uses seed ``seeds[b] + 7919 j``, as ``guidance.sim.simulate`` does).
    ``waypoints`` takes ``waypoints`` = one list of [x, y] per intruder.

"spread" (coordinated)
    The intruders aim at DIFFERENT gaps of the team. The candidate gaps are
    the points where the boats' coverage is thinnest: P1, the midpoints
    between consecutive boats, P2 (the outer ends of the sides, eq. 16). At
    every step the live intruders take distinct candidates maximising the
    smallest danger g_j = beta - k alpha(x_j, .) among them (ties: larger sum,
    then the first permutation), and head straight for them. Against a rule
    that sends the whole team after one intruder this leaves the others an
    open gap; against groups it loads every group at once.

"converge_split" (coordinated)
    Phase 1: all live intruders drive to one rendezvous point at height
    ``standoff_fraction`` (default 0.35) of their mean starting distance
    from S, above the middle of their threat points, and wait there for
    each other (at most ``wait_s``, default 30 s, after the first one
    arrives). Phase 2: they split: the intruder that is j-th by threat point
    takes the j-th of m equal sectors of S and re-aims every step at the
    most dangerous point of its sector (a dense sample of ``samples``
    points, default 101, plus the sector's gap points). Bunching first fools
    a rule that assigns by distance (everyone looks alike), then the split
    asks the team to cover m far-apart points at once.

The coordinated policies need a convex R (straight paths); for a non-convex
R they raise GuidanceError.
"""

from __future__ import annotations

import itertools

import numpy as np

from ._kernels import alpha_many
from .attackers import ATTACKERS, make_attacker
from .errors import GuidanceError, check_positive, check_speeds

__all__ = ["TEAM_ATTACKERS", "COORDINATED", "make_team_attacker", "TeamAttacker"]

#: coordinated team policies
COORDINATED = ("spread", "converge_split")
#: every team policy: the independent suite then the coordinated ones
TEAM_ATTACKERS = tuple(ATTACKERS) + COORDINATED

_SEED_STRIDE = 7919


class TeamAttacker:
    """Base: m intruders in each of B scenarios (see the module docstring)."""

    name = "?"
    PARAMS: dict[str, object] = {}

    def __init__(self, region, v_i, eps_m, seeds, m, *, v_r, dt_s, **params):
        v_r, v_i = check_speeds(v_r, v_i, f"attacker {self.name!r}")
        dt_s = check_positive(dt_s, "dt_s", f"attacker {self.name!r}")
        unknown = sorted(set(params) - set(self.PARAMS))
        if unknown:
            acc = ", ".join(sorted(self.PARAMS)) or "none"
            raise GuidanceError(f"attacker {self.name!r}: unknown parameter {unknown[0]!r} (accepted: {acc})")
        if int(m) < 1:
            raise GuidanceError(f"attacker {self.name!r}: needs m >= 1 intruders (got {m!r})")
        self.region = region
        self.v_i = v_i
        self.v_r = v_r
        self.k = v_r / v_i
        self.eps_m = float(eps_m)
        self.dt_s = dt_s
        self.m = int(m)
        self.seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
        self.params = {**self.PARAMS, **params}
        self._init()

    def _init(self):
        pass

    def velocity_batch(self, t_s, X, live, C):
        raise NotImplementedError

    # helpers
    def _toward(self, X, T):
        D = T - X
        d = np.hypot(D[..., 0], D[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            U = np.where(d[..., None] > 0, D / d[..., None], 0.0)
        # keep full speed: an aim point on S is crossed, not approached
        return U * self.v_i


class Independent(TeamAttacker):
    """Each intruder runs one single-intruder policy of guidance.attackers."""

    PARAMS = {"waypoints": None, "standoff_m": None, "first": None, "switch_t_s": None,
              "switch_fraction": None, "hold_s": None, "drift": None}

    def _init(self):
        p = {k: v for k, v in self.params.items() if v is not None}
        wps = p.pop("waypoints", None)
        self.pols = []
        for j in range(self.m):
            pj = dict(p)
            if self.name == "waypoints":
                if wps is None or len(wps) != self.m:
                    raise GuidanceError(
                        f"attacker 'waypoints': needs one waypoint list per intruder ({self.m}), got "
                        f"{0 if wps is None else len(wps)}")
                pj["waypoints"] = wps[j]
            self.pols.append(make_attacker(self.name, self.region, self.v_i, self.eps_m,
                                           self.seeds + _SEED_STRIDE * j, v_r=self.v_r,
                                           dt_s=self.dt_s, **pj))

    def velocity_batch(self, t_s, X, live, C):
        V = np.zeros_like(X)
        for j, pol in enumerate(self.pols):
            if live[:, j].any():
                V[:, j] = pol.velocity_batch(t_s, X[:, j], C)
        return np.where(live[..., None], V, 0.0)


def _gap_points(C, L):
    """P1, midpoints between consecutive boats, P2: (B, n + 1)."""
    B = C.shape[0]
    return np.concatenate([np.zeros((B, 1)), 0.5 * (C[:, 1:] + C[:, :-1]), np.full((B, 1), L)], axis=1)


def _danger(region, C, X, S, k, points=None):
    """g_j(s) = beta(s) - k alpha(x_j, s): X (B, m, 2), S (B, K) -> (B, m, K).

    ``points``: F(S) when the caller has it (B or 1, K, 2); convex R only.
    """
    B, m, _ = X.shape
    beta = np.min(np.abs(S[:, :, None] - C[:, None, :]), axis=2)           # (B, K)
    if region.is_convex:
        P = region.boundary.point_at(S) if points is None else points
        al = np.hypot(P[:, None, :, 0] - X[:, :, None, 0], P[:, None, :, 1] - X[:, :, None, 1])
    else:
        al = alpha_many(region, X.reshape(-1, 2), np.repeat(S, m, axis=0)).reshape(B, m, -1)
    return beta[:, None, :] - k * al


class Spread(TeamAttacker):
    name = "spread"

    def _init(self):
        if not self.region.is_convex:
            raise GuidanceError("attacker 'spread': needs a convex R (straight paths)")

    def velocity_batch(self, t_s, X, live, C):
        B, m, _ = X.shape
        L = self.region.boundary.length_m
        G = _gap_points(C, L)                                                  # (B, K)
        K = G.shape[1]
        g = _danger(self.region, C, X, G, self.k)                              # (B, m, K)
        aim_s = np.zeros((B, m))
        q_rows = live.sum(axis=1)
        for q in np.unique(q_rows):
            if q == 0:
                continue
            rows = np.flatnonzero(q_rows == q)
            # live intruders of each row, in index order
            idx = np.argsort(~live[rows], axis=1, kind="stable")[:, :q]         # (R, q)
            gq = np.take_along_axis(g[rows], idx[:, :, None], axis=1)          # (R, q, K)
            if q <= K:
                perms = np.array(list(itertools.permutations(range(K), int(q))))   # (P, q)
            else:   # more intruders than gaps: repeats allowed
                perms = np.array(list(itertools.product(range(K), repeat=int(q))))
            vals = gq[:, np.arange(q)[None, :], perms]                          # (R, P, q)
            key = vals.min(axis=2) + 1e-6 * vals.sum(axis=2)
            best = perms[np.argmax(key, axis=1)]                                # (R, q)
            sub = aim_s[rows]
            np.put_along_axis(sub, idx, np.take_along_axis(G[rows], best, axis=1), axis=1)
            aim_s[rows] = sub
        T = self.region.boundary.point_at(aim_s)
        return np.where(live[..., None], self._toward(X, T), 0.0)


class ConvergeSplit(TeamAttacker):
    name = "converge_split"
    PARAMS = {"standoff_fraction": 0.35, "wait_s": 30.0, "radius_m": None, "samples": 101}

    def _init(self):
        if not self.region.is_convex:
            raise GuidanceError("attacker 'converge_split': needs a convex R (straight paths)")
        sf = float(self.params["standoff_fraction"])
        if not 0.0 < sf <= 1.0:
            raise GuidanceError(f"attacker 'converge_split': standoff_fraction must be in (0, 1] (got {sf!r})")
        self.samples = int(self.params["samples"])
        if self.samples < 2:
            raise GuidanceError(f"attacker 'converge_split': samples must be >= 2 (got {self.samples!r})")
        self.phase = None

    def _start(self, X, live):
        from .attackers import inward_normals
        from .certified import threat_point
        bd = self.region.boundary
        B, m, _ = X.shape
        a = threat_point(self.region, X)                                        # (B, m)
        dist = bd.project(X)[1]
        cnt = np.maximum(live.sum(axis=1), 1)
        a_mid = np.sum(np.where(live, a, 0.0), axis=1) / cnt
        h = float(self.params["standoff_fraction"]) * np.sum(np.where(live, dist, 0.0), axis=1) / cnt
        e = bd.edge_index(a_mid)
        P = bd.point_at(a_mid) + h[:, None] * inward_normals(self.region)[e]
        inside = self.region.contains(P)
        P = np.where(inside[:, None], P, np.sum(np.where(live[..., None], X, 0.0), axis=1) / cnt[:, None])
        self.rendezvous = P                                                     # (B, 2)
        r = self.params["radius_m"]
        self.radius = self.v_i * self.dt_s * 1.01 if r is None else float(r)
        self.phase = np.zeros(B, dtype=int)                                     # 0 converge, 1 split
        self.t_first = np.full(B, np.nan)
        grid = np.linspace(0.0, bd.length_m, self.samples)
        self.grid = grid
        self.grid_xy = bd.point_at(grid)

    def velocity_batch(self, t_s, X, live, C):
        if self.phase is None:
            self._start(X, live)
        B, m, _ = X.shape
        L = self.region.boundary.length_m
        d = np.hypot(X[..., 0] - self.rendezvous[:, None, 0], X[..., 1] - self.rendezvous[:, None, 1])
        there = (d <= self.radius) | ~live
        first = there & live
        self.t_first = np.where(np.isnan(self.t_first) & first.any(axis=1), t_s, self.t_first)
        go = (self.phase == 0) & (there.all(axis=1) | (t_s - self.t_first >= float(self.params["wait_s"])))
        # an intruder lost during phase 1 (it cannot be: none crosses S) -- keep simple
        self.phase[go] = 1
        V = np.zeros_like(X)
        conv = self.phase == 0
        if conv.any():
            T = np.broadcast_to(self.rendezvous[conv][:, None, :], X[conv].shape)
            Dv = T - X[conv]
            dd = np.hypot(Dv[..., 0], Dv[..., 1])
            speed = np.minimum(self.v_i, dd / self.dt_s)
            with np.errstate(invalid="ignore", divide="ignore"):
                U = np.where(dd[..., None] > 0, Dv / dd[..., None], 0.0)
            V[conv] = U * speed[..., None]
        split = ~conv
        if split.any():
            rows = np.flatnonzero(split)
            Xr, Cr, lv = X[rows], C[rows], live[rows]
            from .certified import threat_point
            a = np.where(lv, threat_point(self.region, Xr), np.inf)
            order = np.argsort(a, axis=1, kind="stable")                          # live first, by a
            slot = np.empty_like(order)
            np.put_along_axis(slot, order, np.broadcast_to(np.arange(m), order.shape), axis=1)
            q = np.maximum(lv.sum(axis=1), 1)
            lo = L * slot / q[:, None]
            hi = L * (slot + 1) / q[:, None]
            gaps = _gap_points(Cr, L)
            S = np.concatenate([np.broadcast_to(self.grid, (rows.size, self.grid.size)), gaps], axis=1)
            bd = self.region.boundary
            pts = np.concatenate([np.broadcast_to(self.grid_xy, (rows.size,) + self.grid_xy.shape),
                                  bd.point_at(gaps)], axis=1)
            g = _danger(self.region, Cr, Xr, S, self.k, points=pts)                # (R, m, K)
            inside = (S[:, None, :] >= lo[..., None] - 1e-9) & (S[:, None, :] <= hi[..., None] + 1e-9)
            g = np.where(inside, g, -np.inf)
            j = np.argmax(g, axis=2)
            aim = np.take_along_axis(np.broadcast_to(S[:, None, :], g.shape), j[..., None], axis=2)[..., 0]
            V[rows] = self._toward(Xr, self.region.boundary.point_at(aim))
        return np.where(live[..., None], V, 0.0)


_CLASSES = {"spread": Spread, "converge_split": ConvergeSplit}


def make_team_attacker(name, region, v_i, eps_m, seeds, m, *, v_r, dt_s, **params) -> TeamAttacker:
    """A team policy by name (:data:`TEAM_ATTACKERS`) for m intruders in each of len(seeds) scenarios.

    Parameters
    ----------
    name : str
    region : Region
    v_i, v_r : float
        Intruder and boat maximum speeds (m/s); the intruders model the team with k = v_r / v_i.
    eps_m : float
        The interception tolerance the intruders must beat (used by ``slide``).
    seeds : array_like of int (B,)
    m : int
        Intruders per scenario.
    dt_s : float
        The simulator's step (s).
    **params
        Policy parameters; an unknown one raises GuidanceError naming it.
    """
    if name in _CLASSES:
        return _CLASSES[name](region, v_i, eps_m, seeds, m, v_r=v_r, dt_s=dt_s, **params)
    if name in ATTACKERS:
        cls = type(f"Independent_{name}", (Independent,), {"name": name})
        return cls(region, v_i, eps_m, seeds, m, v_r=v_r, dt_s=dt_s, **params)
    raise GuidanceError(f"attacker: unknown name {name!r} (choose from {', '.join(TEAM_ATTACKERS)})")
