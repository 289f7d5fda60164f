"""Report of a loopback run (demo, fault campaign): numbers and pictures.

One module: the table, the reading and the pictures are drawn from the same per-run records
(results.json, the trace, the certificate), and are written together.

Numbers come from the mock's judgement with TRUE positions (results.json)
and from guidance (the certificate, W(t0) at the first traced instant).
summary.md's reading says what the certificate is, why runs escape when eps
is below it, and which certified runs are not within it (:func:`run_certificate`,
:func:`within_certificate`: TRUE miss > the dynamic certificate from the run's
state at t0 + (v_i + v_r) x setpoint period) and why. Pictures are drawn in the site's local metric
frame: the map, per run the whole site (water, S with P1/P2, scale bar, north
arrow, tracks, crossing point, nearest boat) beside a panel along S (arc
length across, distance off S up, stretched so the tracks show), and the
timeline (arc length of every boat and the intruder's projection over time
with an eps band about its threat point, as in the paper's figures 5, 7 and
8), every run on one time axis.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .plots import boat_colours         # one palette for every figure of the lab

__all__ = ["summarise_run", "one_line", "write_report", "summary_md", "default_t_max_s", "draw_site", "reading",
           "within_certificate", "run_certificate", "formation_error_m", "certificate_tolerance_m", "hull_accel_m_s2", "hull_faults", "hull_fault_text", "along_s", "figures",
           "plot_map", "plot_timeline"]


def default_t_max_s(team_cfg) -> float:
    """Simulated time budget: the farthest water point reached at v_i, three times over, >= 120 s."""
    region = team_cfg.site.region
    minx, miny, maxx, maxy = region.polygon.bounds
    diag_m = math.hypot(maxx - minx, maxy - miny)
    return max(120.0, 3.0 * diag_m / team_cfg.threat.v_i_m_s)


def certificate_tolerance_m(team_cfg) -> float:
    """(v_i + v_r) x the setpoint period: how far boat and intruder close within one setpoint, m."""
    return (team_cfg.threat.v_i_m_s + team_cfg.team.v_r_m_s) / team_cfg.team.setpoint_rate_hz


def formation_error_m(site, gain: float, c, x) -> float:
    """max_i |c_i - c_i*| of boats at arc lengths ``c`` (any order; ranked along S) against the tuned
    formation c_i* = k' a(x) + (1 - k') b_i for an intruder at ``x`` (DESIGN sec. 3 "Sensing"), m."""
    from guidance.certified import formation_targets, threat_point

    c = np.sort(np.asarray(c, dtype=float).reshape(-1))
    a = float(np.asarray(threat_point(site.region, np.asarray(x, dtype=float).reshape(1, 2))).reshape(-1)[0])
    target = np.asarray(formation_targets(site.boundary.length_m, c.size, float(gain), a), dtype=float).reshape(-1)
    return float(np.max(np.abs(c - target)))


def run_certificate(team_cfg, law: str, c0=None, x0=None, *, intruders: int = 1) -> dict:
    """The bound that applies to one run, from its state when the intruder set off (issue 15).

    ``certificate_dynamic_m`` = the team's in-formation dynamic certificate
    (``mav_bridge.config.team_certificate``: worst hull, threat, tuned gain k') plus the formation
    error max_i |c_i - c_i*| the boats carried at t0 (boats at ``c0``, intruder at ``x0``; None: no
    state known, the error is left out and ``formation_error_t0_m`` is None);
    ``certificate_tolerance_m`` = (v_i + v_r) x the setpoint period. For a law without a certificate
    (the paper's), or a run with several intruders (the certificate is for one), both are None.
    ``certificate_kinematic_m`` and ``gain`` are the team's whatever the law.
    """
    from mav_bridge.config import team_certificate

    d = team_certificate(team_cfg)
    out = {"certificate_dynamic_m": None, "certificate_kinematic_m": float(d.kinematic_m), "gain": float(d.gain),
           "formation_error_t0_m": None, "certificate_tolerance_m": None}
    if law != "certified" or intruders > 1:
        return out
    err = None
    if c0 is not None and x0 is not None and len(c0) == team_cfg.n:
        err = formation_error_m(team_cfg.site, d.gain, c0, x0)
    out.update(certificate_dynamic_m=float(d.value_m) + (err or 0.0), formation_error_t0_m=err,
               certificate_tolerance_m=certificate_tolerance_m(team_cfg))
    return out


def within_certificate(miss_m, certificate_m, tolerance_m) -> bool | None:
    """The one definition of "within the certificate" (issue 15): TRUE miss <= certificate + tolerance,
    with the run's ``certificate_dynamic_m`` and ``certificate_tolerance_m`` (:func:`run_certificate`);
    None when any is unknown (the paper law: no certificate).

    >>> within_certificate(64.0, 62.2, 2.5), within_certificate(65.0, 62.2, 2.5), within_certificate(None, 62.2, 2.5)
    (True, False, None)
    """
    if miss_m is None or certificate_m is None or tolerance_m is None:
        return None
    return bool(miss_m <= certificate_m + tolerance_m)


def hull_accel_m_s2(team_cfg) -> float:
    """The team's acceleration limit, m/s^2: the worst boat's in the team file (``mav_bridge.config.team_hull``)."""
    from mav_bridge.config import team_hull

    return float(team_hull(team_cfg).accel_m_s2)


def hull_faults(results: dict) -> dict:
    """{boat id: {key: {"team_file": v, "mock": v}}} of every boat whose mock hull is not the team
    file's (a faults file's ``[boat]`` / ``[boats.<id>]`` hull keys), from the mock's results.json."""
    return {bid: dict(st.get("hull_fault_keys") or {}) for bid, st in (results.get("boats") or {}).items()
            if isinstance(st, dict) and st.get("hull_fault")}


def _local(site, lonlat) -> np.ndarray:
    a = np.asarray(lonlat, dtype=float).reshape(-1, 2)
    x, y = site.frame.to_local(a[:, 0], a[:, 1])
    return np.column_stack([np.asarray(x, float), np.asarray(y, float)])


def _boat_arrays(site, trace):
    """Per boat id: (t_s[T], xy[T,2], s_m[T]) from the trace."""
    ids = sorted({bid for rec in trace for bid in rec.get("boats", {})})
    out = {}
    for bid in ids:
        rows = [(rec["t_s"], rec["boats"][bid][0], rec["boats"][bid][1]) for rec in trace if bid in rec.get("boats", {})]
        if not rows:
            continue
        arr = np.asarray(rows, dtype=float)
        xy = _local(site, arr[:, 1:3])
        out[bid] = (arr[:, 0], xy, site.boundary.arclength_of(xy))
    return out


def _intruder_arrays(site, trace):
    ids = sorted({k for rec in trace for k in rec.get("intruders", {})})
    out = {}
    for iid in ids:
        rows = [(rec["t_s"], *rec["intruders"][iid][:2]) for rec in trace if iid in rec.get("intruders", {})]
        arr = np.asarray(rows, dtype=float)
        xy = _local(site, arr[:, 1:3])
        out[iid] = (arr[:, 0], xy, site.boundary.arclength_of(xy))
    return out


def summarise_run(team_cfg, attack: str, law: str, results: dict, trace: list[dict], *,
                  t_go_s: float | None = None, daemon_stats: dict | None = None) -> dict:
    """One row of summary.json for one attack and law.

    W(t0) is evaluated at t0 = ``t_go_s``, the instant the intruder set off
    (the first traced instant at or after it), with the TRUE boat positions.
    """
    from guidance import certificate, escape_margin

    site = team_cfg.site
    v_r, v_i = team_cfg.team.v_r_m_s, team_cfg.threat.v_i_m_s
    n = len(team_cfg.boats)
    cert_m = float(certificate(site.region, n, v_r, v_i))
    margin_t0_m = c0 = x0 = None
    if trace:
        first = next((r for r in trace if r.get("intruders") and r.get("boats")
                      and (t_go_s is None or r["t_s"] >= t_go_s)), None)
        if first is not None:
            boats = _local(site, [b[:2] for b in first["boats"].values()])
            c0 = np.sort(site.boundary.arclength_of(boats))
            x0 = _local(site, [next(iter(first["intruders"].values()))[:2]])[0]
            if len(first["boats"]) != n:
                c0 = None                   # a boat missing at t0: no formation error to state
            margin_t0_m = float(escape_margin(site.region, np.sort(site.boundary.arclength_of(boats)), x0,
                                              v_r, v_i)[0])
    radio = results.get("radio", {}) or {}
    lost = _sum_key(radio, ("lost_uplink",))
    if lost is not None:
        lost += _sum_key(radio, ("lost_downlink",)) or 0
    boats_stats = results.get("boats", {}) or {}
    received = _sum_key(boats_stats, ("setpoints_received",))
    accepted = _sum_key(boats_stats, ("setpoints_accepted",))
    dstats = daemon_stats or {}
    sent = _sum_key(dstats, ("setpoints_sent",))
    late = _sum_key(dstats, ("late_ticks",))            # ticks > half a period late (diagnostic)
    missed = _sum_key(dstats, ("setpoint_gaps_over_tolerance",))
    tol_s = float(getattr(team_cfg.team, "setpoint_gap_tolerance_s", 0.5))
    ap_gaps = None
    if boats_stats and all("setpoint_gaps_long_s" in b for b in boats_stats.values()):
        ap_gaps = sum(sum(1 for g in b["setpoint_gaps_long_s"] if g > tol_s) for b in boats_stats.values())
    intruders = []
    for rec in results.get("intruders", []):
        intruders.append({
            "mmsi": rec.get("mmsi"),
            "outcome": rec.get("outcome"),
            "miss_m": _num(rec.get("miss_m")),
            "t_cross_s": _num(rec.get("t_cross_s")),
            "s_cross_m": _num(rec.get("s_cross_m")),
            "lon_deg": _num(rec.get("lon_deg")),
            "lat_deg": _num(rec.get("lat_deg")),
            "nearest_boat": rec.get("nearest_boat"),
        })
    main = intruders[0] if intruders else {}
    # the certificate is proven for one intruder: a run with several is not judged against it
    certified = law == "certified" and len(intruders) <= 1
    lag_m = _formation_lag_at_crossing(team_cfg, trace, main) if certified else None
    rc = run_certificate(team_cfg, law, c0, x0, intruders=len(intruders))
    return {
        "attack": attack,
        "law": law,
        "outcome": main.get("outcome"),
        "miss_m": main.get("miss_m"),
        "eps_m": team_cfg.threat.eps_m,
        "certificate_m": cert_m,                  # kinematic, in formation (DESIGN sec. 3)
        "certificate_kind": "kinematic",
        # the bound for this run (run_certificate): dynamic, from the state at t0; null for the paper law
        "certificate_dynamic_m": rc["certificate_dynamic_m"],
        "certificate_kinematic_m": rc["certificate_kinematic_m"],
        "gain": rc["gain"],
        "formation_error_t0_m": rc["formation_error_t0_m"],
        "certificate_tolerance_m": rc["certificate_tolerance_m"],
        "within_certificate": within_certificate(main.get("miss_m"), rc["certificate_dynamic_m"],
                                                 rc["certificate_tolerance_m"]),
        # |c_j - c_j*| of the boat nearest the crossing, at the crossing (the certificate assumes 0)
        "formation_lag_at_crossing_m": lag_m,
        "margin_t0_m": margin_t0_m,
        "t_cross_s": main.get("t_cross_s"),
        "s_cross_m": main.get("s_cross_m"),
        "cross_lon_deg": main.get("lon_deg"),
        "cross_lat_deg": main.get("lat_deg"),
        "nearest_boat": main.get("nearest_boat"),
        "t0_s": t_go_s,
        "setpoints_sent": sent,
        "setpoints_received": received,
        "setpoints_accepted": accepted,
        "missed_periods": missed,                 # setpoint gaps beyond the tolerance, by the daemons
        "autopilot_gaps_over_tolerance": ap_gaps,  # the same, as the autopilots saw the stream
        "late_ticks": late,
        "radio_packets_lost": lost,
        "intruders": intruders,
        # the mock's hulls were not the team file's (a faults file's hull keys): the run tests a hull
        # worse (or better) than the guidance was told about
        "hull_fault": bool(hull_faults(results)),
        "hull_faults": hull_faults(results),
    }


def _formation_lag_at_crossing(team_cfg, trace, rec) -> float | None:
    """How far the boat nearest the crossing was from its place in the tuned certified formation
    c_j* = k' a(x) + (1 - k') b_j (rank j along S, k' the team's gain) when the intruder crossed, m.

    The dynamic certificate bounds this for the team file's hull; a hull that cannot keep up shows here. None without a crossing or a trace record at it.
    """
    from guidance.certified import formation_targets, threat_point

    nb, t_cross = rec.get("nearest_boat"), rec.get("t_cross_s")
    if nb is None or t_cross is None or not trace:
        return None
    site = team_cfg.site
    n = len(team_cfg.boats)
    near = [r for r in trace if len(r.get("boats", {})) == n and r.get("intruders") and nb in r["boats"]]
    if not near:
        return None
    r = min(near, key=lambda r: abs(r["t_s"] - t_cross))
    ids = list(r["boats"])
    c = site.boundary.arclength_of(_local(site, [b[:2] for b in r["boats"].values()]))
    iid = str(rec.get("mmsi")) if str(rec.get("mmsi")) in r["intruders"] else next(iter(r["intruders"]))
    x = _local(site, [r["intruders"][iid][:2]])[0]
    from mav_bridge.config import team_certificate

    a = float(np.asarray(threat_point(site.region, x.reshape(1, 2))).reshape(-1)[0])
    target = np.asarray(formation_targets(site.boundary.length_m, n, team_certificate(team_cfg).gain, a)).reshape(-1)
    rank = int(np.argsort(np.argsort(c))[ids.index(nb)])
    return float(abs(c[ids.index(nb)] - target[rank]))


def _num(v):
    return None if v is None else float(v)


def _sum_key(table, keys) -> int | None:
    """Sum of the first matching counter over a {name: {counter: value}} table."""
    total, found = 0, False
    for entry in table.values() if isinstance(table, dict) else []:
        if not isinstance(entry, dict):
            continue
        for k in keys:
            if isinstance(entry.get(k), (int, float)):
                total += entry[k]
                found = True
                break
    return int(total) if found else None


def _fmt(v, spec=".1f", none="-"):
    return none if v is None else format(v, spec)


def one_line(row: dict) -> str:
    dyn = row.get("certificate_dynamic_m")
    cert = (f"certificate {_fmt(dyn)} m dynamic, {_fmt(row['certificate_m'])} m kinematic" if dyn is not None
            else f"no certificate; kinematic {_fmt(row['certificate_m'])} m")
    return (f"{row['attack']:>9} / {row['law']:<9}: {row['outcome'] or '?':<11} "
            f"miss {_fmt(row['miss_m'])} m ({cert}, "
            f"eps {_fmt(row['eps_m'])} m, W(t0) {_fmt(row['margin_t0_m'])} m), "
            f"crossed at s = {_fmt(row['s_cross_m'], '.0f')} m, t = {_fmt(row['t_cross_s'])} s")


# -- the reading ------------------------------------------------------------------

def _why_outside(row, tol_m, accel_m_s2, v_r) -> str:
    """Why a certified run's TRUE miss is above its certificate + tolerance: what the report measures
    in the run (the nearest boat's distance from its place in the tuned formation at the crossing,
    setpoint gaps, radio loss) and the hull's own scale (v_r^2 / (2a))."""
    cert_m = row["certificate_dynamic_m"]
    excess = row["miss_m"] - cert_m - tol_m
    parts = []
    lag = row.get("formation_lag_at_crossing_m")
    if lag is not None and lag > tol_m:
        parts.append(f"at the crossing the boat nearest it ({row.get('nearest_boat')}) was {lag:.1f} m from its "
                     "place in the certified formation")
    if accel_m_s2:
        slide = v_r ** 2 / (2 * accel_m_s2)
        parts.append(f"the hulls accelerate at {accel_m_s2:g} m/s^2: a boat whose place starts moving along S at "
                     f"v_r falls v_r^2 / (2a) = {slide:.0f} m behind before it matches the speed "
                     f"(2 v_r^2 / a = {4 * slide:.0f} m if the place reverses), which the dynamic certificate "
                     "bounds only for the hull the team file states")
    if row.get("hull_fault"):
        parts.append("the mock's hulls were worse than the team file states (hull fault: "
                     + hull_fault_text(row.get("hull_faults") or {}) + ")")
    trouble = [f"{v} {k}" for k, v in (("setpoint gaps beyond tolerance", row.get("missed_periods")),
                                        ("radio packets lost", row.get("radio_packets_lost"))) if v]
    if trouble:
        parts.append("the run also had " + ", ".join(trouble))
    why = "; ".join(parts) if parts else "no term the report measures explains it: read the run's logs"
    return (f"{row['attack']} / {row['law']}: TRUE miss {row['miss_m']:.1f} m > {cert_m:.1f} + {tol_m:.1f} m "
            f"(by {excess:.1f} m). Why: {why}.")


def reading(team_cfg, rows, *, notes=()) -> list[str]:
    """The paragraph of summary.md that makes the table read on its own (Markdown lines).

    What the certificates are (the kinematic eps* and the dynamic one for the team's hull and
    threat), why runs 'escape' when eps is below it, and which certified runs are not within it
    (:func:`within_certificate`) and why.
    """
    from mav_bridge.config import team_certificate, team_hull, team_size_dynamic, team_threat

    site = team_cfg.site
    n = len(team_cfg.boats)
    v_r, v_i, eps = team_cfg.team.v_r_m_s, team_cfg.threat.v_i_m_s, team_cfg.threat.eps_m
    k = min(v_r / v_i, 1.0)
    L = site.boundary.length_m
    d = team_certificate(team_cfg)
    cert_m, dyn_m = float(d.kinematic_m), float(d.value_m)
    hull, threat = team_hull(team_cfg), team_threat(team_cfg)
    tol_m = certificate_tolerance_m(team_cfg)
    lim = ", ".join(f"{name} {v:g}" for name, v in (("lateral", threat.lat_accel_m_s2),
                                                    ("speed change", threat.accel_m_s2)) if math.isfinite(v))
    out = [
        "## Reading",
        "",
        f"**The certificates.** The kinematic eps* = (1 - k) L / (2n) = (1 - {k:.3f}) x {L:.0f} m / (2 x {n}) = "
        f"{cert_m:.1f} m (k = v_r / v_i{'' if site.boundary.is_straight else ', plus the term for a bent S'}; "
        "DESIGN sec. 3) is what the certified law guarantees to boats that change speed instantly: once they "
        "are in formation no intruder motion gets a miss above it, and on a straight S no strategy guarantees "
        f"less. The team's hulls are not instant (worst boat: {hull.accel_m_s2:g} m/s^2, brake "
        f"{hull.brake_m_s2:g} m/s^2, turn {hull.turn_rate_deg_s:g} deg/s, latency {hull.latency_s:g} s; the "
        f"intruder {'kinematic' if threat.kinematic else 'limited to ' + lim + ' m/s^2'}): the **dynamic "
        f"certificate** for them is {dyn_m:.1f} m with the gain k' = {d.gain:.3f} (coverage "
        f"{d.coverage_m:.1f} + curvature {d.curvature_m:.1f} + tracking lag {d.lag_m:.1f} + latency "
        f"{d.latency_m:.1f} m; `guidance.certified.dynamic_certificate`). It too holds in formation: a run "
        "that starts out of formation carries that error on top, and each run's bound below includes it.",
        "",
    ]
    if eps < dyn_m:
        need = team_size_dynamic(team_cfg)
        out += [
            f"**Why the runs 'escape'.** eps = {eps:g} m is the operator's tolerance from the team file "
            f"(`threat.eps_m`), not what the law can do: it is below the certificate, so an intruder can "
            f"always pass more than eps from every boat, and 'escaped' at eps is the expected outcome. The "
            f"number to read is the TRUE miss against the certificate"
            + (f"; {need} boats would guarantee eps with these hulls (`usv-intercept site show`)." if need else "."),
            "",
        ]
    else:
        out += [f"**eps** = {eps:g} m (the operator's tolerance) is at or above the certificate, so a certified "
                "run that starts in formation intercepts.", ""]
    several = [r for r in rows if len(r.get("intruders") or []) > 1]
    certified = [r for r in rows if r.get("within_certificate") is not None]
    outside = [r for r in certified if r.get("within_certificate") is False]
    rule = (f"A certified run is *within the certificate* when its TRUE miss <= its certificate + (v_i + v_r) x "
            f"setpoint period, its certificate being the dynamic one ({dyn_m:.1f} m) plus the formation error "
            f"max_i |c_i - c_i*| the boats carried when the intruder set off (c_i* = k' a + (1 - k') b_i), and "
            f"{tol_m:.1f} m what boat and intruder close in one setpoint period. The paper's law has no "
            "certificate: its runs are for comparison.")
    if several:
        out += [f"This site sends {max(len(r['intruders']) for r in several)} intruders at once. The certificate "
                "is proven for one intruder, so these runs are not judged against it (within certificate: -); "
                "the table's miss is the first intruder's, summary.json has each one's.", ""]
    if not certified:
        if not several:
            out += [rule + " No certified run finished.", ""]
    elif not outside:
        out += [rule + (f" Every certified run ({', '.join(r['attack'] for r in certified)}) is within it."
                        if len(certified) > 1 else f" The certified run ({certified[0]['attack']}) is within it."), ""]
    else:
        out += [rule + f" **Not within the certificate** ({len(outside)} of {len(certified)}):", ""]
        out += [f"- {_why_outside(r, tol_m, hull_accel_m_s2(team_cfg), v_r)}" for r in outside]
        out += [""]
    faulted = [r for r in rows if r.get("hull_fault")]
    if faulted:
        out += ["**Hull faults.** In these runs the mock's hulls were not the ones the team file gives the "
                "guidance (a faults file's hull keys): the run tests a boat worse than claimed.", ""]
        out += [f"- {r['attack']} / {r['law']}: {hull_fault_text(r['hull_faults'])}" for r in faulted] + [""]
    out += [f"- {note}" for note in notes] + ([""] if notes else [])
    return out


def hull_fault_text(faults: dict) -> str:
    """'b2 max_accel_m_s2 0.5 (team file 1), ...' for :func:`hull_faults`' table."""
    return "; ".join(f"{bid} " + ", ".join(f"{k} {v['mock']:g} (team file {v['team_file']:g})"
                                           for k, v in keys.items()) for bid, keys in sorted(faults.items()))


# -- pictures -------------------------------------------------------------------

#: S, P1 and P2; no boat is drawn in it
S_COLOUR = "#c0392b"
ESCAPED_COLOUR = "#f39c12"
INTERCEPTED_COLOUR = "#27ae60"
INTRUDER_COLOUR = "black"
#: one line style per intruder (several on one site)
INTRUDER_STYLES = ("--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)))


def _end_labels(ax, s_xy, span) -> None:
    """P1 and P2 beyond the ends of S, each pushed away from the line so nothing sits on it."""
    for name, p, q in (("P1", s_xy[0], s_xy[1]), ("P2", s_xy[-1], s_xy[-2])):
        ax.plot(*p, "o", color=S_COLOUR, ms=6, zorder=3)
        d = (p - q) / max(np.hypot(*(p - q)), 1e-9)
        ax.annotate(name, p, xytext=(22 * d[0], 22 * d[1]), textcoords="offset points", ha="center",
                    va="center", fontsize=9, weight="bold", zorder=7,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def draw_site(ax, site) -> None:
    """Water, keep-out holes, S with P1/P2, a scale bar and a north arrow, in local metres."""
    poly = site.region.polygon
    ext = np.asarray(poly.exterior.coords)
    ax.fill(ext[:, 0], ext[:, 1], color="#cfe6f5", zorder=0, label="water R")
    ax.plot(ext[:, 0], ext[:, 1], color="#6a9fc4", lw=0.8, zorder=1)
    for i, hole in enumerate(poly.interiors):
        h = np.asarray(hole.coords)
        ax.fill(h[:, 0], h[:, 1], facecolor="#e8e2d0", hatch="//", edgecolor="#9b8f6f", zorder=1,
                label="land or keep-out (not R)" if i == 0 else None)
    s = site.boundary.vertices
    ax.plot(s[:, 0], s[:, 1], color=S_COLOUR, lw=3, zorder=2, label="guarded line S")
    minx, miny, maxx, maxy = poly.bounds
    span = max(maxx - minx, maxy - miny)
    _end_labels(ax, s, span)
    ax.set_aspect("equal")
    bar = 10 ** math.floor(math.log10(span / 4))
    bar *= 5 if span / bar > 20 else (2 if span / bar > 8 else 1)
    x0, y0 = maxx - 0.05 * (maxx - minx) - bar, miny + 0.04 * (maxy - miny)
    ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=3, zorder=5)
    ax.text(x0 + bar / 2, y0 + 0.015 * span, f"{bar:g} m", ha="center", va="bottom", fontsize=8, zorder=5)
    # true north at the site centre, from the frame (grid north may differ)
    cx, cy = (minx + maxx) / 2, (miny + maxy) / 2
    lon, lat = site.frame.to_lonlat(cx, cy)
    nx, ny = site.frame.to_local(float(lon), float(lat) + 1e-3)
    d = np.array([float(nx) - cx, float(ny) - cy])
    d /= np.linalg.norm(d)
    ax_x, ax_y = maxx - 0.06 * (maxx - minx), maxy - 0.12 * (maxy - miny)
    ax.annotate("N", xy=(ax_x + d[0] * 0.06 * span, ax_y + d[1] * 0.06 * span), xytext=(ax_x, ax_y),
                arrowprops=dict(arrowstyle="-|>", color="k"), ha="center", va="center", fontsize=9,
                weight="bold", zorder=5)
    ax.set_xlabel("x (m, local frame)")
    ax.set_ylabel("y (m)")


def _end_ticks(axis, L: float) -> None:
    """Ticks along S with its ends named: 'P1' at 0, 'P2' at L (round ticks too near an end dropped)."""
    from matplotlib.ticker import MaxNLocator

    inner = [v for v in MaxNLocator(nbins=6).tick_values(0.0, L) if 0.08 * L < v < 0.92 * L]
    axis.set_ticks([0.0, *inner, L])
    axis.set_ticklabels(["P1  0", *(f"{v:g}" for v in inner), f"P2  {L:.0f}"])


def _water_side(site) -> float:
    """+1 if R lies to the left of S (walking P1 -> P2), else -1."""
    import shapely

    bd = site.boundary
    mid = 0.5 * bd.length_m
    t = bd.tangent_at(mid)
    p = bd.point_at(mid) + 1.0 * np.array([-t[1], t[0]])
    return 1.0 if shapely.contains_xy(site.region.polygon, p[0], p[1]) else -1.0


def along_s(site, xy):
    """(s, d): arc length along S and signed distance from S, positive on the water side, m."""
    bd = site.boundary
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    s, d = bd.project(xy)
    foot = bd.point_at(s)
    t = bd.tangent_at(s)
    cross = t[:, 0] * (xy[:, 1] - foot[:, 1]) - t[:, 1] * (xy[:, 0] - foot[:, 0])
    return s, np.where(cross * _water_side(site) < 0, -d, d)


def _crossings(site, row):
    """(rec, xy) of every intruder that crossed, in local metres."""
    out = []
    for rec in row["intruders"]:
        if rec.get("lon_deg") is not None:
            out.append((rec, _local(site, [[rec["lon_deg"], rec["lat_deg"]]])[0]))
    return out


def _crossing_style(rec, several: bool = False) -> dict:
    won = rec.get("outcome") == "intercepted"
    who = f" of {rec.get('mmsi')}" if several else ""
    return dict(marker="X", color=INTERCEPTED_COLOUR if won else ESCAPED_COLOUR, ms=11, mec="k", ls="none",
                zorder=8, label=f"crossing{who} ({rec['outcome']}, TRUE miss {_fmt(rec['miss_m'])} m)")


def plot_map(fig, gs_row, team_cfg, row, trace, *, legend: bool = True):
    """One run's map: the whole site (left) and a panel along S, the across-S scale stretched (right).

    Returns the two axes. The legend (to the right) holds every symbol of both panels.
    """
    site = team_cfg.site
    bd = site.boundary
    ax = fig.add_subplot(gs_row[0])
    az = fig.add_subplot(gs_row[1])
    draw_site(ax, site)
    boats = _boat_arrays(site, trace)
    intruders = _intruder_arrays(site, trace)
    colours = boat_colours(len(boats))
    d_max = 0.0
    for (bid, (_, xy, _)), col in zip(boats.items(), colours):
        ax.plot(xy[:, 0], xy[:, 1], color=col, lw=1.6, zorder=4, label=f"boat {bid}")
        ax.plot(*xy[0], "s", color=col, mec="k", mew=0.5, ms=5, zorder=5)
        s, d = along_s(site, xy)
        d_max = max(d_max, float(np.max(np.abs(d))))
        az.plot(s, d, color=col, lw=1.6, zorder=4)
        az.plot(s[0], d[0], "s", color=col, mec="k", mew=0.5, ms=5, zorder=5)
    for j, (iid, (_, xy, _)) in enumerate(intruders.items()):
        lab = "intruder" + (f" {iid}" if len(intruders) > 1 else "")
        ls = INTRUDER_STYLES[j % len(INTRUDER_STYLES)]
        ax.plot(xy[:, 0], xy[:, 1], color=INTRUDER_COLOUR, lw=1.2, ls=ls, zorder=4, label=lab + " track")
        ax.plot(*xy[0], "^", color=INTRUDER_COLOUR, ms=7, zorder=5)
        s, d = along_s(site, xy)
        az.plot(s, d, color=INTRUDER_COLOUR, lw=1.2, ls=ls, zorder=4)
        az.plot(s[0], d[0], "^", color=INTRUDER_COLOUR, ms=7, zorder=5)
    several = len(row["intruders"]) > 1
    for rec, cp in _crossings(site, row):
        ax.plot(*cp, **_crossing_style(rec, several))
        s_c = rec["s_cross_m"] if rec.get("s_cross_m") is not None else float(bd.arclength_of(cp[None])[0])
        az.plot(s_c, 0.0, **_crossing_style(rec, several))
        if rec.get("t_cross_s") is not None:
            for (bid, (t, xy, _)), col in zip(boats.items(), colours):
                j = int(np.argmin(np.abs(t - rec["t_cross_s"])))
                s, d = along_s(site, xy[j])
                az.plot(s[0], d[0], "o", color=col, mec="k", mew=0.6, ms=6, zorder=6)
        nb = rec.get("nearest_boat")
        if nb in boats and rec.get("t_cross_s") is not None:
            t, xy, _ = boats[nb]
            j = int(np.argmin(np.abs(t - rec["t_cross_s"])))
            ring = dict(marker="o", mfc="none", mec="k", ms=14, mew=1.5, ls="none", zorder=7)
            ax.plot(*xy[j], **ring)
            s, d = along_s(site, xy[j])
            az.plot(s[0], d[0], **ring)
    # the panel along S: S is the x axis, P1 at 0 and P2 at L; the water side up
    L = bd.length_m
    top = max(4.0 * d_max, 3.0 * team_cfg.threat.eps_m, 40.0)
    az.axhline(0.0, xmin=0, xmax=1, color=S_COLOUR, lw=3, zorder=2)
    az.set_xlim(-0.03 * L, 1.03 * L)
    az.set_ylim(-0.12 * top, top)
    _end_ticks(az.xaxis, L)
    az.set_xlabel("along S (m, from P1)")
    az.set_ylabel("off S toward the water (m)")
    az.set_title("along S (across-S scale stretched; tracks beyond the top are cut)", fontsize=9)
    az.grid(True, color="0.85", lw=0.5)
    ax.set_title(f"{row['attack']} vs {row['law']} law", fontsize=10)
    if legend:
        handles, labels = ax.get_legend_handles_labels()
        from matplotlib.lines import Line2D

        extra = [(Line2D([], [], marker="s", color="0.5", mec="k", mew=0.5, ls="none", ms=5), "boat start"),
                 (Line2D([], [], marker="o", color="0.5", mec="k", mew=0.6, ls="none", ms=6),
                  "boat at the crossing (right panel)"),
                 (Line2D([], [], marker="^", color=INTRUDER_COLOUR, ls="none", ms=7), "intruder start"),
                 (Line2D([], [], marker="o", mfc="none", mec="k", ms=12, mew=1.5, ls="none"),
                  "nearest boat at the crossing")]
        for h, lab in extra:
            handles.append(h)
            labels.append(lab)
        az.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return ax, az


def plot_timeline(ax, team_cfg, row, trace, *, legend: bool = True) -> None:
    """Arc length along S over simulated time: each boat, the intruder's projection, an eps band
    around its threat point a(x), the crossing, and the ends of S (P1 at 0, P2 at L)."""
    from guidance.certified import threat_point

    site = team_cfg.site
    L = site.boundary.length_m
    eps = team_cfg.threat.eps_m
    boats = _boat_arrays(site, trace)
    for (bid, (t, _, s)), col in zip(boats.items(), boat_colours(len(boats))):
        ax.plot(t, s, color=col, lw=1.3, label=f"boat {bid}", zorder=3)
    for j, (iid, (t, xy, s)) in enumerate(_intruder_arrays(site, trace).items()):
        who = "intruder" + (f" {iid}" if j or len(row["intruders"]) > 1 else "")
        ax.plot(t, s, color=INTRUDER_COLOUR, ls=INTRUDER_STYLES[j % len(INTRUDER_STYLES)], lw=1.2,
                label=f"{who}: projection on S", zorder=4)
        a = np.asarray(threat_point(site.region, xy), dtype=float)
        ax.fill_between(t, np.clip(a - eps, 0, L), np.clip(a + eps, 0, L), color="#f4d03f", alpha=0.8, lw=0,
                        zorder=1, label=f"threat point a(x) +/- eps ({eps:g} m)" if j == 0 else None)
    several = len(row["intruders"]) > 1
    for rec in row["intruders"]:
        if rec.get("t_cross_s") is not None and rec.get("s_cross_m") is not None:
            ax.plot(rec["t_cross_s"], rec["s_cross_m"], **_crossing_style(rec, several))
    if row.get("t0_s") is not None:
        ax.axvline(row["t0_s"], color="0.4", lw=0.8, ls=":", label="intruder sets off (t0)")
    for s_end in (0.0, L):
        ax.axhline(s_end, color=S_COLOUR, lw=0.8)
    ax.set_ylim(-0.06 * L, 1.06 * L)
    _end_ticks(ax.yaxis, L)
    ax.set_ylabel("arc length along S (m)")
    ax.set_title(f"{row['attack']} vs {row['law']} law: TRUE miss {_fmt(row['miss_m'])} m, "
                 f"certificate {_fmt(row.get('certificate_dynamic_m'))} m (kinematic {_fmt(row['certificate_m'])} m), "
                 f"eps {_fmt(row['eps_m'], 'g')} m", fontsize=9)
    ax.grid(True, color="0.9", lw=0.5)
    if legend:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _map_figure(team_cfg, runs):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(17, 5.8 * len(runs)))
    gs = fig.add_gridspec(len(runs), 2, width_ratios=[1.0, 1.55], wspace=0.18, hspace=0.3)
    for i, (row, trace) in enumerate(runs):
        plot_map(fig, (gs[i, 0], gs[i, 1]), team_cfg, row, trace)
    return fig


def _timeline_figure(team_cfg, runs):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.6 * len(runs) + 0.6))
    axes = fig.subplots(len(runs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (row, trace) in zip(axes, runs):
        plot_timeline(ax, team_cfg, row, trace)
    axes[-1].set_xlabel("simulated time (s), one axis for every run")
    ends = [rec["t_s"] for _, trace in runs for rec in trace[-1:]]
    if ends:
        axes[0].set_xlim(0.0, 1.02 * max(ends))
    return fig


def figures(team_cfg, runs) -> dict:
    """{"map.png": Figure, "timeline.png": Figure} for ``runs`` [(row, trace), ...] (not saved)."""
    return {"map.png": _map_figure(team_cfg, runs), "timeline.png": _timeline_figure(team_cfg, runs)}


def write_report(out: Path, team_cfg, site_dir: Path, speedup: float, wall_s: float, runs, *,
                 notes=(), backend: str = "mock") -> dict:
    """summary.json, summary.md, map.png, timeline.png in ``out``; returns the summary.

    ``notes``: one line each for what the demo left out (a comparison the site refuses).
    ``backend``: the boats' autopilots, "mock" or "sitl" (real ArduPilot SITL firmware).
    """
    rows = [r for r, _ in runs]
    summary = {
        "site": site_dir.name,
        "boats": len(team_cfg.boats),
        "v_r_m_s": team_cfg.team.v_r_m_s,
        "v_i_m_s": team_cfg.threat.v_i_m_s,
        "eps_m": team_cfg.threat.eps_m,
        "length_m": team_cfg.site.boundary.length_m,
        "speedup": speedup,
        "backend": backend,
        "wall_s": round(wall_s, 2),
        "notes": list(notes),
        "runs": rows,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if runs:
        for name, fig in figures(team_cfg, runs).items():
            fig.savefig(out / name, dpi=110, bbox_inches="tight")
    (out / "summary.md").write_text(summary_md(team_cfg, site_dir.name, speedup, wall_s, rows, notes=notes,
                                                        backend=backend))
    return summary


def summary_md(team_cfg, site_name: str, speedup: float, wall_s: float, rows, *, notes=(),
               backend: str = "mock") -> str:
    """The text of summary.md: the setting, the table, the reading, the pictures."""
    lines = [
        f"# usv-intercept demo: {site_name}",
        "",
        f"{len(team_cfg.boats)} boats at v_r = {team_cfg.team.v_r_m_s:g} m/s against an intruder of "
        f"v_i = {team_cfg.threat.v_i_m_s:g} m/s; S is {team_cfg.site.boundary.length_m:.0f} m long, "
        f"eps = {team_cfg.threat.eps_m:g} m. "
        + (f"ArduPilot SITL autopilots (one motor boat per boat), the mock's radio hub and intruder actor, and "
           f"the daemons ran at {speedup:g}x; {wall_s:.1f} s wall." if backend == "sitl" else
           f"Mock and daemons ran at {speedup:g}x; {wall_s:.1f} s wall."),
        ("Misses are measured by the intruder actor from TRUE boat positions (each SITL's SIM_STATE)."
         if backend == "sitl" else "Misses are measured by the mock from TRUE boat positions."),
        "",
        "| attack | law | outcome | TRUE miss (m) | certificate (m), dynamic / kinematic | within certificate | W(t0) (m) "
        "| t cross (s) | s cross (m) | crossing lon, lat | setpoints sent | radio lost |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ll = ("-" if r["cross_lon_deg"] is None
              else f"{r['cross_lon_deg']:.5f}, {r['cross_lat_deg']:.5f}")
        within = {True: "yes", False: "**NO**", None: "-"}[r.get("within_certificate")]
        lines.append(
            f"| {r['attack']} | {r['law']} | {r['outcome']} | {_fmt(r['miss_m'], '.2f')} | "
            f"{_fmt(r.get('certificate_dynamic_m'), '.2f')} / {_fmt(r['certificate_m'], '.2f')} | {within} | "
            f"{_fmt(r['margin_t0_m'], '.2f')} | "
            f"{_fmt(r['t_cross_s'])} | {_fmt(r['s_cross_m'], '.0f')} | {ll} | "
            f"{_fmt(r['setpoints_sent'], 'd')} | {_fmt(r['radio_packets_lost'], 'd')} |")
    lines += ["", *reading(team_cfg, rows, notes=notes),
              "![map](map.png)", "",
              "The map: left the whole site; right the same tracks along S (P1 at 0, P2 at L), the "
              "distance off S stretched so the boats' tracks show.", "",
              "![timeline](timeline.png)", "",
              "Per-boat MAVLink logs (.tlog, for MAVExplorer or mavlogdump.py) are in each run's "
              "`tlogs/` folder.", ""]
    return "\n".join(lines)
