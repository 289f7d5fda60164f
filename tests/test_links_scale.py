"""What keeps a big team's radio cheap (issue 17, point 3): the daemon skips, unparsed, the frames of
message ids it never reads; several messages share one datagram on the way out (the daemon's 1 Hz
telemetry, one step of a mock autopilot's streams) and every reader still gets each of them."""

import pytest
from pymavlink.dialects.v20 import common as ml

from mav_bridge.daemon.links import AUTOPILOT_UNUSED_MSGIDS, TEAM_LINK_MSGIDS, MavLink, parse_connection
from sitl_mock.links import DATAGRAM_MAX_BYTES, LinkRouter, split_frames


@pytest.fixture(scope="module")
def sydney_cfgs():
    """The decision configurations of the default site's first two boats (built once: about 1 s)."""
    from mav_bridge.config import load_team
    from mav_bridge.daemon.settings import decision_config

    team = load_team("sydney-heads")
    return [decision_config(team, b) for b in team.boats[:2]]


def _link(got):
    return MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, on_message=lambda m, _l: got.append(m))


def _packets(mav):
    return [bytes(m.pack(mav)) for m in (
        mav.heartbeat_encode(11, 3, 129, 15, 4),
        mav.named_value_float_encode(1, b"margin", 2.5),
        mav.global_position_int_encode(0, -338300000, 1513000000, 0, 0, 10, -20, 0, 9000),
        mav.attitude_encode(0, 0.1, 0.2, 0.3, 0, 0, 0),
        mav.named_value_int_encode(1, b"target_id", 503000001))]


def test_team_link_reads_only_positions_and_ais_and_counts_what_it_skips():
    got = []
    link = _link(got)
    link.filter_msgids(keep=TEAM_LINK_MSGIDS)
    mav = ml.MAVLink(None, 7, 191)
    frames = _packets(mav)
    out = link.feed(b"".join(frames), datagram=True)          # five packets in one datagram
    assert [m.get_type() for m in out] == ["GLOBAL_POSITION_INT"] == [m.get_type() for m in got]
    assert out[0].vx == 10 and out[0].vy == -20 and out[0].get_srcSystem() == 7
    assert link.skipped == 4 and link.parse_errors == 0
    # a corrupt wanted frame is still a parse error; a truncated tail goes to the parser too
    bad = bytearray(frames[2])
    bad[-1] ^= 0xFF
    assert link.feed(bytes(bad) + frames[1] + frames[2][:9], datagram=True) == []
    assert link.parse_errors >= 1 and link.skipped == 5


def test_autopilot_link_drops_only_unused_streams_and_signed_links_filter_nothing():
    got = []
    link = _link(got)
    link.filter_msgids(drop=AUTOPILOT_UNUSED_MSGIDS)
    mav = ml.MAVLink(None, 1, 1)
    link.feed(b"".join(_packets(mav)), datagram=True)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "NAMED_VALUE_FLOAT", "GLOBAL_POSITION_INT",
                                           "NAMED_VALUE_INT"] and link.skipped == 1
    signed = []
    s_link = _link(signed)
    s_link.filter_msgids(keep=TEAM_LINK_MSGIDS)
    s_link.setup_signing(bytes(range(32)))
    s_link.feed(b"".join(_packets(ml.MAVLink(None, 7, 191))), datagram=True)   # unsigned: every one refused
    assert s_link.skipped == 0 and s_link.parse_errors == 5 and signed == []


def test_send_many_is_one_datagram_every_parser_reads_whole():
    link = _link([])
    sent = []
    link.send_bytes = lambda buf, messages=1: sent.append((bytes(buf), messages)) or True
    msgs = [link.mav.named_value_float_encode(5, name, v) for name, v in ((b"margin", 1.0), (b"s_m", 2.0))]
    assert link.send_many(msgs + [link.mav.named_value_int_encode(5, b"target_id", 42)])
    assert [n for _, n in sent] == [3]
    sent = [b for b, _ in sent]
    rx = ml.MAVLink(None, 2, 1)
    got = rx.parse_buffer(sent[0])
    assert [(m.get_type(), m.get_seq()) for m in got] == [("NAMED_VALUE_FLOAT", 0), ("NAMED_VALUE_FLOAT", 1),
                                                          ("NAMED_VALUE_INT", 2)]
    assert [len(p) for p in split_frames(sent[0])] == [len(m.get_msgbuf()) for m in got]


