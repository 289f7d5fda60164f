"""Simulator speed and the laws' worst miss over the adversary suite.

    .venv/bin/python benchmarks/bench_sim.py [--seeds 500] [--quick]

1. Boat-steps per second (boats x steps / wall time) of ``simulate`` (one
   scenario) and ``simulate_batch`` (1,000 seeds), n = 5 and n = 20, for the
   certified and the paper law against the greedy intruder on straight.toml.
2. Worst miss over the suite (every attacker, ``--seeds`` random starts each)
   for the paper, certified and static laws on straight.toml, next to
   eps* = (1 - k) L / (2n) and L / (2n). Each law starts from its own posture:
   paper and static at the static barrier, certified in formation (where its
   certificate applies) and also from its patrol posture (formation about
   L / 2). For the paper and static laws the worst miss is also given over
   the seeds where the paper's condition W(t0) <= eps holds (otherwise any law
   loses, by necessity).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from guidance.attackers import ATTACKERS  # noqa: E402
from guidance.sim import simulate, simulate_batch  # noqa: E402
from lab.scenario import load_scenario  # noqa: E402


def speed(sc, n, law, seeds, t_max_s):
    common = dict(v_r=sc.v_r, v_i=sc.v_i, attacker="greedy", law=law, n=n, eps_m=sc.eps_m,
                  dt_s=sc.dt_s, t_max_s=t_max_s)
    t0 = time.perf_counter()
    res = simulate(sc.region, intruder_start=sc.intruder_start, seed=1, **common)
    single = n * (res.t_s.size - 1) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    b = simulate_batch(sc.region, seeds=np.arange(seeds), **common)
    wall = time.perf_counter() - t0
    return single, n * seeds * b.steps / wall, b.steps, wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=500)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="fewer seeds, for a smoke run")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.batch = 50, 100
    sc = load_scenario(ROOT / "configs" / "scenarios" / "straight.toml")
    L = sc.region.boundary.length_m
    k = sc.v_r / sc.v_i
    print(f"straight.toml: L = {L:g} m, V_R = {sc.v_r:g}, V_I = {sc.v_i:g}, dt = {sc.dt_s:g} s, eps = {sc.eps_m:g} m")
    print("\n1. speed (greedy intruder, random starts; batch steps = until the last seed crosses)")
    print(f"{'law':>10} {'n':>3} {'single boat-steps/s':>20} {'batch boat-steps/s':>19} {'batch':>6} {'steps':>6} {'wall s':>7}")
    for law in ("certified", "paper"):
        for n in (5, 20):
            single, batch, steps, wall = speed(sc, n, law, args.batch, 60.0)
            print(f"{law:>10} {n:>3} {single:>20,.0f} {batch:>19,.0f} {args.batch:>6} {steps:>6} {wall:>7.1f}")
    n = sc.n
    print(f"\n2. worst miss over the suite ({', '.join(ATTACKERS)}), {args.seeds} seeds each, n = {n}")
    print(f"   eps* = (1 - k) L / (2n) = {(1 - k) * L / (2 * n):.3f} m, L / (2n) = {L / (2 * n):.3f} m,"
          f" discretisation (V_I + V_R) dt = {(sc.v_i + sc.v_r) * sc.dt_s:.3f} m")
    wp = {"waypoints": [[20.0, 40.0], [70.0, 20.0], [30.0, 30.0]]}
    runs = [("paper", "static"), ("static", "static"), ("certified", "formation"), ("certified", "patrol")]
    print(f"{'law':>10} {'start':>10} {'worst miss':>11} {'by attacker':<66} {'| W0<=eps':>10} {'| W0<=0':>8}")
    for law, start in runs:
        worst, worst_ok, worst_neg, per = 0.0, 0.0, 0.0, []
        for name in ATTACKERS:
            b = simulate_batch(sc.region, seeds=np.arange(args.seeds), v_r=sc.v_r, v_i=sc.v_i, attacker=name,
                               attacker_params=wp if name == "waypoints" else None, law=law, n=n,
                               boats_start=start, eps_m=sc.eps_m, dt_s=sc.dt_s, t_max_s=sc.t_max_s)
            m = float(np.nanmax(b.miss_m))
            ok = b.margin_t0_m <= sc.eps_m
            m_ok = float(np.nanmax(b.miss_m[ok])) if ok.any() else float("nan")
            neg = b.margin_t0_m <= 0.0
            m_neg = float(np.nanmax(b.miss_m[neg])) if neg.any() else float("nan")
            worst, worst_ok, worst_neg = max(worst, m), max(worst_ok, m_ok), max(worst_neg, m_neg)
            per.append(f"{name[:4]} {m:.2f}")
            if (b.outcome == "timeout").any():
                per[-1] += f" ({int((b.outcome == 'timeout').sum())} t/o)"
        print(f"{law:>10} {start:>10} {worst:>11.3f} {', '.join(per):<66} {worst_ok:>10.3f} {worst_neg:>8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
