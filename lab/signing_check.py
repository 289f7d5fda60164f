"""MAVLink 2 signing against a third party: the fault campaign's measurement (DESIGN sec. 5, hostile input).

Two real daemons (:class:`mav_bridge.daemon.app.Daemon` with their real links) run against the
real mock world (:class:`sitl_mock.world.World`: signed autopilots, the radio hub) in one event
loop on loopback, free ports, clocks sped up; every boat and daemon holds the team key. A third
party sits on the radio as the hub's ground-station link (it hears everything the hub forwards;
whatever it sends is forwarded to every boat) and has no key. It sends, unsigned and signed with a
wrong key, as a team-mate's id and as a stranger's:

- setpoints and commands (disarm, HOLD) for boat 1 and a forged position of boat 2 (300 m off);
- AIS tracks of an intruder that is not there;
- then, after boat 2's daemon stops, a replay of boat 2's own signed traffic it recorded.

On the autopilot link (the sans-IO mock autopilot with the key, the daemon's link class signing):
a replayed signed setpoint, one recorded two minutes before its stream opened, and an unsigned
one. :func:`run_signing_check` returns the counts; the fault campaign prints them and
``tests/test_signing_team.py`` asserts on them.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path

from mav_bridge.config import load_team
from sitl_mock.teamfile import load_mock
from mav_bridge.daemon.links import MavLink, mavlink2, parse_connection, signing_timestamp

__all__ = ["run_signing_check", "autopilot_replay_check", "forger", "hostile_frames", "ais_frame",
           "TEAM_KEY", "WRONG_KEY", "FAKE_MMSI"]

TEAM_KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
FAKE_MMSI = 503999999
_SITE = Path(__file__).resolve().parent.parent / "configs" / "sydney-heads"


class _ThirdParty(asyncio.DatagramProtocol):
    """A radio node without the key: records what the hub forwards to it, sends to the hub."""

    def __init__(self):
        self.transport = None
        self.hub_addr = None
        self.heard: list[bytes] = []

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.hub_addr = addr
        self.heard.append(data)

    def send(self, data: bytes):
        self.transport.sendto(data, self.hub_addr)


def forger(sysid: int, compid: int, key: bytes | None = None):
    """A pymavlink encoder for (sysid, compid), signing with ``key`` when given."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = signing_timestamp()
    return mav


