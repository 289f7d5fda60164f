"""MAVLink 2 signing on both links against a third party (issue 9, "Hostile input").

Two real daemons (``mav_bridge.daemon.app.Daemon``, their real ``MavLink`` links) run against
the real mock world (``sitl_mock.world.World``: signed autopilots, the radio hub) in one event
loop on loopback, free ports, clocks sped up 4x, every boat and daemon holding the team key. A
third party sits on the radio as the ground-station link of the hub (it hears everything the
hub forwards and whatever it sends is forwarded to every boat) and has no key. It sends, each
unsigned and signed with a wrong key:

- setpoints and commands (disarm, HOLD) for boat 1, and a forged team-mate position for boat 2:
  boat 1's daemon refuses them at the signature check (its team link's ``parse_errors`` counts
  them), keeps b2 where b2 really is, and its autopilot stays armed in GUIDED;
- AIS tracks (an intruder that is not there): refused too (the daemon used to accept
  AIS_VESSEL unsigned on a signed team link);
- replays: after b2's daemon stops, the third party re-sends b2's signed traffic it recorded;
  boat 1 refuses every replayed packet (old timestamp) and b2 leaves its ranking.

On the autopilot link (sans-IO mock autopilot with the key, the daemon's own link class signing):
a replayed signed setpoint and one recorded more than a minute before the stream opened are
refused and counted. Last, the pymavlink signature check's order: one forged packet with a bad
signature and a far-future timestamp must not lock a signed receiver out of the genuine stream
(the daemon's links and the mock's codec both check the signature first).
"""

import asyncio
import dataclasses
import math
import pathlib

import pytest

from mav_bridge.config import load_team
from mav_bridge.daemon.app import Daemon, decision_config, settings_from_team
from mav_bridge.daemon.links import MavLink, mavlink2, parse_connection, signing_timestamp
from mav_bridge.fuzz import _pack_v2

SITE = pathlib.Path(__file__).resolve().parent.parent / "configs" / "sydney-heads"
KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
SCALE = 4.0
N_EACH = 20
FAKE_MMSI = 503999999


class ThirdParty(asyncio.DatagramProtocol):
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


def _forger(sysid, compid, key=None):
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = signing_timestamp()
    return mav


