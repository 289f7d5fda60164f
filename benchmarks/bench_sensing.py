"""The guarantee from the patrol posture against the detection range, and the blind guarantee (issue 17).

    python benchmarks/bench_sensing.py [SITE] [--out docs/img/patrol-guarantee.png]

For the site's team file (default sydney-heads: its hulls and threat, the tuned gain k'), prints per
detection range d the patrol posture ``guidance.blind.patrol_plan`` chooses (gain g: 0 = static
barrier, k' = centred formation) and its guarantee from first detection, beside the guarantee of the
two extreme postures, and draws the figure. Then the site's blind guarantee (worst loss point of R,
the daemons' hold-over). Every number is computed, nothing is simulated.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RANGES_M = (0, 50, 100, 150, 200, 300, 400, 500, 600, 800, 1000, 1200, 1500, 2000, 2500, 3000)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("site", nargs="?", default="sydney-heads")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "patrol-guarantee.png")
    args = ap.parse_args(argv)

    from guidance.blind import patrol_guarantee, patrol_plan
    from mav_bridge.config import load_team, resolve_site, team_certificate, team_hull, team_threat
    from mav_bridge.config.sensing import team_blind_guarantee
    from mav_bridge.daemon.model import TimingConfig

    cfg = load_team(resolve_site(args.site) / "team.toml")
    region, n = cfg.site.region, cfg.n
    v_r, v_i, hull, threat = cfg.team.v_r_m_s, cfg.threat.v_i_m_s, team_hull(cfg), team_threat(cfg)
    dyn = team_certificate(cfg)
    L = region.boundary.length_m
    t0 = time.perf_counter()
    rows = []
    for d in RANGES_M:
        p = patrol_plan(region, n, v_r, v_i, hull, threat, detection_range_m=d)
        centred = patrol_guarantee(region, n, v_r, v_i, hull, threat, detection_range_m=d, gain=dyn.gain)
        barrier = patrol_guarantee(region, n, v_r, v_i, hull, threat, detection_range_m=d, gain=0.0)
        rows.append((d, p.gain, p.value_m, centred, barrier))
    print(f"site {args.site}: n = {n}, L = {L:.1f} m, V_R {v_r:g}, V_I {v_i:g}, hull {hull.as_dict()}, "
          f"gain k' = {dyn.gain:.3f}; in formation (dynamic certificate) {dyn.value_m:.1f} m, "
          f"static barrier L/(2n) {L / (2 * n):.1f} m")
    print("| detection range (m) | patrol gain chosen | guarantee (m) | centred formation (m) | static barrier (m) |")
    print("|---|---|---|---|---|")
    for d, g, v, c, b in rows:
        print(f"| {d:g} | {g:.3f} | {v:.1f} | {c:.1f} | {b:.1f} |")
    hold_s = min(cfg.threat.track_timeout_s, TimingConfig().track_predict_s)
    blind = team_blind_guarantee(cfg, hold_s)
    if blind is not None:
        print(f"blind guarantee (a track lost {hold_s:g} s after its last report, worst loss point of R, boats in "
              f"formation then): {blind[0]:.1f} m at x0 = ({blind[1][0]:.0f}, {blind[1][1]:.0f}) m "
              f"(geometric {blind[2].geometric_m:.1f}, lag {blind[2].lag_m:.1f}, latency {blind[2].latency_m:.1f})")
    print(f"computed in {time.perf_counter() - t0:.1f} s")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.array([r[0] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(d, [r[3] for r in rows], "--", color="#7f8c8d", label=f"centred formation (g = k' = {dyn.gain:.2f})")
    ax.plot(d, [r[4] for r in rows], ":", color="#7f8c8d", label="static barrier (g = 0)")
    ax.plot(d, [r[2] for r in rows], "o-", color="#2c3e50", label="posture chosen (best g)")
    ax.axhline(dyn.value_m, color="#27ae60", lw=1, label=f"in formation: dynamic certificate {dyn.value_m:.1f} m")
    ax.axhline(L / (2 * n), color="#c0392b", lw=1, ls="-.", label=f"static barrier, never moving: {L / (2 * n):.1f} m")
    ax.set_xlabel("detection range d: distance from S at which the intruder is first tracked (m)")
    ax.set_ylabel("guaranteed miss from first detection (m)")
    ax.set_title(f"{args.site}: patrol posture by detection range ({n} boats, V_R {v_r:g}, V_I {v_i:g} m/s, "
                 f"hull {hull.accel_m_s2:g} m/s^2)", fontsize=9)
    ax.set_ylim(0, max(max(r[3] for r in rows), L / (2 * n)) * 1.05)
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