def hostile_frames(mav, own_sysid: int, mate_lonlat) -> dict[str, bytes]:
    """What the third party sends as ``mav``: a setpoint, disarm and HOLD for ``own_sysid``, and a
    team-mate position 300 m north of ``mate_lonlat``."""
    lon, lat = mate_lonlat
    return {
        "setpoint": mav.set_position_target_global_int_encode(0, own_sysid, 1, 5, 0x0DC7, 0, 0, 0, -9.0, 3.0, 0,
                                                               0, 0, 0, 0, 0).pack(mav),
        "disarm": mav.command_long_encode(own_sysid, 1, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0).pack(mav),
        "hold": mav.command_long_encode(own_sysid, 1, 176, 0, 1.0, 4.0, 0, 0, 0, 0, 0).pack(mav),
        "mate_position": mav.global_position_int_encode(0, int((lat + 0.0027) * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0,
                                                        0).pack(mav),
    }


def ais_frame(mav, lon_deg: float, lat_deg: float, mmsi: int = FAKE_MMSI) -> bytes:
    """An AIS_VESSEL report of ``mmsi`` at (lon, lat), 15 m/s, packed by ``mav``."""
    return mav.ais_vessel_encode(mmsi, int(lat_deg * 1e7), int(lon_deg * 1e7), 9000, 9000, 1500, 0, 0, 0, 0, 0, 0,
                                 0, b"", b"", 0, 0x7F).pack(mav)


async def _until(cond, wall_timeout_s: float) -> bool:
    for _ in range(int(wall_timeout_s / 0.02)):
        if cond():
            return True
        await asyncio.sleep(0.02)
    return bool(cond())


def _offset_m(lonlat_a, lonlat_b) -> float:
    (lon_a, lat_a), (lon_b, lat_b) = lonlat_a, lonlat_b
    return math.hypot((lat_a - lat_b) * 111_320.0, (lon_a - lon_b) * 111_320.0 * math.cos(math.radians(lat_a)))


async def _team_check(site_dir: Path, scale: float, n_each: int, seed: int, engage_timeout_s: float) -> dict:
    from sitl_mock.world import BoatSpec, World, WorldConfig

    from mav_bridge.daemon.app import Clock, Daemon, decision_config, make_link, settings_from_team

    team = load_team(site_dir)
    b1, b2 = team.boats[0], team.boats[1]
    start = team.site.static_barrier_lonlat(2)
    loop = asyncio.get_running_loop()
    third = _ThirdParty()
    tp_transport, _ = await loop.create_datagram_endpoint(lambda: third, local_addr=("127.0.0.1", 0))
    tp_port = tp_transport.get_extra_info("sockname")[1]
    specs = [BoatSpec(id=b.id, sysid=b.sysid, autopilot_port=0, lon_deg=float(start[i][0]),
                      lat_deg=float(start[i][1]), team_port=0, signing_key=TEAM_KEY, gps_lock_s=0.5)
             for i, b in enumerate((b1, b2))]
    world = World(WorldConfig(boats=specs, speedup=scale, ground_station=("127.0.0.1", tp_port), seed=seed))
    await world.start()
    stop = asyncio.Event()
    world_task = asyncio.ensure_future(world.run(stop))
    daemons, tasks = {}, {}

    async def sleep_sim(s):
        await asyncio.sleep(s / scale)

    try:
        for b in (b1, b2):
            s = dataclasses.replace(settings_from_team(team, b),
                                    autopilot=f"udpout:127.0.0.1:{world.autopilot_port(b.id)}",
                                    team_link=f"udpout:127.0.0.1:{world.team_port(b.id)}",
                                    engage_auto=True, signing_key=TEAM_KEY)
            daemons[b.id] = Daemon(s, decision_config(team, b), clock=Clock(scale), make_link=make_link)
            tasks[b.id] = asyncio.ensure_future(daemons[b.id].run(install_signals=False))
        d1, ap1 = daemons["b1"], world.autopilots["b1"]

        def ready():
            return (all(ap.armed and ap.mode == "GUIDED" for ap in world.autopilots.values()) and 2 in d1.mates
                    and third.hub_addr is not None and d1.engagement.state == "engaged")

        if not await _until(ready, engage_timeout_s):
            raise RuntimeError(f"the signed team did not engage within {engage_timeout_s} s wall")

        # 1. setpoints, commands and a forged mate position, as b2's id and a stranger's, unsigned / wrong key
        b2_true = world.true_positions()["b2"]
        errors0, accepted0 = d1.team.parse_errors, ap1.counters["setpoints_accepted"]
        sent = 0
        for mav in (forger(2, 191), forger(2, 191, WRONG_KEY), forger(66, 1), forger(66, 1, WRONG_KEY)):
            frames = hostile_frames(mav, b1.sysid, b2_true)
            for _ in range(n_each):
                for data in frames.values():
                    third.send(data)
                    sent += 1
                await asyncio.sleep(0.002)          # paced: no socket buffer overflow on loopback
        await sleep_sim(1.0)
        hostile = {
            "sent": sent, "refused_by_team_link": d1.team.parse_errors - errors0,
            "mate_offset_m": round(_offset_m((d1.mates[2].lon_deg, d1.mates[2].lat_deg), b2_true), 1),
            "forged_mate_offset_m": round(_offset_m((b2_true[0], b2_true[1] + 0.0027), b2_true), 1),
            "autopilot_mode": ap1.mode, "autopilot_armed": bool(ap1.armed),
            "engaged": d1.engagement.state == "engaged",
            "setpoints_accepted_since": ap1.counters["setpoints_accepted"] - accepted0,
            "refused_by_autopilots": {k: ap.counters["refused_unsigned"] + ap.counters["refused_bad_signature"]
                                      for k, ap in world.autopilots.items()},
        }

        # 2. AIS tracks of an intruder that is not there, from the ground-station id, unsigned / wrong key
        lon, lat = (float(v) for v in load_mock(team).intruder_start[0])
        errors1, ais_sent = d1.team.parse_errors, 0
        for mav in (forger(250, 1), forger(250, 1, WRONG_KEY)):
            for _ in range(n_each):
                third.send(ais_frame(mav, lon, lat))
                ais_sent += 1
        await sleep_sim(1.0)
        ais = {"sent": ais_sent, "refused_by_team_link": d1.team.parse_errors - errors1,
               "track_taken": FAKE_MMSI in d1.tracks, "became_target": d1.state.target_mmsi == FAKE_MMSI}

        # 3. replay: b2's daemon stops; its recorded signed traffic is sent again
        recorded = [d for d in third.heard
                    if len(d) > 10 and d[0] == 0xFD and d[2] & 1 and d[5] == b2.sysid and d[6] == 191]
        daemons["b2"].stop()
        await asyncio.wait_for(tasks["b2"], 10)
        await sleep_sim(0.5)
        mates0, errors2, t_mate = d1.stats.mates_in, d1.team.parse_errors, d1.mates[b2.sysid].t_s
        replayed = recorded[-40:]
        for i, data in enumerate(replayed):
            third.send(data)
            if i % 8 == 7:
                await asyncio.sleep(0.002)
        await sleep_sim(1.0)
        replay = {"recorded": len(recorded), "sent": len(replayed),
                  "refused_by_team_link": d1.team.parse_errors - errors2,
                  "positions_taken": d1.stats.mates_in - mates0,
                  "mate_fix_unchanged": d1.mates[b2.sysid].t_s == t_mate}
        left = await _until(lambda: d1.state.ranked == (b1.sysid,),
                            4.0 * team.team.mate_timeout_s / scale + 5.0)
        replay["silent_mate_left_ranking"] = bool(left)
        return {"third_party": hostile, "ais": ais, "replay": replay}
    finally:
        for d in daemons.values():
            d.stop()
        for t in tasks.values():
            try:
                await asyncio.wait_for(t, 10)
            except BaseException:       # noqa: BLE001 - cleanup must go on
                t.cancel()
        stop.set()
        try:
            await asyncio.wait_for(world_task, 10)
        finally:
            world.close()
            tp_transport.close()


def autopilot_replay_check() -> dict:
    """The autopilot link, sans IO: a signed mock autopilot and the daemon's signing link class.
    Two setpoints accepted, then both replayed, one recorded two minutes before its stream opened
    (another link id) and one unsigned: the counts of what was accepted and refused."""
    from sitl_mock.autopilot import Autopilot, AutopilotConfig
    from sitl_mock.clock import ManualClock
    from sitl_mock.dynamics import BoatState

    ap = Autopilot(AutopilotConfig(sysid=1, gps_lock_s=0.0, signing_key=TEAM_KEY),
                   BoatState.at(-33.83, 151.30, 0.0), ManualClock())

    def capture(link_id: int, timestamp=None):
        link = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, name=f"link{link_id}")
        link.setup_signing(TEAM_KEY, link_id=link_id)
        if timestamp is not None:
            link.mav.signing.timestamp = timestamp
        out: list[bytes] = []
        link.send_bytes = lambda buf: out.append(bytes(buf)) or True       # capture instead of a socket
        return link, out

    def setpoint(link, vn):
        link.send(link.mav.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, vn, 0.0, 0, 0, 0,
                                                                 0, 0, 0))

    link, sent = capture(0)
    link.send(link.mav.command_long_encode(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))       # arm
    link.send(link.mav.command_long_encode(1, 1, 176, 0, 1.0, 15.0, 0, 0, 0, 0, 0))    # GUIDED
    for d in sent:
        ap.receive(d)
    sent.clear()
    for vn in (1.0, 1.0, 1.0):
        setpoint(link, vn)
    first, second, third = sent
    ap.receive(first)
    ap.receive(second)
    acc0, bad0, uns0 = (ap.counters[k] for k in ("setpoints_accepted", "refused_bad_signature", "refused_unsigned"))
    ap.receive(first)
    ap.receive(second)
    replay_accepted = ap.counters["setpoints_accepted"] - acc0
    ap.receive(third)
    genuine_after = ap.counters["setpoints_accepted"] - acc0 - replay_accepted
    old, rec = capture(7, signing_timestamp() - 120 * 100_000)
    setpoint(old, 2.0)
    ap.receive(rec[0])
    stranger = forger(1, 191)
    ap.receive(stranger.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, -9.0, 0.0, 0, 0, 0, 0, 0,
                                                              0).pack(stranger))
    return {"armed_guided": bool(ap.armed and ap.mode == "GUIDED"),
            "replayed": 2, "replayed_accepted": replay_accepted, "genuine_after_replay_accepted": genuine_after,
            "stale_stream_sent": 1, "unsigned_sent": 1,
            "accepted_total_after": ap.counters["setpoints_accepted"] - acc0,
            "refused_bad_signature": ap.counters["refused_bad_signature"] - bad0,
            "refused_unsigned": ap.counters["refused_unsigned"] - uns0}


def run_signing_check(site_dir=None, *, scale: float = 4.0, n_each: int = 20, seed: int = 3,
                      engage_timeout_s: float = 60.0, timeout_s: float = 180.0) -> dict:
    """Both checks: ``{"team": {"third_party", "ais", "replay"}, "autopilot": {...}}`` (module docstring)."""
    team = asyncio.run(asyncio.wait_for(
        _team_check(Path(site_dir or _SITE), scale, n_each, seed, engage_timeout_s), timeout_s))
    return {"team": team, "autopilot": autopilot_replay_check()}
