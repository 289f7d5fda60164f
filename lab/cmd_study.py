"""``usv-intercept study``: Monte Carlo studies with several intruders (paper sec. 4.4 / 5.2).

One module: both studies share the scenario reading, the rules' runs and the figures.

study multi [--sites ...] [--seeds N] [--json] [--plot OUT.png]
    For every site, m intruders in {2, 3}, n boats in {5, 8} and every team
    attacker (guidance.coordinated: the single-intruder suite run by each
    intruder independently, and the coordinated ``spread`` and
    ``converge_split``), N seeds (default 200): the capture rate
    (intercepted / intruders), the worst and mean miss, for the paper's rule
    (``paper22``: eq. 21-22 + law 17) and ours (guidance.assign). Both rules
    meet the same intruder starts (drawn uniformly in R from each seed) and
    start from the same boat posture (the static barrier, ``--boats-start``).
    ``hopeless`` counts intruders with W(t0) > eps against the start
    posture: no law intercepts those if they go straight (the necessity half
    of Theorem 1). Batched over seeds (guidance.multisim).
    ``waypoints`` is not in the suite here: it is a scripted path (see
    ``study scenario``).

study scenario SCENARIO [--rule paper22|ours|both] [--json] [--plot OUT.png]
    One scenario with several intruders (e.g. configs/scenarios/
    paper-two-intruders.toml, the paper's figures 6-8): outcome per intruder,
    and with --plot the map (boats at the instants the intruders pass their
    waypoints, arrows for their motion) and one timeline per intruder (arc
    lengths over time, each boat drawn in the colour of the intruder it
    answers).

Sites (``--sites``): ``straight`` (S = 100 m straight, R = 100 x 80 m),
``tent`` (S bent by 15 m at its middle, convex R), a scenario TOML (its
[geometry], team.v_r, intruder.v_i) or a site folder / team.toml (the site's
R and S, team.v_r_m_s, threat.v_i_m_s). Built-in sites use the paper's speeds
V_R = 3.0, V_I = 4.2 m/s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from guidance import Region
from guidance.assign import RULES
from guidance.certified import certificate, threat_point
from guidance.coordinated import TEAM_ATTACKERS
from guidance.errors import GuidanceError
from guidance.margin import escape_margin_batch
from guidance.multisim import multi_starts, simulate_multi_batch

from mav_bridge.errors import ConfigError, UsageError

__all__ = ["add_arguments", "run", "study_multi", "load_multi_scenario", "run_multi_scenario", "SITES"]

#: built-in sites: geometry in local metres, the paper's speeds
SITES = {
    "straight": {
        "boundary": [[0, 0], [100, 0]],
        "region": [[0, 0], [100, 0], [100, 80], [0, 80]],
        "v_r": 3.0, "v_i": 4.2,
    },
    "tent": {
        "boundary": [[0, 0], [50, -15], [100, 0]],
        "region": [[0, 0], [50, -15], [100, 0], [100, 80], [0, 80]],
        "v_r": 3.0, "v_i": 4.2,
    },
}

#: the study's attackers: every team policy except the scripted waypoints
STUDY_ATTACKERS = tuple(a for a in TEAM_ATTACKERS if a != "waypoints")


def add_arguments(parser, command: str) -> None:
    sub = parser.add_subparsers(dest="study", metavar="STUDY", required=True)
    p = sub.add_parser("multi", help="several intruders: paper-22 against ours, over seeds",
                       description="several intruders: paper-22 against ours, over seeds")
    p.add_argument("--sites", nargs="+", default=["straight"], metavar="SITE",
                   help="built-in (straight, tent), a scenario TOML, a site folder, or the name of a site "
                        "under configs/ (default: straight)")
    p.add_argument("--seeds", type=int, default=200, metavar="N", help="seeds per configuration (default 200)")
    p.add_argument("--m", type=_int_list, default=[2, 3], metavar="M,..", help="intruder counts (default 2,3)")
    p.add_argument("--n", type=_int_list, default=[5, 8], metavar="N,..", help="team sizes (default 5,8)")
    p.add_argument("--attackers", type=_choice_list("attacker", TEAM_ATTACKERS), default=list(STUDY_ATTACKERS),
                   metavar="A,..", help=f"team attackers, from {', '.join(TEAM_ATTACKERS)} "
                                        "(default: all but waypoints, a scripted path)")
    p.add_argument("--rules", type=_choice_list("rule", RULES), default=list(RULES), metavar="R,..",
                   help=f"assignment rules, from {', '.join(RULES)} (default {','.join(RULES)})")
    p.add_argument("--eps", default="auto", metavar="M",
                   help="interception tolerance in metres, or 'auto' (default): the single-intruder "
                        "certificate of n boats plus (V_I + V_R) dt")
    p.add_argument("--dt", type=float, default=0.05, metavar="S", help="simulation step (default 0.05 s)")
    p.add_argument("--t-max", type=float, default=None, metavar="S",
                   help="horizon (default: max(150 s, 3 x R's diameter / V_I))")
    p.add_argument("--boats-start", default="static", choices=["static", "patrol", "own"],
                   help="boat posture at t0 (default static barrier, the same for both rules)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="OUT.png", help="bar chart of capture rates and misses")
    s = sub.add_parser("scenario", help="one scenario with several intruders (paper figures 6-8)",
                       description="one scenario with several intruders (paper figures 6-8)")
    s.add_argument("scenario", metavar="SCENARIO", help="scenario TOML (configs/scenarios/paper-two-intruders.toml)")
    s.add_argument("--rule", choices=list(RULES) + ["both"], default="both", help="assignment rule to run")
    s.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    s.add_argument("--plot", metavar="OUT.png", help="map + one timeline per intruder (paper figures 6-8)")


def _choice_list(what: str, choices):
    """An argparse type: names separated by commas, each one of ``choices``."""
    def parse(text):
        names = _name_list(text)
        bad = [v for v in names if v not in choices]
        if bad or not names:
            raise argparse.ArgumentTypeError(f"unknown {what} {bad[0]!r} (choose from {', '.join(choices)})"
                                             if bad else f"expected {what} names separated by commas")
        return names
    parse.__name__ = f"{what} list"
    return parse


def _int_list(text):
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return vals


def _name_list(text):
    return [v.strip() for v in text.split(",") if v.strip()]


# -- progress -------------------------------------------------------------------------
class _Bar:
    """``[#####.....] 12/56  label`` on stderr, redrawn in place."""

    def __init__(self, total: int, stream=None):
        self.total = max(int(total), 1)
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.t0 = time.monotonic()

    def show(self, label: str, fraction: float = 0.0) -> None:
        width = 30
        f = min((self.done + min(max(fraction, 0.0), 1.0)) / self.total, 1.0)
        bar = "#" * int(round(f * width))
        el = time.monotonic() - self.t0
        self.stream.write(f"\r[{bar:<{width}}] {self.done}/{self.total} {el:5.0f}s  {label:<44.44}")
        self.stream.flush()

    def step(self) -> None:
        self.done += 1

    def close(self) -> None:
        if self.done >= self.total:
            self.show("done")
        self.stream.write("\n")
        self.stream.flush()


# -- sites ------------------------------------------------------------------------------
def _site(spec: str):
    """(name, region, v_r, v_i) for a --sites entry."""
    if spec in SITES:
        g = SITES[spec]
        return spec, Region(g["region"], g["boundary"]), g["v_r"], g["v_i"]
    from mav_bridge.config import REPO_CONFIGS, load_team, resolve_site

    path = Path(spec)
    if not path.exists() and (REPO_CONFIGS / spec / "team.toml").is_file():
        path = resolve_site(spec)                 # a bare name under configs/, as the demo takes it
    if not path.exists():
        raise UsageError(f"--sites: {spec!r} is neither a built-in site ({', '.join(SITES)}), a file or folder, "
                         f"nor a site under {REPO_CONFIGS}")
    if path.suffix == ".toml" and "geometry" in _read_toml(path):
        raw = _read_toml(path)
        region = _region(raw, path)
        v_r = _number(raw, "team", "v_r", path)
        v_i = _number(raw, "intruder", "v_i", path)
        return path.stem, region, v_r, v_i
    team_path = path / "team.toml" if path.is_dir() else path
    cfg = load_team(team_path)
    return (path.name if path.is_dir() else path.parent.name), cfg.site.region, \
        float(cfg.team.v_r_m_s), float(cfg.threat.v_i_m_s)


def _site_limits(spec: str):
    """(hull, threat) of a --sites entry: a team file's (``mav_bridge.config.team_hull`` /
    ``team_threat``), else (None, None): a built-in site or a scenario file names no limits."""
    if spec in SITES:
        return None, None
    from mav_bridge.config import REPO_CONFIGS, load_team, resolve_site, team_hull, team_threat

    path = Path(spec)
    if not path.exists() and (REPO_CONFIGS / spec / "team.toml").is_file():
        path = resolve_site(spec)
    if path.suffix == ".toml" and "geometry" in _read_toml(path):
        return None, None
    cfg = load_team(path / "team.toml" if path.is_dir() else path)
    return team_hull(cfg), team_threat(cfg)


def _certificates(name, region, v_r, v_i, ns, hull, threat) -> dict:
    """{n: the single-intruder certificates of n boats}: kinematic eps*, and the dynamic one for the
    site's hulls and threat with its gain k' (equal to eps* for a site that names no limits)."""
    from guidance.certified import dynamic_certificate

    out = {}
    for n in ns:
        d = dynamic_certificate(region, n, v_r, v_i, hull, threat)
        out[str(n)] = {"certificate_kinematic_m": float(d.kinematic_m), "certificate_dynamic_m": float(d.value_m),
                       "gain": float(d.gain)}
    return out


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", file=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", file=path) from None


