"""The dynamic certificate against the best worst miss the adversary suite finds, over hulls and team sizes.

    .venv/bin/python benchmarks/bench_certificate.py [--quick] [--seeds 8] [--figure docs/img/certificate-vs-gain.png]

On the default site's line (sydney-heads: L = 1866.7 m, V_R = 10, V_I = 15 m/s), for hull
acceleration 0.25, 0.5, 1, 2 and 4 m/s^2 (brake as accel, 45 deg/s, 0.3 s latency: the shipped
hull but for the acceleration) and n = 3, 5, 10, 20 boats:

- the kinematic certificate eps* = (1 - k) L / (2n), the static barrier L / (2n), the untuned
  law's dynamic certificate (k' = k) and the tuned one with the gain k' it chooses;
- the worst TRUE miss of the tuned law over the suite (greedy, slide, reverse, jink, turn-slide;
  ``--seeds`` random starts each, boats in formation at rest, headings across S) in the 1-D
  simulator with the hull (``guidance.sim.simulate_batch(hull=...)``), and its ratio to the
  certificate (<= 1 + (V_I + V_R) dt / cert: the bound holds; near 1: it is tight).

``--figure`` draws the default hull's certificate against k' (n = 5) with its terms.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from guidance.certified import _dynamic_terms, dynamic_certificate  # noqa: E402
from guidance.hull import Hull  # noqa: E402
from guidance.sim import simulate_batch  # noqa: E402
from mav_bridge.config import load_team  # noqa: E402

SUITE = ("greedy", "slide", "reverse", "jink", "turn-slide")
DT_S = 0.05


def worst_miss(region, n, v_r, v_i, hull, seeds, t_max_s):
    worst, who = 0.0, None
    for att in SUITE:
        b = simulate_batch(region, seeds=np.arange(seeds), v_r=v_r, v_i=v_i, attacker=att, law="certified",
                           n=n, boats_start="formation", dt_s=DT_S, t_max_s=t_max_s, hull=hull,
                           boats_heading_rad=math.pi / 2)
        m = float(np.nanmax(b.miss_m)) if np.isfinite(b.miss_m).any() else math.nan
        if m > worst:
            worst, who = m, att
    return worst, who


def figure(region, n, v_r, v_i, hull, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = min(v_r / v_i, 1.0)
    g = np.linspace(0.0, k, 61)
    value, lag, latency, coverage, curvature = _dynamic_terms(region, n, v_r, v_i, hull, None, g, math.inf, True)
    best = dynamic_certificate(region, n, v_r, v_i, hull)
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(g, value, lw=2.2, color="k", label="dynamic certificate")
    ax.plot(g, coverage + curvature, ls="--", label="coverage (1 - k') L / 2n")
    ax.plot(g, lag, ls=":", label="tracking lag (hull behind a target at k' V_I)")
    ax.plot(g, latency, ls="-.", label="latency k' V_I tau")
    ax.axhline(region.boundary.length_m / (2 * n), color="grey", lw=0.8)
    ax.text(0.01, region.boundary.length_m / (2 * n) + 2, "static barrier L / 2n", color="grey", fontsize=8)
    ax.axhline(best.kinematic_m, color="tab:red", lw=0.8)
    ax.text(0.01, best.kinematic_m + 2, "kinematic eps* (instant hulls)", color="tab:red", fontsize=8)
    ax.plot([best.gain], [best.value_m], "o", color="k")
    ax.annotate(f"chosen k' = {best.gain:.3f}: {best.value_m:.1f} m", (best.gain, best.value_m),
                textcoords="offset points", xytext=(-150, 14), fontsize=9)
    ax.set_xlabel("gain k' (0: static barrier; k = V_R / V_I: the untuned law)")
    ax.set_ylabel("bound on the miss, m")
    ax.set_title(f"sydney-heads, n = {n}, hull {hull.accel_m_s2:g} m/s^2, {hull.turn_rate_deg_s:g} deg/s, "
                 f"{hull.latency_s:g} s", fontsize=10)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(0.0, 0.47))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"figure: {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one hull and one team size, 2 seeds")
    ap.add_argument("--seeds", type=int, default=8, help="random starts per attacker (default 8)")
    ap.add_argument("--figure", metavar="PNG", help="also draw the certificate against k' (default hull, n = 5)")
    args = ap.parse_args(argv)
    cfg = load_team(ROOT / "configs" / "sydney-heads" / "team.toml")
    region = cfg.site.region
    v_r, v_i = float(cfg.team.v_r_m_s), float(cfg.threat.v_i_m_s)
    L = region.boundary.length_m
    accels = (1.0,) if args.quick else (0.25, 0.5, 1.0, 2.0, 4.0)
    sizes = (5,) if args.quick else (3, 5, 10, 20)
    seeds = 2 if args.quick else args.seeds
    t_max_s = 3.0 * math.hypot(*np.ptp(region.polygon.exterior.coords, axis=0)) / v_i + 120.0
    print(f"sydney-heads: L = {L:.1f} m, V_R = {v_r:g}, V_I = {v_i:g} m/s, k = {v_r / v_i:.4f}; hull: accel as "
          f"given, brake = accel, 45 deg/s, 0.3 s latency; suite {', '.join(SUITE)}, {seeds} seeds each, "
          f"dt {DT_S} s (tolerance (V_I + V_R) dt = {(v_i + v_r) * DT_S:.2f} m)")
    print(f"{'accel':>6} {'n':>3} {'L/2n':>7} {'eps*':>7} {'untuned':>8} {'gain':>6} {'dynamic':>8} "
          f"{'worst':>8} {'by':>10} {'worst/cert':>10} {'wall s':>7}")
    for a in accels:
        hull = Hull(a, turn_rate_deg_s=45.0, latency_s=0.3)
        for n in sizes:
            t0 = time.perf_counter()
            d = dynamic_certificate(region, n, v_r, v_i, hull)
            untuned = dynamic_certificate(region, n, v_r, v_i, hull, gain=min(v_r / v_i, 1.0))
            worst, who = worst_miss(region, n, v_r, v_i, hull, seeds, t_max_s)
            print(f"{a:6.2f} {n:3d} {L / (2 * n):7.1f} {d.kinematic_m:7.1f} {untuned.value_m:8.1f} {d.gain:6.3f} "
                  f"{d.value_m:8.1f} {worst:8.1f} {who:>10} {worst / d.value_m:10.3f} "
                  f"{time.perf_counter() - t0:7.1f}", flush=True)
    if args.figure:
        figure(region, 5, v_r, v_i, Hull(1.0, turn_rate_deg_s=45.0, latency_s=0.3), args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
