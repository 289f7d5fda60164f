"""A stand-in for ``build/sitl/bin/ardurover`` in CI, where no ArduPilot SITL is built: the mock's
ArduPilot autopilot for one boat behind TCP listeners, numbered and started as SITL numbers them.

It takes SITL's command line (``--model M --defaults A,B -I N --sysid S --home LAT,LON,ALT,HDG -w
--speedup X``) and serves the one autopilot on TCP 5760 + 10 N, 5762 + 10 N and 5763 + 10 N of
127.0.0.1 (every connection a link of its own, as SITL's serial ports), until SIGTERM. The mock sends
no SIM_STATE: a reader of its truth falls back to GLOBAL_POSITION_INT (no GPS noise here). It has the
SITL's sea parameters (SIM_WAVE_ENABLE, SIM_WIND_SPD) so a client can set them. ``SITL_STANDIN_MARK``
(a file path in the environment) gets one JSON line, this process's pid and argv, once it listens, so a test can
see which processes ran.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl_mock.dynamics import BoatParams  # noqa: E402
from sitl_mock.links import TcpListener  # noqa: E402
from sitl_mock.world import BoatSpec, World, WorldConfig  # noqa: E402


async def serve(args) -> int:
    lat, lon, _alt, hdg = (float(x) for x in args.home.split(","))
    base = 5760 + 10 * args.instance
    spec = BoatSpec(id="boat", sysid=args.sysid, autopilot_port=0, lon_deg=lon, lat_deg=lat, heading_deg=hdg,
                    boat=BoatParams(max_speed_m_s=args.max_speed, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0),
                    gps_lock_s=args.gps_lock)
    world = World(WorldConfig(boats=[spec], speedup=args.speedup))
    await world.start()
    world.autopilots["boat"].params.update({"SIM_WAVE_ENABLE": 1.0, "SIM_WIND_SPD": 3.0})
    listeners = [TcpListener(world.routers["boat"], "127.0.0.1", p) for p in (base, base + 2, base + 3)]
    for lst in listeners:
        await lst.start()
    mark = os.environ.get("SITL_STANDIN_MARK")
    if mark:
        with open(mark, "a") as f:
            f.write(json.dumps({"pid": os.getpid(), "argv": sys.argv[1:]}) + "\n")
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await world.run(stop)
    finally:
        for lst in listeners:
            lst.close()
    return 0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--model", required=True)
    p.add_argument("--defaults", required=True)
    p.add_argument("-I", dest="instance", type=int, required=True)
    p.add_argument("--sysid", type=int, required=True)
    p.add_argument("--home", required=True)
    p.add_argument("-w", action="store_true")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--max-speed", type=float, default=float(os.environ.get("SITL_STANDIN_MAX_SPEED", "3.0")))
    p.add_argument("--gps-lock", type=float, default=float(os.environ.get("SITL_STANDIN_GPS_LOCK_S", "2.0")))
    argv = sys.argv[1:]
    if "--home" in argv:              # SITL's getopt takes '--home -33.8,...'; argparse needs '--home=-33.8,...'
        i = argv.index("--home")
        argv[i:i + 2] = [f"--home={argv[i + 1]}"]
    return asyncio.run(serve(p.parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())