def _number(raw, table, key, path, *, default=None, positive=True):
    tab = raw.get(table, {})
    if not isinstance(tab, dict):
        raise ConfigError("must be a table", file=path, key=table, value=tab)
    if key not in tab:
        if default is not None:
            return default
        raise ConfigError("missing key", file=path, key=f"{table}.{key}")
    v = tab[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError("must be a number", file=path, key=f"{table}.{key}", value=v)
    if positive and v <= 0:
        raise ConfigError("must be > 0", file=path, key=f"{table}.{key}", value=v)
    if not positive and v < 0:
        raise ConfigError("must be >= 0", file=path, key=f"{table}.{key}", value=v)
    return float(v)


def _region(raw, path):
    geo = raw.get("geometry")
    if not isinstance(geo, dict):
        raise ConfigError("missing table", file=path, key="geometry")
    for key in ("boundary", "region"):
        if key not in geo:
            raise ConfigError("missing key", file=path, key=f"geometry.{key}")
    try:
        return Region(geo["region"], geo["boundary"])
    except GuidanceError as exc:
        raise ConfigError(str(exc), file=path, key="geometry") from None


def _eps(arg, region, n, v_r, v_i, dt):
    if arg == "auto":
        return certificate(region, n, v_r, v_i) + (v_i + v_r) * dt
    try:
        e = float(arg)
    except ValueError:
        raise UsageError(f"--eps: expected metres or 'auto', got {arg!r}") from None
    if not (math.isfinite(e) and e >= 0):
        raise UsageError(f"--eps: must be >= 0 m, got {arg!r}")
    return e


# -- the study ------------------------------------------------------------------------
def study_multi(sites, *, seeds=200, ms=(2, 3), ns=(5, 8), attackers=STUDY_ATTACKERS, rules=RULES,
                eps="auto", dt_s=0.05, t_max_s=None, boats_start="static", bar=None) -> dict:
    """Run the study; returns the JSON-ready report (``rows``: one per site, m, n, attacker, rule)."""
    for a in attackers:
        if a not in TEAM_ATTACKERS:
            raise UsageError(f"--attackers: unknown {a!r} (choose from {', '.join(TEAM_ATTACKERS)})")
    for r in rules:
        if r not in RULES:
            raise UsageError(f"--rules: unknown {r!r} (choose from {', '.join(RULES)})")
    if int(seeds) < 1:
        raise UsageError(f"--seeds: must be >= 1, got {seeds!r}")
    if not (dt_s > 0 and (t_max_s is None or t_max_s > 0)):
        raise UsageError(f"--dt and --t-max must be > 0 (got {dt_s!r}, {t_max_s!r})")
    loaded = [_site(s) for s in sites]
    certs = {s[0]: _certificates(*s, ns, *_site_limits(spec)) for s, spec in zip(loaded, sites)}
    seed_arr = np.arange(1, int(seeds) + 1)
    rows = []
    total = len(loaded) * len(ms) * len(ns) * len(attackers) * len(rules)
    if bar is not None:
        bar.total = total
    horizons = {}
    for name, region, v_r, v_i in loaded:
        t_max = t_max_s if t_max_s is not None else max(150.0, 3.0 * region.size_m / v_i)
        horizons[name] = t_max
        for m in ms:
            starts = multi_starts(region, seed_arr, m)
            for n in ns:
                e = _eps(eps, region, n, v_r, v_i, dt_s)
                for att in attackers:
                    for rule in rules:
                        label = f"{name} m={m} n={n} {att} {rule}"
                        if bar is not None:
                            bar.show(label)
                        t0 = time.monotonic()
                        res = simulate_multi_batch(
                            region, seeds=seed_arr, v_r=v_r, v_i=v_i, n=n, m=m, rule=rule,
                            attacker=att, intruder_start=starts, boats_start=boats_start, eps_m=e,
                            dt_s=dt_s, t_max_s=t_max,
                            progress=None if bar is None else (lambda f, lab=label: bar.show(lab, f)))
                        c0 = np.repeat(res.boats_start_s_m, m, axis=0)
                        w0 = escape_margin_batch(region, c0, starts.reshape(-1, 2), v_r, v_i)[0]
                        row = {"site": name, "m": m, "n": n, "attacker": att, "rule": rule,
                               "eps_m": e, "hopeless": int(np.sum(w0 > e)),
                               **res.summary(), "wall_s": round(time.monotonic() - t0, 2)}
                        rows.append(row)
                        if bar is not None:
                            bar.step()
    totals = {}
    for rule in rules:
        rr = [r for r in rows if r["rule"] == rule]
        got = sum(r["intercepted"] for r in rr)
        allv = sum(r["intruders"] for r in rr)
        worst = [r["worst_miss_m"] for r in rr if r["worst_miss_m"] is not None]
        totals[rule] = {"intercepted": got, "intruders": allv,
                        "capture_rate": got / allv if allv else None,
                        "worst_miss_m": max(worst) if worst else None,
                        "mean_of_mean_miss_m": float(np.mean([r["mean_miss_m"] for r in rr
                                                              if r["mean_miss_m"] is not None])) if rr else None,
                        "timeouts": sum(r["timeouts"] for r in rr)}
    return {"seeds": int(seeds), "m": list(ms), "n": list(ns), "attackers": list(attackers),
            "rules": list(rules), "eps": eps, "dt_s": dt_s, "t_max_s": horizons,
            "boats_start": boats_start, "sites": [s[0] for s in loaded], "rows": rows, "totals": totals,
            # the single-intruder certificates per site and n (the study's boats are kinematic: eps 'auto'
            # and the runs use the kinematic model; the dynamic bound is what the site's hulls would get)
            "certificates": certs}


def _fmt(v, spec=".2f"):
    return "-" if v is None else format(v, spec)


def _table(rep) -> str:
    rules = rep["rules"]
    by = {}
    for r in rep["rows"]:
        by.setdefault((r["site"], r["m"], r["n"], r["attacker"]), {})[r["rule"]] = r
    sw = max([10] + [len(r["site"]) for r in rep["rows"]])
    head = f"{'site':<{sw}} {'m':>1} {'n':>2} {'attacker':<15} {'eps_m':>5} {'hopeless':>8}"
    for rule in rules:
        head += f" | {rule + ' capture':>15} {'worst':>6} {'mean':>5}"
    if set(rules) >= {"paper22", "ours"}:
        head += " | ours-p22"
    lines = [head, "-" * len(head)]
    for (site, m, n, att), rr in by.items():
        any_r = next(iter(rr.values()))
        line = f"{site:<{sw}} {m:>1} {n:>2} {att:<15} {any_r['eps_m']:>5.2f} {any_r['hopeless']:>4}/{any_r['intruders']:<3}"
        for rule in rules:
            r = rr.get(rule)
            if r is None:
                line += f" | {'':>15} {'':>6} {'':>5}"
                continue
            cap = f"{r['capture_rate']:.3f} ({r['intercepted']})"
            line += f" | {cap:>15} {_fmt(r['worst_miss_m']):>6} {_fmt(r['mean_miss_m']):>5}"
        if set(rules) >= {"paper22", "ours"} and "paper22" in rr and "ours" in rr:
            line += f" | {rr['ours']['capture_rate'] - rr['paper22']['capture_rate']:+.3f}"
        lines.append(line)
    lines.append("")
    for rule, t in rep["totals"].items():
        lines.append(f"total {rule:<8} capture {_fmt(t['capture_rate'], '.3f')} "
                     f"({t['intercepted']}/{t['intruders']}), worst miss {_fmt(t['worst_miss_m'])} m, "
                     f"mean of mean misses {_fmt(t['mean_of_mean_miss_m'])} m, timeouts {t['timeouts']}")
    for site, per_n in rep.get("certificates", {}).items():
        lines.append(f"certificates of {site} (one intruder, in formation): " + "; ".join(
            f"n = {n}: {c['certificate_dynamic_m']:.2f} m dynamic (k' = {c['gain']:.3f}), "
            f"{c['certificate_kinematic_m']:.2f} m kinematic" for n, c in per_n.items()))
    lines.append(f"seeds {rep['seeds']} per configuration; eps {rep['eps']} "
                 f"(auto = certificate(n) + (V_I + V_R) dt); dt {rep['dt_s']} s; boats start: {rep['boats_start']}; "
                 "hopeless = intruders with W(t0) > eps (no law stops them if they go straight)")
    return "\n".join(lines)


def _plot_study(rep, out_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rules = rep["rules"]
    keys = []
    by = {}
    for r in rep["rows"]:
        k = (r["site"], r["m"], r["n"], r["attacker"])
        if k not in by:
            keys.append(k)
        by.setdefault(k, {})[r["rule"]] = r
    x = np.arange(len(keys))
    w = 0.8 / max(len(rules), 1)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(max(10, 0.32 * len(keys) + 3), 8), sharex=True)
    colours = {"paper22": "#7f8c8d", "ours": "#2980b9"}
    for i, rule in enumerate(rules):
        cap = [by[k].get(rule, {}).get("capture_rate", np.nan) for k in keys]
        mean = [by[k].get(rule, {}).get("mean_miss_m") or np.nan for k in keys]
        worst = [by[k].get(rule, {}).get("worst_miss_m") or np.nan for k in keys]
        off = (i - (len(rules) - 1) / 2) * w
        a1.bar(x + off, cap, w, label=rule, color=colours.get(rule))
        a2.bar(x + off, mean, w, label=f"{rule} mean miss", color=colours.get(rule))
        a2.scatter(x + off, worst, marker="_", s=80, color="k", zorder=3,
                   label="worst miss" if i == 0 else None)
    a1.set_ylabel("capture rate (intercepted / intruders)")
    a1.set_ylim(0, 1)
    a1.legend(loc="upper right", fontsize=8)
    a1.set_title(f"several intruders: paper eq. 22 vs ours ({rep['seeds']} seeds each, eps {rep['eps']})",
                 fontsize=10)
    a2.set_ylabel("miss (m)")
    a2.legend(loc="upper right", fontsize=8)
    a2.set_xticks(x)
    a2.set_xticklabels([f"{s} m{m} n{n}\n{a}" for s, m, n, a in keys], rotation=90, fontsize=7)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


# -- one scenario (the paper's figures 6-8) -------------------------------------------------
def load_multi_scenario(path) -> dict:
    """Read a several-intruder scenario TOML (format: configs/scenarios/paper-two-intruders.toml).

    [geometry] boundary, region; [team] n, v_r, optional start (arc lengths);
    [intruder] v_i, start = [[x, y], ...] (one per intruder), attacker (a team
    attacker name), waypoints = [[[x, y], ...], ...] (one path per intruder,
    for attacker "waypoints"); [run] rule (paper22 | ours), eps, dt, t_max, seed.
    """
    path = Path(path)
    raw = _read_toml(path)
    region = _region(raw, path)
    team = raw.get("team", {})
    n = team.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError("must be a positive integer", file=path, key="team.n", value=n)
    v_r = _number(raw, "team", "v_r", path)
    intr = raw.get("intruder")
    if not isinstance(intr, dict):
        raise ConfigError("missing table", file=path, key="intruder")
    v_i = _number(raw, "intruder", "v_i", path)
    try:
        X0 = np.asarray(intr.get("start"), dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("must be [[x, y], ...] in metres", file=path, key="intruder.start",
                          value=intr.get("start")) from None
    if X0.ndim != 2 or X0.shape[1] != 2 or X0.shape[0] < 1 or not np.isfinite(X0).all():
        raise ConfigError("must be [[x, y], ...] in metres", file=path, key="intruder.start", value=intr.get("start"))
    inside = region.contains(X0)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise ConfigError(f"intruder {i} starts outside R", file=path, key="intruder.start", value=X0[i].tolist())
    m = X0.shape[0]
    attacker = intr.get("attacker", "waypoints")
    if attacker not in TEAM_ATTACKERS:
        raise ConfigError(f"unknown attacker (choose from {', '.join(TEAM_ATTACKERS)})", file=path,
                          key="intruder.attacker", value=attacker)
    params = {}
    if attacker == "waypoints":
        wps = intr.get("waypoints")
        if not isinstance(wps, list) or len(wps) != m:
            raise ConfigError(f"needs one waypoint list per intruder ({m})", file=path,
                              key="intruder.waypoints", value=wps)
        for j, wp in enumerate(wps):
            try:
                a = np.asarray(wp, dtype=float)
            except (TypeError, ValueError):
                a = np.zeros((0,))
            if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1 or not np.isfinite(a).all():
                raise ConfigError(f"waypoints of intruder {j} must be [[x, y], ...]", file=path,
                                  key="intruder.waypoints", value=wp)
            out = ~region.contains(a)
            if out.any():
                raise ConfigError(f"waypoint {int(np.flatnonzero(out)[0])} of intruder {j} is outside R",
                                  file=path, key="intruder.waypoints", value=wp)
        params["waypoints"] = wps
    runt = raw.get("run", {})
    rule = runt.get("rule", "ours")
    if rule not in RULES:
        raise ConfigError(f"unknown rule (choose from {', '.join(RULES)})", file=path, key="run.rule", value=rule)
    start = team.get("start", "static")
    if not isinstance(start, (str, list)):
        raise ConfigError("must be a posture name or arc lengths", file=path, key="team.start", value=start)
    return {
        "path": str(path), "region": region, "n": n, "m": m, "v_r": v_r, "v_i": v_i,
        "boats_start": start, "intruder_start": X0, "attacker": attacker, "attacker_params": params,
        "rule": rule, "eps_m": _number(raw, "run", "eps", path, default=1.0, positive=False),
        "dt_s": _number(raw, "run", "dt", path, default=0.01),
        "t_max_s": _number(raw, "run", "t_max", path, default=200.0),
        "seed": int(runt.get("seed", 1)),
    }


def run_multi_scenario(sc: dict, rule: str):
    try:
        return simulate_multi_batch(
            sc["region"], seeds=[sc["seed"]], v_r=sc["v_r"], v_i=sc["v_i"], n=sc["n"], m=sc["m"], rule=rule,
            attacker=sc["attacker"], attacker_params=sc["attacker_params"],
            intruder_start=sc["intruder_start"][None], boats_start=sc["boats_start"], eps_m=sc["eps_m"],
            dt_s=sc["dt_s"], t_max_s=sc["t_max_s"], record=True)
    except GuidanceError as exc:
        raise ConfigError(str(exc), file=sc["path"]) from None


def _scenario_report(sc, results) -> dict:
    out = {"scenario": sc["path"], "n": sc["n"], "m": sc["m"], "eps_m": sc["eps_m"], "rules": {}}
    for rule, res in results.items():
        intr = []
        for j in range(sc["m"]):
            miss = res.miss_m[0, j]
            intr.append({"intruder": j + 1, "outcome": str(res.outcome[0, j]),
                         "miss_m": None if math.isnan(miss) else float(miss),
                         "t_cross_s": None if math.isnan(res.t_cross_s[0, j]) else float(res.t_cross_s[0, j]),
                         "s_cross_m": None if math.isnan(res.s_cross_m[0, j]) else float(res.s_cross_m[0, j])})
        out["rules"][rule] = {"intruders": intr, "capture_rate": res.capture_rate}
    return out


def _waypoint_instants(sc, res, j):
    """Step indices at which intruder j is nearest each of its waypoints (the paper's a, b, c, d)."""
    xy = res.intruders_xy_m[:, 0, j]
    if sc["attacker"] != "waypoints":
        T = xy.shape[0]
        return np.linspace(0, T - 1, 4).astype(int)
    idx = []
    lo = 0
    for w in np.asarray(sc["attacker_params"]["waypoints"][j], dtype=float):
        d = np.hypot(xy[lo:, 0] - w[0], xy[lo:, 1] - w[1])
        i = lo + int(np.argmin(d))
        idx.append(i)
        lo = i
    return np.asarray(idx)


def _plot_scenario(sc, results, out_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    region = sc["region"]
    bd = region.boundary
    m, n = sc["m"], sc["n"]
    rules = list(results)
    fig, axes = plt.subplots(len(rules), 1 + m, figsize=(5.2 * (1 + m), 4.8 * len(rules)), squeeze=False)
    icol = plt.cm.tab10(np.arange(m) % 10)
    ext = np.asarray(region.polygon.exterior.coords)
    for row, rule in enumerate(rules):
        res = results[rule]
        ax = axes[row, 0]
        ax.fill(ext[:, 0], ext[:, 1], color="#dcecf7", zorder=0)
        ax.plot(bd.vertices[:, 0], bd.vertices[:, 1], color="#c0392b", lw=3, zorder=1)
        ax.annotate("P1", bd.p1, textcoords="offset points", xytext=(-14, -10))
        ax.annotate("P2", bd.p2, textcoords="offset points", xytext=(4, -10))
        C = res.boats_s_m[:, 0]
        U = np.diff(C, axis=0, append=C[-1:]) / res.dt_s
        span = max(np.ptp(ext[:, 0]), np.ptp(ext[:, 1]))
        for j in range(m):
            xy = res.intruders_xy_m[:, 0, j]
            ax.plot(xy[:, 0], xy[:, 1], color=icol[j], lw=1.3, zorder=2, label=f"intruder {j + 1}")
            ax.plot(*xy[0], "o", color=icol[j], ms=5)
            inst = _waypoint_instants(sc, res, j)
            for lab, i in zip("abcdefgh", inst):
                ax.plot(*xy[i], "s", color=icol[j], ms=6, zorder=4)
                ax.annotate(f"{lab}{j + 1}", xy[i], textcoords="offset points", xytext=(5, 4),
                            fontsize=9, weight="bold", color=icol[j])
                p = bd.point_at(C[i])
                tan = bd.tangent_at(C[i])
                ans = res.answer[i, 0]
                for b in range(n):
                    colb = icol[ans[b]] if ans[b] >= 0 else "0.5"
                    ax.plot(*p[b], "o", color=colb, mec="k", ms=5, zorder=5)
                    if abs(U[i, b]) > 1e-6:
                        d = tan[b] * 0.05 * span * np.sign(U[i, b])
                        ax.annotate("", xy=p[b] + d, xytext=p[b],
                                    arrowprops=dict(arrowstyle="->", color=colb, lw=1.2), zorder=6)
            if not math.isnan(res.s_cross_m[0, j]):
                ax.plot(*bd.point_at(res.s_cross_m[0, j]), "x", color="k", ms=10, mew=2, zorder=7)
        ax.set_aspect("equal")
        ax.set_title(f"{rule}: boats at a-d (colour = intruder answered)", fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
        t = res.t_s
        for j in range(m):
            ay = axes[row, 1 + j]
            s_int = threat_point(region, res.intruders_xy_m[:, 0, j])
            ay.plot(t, s_int, "--", color=icol[j], lw=2, label=f"intruder {j + 1}: threat point a(x)")
            for b in range(n):
                ans = res.answer[:, 0, b]
                for jj in range(-1, m):
                    seg = np.where(ans == jj, C[:, b], np.nan)
                    if np.isfinite(seg).any():
                        ay.plot(t, seg, color=icol[jj] if jj >= 0 else "0.6",
                                lw=2.0 if jj == j else 0.8, alpha=1.0 if jj == j else 0.5)
                ay.annotate(f"{b + 1}", (t[0], C[0, b]), textcoords="offset points", xytext=(-10, -3), fontsize=7)
            for lab, i in zip("abcdefgh", _waypoint_instants(sc, res, j)):
                ay.axvline(t[i], color="0.75", lw=0.8)
                ay.annotate(f"{lab}{j + 1}", (t[i], bd.length_m), textcoords="offset points", xytext=(2, -10), fontsize=8)
            o = res.outcome[0, j]
            miss = res.miss_m[0, j]
            ay.set_title(f"{rule}, intruder {j + 1}: {o}, miss {miss:.2f} m (eps {sc['eps_m']:g})"
                         if not math.isnan(miss) else f"{rule}, intruder {j + 1}: {o}", fontsize=9)
            ay.set_xlabel("t (s)")
            ay.set_ylabel("arc length on S (m); thick = boats answering it")
            ay.set_ylim(-0.02 * bd.length_m, 1.05 * bd.length_m)
            ay.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_path, dpi=100)
    plt.close(fig)


# -- entry point ---------------------------------------------------------------------------
def run(args) -> int:
    if args.study == "multi":
        bar = _Bar(1)
        try:
            rep = study_multi(args.sites, seeds=args.seeds, ms=args.m, ns=args.n, attackers=args.attackers,
                              rules=args.rules, eps=args.eps, dt_s=args.dt, t_max_s=args.t_max,
                              boats_start=args.boats_start, bar=bar)
        finally:
            bar.close()
        rep["command"] = (f"usv-intercept study multi --sites {' '.join(args.sites)} --seeds {args.seeds} "
                          f"--m {','.join(map(str, args.m))} --n {','.join(map(str, args.n))} "
                          f"--attackers {','.join(args.attackers)} --rules {','.join(args.rules)} "
                          f"--eps {args.eps} --dt {args.dt:g} "
                          + (f"--t-max {args.t_max:g} " if args.t_max is not None else "") +
                          f"--boats-start {args.boats_start}")
        if args.plot:
            _plot_study(rep, args.plot)
            rep["plot"] = args.plot
        if args.json:
            print(json.dumps(rep, indent=2))
        else:
            print(rep["command"])
            print(_table(rep))
            if args.plot:
                print(f"plot: {args.plot}")
        return 0
    sc = load_multi_scenario(args.scenario)
    rules = list(RULES) if args.rule == "both" else [args.rule]
    results = {rule: run_multi_scenario(sc, rule) for rule in rules}
    rep = _scenario_report(sc, results)
    if args.plot:
        _plot_scenario(sc, results, args.plot)
        rep["plot"] = args.plot
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(f"{sc['path']}: n = {sc['n']} boats, m = {sc['m']} intruders, eps = {sc['eps_m']:g} m")
        for rule, r in rep["rules"].items():
            parts = [f"intruder {i['intruder']}: {i['outcome']}"
                     + (f", miss {i['miss_m']:.2f} m at s = {i['s_cross_m']:.1f} m, t = {i['t_cross_s']:.1f} s"
                        if i["miss_m"] is not None else "") for i in r["intruders"]]
            print(f"  {rule:<8} " + "; ".join(parts))
        if args.plot:
            print(f"plot: {args.plot}")
    return 0
