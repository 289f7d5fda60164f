"""``usv-intercept check SCENARIO`` and ``usv-intercept simulate SCENARIO``.

check
    The escape margin W(t0) of the scenario's start (eq. 10) and its worst
    point; whether the paper's condition W(t0) <= eps holds (necessary, NOT
    sufficient: DESIGN sec. 3); the certified law's dynamic certificate for the
    scenario's hull and threat (``guidance.certified.dynamic_certificate``, with
    its gain k'; equal to the kinematic eps* when the scenario names no limits)
    beside the kinematic one, and the static barrier's L / (2n); team sizes for
    the scenario's eps.
simulate
    One run of the kinematic simulator (``guidance.simulate``), or with
    ``--seeds N`` a Monte Carlo batch over seeds seed .. seed + N - 1
    (``guidance.simulate_batch``): each seed draws its own intruder start
    uniformly in R (``--fixed-start`` keeps the scenario's start) and its own
    policy choices. ``--plot`` draws the run (with ``--seeds``: the worst seed).
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from guidance.attackers import ATTACKERS
from guidance.certified import (certificate, dynamic_certificate, team_size_certified,
                                team_size_certified_dynamic, team_size_paper_claim, team_size_static)
from guidance.sim import LAWS, initial_boats, simulate, simulate_batch

from mav_bridge.errors import UsageError
from .scenario import load_scenario

__all__ = ["add_arguments", "run", "check_report", "simulate_report"]


def add_arguments(parser, command: str) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (configs/scenarios/*.toml)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    if command == "simulate":
        parser.add_argument("--law", choices=LAWS, help="override run.law (default: the scenario's)")
        parser.add_argument("--attacker", choices=ATTACKERS,
                            help="override intruder.attacker (default: the scenario's)")
        parser.add_argument("--seeds", type=int, metavar="N",
                            help="Monte Carlo over N seeds (batch mode); starts drawn in R per seed")
        parser.add_argument("--fixed-start", action="store_true",
                            help="with --seeds: keep the scenario's intruder start for every seed")
        parser.add_argument("--plot", metavar="OUT.png", help="draw the run (the worst seed with --seeds)")


class _Progress:
    """A progress bar on stderr, drawn only once the work has taken more than a second."""

    def __init__(self, label: str, stream=None, delay_s: float = 1.0):
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.t0 = time.monotonic()
        self.delay_s = delay_s
        self.drawn = False

    def __call__(self, fraction: float) -> None:
        if time.monotonic() - self.t0 < self.delay_s:
            return
        width = 30
        f = min(max(float(fraction), 0.0), 1.0)
        bar = "#" * int(round(f * width))
        self.stream.write(f"\r{self.label} [{bar:<{width}}] {100 * f:5.1f}%")
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()


def _num(v):
    if v is None:
        return None
    v = float(v)
    return None if math.isnan(v) else v


def _start_c(sc):
    """Boats' arc lengths at t0 as the scenario places them."""
    return initial_boats(sc.region, sc.n, sc.boats_start, sc.v_r, sc.v_i, sc.intruder_start)


def check_report(sc) -> dict:
    """The ``check`` numbers (the JSON object of ``check --json``)."""
    from guidance.margin import escape_margin
    region = sc.region
    L = region.boundary.length_m
    c0 = _start_c(sc)
    w, s_w = escape_margin(region, c0, sc.intruder_start, sc.v_r, sc.v_i)
    d = float(region.boundary.project(sc.intruder_start[None])[1][0])
    dyn = dynamic_certificate(region, sc.n, sc.v_r, sc.v_i, sc.hull, sc.threat)
    return {
        "margin_m": float(w),
        "worst_s_m": float(s_w),
        "paper_condition_holds": bool(w <= sc.eps_m),
        "certified_eps_m": float(certificate(region, sc.n, sc.v_r, sc.v_i)),
        "static_eps_m": L / (2.0 * sc.n),
        # issue 15: the bound for the scenario's hull and threat, its gain k', and the kinematic eps* beside it
        "certificate_dynamic_m": float(dyn.value_m),
        "certificate_kinematic_m": float(dyn.kinematic_m),
        "gain": float(dyn.gain),
        "hull": None if sc.hull is None else sc.hull.as_dict(),
        "threat": None if sc.threat is None else sc.threat.as_dict(),
        # issue 17: the guarantee from the patrol posture at first detection ([intruder] detection_range_m)
        **_patrol(sc),
        "team_size": {
            "static": team_size_static(L, sc.eps_m),
            "paper_claim": team_size_paper_claim(L, sc.eps_m, d, sc.v_r, sc.v_i),
            "certified": team_size_certified(region, sc.eps_m, sc.v_r, sc.v_i),
            "certified_dynamic": team_size_certified_dynamic(region, sc.eps_m, sc.v_r, sc.v_i, sc.hull, sc.threat),
        },
    }


