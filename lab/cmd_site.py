"""``usv-intercept site show SITE [--plot OUT.png] [--json]``: a site at a glance.

SITE is a site folder (``site.geojson`` and, if present, ``team.toml``), a
``.geojson`` file, a team ``.toml`` file, or the bare name of a site under
``configs/`` (``sydney-heads``), resolved as the demo resolves it. Everything is validated first
(``mav_bridge.config``); a defect is one line on stderr and exit code 2.

Printed: the length L of S (frame and geodesic), R's area, convex or not and
why, the frame, how far S was snapped onto R's boundary; with a team file also
the certified law's guarantee eps* (DESIGN sec. 3), the static barrier's miss
L / (2n), the dynamic certificate for the team file's hulls and threat (worst
boat; with its tuned gain k') beside the kinematic eps*, and the team sizes
for the team's eps: static barrier, certified law with these hulls (the
dynamic certificate; the kinematic count beside it), and the paper's eq. 20
claim (a claim, not a guarantee) for an intruder detected at the mock's start.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point

from mav_bridge.config import REPO_CONFIGS, Site, TeamConfig, load_site, load_team, resolve_site
from mav_bridge.errors import UsageError
from sitl_mock.teamfile import load_mock

__all__ = ["add_arguments", "run", "summarise", "plot_site"]


def add_arguments(parser, command: str) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print a site's geometry, frame, certificate and team sizes",
                          description="print a site's geometry, frame, certificate and team sizes")
    show.add_argument("site", metavar="SITE",
                      help="site folder, .geojson file, team .toml file, or the name of a site under configs/ "
                           "(e.g. sydney-heads)")
    show.add_argument("--plot", metavar="OUT.png", help="also draw the site (metres) to this PNG file")
    show.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    show.add_argument("--crs", metavar="CRS", help="projected CRS for the frame (overrides the team file's frame.crs)")


def _load(target: str, crs: str | None) -> tuple[Site, TeamConfig | None]:
    p = Path(target)
    if not p.exists():
        if not (REPO_CONFIGS / target).is_dir():
            raise UsageError(f"SITE {target!r}: no such file or folder, nor a site of that name in {REPO_CONFIGS}")
        p = resolve_site(target)          # a bare name under configs/, as the demo takes it
    team_file = p / "team.toml" if p.is_dir() else (p if p.suffix.lower() == ".toml" else None)
    if team_file is not None and team_file.is_file():
        cfg = load_team(team_file, crs=crs)
        return cfg.site, cfg
    if p.is_dir() and not (p / "site.geojson").exists() and team_file is None:
        raise UsageError(f"SITE {target!r}: folder has neither site.geojson nor team.toml")
    return load_site(p, crs=crs), None


def summarise(site: Site, cfg: TeamConfig | None) -> dict:
    """The numbers ``site show`` prints, as a JSON-ready dict."""
    b = site.boundary
    p1 = site.guarded_lonlat[0]
    p2 = site.guarded_lonlat[-1]
    out = {
        "folder": str(site.folder),
        "geojson": str(site.geojson_path),
        "team_file": None if cfg is None else str(cfg.path),
        "frame": site.frame.description,
        "length_m": b.length_m,
        "geodesic_length_m": site.geodesic_length_m,
        "straight": bool(b.is_straight),
        "vertices": int(b.vertices.shape[0]),
        "p1_lonlat": [float(p1[0]), float(p1[1])],
        "p2_lonlat": [float(p2[0]), float(p2[1])],
        "area_m2": site.area_m2,
        "convex": site.is_convex,
        "nonconvex_reason": site.nonconvex_reason,
        "water_holes": len(site.water_lonlat) - 1,
        "keep_out_areas": len(site.keep_out_lonlat),
        "snap_m": site.snap_m,
        "convexified_m": site.convexified_m,
        "scenarios": [str(s) for s in site.scenarios],
    }
    if cfg is not None:
        from guidance.certified import (certificate, team_size_certified, team_size_paper_claim,
                                        team_size_static)
        n = cfg.n
        v_r, v_i, eps = cfg.team.v_r_m_s, cfg.threat.v_i_m_s, cfg.threat.eps_m
        L = b.length_m
        from mav_bridge.config import team_certificate, team_hull, team_size_dynamic, team_threat

        cert = float(certificate(site.region, n, v_r, v_i))
        dyn = team_certificate(cfg)
        ix, iy = site.to_local(*load_mock(cfg).intruder_start[0])
        d_m = float(shapely.distance(b.line, Point(float(ix), float(iy))))
        out["team"] = {
            "boats": [bt.id for bt in cfg.boats],
            "n": n,
            "v_r_m_s": v_r,
            "v_i_m_s": v_i,
            "k": v_r / v_i,
            "eps_m": eps,
            "law": cfg.team.law,
            "certificate_m": cert,
            "certificate_ok": cert <= eps,
            "static_barrier_miss_m": L / (2 * n),
            "team_size_static": team_size_static(L, eps),
            "team_size_certified": team_size_certified(site.region, eps, v_r, v_i),
            # issue 15: the bound with the team file's hulls (worst boat) and threat, and the sizing from it
            "hull": team_hull(cfg).as_dict(),
            "threat_limits": team_threat(cfg).as_dict(),
            "certificate_dynamic_m": float(dyn.value_m),
            "certificate_dynamic_ok": float(dyn.value_m) <= eps,
            "gain": float(dyn.gain),
            "certificate_terms_m": {"coverage": float(dyn.coverage_m), "curvature": float(dyn.curvature_m),
                                    "lag": float(dyn.lag_m), "latency": float(dyn.latency_m)},
            "team_size_certified_dynamic": team_size_dynamic(cfg),
            "paper_claim_d_m": d_m,
            "team_size_paper_claim": team_size_paper_claim(L, eps, d_m, v_r, v_i),
            **_sensing(cfg),                    # issue 17: blind and patrol postures
        }
    return out


def _sensing(cfg: TeamConfig) -> dict:
    """The blind guarantee (a track lost beyond the daemons' hold-over, worst loss point of R) and the
    patrol posture's guarantee at first detection (``[threat] detection_range_m``; null without)."""
    from mav_bridge.config.sensing import team_blind_guarantee, team_patrol_plan
    from mav_bridge.daemon.model import TimingConfig

    hold_s = min(cfg.threat.track_timeout_s, TimingConfig().track_predict_s)
    blind = team_blind_guarantee(cfg, hold_s)
    patrol = team_patrol_plan(cfg)
    return {"blind_guarantee_m": None if blind is None else float(blind[0]), "blind_hold_over_s": hold_s,
            "detection_range_m": cfg.threat.detection_range_m,
            "patrol_guarantee_m": None if patrol is None else float(patrol.value_m),
            "patrol_gain": None if patrol is None else float(patrol.gain)}


def _sensing_lines(t: dict) -> list:
    out = []
    if t.get("blind_guarantee_m") is not None:
        out.append(f"  track lost beyond its {t['blind_hold_over_s']:g} s hold-over: the blind posture guarantees a miss "
                   f"<= {t['blind_guarantee_m']:.2f} m (worst loss point of R; the static barrier's "
                   f"{t['static_barrier_miss_m']:.2f} m in the limit)")
    if t.get("patrol_guarantee_m") is not None:
        out.append(f"  detection range {t['detection_range_m']:g} m: patrol posture gain {t['patrol_gain']:.3f} (0: static "
                   f"barrier, {t['gain']:.3f}: centred formation) guarantees a miss <= {t['patrol_guarantee_m']:.2f} m "
                   f"from first detection (in formation: {t['certificate_dynamic_m']:.2f} m)")
    elif "detection_range_m" in t:
        out.append("  no detection range ([threat] detection_range_m): patrol in the centred formation, no patrol "
                   "guarantee")
    return out


def _lim(v) -> str:
    return "no limit" if v is None else f"{v:g}"


def _fmt_n(n) -> str:
    return "no finite team" if n is None else str(n)


def _show_path(p: str) -> str:
    """A path relative to the working directory when it lies below it."""
    rel = os.path.relpath(p)
    return p if rel.startswith("..") else rel


def _text(s: dict) -> str:
    lines = [
        f"site: {_show_path(s['folder'])}",
        f"  geojson: {_show_path(s['geojson'])}"
        + (f"   team file: {_show_path(s['team_file'])}" if s["team_file"] else ""),
        f"  frame: {s['frame']}",
        f"  S: L = {s['length_m']:.1f} m (geodesic {s['geodesic_length_m']:.1f} m), "
        f"{'straight' if s['straight'] else 'bent'}, {s['vertices']} vertices, "
        f"P1 (lon {s['p1_lonlat'][0]:.6f}, lat {s['p1_lonlat'][1]:.6f}) -> "
        f"P2 (lon {s['p2_lonlat'][0]:.6f}, lat {s['p2_lonlat'][1]:.6f})",
        f"  S snapped onto R's boundary by at most {s['snap_m']:.3f} m",
        f"  R: area {s['area_m2'] / 1e6:.3f} km^2, "
        + ("convex" if s["convex"] else f"non-convex ({s['nonconvex_reason']}): shortest-path alpha")
        + (f" (taken as its convex hull, at most {s['convexified_m']:.3f} m off)" if s["convexified_m"] else ""),
    ]
    t = s.get("team")
    if t:
        h, th = t["hull"], t["threat_limits"]
        lines += [
            f"  team: {t['n']} boats ({', '.join(t['boats'])}), V_R {t['v_r_m_s']:g} m/s, "
            f"V_I {t['v_i_m_s']:g} m/s (k = {t['k']:.3f}), eps {t['eps_m']:g} m, law {t['law']}",
            f"  hulls (worst boat): accel {_lim(h['accel_m_s2'])} m/s^2, brake {_lim(h['brake_m_s2'])} m/s^2, "
            f"turn {_lim(h['turn_rate_deg_s'])} deg/s, latency {h['latency_s']:g} s; intruder: "
            + ("kinematic (no turn or speed-change limit)" if th["lat_accel_m_s2"] is None and th["accel_m_s2"] is None
               else f"lateral {_lim(th['lat_accel_m_s2'])} m/s^2, speed change {_lim(th['accel_m_s2'])} m/s^2"),
            f"  certified law guarantees a miss <= {t['certificate_dynamic_m']:.2f} m with these hulls (dynamic "
            f"certificate, gain k' = {t['gain']:.3f}; {'within' if t['certificate_dynamic_ok'] else 'ABOVE'} eps "
            f"{t['eps_m']:g} m); kinematic eps* = {t['certificate_m']:.2f} m; "
            f"static barrier L/(2n) = {t['static_barrier_miss_m']:.2f} m",
            f"  team size for eps {t['eps_m']:g} m: static barrier {_fmt_n(t['team_size_static'])}, "
            f"certified {_fmt_n(t['team_size_certified_dynamic'])} with these hulls (kinematic "
            f"{_fmt_n(t['team_size_certified'])}), paper's claim (eq. 20, not a guarantee; "
            f"intruder detected {t['paper_claim_d_m']:.0f} m from S) {_fmt_n(t['team_size_paper_claim'])}",
            *_sensing_lines(t),
        ]
    return "\n".join(lines)


def run(args) -> int:
    if args.action != "show":  # pragma: no cover - argparse enforces the choices
        raise UsageError(f"unknown action {args.action!r}")
    site, cfg = _load(args.site, args.crs)
    summary = summarise(site, cfg)
    if args.plot:
        out = Path(args.plot)
        if out.suffix.lower() != ".png":
            raise UsageError(f"--plot {args.plot!r}: the plot is a PNG file (name it *.png)")
        plot_site(site, cfg, out)
        summary["plot"] = str(out)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_text(summary))
        if args.plot:
            print(f"  plot: {args.plot}")
    return 0