def test_mock_autopilot_step_output_shares_datagrams_and_the_tlog_keeps_packets():
    class _Ap:
        class clock:
            @staticmethod
            def now_s():
                return 1.0

    class _Tlog:
        def __init__(self):
            self.records = []

        def write(self, t, data):
            self.records.append(data)

    tlog = _Tlog()
    router = LinkRouter(_Ap(), tlog=tlog)
    sent = {"udp": [], "tcp": []}
    router.writers[("udp", ("127.0.0.1", 1))] = lambda d: sent["udp"].append(d) or True
    router.writers[("tcp", 5762, 1)] = lambda d: sent["tcp"].append(d) or True
    packets = _packets(ml.MAVLink(None, 1, 1))
    many = packets * 12                        # more than one datagram's worth
    router.deliver([(("udp", ("127.0.0.1", 1)), p) for p in many] + [(("tcp", 5762, 1), packets[0])])
    assert sum(len(split_frames(d)) for d in sent["udp"]) == len(many)
    assert all(len(d) <= DATAGRAM_MAX_BYTES for d in sent["udp"]) and 1 < len(sent["udp"]) < len(many)
    assert b"".join(sent["udp"]) == b"".join(many) and sent["tcp"] == [packets[0]]
    assert tlog.records == many                # one tlog record per packet, UDP link only


def test_radio_hub_coalescing_delivers_every_packet_in_fewer_datagrams():
    """Real sockets on 127.0.0.1: 30 packets from each of two boats reach the third whole and in order
    per sender, in fewer datagrams than packets, within the coalescing window plus scheduling."""
    import asyncio
    import socket

    from sitl_mock.clock import SimClock
    from sitl_mock.radio import RadioHub, RadioRouter

    async def main():
        hub = RadioHub(RadioRouter(["a", "b", "c"]), SimClock(1.0), coalesce_s=0.02)
        ports = {n: await hub.open_link(n, 0) for n in "abc"}
        socks = {}
        for n in "abc":
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            socks[n] = s
        try:
            for n in "abc":
                socks[n].sendto(b"", ("127.0.0.1", ports[n]))            # each boat announces itself
            await asyncio.sleep(0.1)
            for s in socks.values():                                       # drain the announcements
                while True:
                    try:
                        s.recvfrom(65536)
                    except BlockingIOError:
                        break
            mavs = {n: ml.MAVLink(None, i + 1, 191) for i, n in enumerate("ab")}
            for k in range(30):
                for n in "ab":
                    socks[n].sendto(mavs[n].global_position_int_encode(k, 0, 0, 0, 0, 0, 0, 0, 0).pack(mavs[n]),
                                    ("127.0.0.1", ports[n]))
                if k % 10 == 9:
                    await asyncio.sleep(0.005)
            await asyncio.sleep(0.2)
            datagrams = []
            while True:
                try:
                    datagrams.append(socks["c"].recvfrom(65536)[0])
                except BlockingIOError:
                    break
            return datagrams, hub.sends
        finally:
            hub.close()
            for s in socks.values():
                s.close()

    datagrams, sends = asyncio.run(main())
    rx = ml.MAVLink(None, 3, 191)
    got = [m for d in datagrams for m in rx.parse_buffer(d) or []]
    for sysid in (1, 2):
        assert [m.time_boot_ms for m in got if m.get_srcSystem() == sysid] == list(range(30))
    assert len(datagrams) < 60 and len(got) == 60
    print(f"60 packets to c in {len(datagrams)} datagrams; hub sends {sends} (120 without coalescing)")


