"""Report of a loopback run (demo, fault campaign): numbers and pictures.

Numbers come from the mock's judgement with TRUE positions (results.json)
and from guidance (the certificate, W(t0) at the first traced instant).
Pictures are drawn in the site's local metric frame: the map (water, S with
P1/P2, scale bar, north arrow, tracks, crossing point, nearest boat) and the
timeline (arc length of every boat and the intruder's projection over time,
as in the paper's figures 5, 7 and 8).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["summarise_run", "one_line", "write_report", "default_t_max_s", "draw_site"]


def default_t_max_s(team_cfg) -> float:
    """Simulated time budget: the farthest water point reached at v_i, three times over, >= 120 s."""
    region = team_cfg.site.region
    minx, miny, maxx, maxy = region.polygon.bounds
    diag_m = math.hypot(maxx - minx, maxy - miny)
    return max(120.0, 3.0 * diag_m / team_cfg.threat.v_i_m_s)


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
    margin_t0_m = None
    if trace:
        first = next((r for r in trace if r.get("intruders") and r.get("boats")
                      and (t_go_s is None or r["t_s"] >= t_go_s)), None)
        if first is not None:
            boats = _local(site, [b[:2] for b in first["boats"].values()])
            c0 = np.sort(site.boundary.arclength_of(boats))
            x0 = _local(site, [next(iter(first["intruders"].values()))[:2]])[0]
            margin_t0_m = float(escape_margin(site.region, c0, x0, v_r, v_i)[0])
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
    return {
        "attack": attack,
        "law": law,
        "outcome": main.get("outcome"),
        "miss_m": main.get("miss_m"),
        "eps_m": team_cfg.threat.eps_m,
        "certificate_m": cert_m,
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
    }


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
    return (f"{row['attack']:>9} / {row['law']:<9}: {row['outcome'] or '?':<11} "
            f"miss {_fmt(row['miss_m'])} m (certificate {_fmt(row['certificate_m'])} m, "
            f"eps {_fmt(row['eps_m'])} m, W(t0) {_fmt(row['margin_t0_m'])} m), "
            f"crossed at s = {_fmt(row['s_cross_m'], '.0f')} m, t = {_fmt(row['t_cross_s'])} s")


# -- pictures -------------------------------------------------------------------

def draw_site(ax, site) -> None:
    """Water, keep-out holes, S with P1/P2, a scale bar and a north arrow, in local metres."""
    poly = site.region.polygon
    ext = np.asarray(poly.exterior.coords)
    ax.fill(ext[:, 0], ext[:, 1], color="#cfe6f5", zorder=0, label="water R")
    ax.plot(ext[:, 0], ext[:, 1], color="#6a9fc4", lw=0.8, zorder=1)
    for hole in poly.interiors:
        h = np.asarray(hole.coords)
        ax.fill(h[:, 0], h[:, 1], color="#e8e2d0", hatch="//", edgecolor="#9b8f6f", zorder=1)
    s = site.boundary.vertices
    ax.plot(s[:, 0], s[:, 1], color="#c0392b", lw=3, zorder=2, label="guarded line S")
    for name, p in (("P1", s[0]), ("P2", s[-1])):
        ax.plot(*p, "o", color="#c0392b", zorder=3)
        ax.annotate(name, p, textcoords="offset points", xytext=(6, 6), fontsize=9, weight="bold")
    ax.set_aspect("equal")
    minx, miny, maxx, maxy = poly.bounds
    span = max(maxx - minx, maxy - miny)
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


def _plot_map(ax, team_cfg, row, trace) -> None:
    site = team_cfg.site
    draw_site(ax, site)
    boats = _boat_arrays(site, trace)
    colors = _colors(len(boats))
    for (bid, (_, xy, _)), col in zip(boats.items(), colors):
        ax.plot(xy[:, 0], xy[:, 1], color=col, lw=1.6, label=f"boat {bid}", zorder=3)
        ax.plot(*xy[0], "s", color=col, ms=4)
    for iid, (_, xy, _) in _intruder_arrays(site, trace).items():
        ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.2, ls="--", label=f"intruder {iid}")
        ax.plot(*xy[0], "k^", ms=6)
    for rec in row["intruders"]:
        if rec.get("lon_deg") is None:
            continue
        cp = _local(site, [[rec["lon_deg"], rec["lat_deg"]]])[0]
        ax.plot(*cp, "X", color="#e67e22" if rec["outcome"] != "intercepted" else "#27ae60", ms=11,
                mec="k", zorder=6, label=f"crossing ({rec['outcome']}, miss {_fmt(rec['miss_m'])} m)")
        nb = rec.get("nearest_boat")
        if nb in boats and rec.get("t_cross_s") is not None:
            t, xy, _ = boats[nb]
            j = int(np.argmin(np.abs(t - rec["t_cross_s"])))
            ax.plot(*xy[j], "o", mfc="none", mec="k", ms=12, mew=1.5, zorder=6,
                    label=f"nearest boat {nb} at crossing")
    ax.set_title(f"{row['attack']} vs {row['law']} law", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _plot_timeline(ax, team_cfg, row, trace) -> None:
    site = team_cfg.site
    boats = _boat_arrays(site, trace)
    for (bid, (t, _, s)), col in zip(boats.items(), _colors(len(boats))):
        ax.plot(t, s, color=col, lw=1.2, label=f"boat {bid}")
    for iid, (t, _, s) in _intruder_arrays(site, trace).items():
        ax.plot(t, s, color="k", ls="--", lw=1.2, label=f"intruder {iid} (projection on S)")
    for rec in row["intruders"]:
        if rec.get("t_cross_s") is not None and rec.get("s_cross_m") is not None:
            ax.plot(rec["t_cross_s"], rec["s_cross_m"], "X", ms=10, mec="k",
                    color="#27ae60" if rec["outcome"] == "intercepted" else "#e67e22")
    ax.axhline(0, color="#c0392b", lw=0.6)
    ax.axhline(site.boundary.length_m, color="#c0392b", lw=0.6)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("arc length along S (m)")
    ax.set_title(f"{row['attack']} vs {row['law']} law: miss {_fmt(row['miss_m'])} m, "
                 f"certificate {_fmt(row['certificate_m'])} m", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _colors(n):
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _grid(n):
    cols = min(2, n)
    rows = math.ceil(n / cols)
    return rows, cols


def write_report(out: Path, team_cfg, site_dir: Path, speedup: float, wall_s: float, runs) -> dict:
    """summary.json, summary.md, map.png, timeline.png in ``out``; returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r, _ in runs]
    summary = {
        "site": site_dir.name,
        "boats": len(team_cfg.boats),
        "v_r_m_s": team_cfg.team.v_r_m_s,
        "v_i_m_s": team_cfg.threat.v_i_m_s,
        "eps_m": team_cfg.threat.eps_m,
        "length_m": team_cfg.site.boundary.length_m,
        "speedup": speedup,
        "wall_s": round(wall_s, 2),
        "runs": rows,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for name, fn, size in (("map.png", _plot_map, (9, 6)), ("timeline.png", _plot_timeline, (9, 4))):
        r, c = _grid(len(runs))
        fig, axes = plt.subplots(r, c, figsize=(size[0] * c, size[1] * r), squeeze=False)
        for ax, (row, trace) in zip(axes.flat, runs):
            fn(ax, team_cfg, row, trace)
        for ax in list(axes.flat)[len(runs):]:
            ax.set_visible(False)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
    lines = [
        f"# usv-intercept demo: {site_dir.name}",
        "",
        f"{len(team_cfg.boats)} boats at v_r = {team_cfg.team.v_r_m_s:g} m/s against an intruder of "
        f"v_i = {team_cfg.threat.v_i_m_s:g} m/s; S is {team_cfg.site.boundary.length_m:.0f} m long, "
        f"eps = {team_cfg.threat.eps_m:g} m. Mock and daemons ran at {speedup:g}x; {wall_s:.1f} s wall.",
        "Misses are measured by the mock from TRUE boat positions. The certificate is the certified "
        "law's proven bound (DESIGN sec. 3); the paper's law has no such bound.",
        "",
        "| attack | law | outcome | miss (m) | certificate (m) | W(t0) (m) | t cross (s) | s cross (m) "
        "| crossing lon, lat | setpoints sent | radio lost |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ll = ("-" if r["cross_lon_deg"] is None
              else f"{r['cross_lon_deg']:.5f}, {r['cross_lat_deg']:.5f}")
        lines.append(
            f"| {r['attack']} | {r['law']} | {r['outcome']} | {_fmt(r['miss_m'], '.2f')} | "
            f"{_fmt(r['certificate_m'], '.2f')} | {_fmt(r['margin_t0_m'], '.2f')} | "
            f"{_fmt(r['t_cross_s'])} | {_fmt(r['s_cross_m'], '.0f')} | {ll} | "
            f"{_fmt(r['setpoints_sent'], 'd')} | {_fmt(r['radio_packets_lost'], 'd')} |")
    lines += ["", "![map](map.png)", "", "![timeline](timeline.png)", "",
              "Per-boat MAVLink logs (.tlog, for MAVExplorer or mavlogdump.py) are in each run's "
              "`tlogs/` folder.", ""]
    (out / "summary.md").write_text("\n".join(lines))
    return summary
