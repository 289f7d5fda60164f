"""``usv-intercept example [--json] [--intruder X Y] [--boats S1 ... Sn] ...``.

The paper's five-boat setting (Marzoughi & Savkin 2021, sec. 5: V_I = 4.2,
V_R = 3.0 m/s, five boats indexed from P1 to P2 along S) on a documented
geometry in the spirit of its figure 4. The paper gives no coordinates for
that figure, so we fix them here, in metres:

* R: the convex polygon (0, 0), (20, -8), (50, -12), (80, -8), (100, 0),
  (100, 60), (0, 60) (the water; the intruder is inside it);
* S: its lower boundary, the bowl (0, 0) -> (20, -8) -> (50, -12) -> (80, -8)
  -> (100, 0), P1 = (0, 0), P2 = (100, 0), L = 103.61 m;
* boats at the static barrier s_i = (2i - 1) L / 10 (the paper law's patrol
  posture) unless ``--boats`` gives their arc lengths;
* the intruder at (62, 30) unless ``--intruder`` says otherwise.

Printed: the escape margin W (eq. 10) and its worst point, and each boat's
side maxima (eq. 6) and command u_i (eq. 7, = eq. 17 here since k < 1). The
wording keeps the one thing W can tell apart: W > eps means the intruder can
escape whatever the boats do; W <= eps is NOT a guarantee that it cannot
(the paper's sufficiency claim is false, DESIGN sec. 3).
"""

from __future__ import annotations

import json
import math

import numpy as np

from guidance import (
    Region,
    escape_margin,
    margin_error_bound_m,
    paper_law,
    side_maxima,
    static_barrier,
)

from mav_bridge.errors import UsageError

__all__ = ["add_arguments", "run", "example", "REGION_XY", "S_XY"]

REGION_XY = [(0.0, 0.0), (20.0, -8.0), (50.0, -12.0), (80.0, -8.0), (100.0, 0.0), (100.0, 60.0), (0.0, 60.0)]
S_XY = REGION_XY[:5]
V_I_M_S = 4.2
V_R_M_S = 3.0
N_BOATS = 5
INTRUDER_XY = (62.0, 30.0)

NECESSITY = ("if W > eps, the intruder escapes by running straight to the worst point at full speed, "
             "whatever the boats do (the necessity half of the paper's Theorem 1, which holds)")
NOT_A_GUARANTEE = ("if W <= eps, that is NOT a guarantee of interception: the paper's Theorem 1 says it is "
                   "sufficient for law (7), and that is false (DESIGN sec. 3: with k < 1 an intruder that "
                   "hugs S and slides along it escapes the law even from W < 0)")


def add_arguments(parser, command: str) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--intruder", nargs=2, type=float, metavar=("X_M", "Y_M"),
                        help=f"intruder position in metres (default {INTRUDER_XY[0]:g} {INTRUDER_XY[1]:g})")
    parser.add_argument("--boats", nargs="+", type=float, metavar="S_M",
                        help="boats' arc lengths on S in metres, from P1 (default: the static barrier of 5)")
    parser.add_argument("--v-r", dest="v_r_m_s", type=float, default=V_R_M_S, metavar="M_S",
                        help=f"our boats' maximum speed (default {V_R_M_S})")
    parser.add_argument("--v-i", dest="v_i_m_s", type=float, default=V_I_M_S, metavar="M_S",
                        help=f"the intruder's maximum speed (default {V_I_M_S})")
    parser.add_argument("--eps", dest="eps_m", type=float, metavar="M",
                        help="interception tolerance eps in metres: also compare W with it")
    parser.add_argument("--delta", dest="delta_m", type=float, default=0.0, metavar="M",
                        help="boundary layer of the law (0 = the paper's sign law)")


