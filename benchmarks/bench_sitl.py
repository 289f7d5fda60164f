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

    python benchmarks/bench_sitl.py loop --speedup 4 --out loop.json     # the SITL boat
    python benchmarks/bench_sitl.py loop --mock                          # the mock, in-process

The loop round a position target behind a fast boat (the fault campaign's stale-track cell): with
configs/sydney-heads-sitl's [autopilot_params] (SITL: PARAM_SET; the mock: its [mock.hull] and params)
and the calm sea, the boat is driven straight at v (velocity setpoints, GUIDED, 10 Hz) until steady,
then given a position target d m behind it ("behind"), or d m behind and 10 m to starboard ("abeam"),
streamed at 10 Hz of simulated time, fixed or jittered by up to +-0.3 m each message ("jitter", seeded).
From the truth (SIM_STATE; the mock's state) it reports: the run-on (how far past the point where the
target was given, along the track), the largest lateral excursion from the track line (either side),
the tactical diameter (the lateral offset where the heading has turned 180 deg), the time to come
within WP_RADIUS of the target, and the peak and least speed from the target to then.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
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


def _start_boat(fleet, name: str, args, folder: Path, params: dict, report: tuple) -> tuple["Boat", dict]:
    """One SITL motor boat in ``fleet`` at the middle of sydney-heads' S, heading along it (instance from
    ``args.instance``, ``args.speedup``): connected on its first port, streams asked, ``params`` set
    (echo awaited) and ``report`` read back; armed in GUIDED. Returns the boat and the parameters."""
    build = sitl.find_build()
    inst = sitl.pick_instances(1, first=args.instance)[0]
    fleet.start(name, inst, sitl.sitl_argv(build, instance=inst, sysid=1, lat_deg=-33.8273, lon_deg=151.2875,
                                           heading_deg=222.0, speedup=args.speedup), folder)
    time.sleep(1.0)
    boat = Boat(sitl.sitl_ports(inst)[0], 1)
    boat.m.wait_heartbeat(timeout=60)
    for mid, hz in ((2, 20), (108, 20)):
        boat.interval(mid, hz)
    got = {k: boat.param(k, v) for k, v in params.items()}
    for k in report:
        got.setdefault(k, boat.param(k))
    print("params:", got, flush=True)
    _arm_guided(boat)
    return boat, got


def hull(args) -> int:
    folder = Path(tempfile.mkdtemp(prefix="bench-sitl-"))       # kept: the SITL's log stays readable
    out = {"speeds": [], "params": {}, "speedup": args.speedup}
    with sitl.SitlFleet() as fleet:
        boat, out["params"] = _start_boat(fleet, "hull", args, folder, {**sitl.CALM_SEA, **dict(args.param)},
                                          ("ATC_ACCEL_MAX", "ATC_DECEL_MAX", "ATC_STR_RAT_MAX", "ATC_TURN_MAX_G",
                                           "CRUISE_SPEED", "CRUISE_THROTTLE", "WP_SPEED"))
        out["instance"] = fleet.sitls[0].instance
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


# ---------------------------------------------------------------------------- the loop
LOOP_PARAMS = {"WP_SPEED": 8.0, "ATC_ACCEL_MAX": 1.0, "ATC_DECEL_MAX": 1.0, "ATC_TURN_MAX_G": 0.6,
               "ATC_STR_RAT_MAX": 120.0}     # configs/sydney-heads-sitl [autopilot_params]
LOOP_CASES = [(g, v, d, j) for j in (False, True) for g in ("behind", "abeam") for v in (4.0, 8.0)
              for d in (5.0, 20.0)]
LOOP_ABEAM_M = 10.0
LOOP_JITTER_M = 0.3
LOOP_SIM_S = 60.0                            # at most this long after the target
WP_RADIUS_M = 2.0


def loop_target(n0: float, e0: float, hdg: float, geometry: str, d: float) -> tuple[float, float]:
    """The target d m behind the boat at (n0, e0) heading ``hdg`` (and LOOP_ABEAM_M to starboard)."""
    side = LOOP_ABEAM_M if geometry == "abeam" else 0.0
    return (n0 - d * math.cos(hdg) - side * math.sin(hdg), e0 - d * math.sin(hdg) + side * math.cos(hdg))


def loop_metrics(track, n0: float, e0: float, hdg: float, target, radius_m: float = WP_RADIUS_M) -> dict:
    """``track``: (t_s, north_m, east_m, speed_m_s, heading_rad) from the moment the target was given.

    >>> tr = [(0.0, 0, 0, 8, 0.0), (1.0, 8, 3, 6, 1.6), (2.0, 6, 10, 5, 3.2), (3.0, 0, 4, 4, 4.0)]
    >>> m = loop_metrics(tr, 0, 0, 0.0, (0, 4), 2.0)
    >>> m["run_on_m"], m["excursion_m"], m["diameter_m"], m["arrive_s"], m["peak_speed_m_s"]
    (8.0, 10.0, 10.0, 3.0, 8.0)
    """
    ch, sh = math.cos(hdg), math.sin(hdg)
    t0 = track[0][0]
    along = [(x[1] - n0) * ch + (x[2] - e0) * sh for x in track]
    lateral = [-(x[1] - n0) * sh + (x[2] - e0) * ch for x in track]    # + starboard
    arrive = next((i for i, x in enumerate(track) if math.hypot(x[1] - target[0], x[2] - target[1]) < radius_m),
                  None)
    upto = arrive + 1 if arrive is not None else len(track)
    swept, prev, turned = 0.0, track[0][4], None
    for i, x in enumerate(track):
        swept += wrap(x[4] - prev)
        prev = x[4]
        if turned is None and abs(swept) >= math.pi:
            turned = i
    exc = max(range(upto), key=lambda i: abs(lateral[i]))
    return {"run_on_m": round(max(along[:upto]), 2),
            "excursion_m": round(abs(lateral[exc]), 2), "excursion_side": "stbd" if lateral[exc] > 0 else "port",
            "diameter_m": round(abs(lateral[turned]), 2) if turned is not None else None,
            "arrive_s": round(track[arrive][0] - t0, 2) if arrive is not None else None,
            "peak_speed_m_s": round(float(max(abs(x[3]) for x in track[:upto])), 2),
            "min_speed_m_s": round(min(x[3] for x in track[:upto]), 2)}


def _jitter(rng, on: bool) -> tuple[float, float]:
    if not on:
        return 0.0, 0.0
    return rng.uniform(-LOOP_JITTER_M, LOOP_JITTER_M), rng.uniform(-LOOP_JITTER_M, LOOP_JITTER_M)


def loop_case_sitl(boat: Boat, speedup: float, geometry: str, v: float, d: float, jitter: bool, seed: int,
                   radius: float = WP_RADIUS_M) -> dict:
    import random

    rng = random.Random(seed)
    lat0, lon0 = boat.samples[-1][1], boat.samples[-1][2]
    k_n = 6371008.8 * math.pi / 180.0
    k_e = k_n * math.cos(math.radians(lat0))

    def ne(s):
        return ((s[1] - lat0) * k_n, (s[2] - lon0) * k_e)

    hdg = boat.samples[-1][5]
    vn, ve = v * math.cos(hdg), v * math.sin(hdg)
    # straight at v: up to speed, then 8 s steady (the track's heading is the one at the target)
    boat.stream(vn, ve, v / 1.0 + 10.0)
    s = boat.samples[-1]
    n0, e0 = ne(s)
    hdg = math.atan2(s[4], s[3])                 # the track: the course over ground
    target = loop_target(n0, e0, hdg, geometry, d)
    k = len(boat.samples)
    t0 = boat.t_s
    arrived_t = None
    while boat.t_s - t0 < LOOP_SIM_S:
        jn, je = _jitter(rng, jitter)
        lat = lat0 + (target[0] + jn) / k_n
        lon = lon0 + (target[1] + je) / k_e
        boat.hold(lat, lon)
        boat.pump(0.1 / speedup)
        x = boat.samples[-1]
        pn, pe = ne(x)
        if arrived_t is None and math.hypot(pn - target[0], pe - target[1]) < radius:
            arrived_t = boat.t_s
        if arrived_t is not None and boat.t_s - arrived_t > 5.0:
            break
    track = []
    for x in boat.samples[k - 1:]:
        pn, pe = ne(x)
        track.append((x[0], pn, pe, x[3] * math.cos(x[5]) + x[4] * math.sin(x[5]), x[5]))   # forward speed
    return {**loop_metrics(track, n0, e0, hdg, target, radius), "track": _decimate(track, n0, e0, hdg)}


def loop_case_mock(geometry: str, v: float, d: float, jitter: bool, seed: int, nav=None,
                   params: dict | None = None) -> dict:
    """The same case on the mock's ArduPilot boat (sydney-heads-sitl's [mock.hull], [autopilot_params]),
    in-process on its own clock; ``nav`` replaces sitl_mock.rover_nav (to measure another version)."""
    import random

    from mav_bridge.config import load_team
    from sitl_mock import autopilot as ap_mod
    from sitl_mock.autopilot import Autopilot, AutopilotConfig
    from sitl_mock.clock import ManualClock
    from sitl_mock.dynamics import BoatState
    from sitl_mock.mav import Codec, mavlink2 as ml
    from sitl_mock.teamfile import boat_params, load_mock

    rng = random.Random(seed)
    team = load_team(ROOT / "configs" / "sydney-heads-sitl" / "team.toml")
    hull, _ = boat_params(team, team.boats[0].id, None, load_mock(team).hull)
    params = {**{k: v_ for k, v_ in team.autopilot_params.items() if not k.startswith("FENCE_")},
              **(params or {})}
    radius = params.get("WP_RADIUS", WP_RADIUS_M)
    clock = ManualClock()
    saved = ap_mod.rover_nav
    if nav is not None:
        ap_mod.rover_nav = nav
    try:
        ap = Autopilot(AutopilotConfig(sysid=1, gps_lock_s=0.0, boat=hull, params=params),
                       BoatState.at(-33.8273, 151.2875, 222.0), clock)
        gcs = Codec(255, 190)

        def send(msg):
            ap.receive(gcs.encode(msg))

        def step(dt=0.05):
            clock.advance(dt)
            ap.update(dt)

        step()
        send(ml.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        send(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0))
        hdg = ap.state.heading_rad
        for i in range(int(round((v / 1.0 + 10.0) / 0.05))):
            if i % 2 == 0:
                send(ml.MAVLink_set_position_target_global_int_message(
                    0, 1, 1, 6, MASK_VELOCITY, 0, 0, 0, v * math.cos(hdg), v * math.sin(hdg), 0, 0, 0, 0, 0, 0))
            step()
        s = ap.state
        n0, e0 = s.north_m, s.east_m
        vn, ve = s.velocity_ne(hull)
        hdg = math.atan2(ve, vn)
        target = loop_target(n0, e0, hdg, geometry, d)
        track = [(clock.now_s(), n0, e0, s.speed_m_s, s.heading_rad)]
        arrived_t = None
        for i in range(int(round(LOOP_SIM_S / 0.05))):
            if i % 2 == 0:
                jn, je = _jitter(rng, jitter)
                lat, lon = s.frame.to_latlon(target[0] + jn, target[1] + je)
                send(ml.MAVLink_set_position_target_global_int_message(
                    0, 1, 1, 6, MASK_POSITION, int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                    0, 0, 0, 0, 0, 0, 0, 0))
            step()
            s = ap.state
            track.append((clock.now_s(), s.north_m, s.east_m, s.speed_m_s, s.heading_rad))
            if arrived_t is None and math.hypot(s.north_m - target[0], s.east_m - target[1]) < radius:
                arrived_t = clock.now_s()
            if arrived_t is not None and clock.now_s() - arrived_t > 5.0:
                break
    finally:
        ap_mod.rover_nav = saved
    return {**loop_metrics(track, n0, e0, hdg, target, radius), "track": _decimate(track, n0, e0, hdg)}


def _decimate(track, n0, e0, hdg, every_s=0.5) -> list:
    """(t from the target, along, lateral, forward speed, heading change deg) every ``every_s``."""
    ch, sh = math.cos(hdg), math.sin(hdg)
    out, t_next = [], -1.0
    for x in track:
        if x[0] >= t_next:
            t_next = x[0] + every_s - 1e-6
            dn, de = x[1] - n0, x[2] - e0
            out.append([round(x[0] - track[0][0], 2), round(dn * ch + de * sh, 2), round(-dn * sh + de * ch, 2),
                        round(x[3], 2), round(math.degrees(wrap(x[4] - hdg)), 1)])
    return out


LOOP_KEYS = ("run_on_m", "excursion_m", "excursion_side", "diameter_m", "arrive_s", "peak_speed_m_s",
             "min_speed_m_s")


def _loop_row(case, m) -> str:
    g, v, d, j = case
    cells = [f"{g:6s}", f"{v:4.0f}", f"{d:4.0f}", "jitter" if j else "fixed "]
    cells += [f"{m[k]!s:>7}" for k in LOOP_KEYS]
    return " ".join(cells)


def loop(args) -> int:
    header = "geom      v    d target  " + " ".join(f"{k[:7]:>7}" for k in LOOP_KEYS)
    out = {"cases": [], "params": {}, "backend": "mock" if args.mock else "sitl"}
    cases = LOOP_CASES if not args.quick else LOOP_CASES[:4]
    if args.mock:
        print(header, flush=True)
        for i, c in enumerate(cases):
            m = loop_case_mock(*c, seed=i, params=dict(args.param))
            out["cases"].append({"case": list(c), **m})
            print(_loop_row(c, m), flush=True)
    else:
        folder = Path(tempfile.mkdtemp(prefix="bench-sitl-loop-"))
        out["speedup"] = args.speedup
        try:
            with sitl.SitlFleet() as fleet:
                boat, out["params"] = _start_boat(fleet, "loop", args, folder, {**sitl.CALM_SEA, **LOOP_PARAMS},
                                                  ("WP_RADIUS", "TURN_RADIUS", "GUID_OPTIONS", "PSC_POS_P",
                                                   "PSC_VEL_P", "PSC_VEL_I", "PSC_VEL_D", "ATC_STR_ACC_MAX"))
                out["instance"] = fleet.sitls[0].instance
                print(header, flush=True)
                for i, c in enumerate(cases):
                    m = loop_case_sitl(boat, args.speedup, *c, seed=i, radius=out["params"]["WP_RADIUS"])
                    out["cases"].append({"case": list(c), **m})
                    print(_loop_row(c, m), flush=True)
                    fleet.check()
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    out["loadavg"] = Path("/proc/loadavg").read_text().split()[:3]
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


def _arm_guided(boat: Boat) -> None:
    t_arm = time.monotonic()
    while not (boat.heartbeat and boat.heartbeat.base_mode & 128):
        boat.command(400, 1)
        boat.pump(1.0)
        if time.monotonic() - t_arm > 180:
            raise RuntimeError("not armable in 180 s: " + "; ".join(boat.texts[-5:]))
    while boat.heartbeat.custom_mode != 15:
        boat.command(176, 1, 15)
        boat.pump(1.0)
        if time.monotonic() - t_arm > 180:
            raise RuntimeError("no GUIDED in 180 s: " + "; ".join(boat.texts[-5:]))
    while not boat.samples or boat.t_s is None:
        for mid, hz in ((2, 20), (108, 20)):
            boat.interval(mid, hz)
        boat.pump(1.0)


def _name_value(text: str) -> tuple[str, float]:
    k, _, v = text.partition("=")
    return k, float(v)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("hull", help="measure the SITL motor boat's envelope")
    h.add_argument("--speeds", type=lambda t: [float(x) for x in t.split(",")], default=[2.0, 4.0, 6.0, 8.0, 10.0])
    h.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=_name_value)
    h.add_argument("--speedup", type=float, default=1.0)
    h.add_argument("--instance", type=int, default=20, help="first SITL instance number to try")
    h.add_argument("--out", default=None)
    lp = sub.add_parser("loop", help="measure the loop round a position target behind a fast boat")
    lp.add_argument("--mock", action="store_true", help="the mock's ArduPilot boat, in-process")
    lp.add_argument("--quick", action="store_true", help="the first four cases only")
    lp.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=_name_value,
                    help="the mock: a parameter over the team file's (e.g. WP_RADIUS=3, SITL's rover.parm)")
    lp.add_argument("--speedup", type=float, default=4.0)
    lp.add_argument("--instance", type=int, default=30, help="first SITL instance number to try")
    lp.add_argument("--out", default=None)
    args = p.parse_args(argv)
    from lab.procs import sigterm_as_interrupt

    with sigterm_as_interrupt():          # SIGTERM stops the SITL as Ctrl-C does (SitlFleet's exit)
        try:
            return loop(args) if args.cmd == "loop" else hull(args)
        except KeyboardInterrupt:
            print("interrupted; the SITL is stopped", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
