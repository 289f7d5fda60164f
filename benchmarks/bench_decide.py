"""Time per call of the daemon's decision step, ``decide``, over the real-time matrix of issue 17.

    .venv/bin/python benchmarks/bench_decide.py [--ticks N] [--quick] [--site NAME ...]

Every case is a team file written for the case (the shipped site's geometry, the case's speeds,
law and number of boats) and read by the loader (``mav_bridge.config.load_team``), so a
combination the loader refuses is printed as refused, with its one-line reason, and not timed.
The matrix: both shipped sites (``sydney-heads`` convex, ``harbour-breakwater`` non-convex),
v_r below v_i (the site's own) and above it (v_r = 13/12 v_i, k = 1.083), both laws (the paper
law with ``allow_nonconvex`` on the non-convex site), n = 5, 20, 30, 50 boats (the loader refuses
the certified law beyond 30), 1, 3 and 5 live intruder tracks (with more than 3 the daemon answers
the 3 most threatening).

One run of a case is ``--ticks`` calls of ``decide`` at the daemon's 10 Hz: every boat's fix is
fresh (own and team-mates near their static-barrier points, moving a little), every intruder
moves at v_i back and forth along a seeded random straight path inside R and is reported every
tick; every tenth call asks for the telemetry margin (``want_margin``, 1 Hz), as the daemon's
loop does. Figures are milliseconds per call: process CPU time (``time.process_time``: time
spent descheduled on a shared machine is not counted) at p50 / p99 / max, and the wall-clock
max (``time.perf_counter``) beside it. The goal of issue 17: p99 <= 5 ms, max <= 20 ms.
``--quick`` (CI, tests/test_benchmarks_run.py) runs 10 ticks of the two non-convex v_r > v_i cases.
``--site``, ``--n`` and ``--law`` pick parts of the matrix.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from mav_bridge.config import load_team
from mav_bridge.daemon.decision import Fix, Inputs, Track, decide
from mav_bridge.daemon.settings import decision_config
from mav_bridge.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
SITES = ("sydney-heads", "harbour-breakwater")
K_ABOVE = 13.0 / 12.0          # v_r / v_i for the "above" cases: harbour-breakwater's v_i 12 -> v_r 13
TELEMETRY_EVERY = 10           # the daemon asks for the margin at 1 Hz of its 10 Hz ticks
PERIOD_S = 0.1


def team_text(site: str, v_r_m_s: float, law: str, n: int) -> str:
    """A team file for the case: the shipped site's [threat] and geometry, the case's [team]."""
    src = load_team(ROOT / "configs" / site)
    lines = [
        "[site]", f'geojson = "{src.site.geojson_path.as_posix()}"', "",
        "[threat]", f"v_i_m_s = {src.threat.v_i_m_s!r}", f"eps_m = {src.threat.eps_m!r}", "",
        "[team]", f"v_r_m_s = {v_r_m_s!r}", f'law = "{law}"',
    ]
    if law == "paper" and not src.site.is_convex:
        lines.append("allow_nonconvex = true")
    for i in range(n):
        lines += ["", "[[boat]]", f'id = "u{i + 1}"', f"sysid = {i + 1}",
                  f'autopilot = "udpout:127.0.0.1:{20000 + i}"', f'team_link = "udpout:127.0.0.1:{21000 + i}"']
    return "\n".join(lines) + "\n"


def intruder_paths(region, count: int, rng) -> list:
    """``count`` straight paths (a, b) inside R, each at least 100 m long (seeded)."""
    minx, miny, maxx, maxy = region.polygon.bounds
    out = []
    while len(out) < count:
        a, b = rng.uniform([minx, miny], [maxx, maxy], size=(2, 2))
        if np.hypot(*(b - a)) >= 100.0 and bool(region.segments_inside(a, b)[0]):
            out.append((a, b))
    return out


def run_case(team, ticks: int, tracks: int, seed: int = 0):
    """``ticks`` calls of ``decide`` for boat 1 of ``team``: (cpu_ms (ticks,), wall_ms (ticks,))."""
    site = team.site
    region = site.region
    rng = np.random.default_rng(seed)
    n = team.n
    cfg = decision_config(team, team.boats[0])
    v_i = team.threat.v_i_m_s
    paths = intruder_paths(region, tracks, rng)
    barrier = site.static_barrier_s(n)
    wobble = rng.uniform(0.0, 2.0 * math.pi, n)
    cpu = np.empty(ticks)
    wall = np.empty(ticks)
    state = None
    for t in range(ticks):
        now = 1000.0 + t * PERIOD_S
        s = np.clip(barrier + 3.0 * np.sin(0.2 * now + wobble), 0.0, site.length_m)
        lon, lat = site.lonlat_at(s)
        fixes = {i + 1: Fix(float(lon[i]), float(lat[i]), 0.0, 0.0, now) for i in range(n)}
        tr = {}
        for j, (a, b) in enumerate(paths):
            span = float(np.hypot(*(b - a)))
            phase = (v_i * now / span + j / max(tracks, 1)) % 2.0
            frac = phase if phase <= 1.0 else 2.0 - phase
            direction = (b - a) / span * (1.0 if phase <= 1.0 else -1.0)
            xy = a + frac * (b - a)
            tlon, tlat = site.to_lonlat(xy[0], xy[1])
            tr[503000001 + j] = Track(503000001 + j, float(tlon), float(tlat), float(v_i * direction[1]),
                                      float(v_i * direction[0]), now)
        own = fixes.pop(1)
        inputs = Inputs(now, own, fixes, tr, want_margin=(t % TELEMETRY_EVERY == 0))
        w0, c0 = time.perf_counter(), time.process_time()
        d = decide(cfg, inputs, state)
        c1, w1 = time.process_time(), time.perf_counter()
        state = d.state
        cpu[t] = 1e3 * (c1 - c0)
        wall[t] = 1e3 * (w1 - w0)
    return cpu, wall


def cases(sites, quick: bool, ns=None, laws=None):
    ns = ns or ((5,) if quick else (5, 20, 30, 50))
    track_counts = (3,) if quick else (1, 3, 5)
    for site in sites:
        src = load_team(ROOT / "configs" / site)
        speed_cases = (("below", src.team.v_r_m_s), ("above", K_ABOVE * src.threat.v_i_m_s))
        for speeds, v_r in speed_cases[1:] if quick else speed_cases:
            for law in laws or ("certified", "paper"):
                for n in ns:
                    for m in track_counts:
                        yield site, speeds, v_r, law, n, m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200, help="decide calls per case (default 200)")
    ap.add_argument("--quick", action="store_true",
                    help="CI: 10 ticks of harbour-breakwater, v_r above v_i, both laws, n = 5, 3 tracks")
    ap.add_argument("--site", action="append", choices=SITES, help="only this shipped site (repeatable)")
    ap.add_argument("--n", action="append", type=int, help="only this many boats (repeatable; default 5, 20, 30, 50)")
    ap.add_argument("--law", action="append", choices=("certified", "paper"), help="only this law (repeatable)")
    args = ap.parse_args(argv)
    ticks = 10 if args.quick else args.ticks
    if ticks < 1:
        ap.error(f"--ticks: must be >= 1, got {ticks}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
          f"load {' '.join(f'{v:.2f}' for v in os.getloadavg())}; {ticks} decide calls per case, "
          f"margin every {TELEMETRY_EVERY}th; ms per call (CPU p50 / p99 / max, wall max)")
    print(f"{'site':<19} {'v_r':<12} {'law':<9} {'n':>3} {'tracks':>6} | {'p50':>7} {'p99':>7} {'max':>7} | "
          f"{'wall max':>8}")
    worst = (0.0, 0.0)
    with tempfile.TemporaryDirectory(prefix="bench_decide_") as tmp:
        sites = args.site or (("harbour-breakwater",) if args.quick else SITES)
        for site, speeds, v_r, law, n, m in cases(sites, args.quick, args.n, args.law):
            path = Path(tmp) / f"{site}-{speeds}-{law}-{n}.toml"
            path.write_text(team_text(site, v_r, law, n))
            label = f"{site:<19} {speeds} {v_r:<6.3g} {law:<9} {n:>3} {m:>6}"
            try:
                team = load_team(path)
            except ConfigError as exc:
                print(f"{label} | refused by the loader: {str(exc).replace(str(path), 'team.toml')}")
                continue
            cpu, wall = run_case(team, ticks, m)
            p50, p99, mx = np.percentile(cpu, [50, 99, 100])
            worst = (max(worst[0], p99), max(worst[1], mx))
            print(f"{label} | {p50:>7.2f} {p99:>7.2f} {mx:>7.2f} | {wall.max():>8.2f}", flush=True)
    print(f"worst over the cases timed: p99 {worst[0]:.2f} ms, max {worst[1]:.2f} ms (CPU); "
          f"goal p99 <= 5 ms, max <= 20 ms; load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
