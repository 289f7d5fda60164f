"""How long this machine stalls a sleeping process (not a test: numbers only).

    .venv/bin/python benchmarks/bench_host.py [--seconds 60] [--period-ms 10] [--processes 2]

Each of ``--processes`` processes sleeps ``--period-ms`` in a loop for ``--seconds`` and records
how late every wake-up was. Prints the lateness distribution (median, p99, p99.9, max) and how
many wake-ups were more than 50 / 100 / 250 / 500 ms late, per process and for the worst one.

Why: the daemon's setpoint stream can only be as regular as the machine lets it be. A companion
computer that stalls its processes for S ms leaves a gap of S ms in the stream (S * speedup of
simulated time in a sped-up simulation: a 100 ms stall at 8x is 0.8 s simulated, beyond the 0.5 s
setpoint_gap_tolerance_s). Run it on the boat's computer, loaded as in the field, before trusting
the stream; run it here to read the soak's numbers.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time


def _probe(seconds: float, period_s: float, q) -> None:
    lates = []
    end = time.monotonic() + seconds
    last = time.monotonic()
    while last < end:
        time.sleep(period_s)
        now = time.monotonic()
        lates.append(max(0.0, now - last - period_s))
        last = now
    lates.sort()
    n = len(lates)

    def quantile_ms(p):
        return round(1e3 * lates[min(n - 1, int(p * n))], 2)

    q.put({"wakeups": n, "median_ms": quantile_ms(0.5), "p99_ms": quantile_ms(0.99),
           "p999_ms": quantile_ms(0.999), "max_ms": round(1e3 * lates[-1], 1),
           **{f"over_{t}ms": sum(x > t / 1e3 for x in lates) for t in (50, 100, 250, 500)}})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="how long each process probes (default 60)")
    ap.add_argument("--period-ms", type=float, default=10.0, help="sleep per wake-up, ms (default 10)")
    ap.add_argument("--processes", type=int, default=2, help="probing processes at once (default 2)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args()
    if not (args.seconds > 0 and args.period_ms > 0 and args.processes >= 1):
        ap.error("--seconds and --period-ms must be > 0, --processes >= 1")
    q = mp.Queue()
    procs = [mp.Process(target=_probe, args=(args.seconds, args.period_ms / 1e3, q)) for _ in range(args.processes)]
    for p in procs:
        p.start()
    results = [q.get(timeout=args.seconds + 60) for _ in procs]
    for p in procs:
        p.join()
    worst = max(results, key=lambda r: r["max_ms"])
    if args.json:
        print(json.dumps({"per_process": results, "worst": worst}, indent=1))
        return
    print(f"{args.processes} processes x {args.seconds:g} s, sleeping {args.period_ms:g} ms per wake-up")
    for i, r in enumerate(results, 1):
        print(f"  process {i}: {r['wakeups']} wake-ups late by median {r['median_ms']} ms, p99 {r['p99_ms']} ms, "
              f"p99.9 {r['p999_ms']} ms, max {r['max_ms']} ms; over 50/100/250/500 ms: "
              f"{r['over_50ms']}/{r['over_100ms']}/{r['over_250ms']}/{r['over_500ms']}")
    stall = worst["max_ms"]
    print(f"worst stall {stall} ms = {stall * 4 / 1e3:.2f} s simulated at 4x, {stall * 8 / 1e3:.2f} s at 8x "
          "(compare with setpoint_gap_tolerance_s, default 0.5 s)")


if __name__ == "__main__":
    main()