def _hostile_frames(mav, own_sysid: int, mate_sysid: int, mate_lonlat):
    """What the third party sends as ``mav``: setpoints, commands, a forged mate position."""
    lon, lat = mate_lonlat
    return {
        "setpoint": mav.set_position_target_global_int_encode(0, own_sysid, 1, 5, 0x0DC7, 0, 0, 0, -9.0, 3.0, 0,
                                                               0, 0, 0, 0, 0).pack(mav),
        "disarm": mav.command_long_encode(own_sysid, 1, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0).pack(mav),
        "hold": mav.command_long_encode(own_sysid, 1, 176, 0, 1.0, 4.0, 0, 0, 0, 0, 0).pack(mav),
        # team-mate b2 "at" a point 300 m north of where it is
        "mate_position": mav.global_position_int_encode(0, int((lat + 0.0027) * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0,
                                                        0).pack(mav),
    }


def _ais(mav, lon, lat):
    return mav.ais_vessel_encode(FAKE_MMSI, int(lat * 1e7), int(lon * 1e7), 9000, 9000, 1500, 0, 0, 0, 0, 0, 0, 0,
                                 b"", b"", 0, 0x7F).pack(mav)


async def _until(cond, wall_timeout_s=20.0):
    for _ in range(int(wall_timeout_s / 0.02)):
        if cond():
            return True
        await asyncio.sleep(0.02)
    return cond()


async def _sleep_sim(s):
    await asyncio.sleep(s / SCALE)


async def _team_world(run_body):
    """Mock world (2 signed boats, hub with the third party as its ground station) + 2 daemons."""
    from sitl_mock.world import BoatSpec, World, WorldConfig

    team = load_team(SITE)
    b1, b2 = team.boats[0], team.boats[1]
    start = team.site.static_barrier_lonlat(2)
    loop = asyncio.get_running_loop()
    third = ThirdParty()
    tp_transport, _ = await loop.create_datagram_endpoint(lambda: third, local_addr=("127.0.0.1", 0))
    tp_port = tp_transport.get_extra_info("sockname")[1]
    specs = [BoatSpec(id=b.id, sysid=b.sysid, autopilot_port=0, lon_deg=float(start[i][0]),
                      lat_deg=float(start[i][1]), team_port=0, signing_key=KEY, gps_lock_s=0.5)
             for i, b in enumerate((b1, b2))]
    world = World(WorldConfig(boats=specs, speedup=SCALE, ground_station=("127.0.0.1", tp_port), seed=3))
    await world.start()
    stop = asyncio.Event()
    world_task = asyncio.ensure_future(world.run(stop))
    daemons, tasks = {}, {}
    try:
        for b in (b1, b2):
            s = dataclasses.replace(settings_from_team(team, b),
                                    autopilot=f"udpout:127.0.0.1:{world.autopilot_port(b.id)}",
                                    team_link=f"udpout:127.0.0.1:{world.team_port(b.id)}",
                                    engage_auto=True, signing_key=KEY)
            d = Daemon(s, decision_config(team, b), clock_scale=SCALE)
            daemons[b.id] = d
            tasks[b.id] = asyncio.ensure_future(d.run(install_signals=False))
        return await run_body(world, daemons, tasks, third, team)
    finally:
        for bid, d in daemons.items():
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


def _ready(world, daemons, third):
    aps = world.autopilots
    d1 = daemons["b1"]
    return (all(ap.armed and ap.mode == "GUIDED" for ap in aps.values()) and 2 in d1.mates
            and third.hub_addr is not None and d1.engagement.state == "engaged")


def _b2_signed_team_packets(third):
    """b2's daemon traffic the third party recorded: signed MAVLink 2 from (2, 191)."""
    return [d for d in third.heard if len(d) > 10 and d[0] == 0xFD and d[2] & 1 and d[5] == 2 and d[6] == 191]


def test_third_party_setpoints_commands_and_positions_are_refused_and_replays_too():
    async def body(world, daemons, tasks, third, team):
        assert await _until(lambda: _ready(world, daemons, third)), "team did not engage"
        d1 = daemons["b1"]
        ap1 = world.autopilots["b1"]
        b2_true = world.true_positions()["b2"]
        errors0 = d1.team.parse_errors
        sent = 0
        for forger in (_forger(2, 191), _forger(2, 191, WRONG_KEY), _forger(66, 1), _forger(66, 1, WRONG_KEY)):
            frames = _hostile_frames(forger, 1, 2, b2_true)
            for _ in range(N_EACH):
                for data in frames.values():
                    third.send(data)
                    sent += 1
                await asyncio.sleep(0.002)          # paced: no socket buffer overflows on loopback
        await _sleep_sim(1.0)
        refused = d1.team.parse_errors - errors0
        lon, lat = d1.mates[2].lon_deg, d1.mates[2].lat_deg
        off_m = math.hypot((lat - b2_true[1]) * 111_320.0,
                           (lon - b2_true[0]) * 111_320.0 * math.cos(math.radians(lat)))
        print(f"third party sent {sent} unsigned / wrongly signed setpoints, commands and mate positions; "
              f"b1's team link refused {refused}; b2 as b1 sees it is {off_m:.1f} m from its true position; "
              f"b1 autopilot {ap1.mode} armed={ap1.armed}, refused by the autopilots: "
              f"{ {k: ap.counters['refused_unsigned'] + ap.counters['refused_bad_signature'] for k, ap in world.autopilots.items()} }")
        assert refused >= sent
        assert off_m < 100.0                                  # not the forged 300 m north
        assert ap1.armed and ap1.mode == "GUIDED" and d1.engagement.state == "engaged"
        assert ap1.counters["setpoints_accepted"] > 0

        # replay: b2's daemon stops; its recorded signed traffic is sent again
        recorded = _b2_signed_team_packets(third)
        assert len(recorded) >= 20
        daemons["b2"].stop()
        await asyncio.wait_for(tasks["b2"], 10)
        await _sleep_sim(0.5)
        mates0, errors1 = d1.stats.mates_in, d1.team.parse_errors
        t_mate = d1.mates[2].t_s
        replayed = recorded[-40:]
        for i, data in enumerate(replayed):
            third.send(data)
            if i % 8 == 7:
                await asyncio.sleep(0.002)
        await _sleep_sim(1.0)
        print(f"replayed {len(replayed)} signed packets of b2: b1 refused {d1.team.parse_errors - errors1}, "
              f"took {d1.stats.mates_in - mates0} positions")
        assert d1.team.parse_errors - errors1 >= len(replayed)
        assert d1.stats.mates_in == mates0 and d1.mates[2].t_s == t_mate
        # b2 stays silent: it leaves b1's ranking after mate_timeout_s
        assert await _until(lambda: d1.state.ranked == (1,), 4.0 * team.team.mate_timeout_s / SCALE + 5.0)

    asyncio.run(asyncio.wait_for(_team_world(body), 120))


def test_third_party_ais_tracks_are_refused_on_a_signed_team_link():
    """An intruder track from someone without the key must not drive the team (the issue's
    requirement). Before the daemon's AIS policy changed (AIS_VESSEL was accepted unsigned and
    wrongly signed on a signed team link) it became boat 1's target."""
    async def body(world, daemons, tasks, third, team):
        assert await _until(lambda: _ready(world, daemons, third)), "team did not engage"
        d1 = daemons["b1"]
        lon, lat = (float(v) for v in team.mock.intruder_start[0])
        for mav in (_forger(250, 1), _forger(250, 1, WRONG_KEY)):
            for _ in range(N_EACH):
                third.send(_ais(mav, lon, lat))
        await _sleep_sim(1.0)
        print(f"b1 tracks: {sorted(d1.tracks)}; target {d1.state.target_mmsi}")
        assert FAKE_MMSI not in d1.tracks and d1.state.target_mmsi != FAKE_MMSI

    asyncio.run(asyncio.wait_for(_team_world(body), 120))


# -------------------------------------------------------------------------------------------
# the autopilot link: the mock autopilot (sans-IO) with the key, the daemon's link class signing
# -------------------------------------------------------------------------------------------

def _signed_autopilot():
    from sitl_mock.autopilot import Autopilot, AutopilotConfig
    from sitl_mock.clock import ManualClock
    from sitl_mock.dynamics import BoatState

    ap = Autopilot(AutopilotConfig(sysid=1, gps_lock_s=0.0, signing_key=KEY), BoatState.at(-33.83, 151.30, 0.0),
                   ManualClock())
    link = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, name="autopilot")
    link.setup_signing(KEY, link_id=0)
    sent = []
    link.send_bytes = lambda buf: sent.append(bytes(buf)) or True      # capture instead of a socket
    return ap, link, sent


