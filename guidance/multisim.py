"""Several intruders against one team, batched over seeds: the simulator of the multi-intruder study.

Same kinematic model and the same step as ``guidance.sim``
(``guidance.kinematics.step``, DESIGN sec. 2-3: one fixed step dt; boats on S
at <= V_R, intruders in R at <= V_I, both act on the state at the start of
the step; an intruder stops when its straight path within the step reaches S,
and the boats are interpolated to that instant). What is new here: m intruders per scenario, an assignment rule
(``"paper22"`` or ``"ours"``, guidance.assign) re-evaluated at every step on
the intruders still live, and team attackers (guidance.coordinated) that may
coordinate. Everything is vectorised over the B scenarios (no Python loop
over seeds).

Outcome per intruder (B, m): ``intercepted`` if some boat is within eps of
its crossing point along S at that instant, ``escaped`` otherwise,
``timeout`` if it has not reached S by t_max. Capture rate = intercepted /
intruders. Discretisation: against a continuous-time bound a simulated miss
can exceed it by at most (V_I + V_R) dt (``guidance.sim``).

Seeds: scenario ``seed`` draws intruder j's start with
``guidance.sim.random_start(region, seed + 7919 j)`` and drives intruder j's
own random choices with the same offset, so a scenario gives the same result
in any batch and for either rule (both rules meet the same intruder starts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assign import RULES, assign_ours_batch, assign_paper22_batch, team_velocity_batch
from .certified import formation_targets
from .coordinated import make_team_attacker
from .errors import GuidanceError
from .kinematics import check_run, crossings_at_start, random_start, step, step_count
from .team import static_barrier

__all__ = ["MultiResult", "simulate_multi_batch", "simulate_multi", "multi_starts"]

_SEED_STRIDE = 7919


@dataclass(frozen=True)
class MultiResult:
    """B scenarios with m intruders each; per-intruder arrays are (B, m), NaN where not applicable.

    With ``record=True`` also the trajectories, sampled every step:
    ``t_s`` (T,), ``boats_s_m`` (T, B, n), ``intruders_xy_m`` (T, B, m, 2),
    ``answer`` (T, B, n) the intruder each boat answered (-1 none).
    """

    rule: str
    attacker: str
    seeds: np.ndarray
    outcome: np.ndarray
    miss_m: np.ndarray
    t_cross_s: np.ndarray
    s_cross_m: np.ndarray
    start_xy_m: np.ndarray
    boats_start_s_m: np.ndarray
    eps_m: float
    dt_s: float
    steps: int
    t_s: np.ndarray | None = None
    boats_s_m: np.ndarray | None = None
    intruders_xy_m: np.ndarray | None = None
    answer: np.ndarray | None = None

    @property
    def capture_rate(self) -> float:
        """Intercepted intruders / all intruders."""
        return float(np.mean(self.outcome == "intercepted"))

    def summary(self) -> dict:
        """capture_rate, intercepted, intruders, worst / mean miss over the crossed intruders, timeouts."""
        crossed = np.isfinite(self.miss_m)
        miss = self.miss_m[crossed]
        return {
            "capture_rate": self.capture_rate,
            "intercepted": int(np.sum(self.outcome == "intercepted")),
            "intruders": int(self.outcome.size),
            "worst_miss_m": float(miss.max()) if miss.size else None,
            "mean_miss_m": float(miss.mean()) if miss.size else None,
            "timeouts": int(np.sum(self.outcome == "timeout")),
        }


def multi_starts(region, seeds, m, *, min_distance_m=0.0):
    """Intruder starts (B, m, 2): intruder j of scenario ``seed`` from ``random_start(seed + 7919 j)``."""
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    return np.stack([random_start(region, seeds + _SEED_STRIDE * j, min_distance_m=min_distance_m)
                     for j in range(int(m))], axis=1)


def _boats_start(region, n, boats_start, v_r, v_i, rule, B):
    L = region.boundary.length_m
    k = min(v_r / v_i, 1.0)
    if isinstance(boats_start, str):
        if boats_start == "own":
            boats_start = "static" if rule == "paper22" else "patrol"
        if boats_start == "static":
            c = static_barrier(L, n)
        elif boats_start == "patrol":
            c = formation_targets(L, n, k, 0.5 * L)
        else:
            raise GuidanceError(f"team.start: unknown posture {boats_start!r} (choose own, static, patrol or give arc lengths)")
    else:
        c = np.asarray(boats_start, dtype=float).reshape(-1)
        if c.size != n or not np.isfinite(c).all() or np.any(np.diff(c) < 0) or c[0] < 0 or c[-1] > L:
            raise GuidanceError(f"team.start: need {n} sorted arc lengths in [0, {L:.6g}] m (got {c.tolist()})")
    return np.broadcast_to(c, (B, n)).copy()


def simulate_multi_batch(region, *, seeds, v_r, v_i, n, m, rule, attacker, attacker_params=None,
                         intruder_start=None, boats_start="static", eps_m=0.0, dt_s=0.05,
                         t_max_s=200.0, delta_m=0.0, min_spacing_m=0.0, hysteresis_m=None,
                         ours_splits="proportional", record=False, progress=None) -> MultiResult:
    """Simulate B scenarios (one per seed) of n boats against m intruders, vectorised.

    Parameters
    ----------
    region : Region
    seeds : array_like of int (B,)
    v_r, v_i : float
        Maximum speeds, m/s.
    n, m : int
        Boats and intruders per scenario.
    rule : {"paper22", "ours"}
        The assignment (guidance.assign) and its law: paper-22 + law (17) per
        group, or ours (certified law on each group's stretch).
    attacker : str
        A team policy of ``guidance.coordinated`` (the single suite run by
        every intruder independently, or a coordinated one).
    attacker_params : dict, optional
    intruder_start : array_like (m, 2) or (B, m, 2), optional
        Default: drawn from the seeds (:func:`multi_starts`).
    boats_start : {"static", "patrol", "own"} or array_like (n,)
        Static barrier (default, the same start for both rules), the certified
        patrol formation about L / 2, each rule's own patrol posture
        (paper22: static, ours: patrol), or arc lengths.
    eps_m : float
        Interception tolerance (m).
    dt_s, t_max_s : float
        Step and horizon, seconds.
    delta_m, min_spacing_m : float
        Paper-law boundary layer; minimum spacing of the order constraint.
    hysteresis_m : float, optional
        Ours: see ``assign_ours``.
    ours_splits : {"proportional", "voronoi", "best"}
        Ours: the split-point family (``assign_ours(splits=...)``).
    record : bool
        Keep the trajectories (memory: T * B * (n + 2 m) floats).
    progress : callable, optional
        ``progress(fraction_done)`` now and then.

    Returns
    -------
    MultiResult
    """
    if rule not in RULES:
        raise GuidanceError(f"rule: unknown {rule!r} (choose from {', '.join(RULES)})")
    v_r, v_i, dt_s, t_max_s, eps_m = check_run(v_r, v_i, dt_s, t_max_s, eps_m)
    n, m = int(n), int(m)
    if n < 1 or m < 1:
        raise GuidanceError(f"team: need n >= 1 boats and m >= 1 intruders (got n={n}, m={m})")
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    B = seeds.size
    if intruder_start is None:
        X = multi_starts(region, seeds, m)
    else:
        X = np.asarray(intruder_start, dtype=float)
        if X.ndim == 2:
            X = np.broadcast_to(X, (B,) + X.shape)
        if X.shape != (B, m, 2) or not np.isfinite(X).all():
            raise GuidanceError(f"intruder.start: expected ({m}, 2) or ({B}, {m}, 2) finite positions, got {X.shape}")
        inside = region.contains(X.reshape(-1, 2))
        if not inside.all():
            i = int(np.flatnonzero(~inside)[0])
            raise GuidanceError(f"intruder.start: {X.reshape(-1, 2)[i].tolist()} is outside R")
        X = X.copy()
    C = _boats_start(region, n, boats_start, v_r, v_i, rule, B)
    pol = make_team_attacker(attacker, region, v_i, eps_m, seeds, m, v_r=v_r, dt_s=dt_s,
                             **(attacker_params or {}))
    start = X.copy()
    c0 = C.copy()
    live = np.ones((B, m), dtype=bool)
    miss = np.full((B, m), np.nan)
    t_cross = np.full((B, m), np.nan)
    s_cross = np.full((B, m), np.nan)

    def score(cross):
        miss[cross.row, cross.col] = cross.miss_m
        t_cross[cross.row, cross.col] = cross.t_s
        s_cross[cross.row, cross.col] = cross.s_m
        live[cross.row, cross.col] = False

    score(crossings_at_start(region, C, X, live))                # intruders placed on S
    steps = step_count(t_max_s, dt_s)
    prev = None
    rec_t, rec_c, rec_x, rec_a = [], [], [], []
    k_step = 0
    for k_step in range(steps):
        if not live.any():
            break
        t = k_step * dt_s
        if rule == "ours":
            asg = assign_ours_batch(region, C, X, v_r, v_i, live=live, previous=prev,
                                    hysteresis_m=hysteresis_m, splits=ours_splits)
            prev = asg
        else:
            asg = assign_paper22_batch(region, C, X, live=live)
        U = team_velocity_batch(region, C, X, v_r, v_i, asg, dt=dt_s, delta_m=delta_m,
                                min_spacing_m=min_spacing_m)
        V = pol.velocity_batch(t, X, live, C)
        if record:
            rec_t.append(t); rec_c.append(C.copy()); rec_x.append(X.copy()); rec_a.append(asg.intruder.copy())
        C, X, cross = step(region, C, U, X, V, live, t, dt_s)
        score(cross)
        if progress is not None and k_step % 50 == 0:
            progress(k_step / steps)
    if record:
        rec_t.append((k_step + 1) * dt_s if live.any() else k_step * dt_s + dt_s)
        rec_c.append(C.copy()); rec_x.append(X.copy()); rec_a.append(np.full((B, n), -1))
    if progress is not None:
        progress(1.0)
    outcome = np.where(np.isnan(miss), "timeout", np.where(miss <= eps_m, "intercepted", "escaped"))
    kw = {}
    if record:
        kw = dict(t_s=np.array(rec_t), boats_s_m=np.array(rec_c), intruders_xy_m=np.array(rec_x),
                  answer=np.array(rec_a))
    return MultiResult(rule=rule, attacker=attacker, seeds=seeds, outcome=outcome.astype(str),
                       miss_m=miss, t_cross_s=t_cross, s_cross_m=s_cross, start_xy_m=start,
                       boats_start_s_m=c0, eps_m=eps_m, dt_s=dt_s, steps=k_step + 1, **kw)


def simulate_multi(region, *, seed=1, **kw) -> MultiResult:
    """One scenario (B = 1) with trajectories: ``simulate_multi_batch(seeds=[seed], record=True, ...)``."""
    kw.setdefault("record", True)
    return simulate_multi_batch(region, seeds=[seed], **kw)