def example(*, intruder_xy=INTRUDER_XY, boats_s_m=None, v_r_m_s=V_R_M_S, v_i_m_s=V_I_M_S,
            eps_m=None, delta_m=0.0) -> dict:
    """The numbers ``usv-intercept example`` prints, as a JSON-ready dict."""
    region = Region(REGION_XY, S_XY)
    b = region.boundary
    for name, v in (("--v-r", v_r_m_s), ("--v-i", v_i_m_s)):
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"{name}: speed must be finite and > 0 (got {v!r})")
    x = np.asarray(intruder_xy, dtype=float)
    if not np.isfinite(x).all() or not bool(region.contains(x)):
        raise UsageError(f"--intruder: ({x[0]:g}, {x[1]:g}) m is not inside the water polygon R "
                         f"{REGION_XY}")
    if boats_s_m is None:
        c = static_barrier(b.length_m, N_BOATS)
    else:
        c = np.asarray(boats_s_m, dtype=float)
        bad = [s for s in c if not (0.0 <= s <= b.length_m)]
        if bad:
            raise UsageError(f"--boats: {float(bad[0])!r} m is not on S = [0, {b.length_m:.3f}] m")
        if np.any(np.diff(c) < 0):
            raise UsageError(f"--boats: arc lengths must be in order from P1 (eq. 2), got {c.tolist()}")
    if eps_m is not None and not (math.isfinite(eps_m) and eps_m >= 0):
        raise UsageError(f"--eps: must be finite and >= 0 (got {eps_m!r})")
    k = v_r_m_s / v_i_m_s
    w, s_worst = escape_margin(region, c, x, v_r_m_s, v_i_m_s)
    m_minus, m_plus = side_maxima(region, c, x, v_r_m_s, v_i_m_s)
    u = paper_law(region, c, x, v_r_m_s, v_i_m_s, delta_m=delta_m)
    pts = b.point_at(c)
    worst_xy = b.point_at(s_worst)
    verdict = None
    if eps_m is not None:
        verdict = ("W > eps: the intruder can escape now" if w > eps_m else
                   "W <= eps: no straight run escapes now; still NOT a guarantee of interception")
    return {
        "setting": "paper sec. 5 speeds, five boats; geometry fixed by usv-intercept (the paper gives none)",
        "region_xy_m": [list(p) for p in REGION_XY],
        "s_xy_m": [list(p) for p in S_XY],
        "length_m": b.length_m,
        "v_r_m_s": v_r_m_s,
        "v_i_m_s": v_i_m_s,
        "k": k,
        "intruder_xy_m": x.tolist(),
        "escape_margin_m": w,
        "margin_error_bound_m": margin_error_bound_m(region, v_r_m_s, v_i_m_s),
        "worst_point": {"s_m": s_worst, "xy_m": worst_xy.tolist()},
        "eps_m": eps_m,
        "verdict": verdict,
        "law": "paper eq. 7" + (" (= eq. 17, k <= 1)" if k <= 1 else " (k > 1: exact side maxima, not eq. 17)"),
        "delta_m": delta_m,
        "boats": [
            {"index": i + 1, "s_m": float(c[i]), "xy_m": pts[i].tolist(),
             "m_minus_m": float(m_minus[i]), "m_plus_m": float(m_plus[i]), "u_m_s": float(u[i])}
            for i in range(c.size)
        ],
        "necessity": NECESSITY,
        "not_a_guarantee": NOT_A_GUARANTEE,
    }


def _direction(u: float) -> str:
    return "toward P2" if u > 0 else ("toward P1" if u < 0 else "hold")


def run(args) -> int:
    out = example(
        intruder_xy=INTRUDER_XY if args.intruder is None else tuple(args.intruder),
        boats_s_m=args.boats, v_r_m_s=args.v_r_m_s, v_i_m_s=args.v_i_m_s,
        eps_m=args.eps_m, delta_m=args.delta_m,
    )
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    lines = [
        "usv-intercept example: the paper's five-boat setting (Marzoughi & Savkin 2021, sec. 5)",
        f"  R  convex polygon {', '.join(f'({p[0]:g}, {p[1]:g})' for p in REGION_XY)}",
        f"  S  P1 (0, 0) -> P2 (100, 0) along R's lower edge, {len(S_XY) - 1} edges, L = {out['length_m']:.2f} m",
        f"  V_R = {out['v_r_m_s']:g} m/s, V_I = {out['v_i_m_s']:g} m/s, k = V_R / V_I = {out['k']:.4f}",
        f"  intruder at ({out['intruder_xy_m'][0]:g}, {out['intruder_xy_m'][1]:g}) m",
        "",
        f"escape margin W = {out['escape_margin_m']:+.3f} m (eq. 10, "
        + ("exact)" if out["margin_error_bound_m"] == 0 else
           f"at most {out['margin_error_bound_m']:.3g} m high: the region's tolerance)"),
        f"  worst point: s = {out['worst_point']['s_m']:.3f} m, at "
        f"({out['worst_point']['xy_m'][0]:.3f}, {out['worst_point']['xy_m'][1]:.3f}) m",
    ]
    lines += [
        "  reading W against the interception tolerance eps:",
        f"  - {NECESSITY};",
        f"  - {NOT_A_GUARANTEE}.",
    ]
    if out["verdict"] is not None:
        lines.append(f"  here eps = {out['eps_m']:g} m: {out['verdict']}")
    lines += [
        "",
        f"commands, {out['law']}" + (f", boundary layer {out['delta_m']:g} m" if out["delta_m"] > 0 else ""),
        "  boat      s [m]       x, y [m]          M- [m]     M+ [m]    u [m/s]",
    ]
    for bt in out["boats"]:
        lines.append(
            f"  {bt['index']:>4}  {bt['s_m']:9.3f}  ({bt['xy_m'][0]:7.2f}, {bt['xy_m'][1]:7.2f})  "
            f"{bt['m_minus_m']:9.3f}  {bt['m_plus_m']:9.3f}  {bt['u_m_s']:+6.2f}  {_direction(bt['u_m_s'])}"
        )
    print("\n".join(lines))
    return 0