def test_autopilot_refuses_replayed_and_stale_signed_packets():
    ap, link, sent = _signed_autopilot()
    link.send(link.mav.command_long_encode(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))
    link.send(link.mav.command_long_encode(1, 1, 176, 0, 1.0, 15.0, 0, 0, 0, 0, 0))
    for d in sent:
        ap.receive(d)
    assert ap.armed and ap.mode == "GUIDED"
    sent.clear()
    for _ in range(3):
        link.send(link.mav.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, 1.0, 0.0, 0, 0, 0, 0,
                                                                 0, 0))
    first, second, third = sent
    ap.receive(first)
    ap.receive(second)
    acc, bad = ap.counters["setpoints_accepted"], ap.counters["refused_bad_signature"]
    ap.receive(first)                    # replay: older than the last accepted in this stream
    ap.receive(second)
    assert ap.counters["setpoints_accepted"] == acc
    assert ap.counters["refused_bad_signature"] == bad + 2
    ap.receive(third)                    # the genuine stream goes on
    assert ap.counters["setpoints_accepted"] == acc + 1

    # a packet recorded more than a minute before: a new stream (another link id) that old is refused
    old = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, name="recorder")
    old.setup_signing(KEY, link_id=7)
    old.mav.signing.timestamp = signing_timestamp() - 120 * 100_000
    rec = []
    old.send_bytes = lambda buf: rec.append(bytes(buf)) or True
    old.send(old.mav.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, 2.0, 0.0, 0, 0, 0, 0, 0, 0))
    ap.receive(rec[0])
    assert ap.counters["setpoints_accepted"] == acc + 1
    assert ap.counters["refused_bad_signature"] == bad + 3
    # and without the key nothing is accepted
    stranger = _forger(1, 191)
    ap.receive(stranger.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, -9.0, 0.0, 0, 0, 0, 0, 0,
                                                              0).pack(stranger))
    assert ap.counters["setpoints_accepted"] == acc + 1 and ap.counters["refused_unsigned"] >= 1


