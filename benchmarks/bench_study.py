"""Cost of the several-intruder assignment (guidance/assign.py) and of the batched study simulator.

    .venv/bin/python benchmarks/bench_study.py

Prints the CPU time per call of assign_ours / assign_paper22 + team_velocity for one
scenario (what a daemon pays per control step) for n in {5, 8, 20} and m in {2, 3}, and the
batched simulator's scenario-steps per second (200 seeds, greedy, n = 5 and 8, m = 2).
Not a test: numbers depend on the machine and its load.
"""

import time

import numpy as np

from guidance import Region
from guidance.assign import assign_ours, assign_paper22, team_velocity
from guidance.multisim import simulate_multi_batch

REGION = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])


def per_call(fn, reps):
    t0 = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - t0) / reps


def main():
    rng = np.random.default_rng(1)
    print("one scenario, per control step (CPU time):")
    for n in (5, 8, 20):
        for m in (2, 3):
            c = np.sort(rng.uniform(0, 100, n))
            X = np.column_stack([rng.uniform(5, 95, m), rng.uniform(5, 75, m)])
            prev = assign_ours(REGION, c, X, 3.0, 4.2)
            t_o = per_call(lambda: team_velocity(REGION, c, X, 3.0, 4.2,
                                                 assign_ours(REGION, c, X, 3.0, 4.2, previous=prev), dt=0.1), 50)
            t_p = per_call(lambda: team_velocity(REGION, c, X, 3.0, 4.2,
                                                 assign_paper22(REGION, c, X), dt=0.1), 50)
            print(f"  n={n:2d} m={m}: ours {1e3 * t_o:6.2f} ms   paper22 {1e3 * t_p:6.2f} ms")
    print("batched simulator, 200 seeds, greedy, m = 2, dt = 0.05 s:")
    for n in (5, 8):
        for rule in ("paper22", "ours"):
            t0 = time.process_time()
            res = simulate_multi_batch(REGION, seeds=np.arange(200), v_r=3.0, v_i=4.2, n=n, m=2, rule=rule,
                                       attacker="greedy", eps_m=3.0, dt_s=0.05, t_max_s=150.0)
            dt = time.process_time() - t0
            print(f"  n={n} {rule:8s}: {res.steps} steps x 200 seeds in {dt:5.2f} s CPU "
                  f"= {res.steps * 200 / dt:9.0f} scenario-steps/s")


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    main()