def _patrol(sc) -> dict:
    """``detection_range_m``, ``patrol_guarantee_m`` and ``patrol_gain`` (``guidance.blind.patrol_plan``:
    the posture between the static barrier and the centred formation with the best guarantee from
    first detection at that range); null without ``[intruder] detection_range_m``."""
    from guidance.blind import patrol_plan

    d = getattr(sc, "detection_range_m", None)
    if d is None:
        return {"detection_range_m": None, "patrol_guarantee_m": None, "patrol_gain": None}
    p = patrol_plan(sc.region, sc.n, sc.v_r, sc.v_i, sc.hull, sc.threat, detection_range_m=d)
    return {"detection_range_m": d, "patrol_guarantee_m": p.value_m, "patrol_gain": p.gain}


def _check_text(sc, rep) -> str:
    region = sc.region
    L = region.boundary.length_m
    k = sc.v_r / sc.v_i
    d = float(region.boundary.project(sc.intruder_start[None])[1][0])
    ts = rep["team_size"]

    def size(v, why):
        return str(v) if v is not None else f"none ({why})"

    lines = [
        f"scenario {sc.path}",
        f"  S: {L:.3f} m ({'straight' if region.boundary.is_straight else 'curved'}), "
        f"R {'convex' if region.is_convex else 'non-convex'}; n = {sc.n} boats, V_R = {sc.v_r:g} m/s, "
        f"V_I = {sc.v_i:g} m/s (k = {k:.4f}), eps = {sc.eps_m:g} m",
        f"  intruder at ({sc.intruder_start[0]:.3f}, {sc.intruder_start[1]:.3f}) m, {d:.3f} m from S; "
        f"boats at {_fmt_list(_start_c(sc))} m",
        "",
        f"escape margin W(t0) = {rep['margin_m']:.3f} m (worst point s = {rep['worst_s_m']:.3f} m)",
    ]
    if rep["paper_condition_holds"]:
        lines += [
            f"paper's condition W(t0) <= eps: holds ({rep['margin_m']:.3f} <= {sc.eps_m:g}).",
            "  This condition is only NECESSARY. It does NOT guarantee interception: the paper's claim",
            "  that law (17) then always intercepts is false (DESIGN sec. 3), and an intruder that",
            "  hugs S and slides along it can still escape the paper law.",
        ]
    else:
        lines += [
            f"paper's condition W(t0) <= eps: FAILS ({rep['margin_m']:.3f} > {sc.eps_m:g}).",
            f"  The intruder escapes against ANY law by driving straight at s = {rep['worst_s_m']:.3f} m.",
        ]
    lines += [
        "",
        "guarantees (any intruder motion, once the boats are in formation):",
        f"  certified law:  miss <= {rep['certificate_dynamic_m']:.3f} m  (dynamic certificate, gain k' = "
        f"{rep['gain']:.4f}, for {_limits_text(sc)}); kinematic eps* = {rep['certified_eps_m']:.3f} m",
        f"  static barrier: miss <= {rep['static_eps_m']:.3f} m  (L / 2n)",
        *([f"  from the patrol posture (gain {rep['patrol_gain']:.4f}; 0: static barrier) with detection at "
           f"{rep['detection_range_m']:g} m: miss <= {rep['patrol_guarantee_m']:.3f} m"]
          if rep.get("patrol_guarantee_m") is not None else []),
        "  paper law:      none",
        "",
        f"team size for eps = {sc.eps_m:g} m:",
        f"  certified law (guaranteed):  {size(ts['certified_dynamic'], 'no team size reaches this eps')}"
        + ("" if sc.hull is None and sc.threat is None else
           f" with this hull (kinematic: {size(ts['certified'], 'no team size reaches this eps')})"),
        f"  static barrier (guaranteed): {size(ts['static'], 'eps must be > 0')}",
        f"  paper's eq. 20 for d = {d:.3f} m: {size(ts['paper_claim'], 'eps + d k <= 0')}"
        "  (the paper's CLAIM, not a guarantee)",
    ]
    return "\n".join(lines)


def _limits_text(sc) -> str:
    """What the scenario says of the hull and the threat, in words."""
    if sc.hull is None and sc.threat is None:
        return "a kinematic hull and threat: no limits named"
    parts = []
    if sc.hull is not None:
        h = sc.hull.as_dict()
        parts.append("hull " + ", ".join(f"{k} {v:g}" for k, v in h.items() if v not in (None, 0.0)))
    if sc.threat is not None:
        t = sc.threat.as_dict()
        parts.append("intruder " + ", ".join(f"{k} {t[k]:g}" for k in ("lat_accel_m_s2", "accel_m_s2")
                                             if t[k] is not None))
    return "; ".join(parts)


def _fmt_list(c) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in c) + "]"