# ----------------------------------------------------------------------------
# the map
# ----------------------------------------------------------------------------

def _nice_length(span_m: float) -> float:
    """A round scale-bar length (1, 2 or 5 x 10^k m) near a fifth of the span."""
    target = max(span_m / 5.0, 1e-3)
    e = math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * 10 ** e <= target:
            return float(m * 10 ** e)
    return float(10 ** e)


def _polygon_path(rings_xy):
    from matplotlib.path import Path as MPath
    verts, codes = [], []
    for r in rings_xy:
        r = np.asarray(r)
        verts.extend(r.tolist())
        codes.extend([MPath.MOVETO] + [MPath.LINETO] * (len(r) - 2) + [MPath.CLOSEPOLY])
    return MPath(verts, codes)


def plot_site(site: Site, cfg: TeamConfig | None, out: Path) -> None:
    """Draw the site in frame metres: water, keep-out, S with P1/P2, scale bar, true-north arrow."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrow, PathPatch, Rectangle

    fr = site.frame
    fig = Figure(figsize=(8.5, 7.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_facecolor("#e9e4d8")                       # outside R
    water = [fr.points_to_local(r) for r in site.water_lonlat]
    ax.add_patch(PathPatch(_polygon_path(water), facecolor="#bcdcf2", edgecolor="#2b6a99", lw=1.0,
                           label="water R"))
    for i, poly in enumerate(site.keep_out_lonlat):
        rings = [fr.points_to_local(r) for r in poly]
        ax.add_patch(PathPatch(_polygon_path(rings), facecolor="#f3b9b0", edgecolor="#b22222", lw=1.0,
                               hatch="///", label="keep-out" if i == 0 else None))
    s = site.boundary.vertices
    ax.plot(s[:, 0], s[:, 1], color="#e06000", lw=3.5, solid_capstyle="round",
            label=f"guarded line S (L = {site.length_m:.0f} m)", zorder=4)
    minx, miny, maxx, maxy = site.region.polygon.bounds
    span = max(maxx - minx, maxy - miny)
    off = 0.025 * span
    for name, p, q in (("P1", s[0], s[1]), ("P2", s[-1], s[-2])):
        ax.plot(*p, "o", color="black", ms=7, zorder=5)
        d = (p - q) / np.hypot(*(p - q))            # beyond the end of S, away from the boats
        ax.annotate(name, p, xytext=(16 * d[0], 16 * d[1]), textcoords="offset points", ha="center",
                    va="center", fontsize=11, weight="bold", zorder=6)
    if cfg is not None:
        bs = fr.points_to_local(np.asarray(load_mock(cfg).boat_start))
        ax.plot(bs[:, 0], bs[:, 1], "^", color="#1b7f3b", ms=8, mec="black", zorder=6,
                label=f"boat start ({cfg.n})")
        for bt, p in zip(cfg.boats, bs):
            ax.annotate(bt.id, p, xytext=(-4, -13), textcoords="offset points", fontsize=8, zorder=6)
        ins = fr.points_to_local(np.asarray(load_mock(cfg).intruder_start))
        ax.plot(ins[:, 0], ins[:, 1], "X", color="#b00020", ms=10, mec="black", zorder=6,
                label="mock intruder start")
    pad = 0.08 * span
    ax.set_xlim(minx - pad, maxx + pad)
    ax.set_ylim(miny - pad, maxy + pad)
    ax.set_aspect("equal")
    ax.ticklabel_format(useOffset=False, style="plain")
    # scale bar, bottom left
    bar = _nice_length(maxx - minx)
    x0, y0 = minx - pad + 0.04 * span, miny - pad + 0.04 * span
    h = 0.012 * span
    ax.add_patch(Rectangle((x0, y0), bar / 2, h, facecolor="black", edgecolor="black", zorder=7))
    ax.add_patch(Rectangle((x0 + bar / 2, y0), bar / 2, h, facecolor="white", edgecolor="black", zorder=7))
    label = f"{bar / 1000:g} km" if bar >= 1000 else f"{bar:g} m"
    ax.text(x0 + bar / 2, y0 + 1.8 * h, label, ha="center", va="bottom", fontsize=9, zorder=7)
    # true-north arrow, top right, turned by the meridian convergence at the site's centre
    cx, cy = 0.5 * (minx + maxx), 0.5 * (miny + maxy)
    lon_c, lat_c = fr.to_lonlat(cx, cy)
    ve, vn = fr.true_to_grid(lon_c, lat_c, 1.0, 0.0)
    u = np.array([float(ve), float(vn)])
    u /= np.hypot(*u)
    alen = 0.08 * span
    ax0 = np.array([maxx + pad - 0.06 * span, maxy + pad - 0.06 * span - alen])
    ax.add_artist(FancyArrow(ax0[0], ax0[1], u[0] * alen, u[1] * alen, width=0.012 * span,
                             head_width=0.035 * span, head_length=0.03 * span, length_includes_head=True,
                             color="black", zorder=7))
    conv = float(fr.meridian_convergence_deg(lon_c, lat_c))
    ax.text(ax0[0] + u[0] * alen, ax0[1] + u[1] * alen + off * 0.6, "N", ha="center", va="bottom",
            fontsize=12, weight="bold", zorder=7)
    ax.text(ax0[0], ax0[1] - off * 0.4, f"true north\n(grid north at {conv:+.2f}°)", ha="center", va="top",
            fontsize=7, zorder=7)
    name = site.folder.name
    kind = "convex" if site.is_convex else "non-convex"
    ax.set_title(f"{name}: L = {site.length_m:.0f} m, R {site.area_m2 / 1e6:.2f} km² ({kind})\n"
                 f"frame: {fr.description}", fontsize=10)
    ax.set_xlabel("x (m, frame east)")
    ax.set_ylabel("y (m, frame north)")
    ax.add_patch(Rectangle((0, 0), 0, 0, facecolor="#e9e4d8", edgecolor="#999999", label="outside R"))
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    ax.grid(True, color="white", lw=0.5, alpha=0.6)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
