"""Benchmarks of the mock world (not tests: numbers only).

Run: .venv/bin/python benchmarks/bench_mock.py
Prints: dynamics steps/s, autopilot setpoints handled/s, autopilot update ticks/s (5 streams due),
radio routing decisions/s, and the simulated/wall ratio a 5-boat world sustains at several speedups.
"""

from __future__ import annotations

import asyncio
import time

from sitl_mock.autopilot import Autopilot, AutopilotConfig
from sitl_mock.clock import ManualClock
from sitl_mock.dynamics import BoatParams, BoatState, Command, step
from sitl_mock.mav import Codec, mavlink2 as ml
from sitl_mock.radio import LinkFaults, RadioRouter
from sitl_mock.world import BoatSpec, World, WorldConfig


def _rate(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def bench_dynamics(n):
    s = BoatState.at(-33.83, 151.30)
    c = Command(speed_m_s=3.0, heading_rad=1.0)
    p = BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0)
    for _ in range(n):
        s = step(s, c, 0.05, p)


def _ap():
    clock = ManualClock()
    ap = Autopilot(AutopilotConfig(gps_lock_s=0.0), BoatState.at(-33.83, 151.30), clock)
    gcs = Codec(255, 190)
    ap.receive(gcs.encode(ml.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    ap.receive(gcs.encode(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0)))
    return clock, ap, gcs


def bench_setpoints(n):
    clock, ap, gcs = _ap()
    pkt = gcs.encode(ml.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, 0x0DC7, 0, 0, 0, 2.0, 1.0,
                                                                         0, 0, 0, 0, 0, 0))
    for _ in range(n):
        ap.receive(pkt)


def bench_update(n):
    clock, ap, _ = _ap()
    for _ in range(n):
        clock.advance(0.02)
        ap.update(0.02)


def bench_router(n):
    r = RadioRouter([f"b{i}" for i in range(5)] + ["intruder"], default=LinkFaults(loss=0.1, jitter_s=0.02))
    for i in range(n):
        r.route("b0", i * 0.001)


async def _world_ratio(speedup, wall_s=3.0):
    boats = [BoatSpec(f"b{i}", i + 1, 0, 151.30 + 0.001 * i, -33.83, gps_lock_s=0.0, team_port=0) for i in range(5)]
    w = World(WorldConfig(boats=boats, speedup=speedup))
    stop = asyncio.Event()
    task = asyncio.create_task(w.run(stop))
    await asyncio.sleep(wall_s)
    stop.set()
    await task
    return w.clock.now_s() / wall_s, w.clock.lag_s


def main():
    print(f"dynamics.step:            {_rate(bench_dynamics, 100_000):10.0f} steps/s")
    print(f"autopilot setpoints:      {_rate(bench_setpoints, 20_000):10.0f} datagrams/s (decode + accept)")
    print(f"autopilot update (50 Hz): {_rate(bench_update, 20_000):10.0f} ticks/s (physics + due streams)")
    print(f"radio routing (6 links):  {_rate(bench_router, 50_000):10.0f} datagrams/s")
    for speedup in (1, 10, 50, 200):
        ratio, lag = asyncio.run(_world_ratio(speedup))
        print(f"world, 5 boats, speedup {speedup:>3}: sustained {ratio:6.1f} sim s per wall s "
              f"(stall clamp dropped {lag:.2f} sim s)")


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    main()