def test_mate_positions_project_every_mate_at_once_exactly_as_one_by_one(sydney_cfgs):
    """decision.mate_positions projects all team-mates' fixes in one call (49 calls a tick at 50
    boats before): the same local positions as placing each on its own, and a fix that cannot be
    placed is still left out alone."""
    import numpy as np

    from mav_bridge.daemon import decision as dec
    from mav_bridge.daemon.decision import Fix, Inputs

    cfg = sydney_cfgs[0]
    rng = np.random.default_rng(3)
    now = 50.0
    mates = {k: Fix(151.285 + 0.01 * rng.random(), -33.83 + 0.01 * rng.random(), 3 * rng.standard_normal(),
                    3 * rng.standard_normal(), now - 0.3 * rng.random(), transit_s=0.05) for k in range(2, 40)}
    mates[40] = Fix(151.29, 95.0, 0.0, 0.0, now)            # latitude out of range: cannot be placed
    mates[41] = Fix(151.29, -33.83, 0.0, 0.0, now - 60.0)   # silent beyond the mate timeout
    one_by_one = {k: dec._try_dead_reckon(m.lon_deg, m.lat_deg, m.vn_m_s, m.ve_m_s, now - m.t_s + m.transit_s, cfg,
                                          dec._input_age_horizon(cfg)) for k, m in mates.items() if k <= 40}
    assert one_by_one[40] is None
    good = {k: m for k, m in mates.items() if k != 40}
    assert dec._project_all(cfg, list(good.items())) is not None          # one projection for all of them
    for given in (good, mates):                                           # the batch, and its fallback
        got = dec.mate_positions(cfg, Inputs(now, None, given, {}))
        assert set(got) == set(range(2, 40))
        for k, xy in got.items():
            np.testing.assert_array_equal(xy, one_by_one[k])


def test_setpoint_memo_gives_the_commands_computed_without_it(monkeypatch, sydney_cfgs):
    """setpoint.aim_point and inward_normal remember their last (cfg, s) (one decision step asks up
    to four times): a run of decision steps along S and back gives the same commands with the memo
    and with both functions computed afresh every time."""
    import numpy as np

    from mav_bridge.daemon import setpoint
    from mav_bridge.daemon.decision import DecisionState, Fix, Inputs, Track, decide

    cfgs = sydney_cfgs
    lons = np.linspace(151.2830, 151.2925, 12)
    lats = np.linspace(-33.8326, -33.8225, 12)

    def run():
        out, states = [], [DecisionState(), DecisionState()]
        for k, (lon, lat) in enumerate(zip(np.r_[lons, lons[::-1]], np.r_[lats, lats[::-1]])):
            for j, cfg in enumerate(cfgs):                  # two boats' configurations, interleaved
                own = Fix(lon + 1e-4 * j, lat, 2.0, -1.0, 10.0 + k, 135.0)
                tracks = {} if k % 3 == 0 else {9: Track(9, 151.2950, -33.8310 + 1e-4 * k, -3.0, -3.0, 10.0 + k)}
                d = decide(cfg, Inputs(10.0 + k, own, {}, tracks), states[j])
                states[j] = d.state
                out.append(d.command)
        return out

    with_memo = run()
    monkeypatch.setattr(setpoint, "aim_point", setpoint.aim_point.__wrapped__)
    monkeypatch.setattr(setpoint, "inward_normal", setpoint.inward_normal.__wrapped__)
    assert run() == with_memo
    assert {c.kind for c in with_memo} >= {"velocity"}


def test_clean_radio_fast_path_routes_and_counts_as_the_general_path():
    """RadioRouter.route on a radio without faults takes a shortcut: the same destinations, delays and
    counters as the general path (forced here by a fault window that is never active)."""
    from sitl_mock.radio import LinkFaults, RadioRouter

    links = ["b1", "b2", "b3", "intruder", "gcs"]
    fast = RadioRouter(list(links))
    general = RadioRouter(list(links), faults={"b2": LinkFaults(loss=1.0, start_s=1e9)})
    no_peer = {"gcs"}
    for k in range(20):
        src = links[k % 4]
        assert fast.route(src, float(k), has_peer=lambda n: n not in no_peer) == \
            general.route(src, float(k), has_peer=lambda n: n not in no_peer)
    assert fast.summary() == general.summary()