def simulate_report(sc, *, seeds=None, fixed_start=False, progress=None):
    """Run the scenario; returns (JSON-ready dict, SimResult of the run to plot)."""
    params = sc.params_for(sc.attacker)
    common = dict(v_r=sc.v_r, v_i=sc.v_i, attacker=sc.attacker, attacker_params=params, law=sc.law,
                  n=sc.n, boats_start=sc.boats_start, eps_m=sc.eps_m, dt_s=sc.dt_s, t_max_s=sc.t_max_s,
                  delta_m=sc.delta_m, min_spacing_m=sc.min_spacing_m, **sc.dynamics())
    if seeds is None:
        res = simulate(sc.region, intruder_start=sc.intruder_start, seed=sc.seed, progress=progress, **common)
        o = res.outcomes[0]
        out = {"law": sc.law, "attacker": sc.attacker, "seed": sc.seed, **o.as_dict()}
        return out, res
    if seeds < 1:
        raise UsageError(f"--seeds: must be >= 1 (got {seeds})")
    seed_list = np.arange(sc.seed, sc.seed + seeds)
    start = sc.intruder_start if fixed_start else None
    b = simulate_batch(sc.region, seeds=seed_list, intruder_start=start, progress=progress, **common)
    recs = b.records()
    crossed = np.isfinite(b.miss_m)
    worst_i = int(np.nanargmax(b.miss_m)) if crossed.any() else 0
    top = {k: v for k, v in recs[worst_i].items() if k not in ("start_m",)}
    out = {
        "law": sc.law, "attacker": sc.attacker, **top,
        "worst_seed": int(seed_list[worst_i]),
        "worst_miss_m": _num(np.nanmax(b.miss_m)) if crossed.any() else None,
        "mean_miss_m": _num(np.nanmean(b.miss_m)) if crossed.any() else None,
        "intercept_rate": float(np.mean(b.outcome == "intercepted")),
        "timeouts": int(np.sum(b.outcome == "timeout")),
        "n_seeds": int(seeds),
        "seeds": recs,
    }
    res = None
    return out, (b, worst_i, res)


def _sim_text(out) -> str:
    def f(v, unit):
        return "-" if v is None else f"{v:.3f} {unit}"
    lines = [f"law {out['law']}, attacker {out['attacker']}"]
    if "n_seeds" in out:
        lines += [
            f"{out['n_seeds']} seeds: intercept rate {100 * out['intercept_rate']:.1f} %, "
            f"worst miss {f(out['worst_miss_m'], 'm')} (seed {out['worst_seed']}), "
            f"mean miss {f(out['mean_miss_m'], 'm')}, timeouts {out['timeouts']}",
            f"worst seed: {out['outcome']}, crossing at s = {f(out['s_cross_m'], 'm')} "
            f"t = {f(out['t_cross_s'], 's')}, W(t0) = {f(out['margin_t0_m'], 'm')}",
        ]
    else:
        lines += [
            f"outcome: {out['outcome']}",
            f"miss: {f(out['miss_m'], 'm')} at s = {f(out['s_cross_m'], 'm')}, t = {f(out['t_cross_s'], 's')}",
            f"W(t0) = {f(out['margin_t0_m'], 'm')}",
        ]
    lines.append(f"certificate {f(out.get('certificate_dynamic_m'), 'm')} dynamic (the scenario's hull and threat), "
                 f"eps* = {f(out['certificate_m'], 'm')} kinematic (certified law, from formation); "
                 f"bound for this law and start: {f(out['bound_m'], 'm') if out['bound_m'] is not None else 'none'}")
    return "\n".join(lines)


def run(args) -> int:
    sc = load_scenario(args.scenario)
    if args.command == "check":
        rep = check_report(sc)
        print(json.dumps(rep) if args.json else _check_text(sc, rep))
        return 0
    sc = sc.with_overrides(law=args.law, attacker=args.attacker)
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds: must be >= 1 (got {args.seeds})")
    if args.fixed_start and args.seeds is None:
        raise UsageError("--fixed-start needs --seeds")
    bar = _Progress("simulating")
    try:
        out, run_ = simulate_report(sc, seeds=args.seeds, fixed_start=args.fixed_start, progress=bar)
    finally:
        bar.close()
    if args.plot:
        from .plots import plot_run
        if args.seeds is None:
            res = run_
        else:
            b, worst_i, _ = run_
            res = simulate(sc.region, v_r=sc.v_r, v_i=sc.v_i, intruder_start=b.start_xy_m[worst_i],
                           attacker=sc.attacker, attacker_params=sc.params_for(sc.attacker), law=sc.law,
                           n=sc.n, boats_start=sc.boats_start, eps_m=sc.eps_m, dt_s=sc.dt_s,
                           t_max_s=sc.t_max_s, seed=int(b.seeds[worst_i]), delta_m=sc.delta_m,
                           min_spacing_m=sc.min_spacing_m, **sc.dynamics())
        try:
            plot_run(sc.region, res, args.plot, title=f"{sc.path.name}: law {sc.law}, attacker {sc.attacker}")
        except OSError as exc:
            raise UsageError(f"--plot: cannot write {args.plot} ({exc})") from None
    print(json.dumps(out) if args.json else _sim_text(out))
    return 0

