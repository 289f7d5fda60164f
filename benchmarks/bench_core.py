"""Time per call of the guidance core: paper_law and escape_margin (and the batch variants).

    .venv/bin/python benchmarks/bench_core.py [--number N] [--repeat R]

Convex R throughout: S is a circular arc of radius 50 m sampled by K vertices
(K = 2: a straight 100 m segment), R is S closed by a straight chord on the
water side. n boats at the static barrier; the intruder cycles through 16
fixed random points inside R (seed 0). Two speed ratios: the paper's
k = 3 / 4.2 < 1 (side ends only, eq. 16) and k = 6 / 4.2 > 1 (closed-form
interior candidates). Figures are process CPU time (time.process_time, so
time spent descheduled on a shared machine is not counted), the best of R
repeats of N calls each (timeit's convention: the least disturbed run), in
microseconds per call; the batch columns are microseconds per row.
The target in issue 2 is <= 50 us for n = 20, K = 1000.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import time
import timeit

import numpy as np

from guidance import (
    Region,
    escape_margin,
    escape_margin_batch,
    paper_law,
    paper_law_batch,
    static_barrier,
)


def make_region(k_vertices: int) -> Region:
    if k_vertices == 2:
        s = np.array([[0.0, 0.0], [100.0, 0.0]])
        return Region(np.vstack([s, [[100.0, 60.0], [0.0, 60.0]]]), s)
    th = np.linspace(np.pi * 1.1, np.pi * 1.9, k_vertices)
    s = np.column_stack([50 * np.cos(th), 50 * np.sin(th)])
    return Region(np.vstack([s, [[s[-1, 0], 10.0], [s[0, 0], 10.0]]]), s)


def intruders(region: Region, count: int = 16) -> np.ndarray:
    rng = np.random.default_rng(0)
    minx, miny, maxx, maxy = region.polygon.bounds
    out = []
    while len(out) < count:
        p = rng.uniform([minx, miny], [maxx, maxy])
        if region.contains(p):
            out.append(p)
    return np.array(out)


def per_call_us(fn, number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.process_time)) / number * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=400, help="calls per repeat (default 400)")
    ap.add_argument("--repeat", type=int, default=5, help="repeats; the best is kept (default 5)")
    ap.add_argument("--batch", type=int, default=1000, help="rows for the batch variants (default 1000)")
    args = ap.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
          f"CPU time, best of {args.repeat} x {args.number} calls, us per call")
    print(f"{'K':>5} {'n':>4} | {'escape k<1':>10} {'law k<1':>9} | {'escape k>1':>10} {'law k>1':>9} | "
          f"{'batch esc k>1':>13} {'batch law k>1':>13}  (us per row, B={args.batch})")
    for k_vertices in (2, 100, 1000):
        region = make_region(k_vertices)
        xs = intruders(region)
        length = region.boundary.length_m
        for n in (5, 20, 100):
            c = static_barrier(length, n)
            row = []
            for v_r in (3.0, 6.0):
                cyc = itertools.cycle(xs)
                row.append(per_call_us(lambda: escape_margin(region, c, next(cyc), v_r, 4.2), args.number, args.repeat))
                cyc = itertools.cycle(xs)
                row.append(per_call_us(lambda: paper_law(region, c, next(cyc), v_r, 4.2), args.number, args.repeat))
            cb = np.tile(c, (args.batch, 1))
            xb = xs[np.arange(args.batch) % len(xs)]
            nb = max(1, args.number // 100)
            eb = per_call_us(lambda: escape_margin_batch(region, cb, xb, 6.0, 4.2), nb, args.repeat) / args.batch
            lb = per_call_us(lambda: paper_law_batch(region, cb, xb, 6.0, 4.2), nb, args.repeat) / args.batch
            print(f"{k_vertices:>5} {n:>4} | {row[0]:>10.1f} {row[1]:>9.1f} | {row[2]:>10.1f} {row[3]:>9.1f} | "
                  f"{eb:>13.2f} {lb:>13.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
