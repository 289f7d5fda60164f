"""MAVLink 2 signing on both links against a third party (issue 9, "Hostile input").

The harness is ``lab.signing_check`` (the fault campaign prints its counts); one world
serves the three team-link attacks. Two real daemons (``mav_bridge.daemon.app.Daemon``, their real
``MavLink`` links) run against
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

import pytest

from mav_bridge.daemon.links import MavLink, mavlink2, parse_connection
from lab.fuzz import _pack_v2
from lab.signing_check import TEAM_KEY as KEY
from lab.signing_check import autopilot_replay_check, forger, run_signing_check


@pytest.fixture(scope="module")
def team_check():
    """One signed team world, three attacks (lab.signing_check); printed for the record."""
    got = run_signing_check()
    print(got)
    return got["team"]


def test_third_party_setpoints_commands_and_positions_are_refused(team_check):
    h = team_check["third_party"]
    assert h["sent"] == 4 * 20 * 4
    assert h["refused_by_team_link"] >= h["sent"]
    # b2 where b2 really is, not where the forgery put it
    assert h["forged_mate_offset_m"] > 250 and h["mate_offset_m"] < 100.0
    assert h["autopilot_armed"] and h["autopilot_mode"] == "GUIDED" and h["engaged"]
    assert h["setpoints_accepted_since"] > 0                 # the genuine stream went on


def test_third_party_ais_tracks_are_refused_on_a_signed_team_link(team_check):
    """An intruder track from someone without the key must not drive the team. Before the daemon's
    AIS policy changed (AIS_VESSEL was accepted unsigned and wrongly signed on a signed team link)
    it became boat 1's target."""
    a = team_check["ais"]
    assert a["refused_by_team_link"] >= a["sent"] == 40
    assert not a["track_taken"] and not a["became_target"]


def test_replayed_signed_team_traffic_is_refused(team_check):
    r = team_check["replay"]
    assert r["recorded"] >= 20 and r["sent"] == min(40, r["recorded"])
    assert r["refused_by_team_link"] >= r["sent"]
    assert r["positions_taken"] == 0 and r["mate_fix_unchanged"]
    assert r["silent_mate_left_ranking"]                     # b2 stays silent: it leaves b1's ranking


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
    r = autopilot_replay_check()
    assert r["armed_guided"]
    assert r["replayed_accepted"] == 0 and r["genuine_after_replay_accepted"] == 1
    assert r["accepted_total_after"] == 1                    # neither the stale stream nor the unsigned one
    assert r["refused_bad_signature"] == 3 and r["refused_unsigned"] >= 1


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
    genuine = forger(1, 1 if receiver == "daemon" else 191, KEY)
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
