"""Measure the ArduPilot SITL motor boat's hull envelope once (issue 18): acceleration, braking and turn
rate over its speeds, on the simulator's own state (SIM_STATE, timed by SYSTEM_TIME: simulated seconds).

    python benchmarks/bench_sitl.py hull --speeds 2,4,6,8,10 --param WP_SPEED=10 --out hull.json

One SITL (``lab.sitl``: the build under $ARDUPILOT_DIR or $HOME/ardupilot, its own scratch folder and
process group, stopped however the script ends) at the middle of sydney-heads' S. The parameters
(``--param``; WP_SPEED and the ATC_* are the Rover's speed and attitude controller) and the calm sea are
set with PARAM_SET and read back. For each speed v: from a standstill (a position target held) a velocity
setpoint of v along the boat's heading at 10 Hz; the acceleration is the slope of the speed between 10 %
and 90 % of v; the top speed is the mean of the last 2 s. Then a 90 degree turn at v (the velocity turned
right): the turn rate is the largest heading rate (SIM_STATE yaw, differenced) and the mean rate over the
middle 80 % of the turn. Then braking to 0.2 m/s along the same heading: the slope between 90 % and 10 %.
Prints one line per speed and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402

from lab import sitl  # noqa: E402

MASK_VELOCITY = 0x0DC7
MASK_POSITION = 0x0DF8


class Boat:
    """A blocking pymavlink link to one SITL (a benchmark script: no asyncio needed)."""

    def __init__(self, port: int, sysid: int):
        self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                            dialect="ardupilotmega")
        self.sysid = sysid
        self.t_s = None           # SITL's simulated time (SYSTEM_TIME)
        self.samples = []          # (t_s, lat, lon, vn, ve, yaw_rad)
        self.heartbeat = None
        self.texts = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.m.recv_match(blocking=True, timeout=0.05)
            while msg is not None:
                self._take(msg)
                msg = self.m.recv_match(blocking=False)

    def _take(self, msg) -> None:
        t = msg.get_type()
        if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != 1:
            return
        if t == "SYSTEM_TIME":
            self.t_s = msg.time_boot_ms / 1000.0
        elif t == "SIM_STATE" and self.t_s is not None:
            self.samples.append((self.t_s, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.vn, msg.ve, msg.yaw))
        elif t == "HEARTBEAT":
            self.heartbeat = msg
        elif t == "STATUSTEXT":
            self.texts.append(msg.text)

    def command(self, cmd: int, *p: float) -> None:
        p = list(p) + [0.0] * (7 - len(p))
        self.m.mav.command_long_send(self.sysid, 1, cmd, 0, *p)

    def interval(self, msg_id: int, hz: float) -> None:
        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def param(self, name: str, value: float | None = None, timeout_s: float = 10.0) -> float:
        """Set (or read, value None) a parameter; returns PARAM_VALUE's value (waits for the echo)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if value is None:
                self.m.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            else:
                self.m.mav.param_set_send(self.sysid, 1, name.encode(), float(value),
                                          mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                msg = self.m.recv_match(blocking=True, timeout=0.1)
                if msg is None:
                    continue
                self._take(msg)
                if msg.get_type() == "PARAM_VALUE" and msg.param_id == name and (
                        value is None or math.isclose(msg.param_value, value, rel_tol=1e-5, abs_tol=1e-6)):
                    return float(msg.param_value)
        raise RuntimeError(f"parameter {name}: no PARAM_VALUE echo in {timeout_s:g} s")

    def velocity(self, vn: float, ve: float) -> None:
        self.m.mav.set_position_target_global_int_send(0, self.sysid, 1, 5, MASK_VELOCITY, 0, 0, 0,
                                                       vn, ve, 0, 0, 0, 0, 0, 0)

    def hold(self, lat: float, lon: float) -> None:
        self.m.mav.set_position_target_global_int_send(0, self.sysid, 1, 5, MASK_POSITION, int(lat * 1e7),
                                                       int(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def speed(self) -> float:
        s = self.samples[-1]
        return math.hypot(s[3], s[4])

    def stream(self, vn: float, ve: float, seconds_sim: float, *, until=None) -> list:
        """Stream a velocity at 10 Hz (wall) for ``seconds_sim`` simulated seconds; the samples taken."""
        t0 = self.t_s
        start = len(self.samples)
        while self.t_s - t0 < seconds_sim:
            self.velocity(vn, ve)
            self.pump(0.1)
            if until is not None and until(self.samples[start:]):
                break
        return self.samples[start:]


def crossing_time(samples, level: float, rising: bool) -> float | None:
    for a, b in zip(samples, samples[1:]):
        va, vb = math.hypot(a[3], a[4]), math.hypot(b[3], b[4])
        if (rising and va < level <= vb) or (not rising and va > level >= vb):
            f = (level - va) / (vb - va) if vb != va else 0.0
            return a[0] + f * (b[0] - a[0])
    return None


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def measure(boat: Boat, v: float) -> dict:
    # standstill: hold position until slower than 0.2 m/s
    s = boat.samples[-1]
    lat, lon = s[1], s[2]
    t0 = boat.t_s
    while boat.speed() > 0.2 and boat.t_s - t0 < 60:
        boat.hold(lat, lon)
        boat.pump(0.1)
    hdg = boat.samples[-1][5]
    vn, ve = v * math.cos(hdg), v * math.sin(hdg)
    run = boat.stream(vn, ve, 6.0 + 3.0 * v)
    t10, t90 = crossing_time(run, 0.1 * v, True), crossing_time(run, 0.9 * v, True)
    accel = 0.8 * v / (t90 - t10) if t10 is not None and t90 is not None and t90 > t10 else None
    tail = [x for x in run if x[0] >= run[-1][0] - 2.0]
    top = sum(math.hypot(x[3], x[4]) for x in tail) / len(tail)
    # a 90 degree turn to the right at v
    h1 = hdg + math.pi / 2
    turn = boat.stream(v * math.cos(h1), v * math.sin(h1), 6.0 + 90.0 / 20.0,
                       until=lambda xs: len(xs) > 2 and abs(wrap(xs[-1][5] - h1)) < math.radians(2))
    rates = [abs(wrap(b[5] - a[5])) / (b[0] - a[0]) for a, b in zip(turn, turn[1:]) if b[0] > a[0]]
    swept = [(x[0], abs(wrap(x[5] - hdg))) for x in turn]
    ta = next((t for t, d in swept if d >= math.radians(9)), None)
    tb = next((t for t, d in swept if d >= math.radians(81)), None)
    turn_mean = math.degrees(math.radians(72) / (tb - ta)) if ta is not None and tb is not None and tb > ta else None
    speed_in_turn = min(math.hypot(x[3], x[4]) for x in turn) if turn else None
    # settle on the new heading, then brake to 0.2 m/s
    boat.stream(v * math.cos(h1), v * math.sin(h1), 4.0)
    v0 = boat.speed()
    brake = boat.stream(0.2 * math.cos(h1), 0.2 * math.sin(h1), 6.0 + 3.0 * v0,
                        until=lambda xs: len(xs) > 2 and math.hypot(xs[-1][3], xs[-1][4]) < 0.25)
    b90, b10 = crossing_time(brake, 0.9 * v0, False), crossing_time(brake, 0.1 * v0 + 0.2, False)
    decel = (0.8 * v0 - 0.2) / (b10 - b90) if b90 is not None and b10 is not None and b10 > b90 else None
    return {"speed_m_s": v, "top_speed_m_s": round(top, 3),
            "accel_m_s2": round(accel, 3) if accel else None,
            "turn_rate_max_deg_s": round(math.degrees(max(rates)), 1) if rates else None,
            "turn_rate_mean_deg_s": round(turn_mean, 1) if turn_mean else None,
            "speed_min_in_turn_m_s": round(speed_in_turn, 2) if speed_in_turn is not None else None,
            "brake_from_m_s": round(v0, 2), "brake_m_s2": round(decel, 3) if decel else None}


def hull(args) -> int:
    build = sitl.find_build()
    inst = sitl.pick_instances(1, first=args.instance)[0]
    ports = sitl.sitl_ports(inst)
    params = dict(sitl.CALM_SEA)
    for text in args.param:
        k, _, v = text.partition("=")
        params[k] = float(v)
    lat, lon, hdg = -33.8273, 151.2875, 222.0        # the middle of sydney-heads' S, heading along it
    folder = Path(tempfile.mkdtemp(prefix="bench-sitl-"))
    out = {"speeds": [], "params": {}, "instance": inst, "speedup": args.speedup}
    with sitl.SitlFleet() as fleet:
        fleet.start("hull", inst, sitl.sitl_argv(build, instance=inst, sysid=1, lat_deg=lat, lon_deg=lon,
                                                 heading_deg=hdg, speedup=args.speedup), folder)
        time.sleep(1.0)
        boat = Boat(ports[0], 1)
        boat.m.wait_heartbeat(timeout=60)
        for mid, hz in ((2, 20), (108, 20)):
            boat.interval(mid, hz)
        out["params"] = {k: boat.param(k, v) for k, v in params.items()}
        for k in ("ATC_ACCEL_MAX", "ATC_DECEL_MAX", "ATC_STR_RAT_MAX", "ATC_TURN_MAX_G", "CRUISE_SPEED",
                  "CRUISE_THROTTLE", "WP_SPEED"):
            out["params"].setdefault(k, boat.param(k))
        print("params:", out["params"], flush=True)
        t_arm = time.monotonic()
        while not (boat.heartbeat and boat.heartbeat.base_mode & 128):
            boat.command(400, 1)
            boat.pump(1.0)
            if time.monotonic() - t_arm > 180:
                raise RuntimeError("not armable in 180 s: " + "; ".join(boat.texts[-5:]))
        while boat.heartbeat.custom_mode != 15:       # GUIDED is refused until the EKF has a position
            boat.command(176, 1, 15)
            boat.pump(1.0)
            if time.monotonic() - t_arm > 180:
                raise RuntimeError("no GUIDED in 180 s: " + "; ".join(boat.texts[-5:]))
        while not boat.samples:                      # a request sent while SITL boots can be lost
            for mid, hz in ((2, 20), (108, 20)):
                boat.interval(mid, hz)
            boat.pump(1.0)
        print(f"armed GUIDED at sim {boat.t_s:.1f} s", flush=True)
        for v in args.speeds:
            row = measure(boat, v)
            out["speeds"].append(row)
            print(json.dumps(row), flush=True)
        out["sitl_log"] = str(fleet.sitls[0].log_path)
    out["loadavg"] = Path("/proc/loadavg").read_text().split()[:3]
    text = json.dumps(out, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("hull", help="measure the SITL motor boat's envelope")
    h.add_argument("--speeds", type=lambda t: [float(x) for x in t.split(",")], default=[2.0, 4.0, 6.0, 8.0, 10.0])
    h.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    h.add_argument("--speedup", type=float, default=1.0)
    h.add_argument("--instance", type=int, default=20, help="first SITL instance number to try")
    h.add_argument("--out", default=None)
    args = p.parse_args(argv)
    from lab.procs import sigterm_as_interrupt

    with sigterm_as_interrupt():          # SIGTERM stops the SITL as Ctrl-C does (SitlFleet's exit)
        try:
            return hull(args)
        except KeyboardInterrupt:
            print("interrupted; the SITL is stopped", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