def _far_future_forgery(sysid, compid, link_id, *, setpoint=False):
    """A HEARTBEAT (or a velocity setpoint) 'signed' with garbage: right stream (link, system,
    component), timestamp 2^48 - 1. The mock autopilot takes HEARTBEAT unsigned (a GCS), so the
    forgery it must refuse is a setpoint."""
    if setpoint:
        cls = mavlink2.MAVLink_set_position_target_global_int_message
        msg = cls(0, 1, 1, 5, 0x0DC7, 0, 0, 0, 9.0, 0.0, 0, 0, 0, 0, 0, 0)
    else:
        cls = mavlink2.MAVLink_heartbeat_message
        msg = cls(11, 3, 129, 15, 4, 3)
    payload = msg.pack(mavlink2.MAVLink(None, sysid, compid))[10:-2]
    sig = bytes([link_id]) + ((1 << 48) - 1).to_bytes(6, "little") + bytes(6)
    return _pack_v2(cls.id, payload, seq=1, src=(sysid, compid), crc_extra=cls.crc_extra, incompat=1, signature=sig)


@pytest.mark.parametrize("receiver", [
    "daemon",
    "mock",
])
def test_one_forged_far_future_timestamp_does_not_lock_out_the_genuine_stream(receiver):
    """MAVLink spec (message signing): a link's timestamp is never updated from a badly signed
    packet; the C library checks the signature first (mavlink_signature_check). Here one forged
    packet on the autopilot's stream makes the daemon refuse every genuine autopilot packet after
    it (own position gone: no setpoints), or on the daemon's stream makes the mock autopilot
    refuse every genuine setpoint (the boat stops), with no key needed."""
    genuine = _forger(1, 1 if receiver == "daemon" else 191, KEY)
    genuine.signing.link_id = 0
    got = []
    if receiver == "daemon":
        rx = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, name="autopilot",
                     on_message=lambda m, _l: got.append(m))
        rx.setup_signing(KEY, link_id=0)
        feed = rx.feed
        make = lambda: genuine.global_position_int_encode(0, -338300000, 1513000000, 0, 0, 0, 0, 0, 0).pack(genuine)
        forged = _far_future_forgery(1, 1, 0)
    else:
        ap, _link, _sent = _signed_autopilot()
        feed = lambda d: got.extend(ap.codec.decode(d))
        make = lambda: genuine.set_position_target_global_int_encode(0, 1, 1, 5, 0x0DC7, 0, 0, 0, 1.0, 0.0, 0, 0, 0,
                                                                     0, 0, 0).pack(genuine)
        forged = _far_future_forgery(1, 191, 0, setpoint=True)
    feed(make())
    assert len(got) == 1
    feed(forged)
    assert len(got) == 1                     # the forgery itself is refused ...
    for _ in range(5):
        feed(make())
    assert len(got) == 6, f"{len(got) - 1} of 5 genuine packets accepted after one forged packet"
