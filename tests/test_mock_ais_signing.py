"""The mock's AIS on a signed team link: the intruder actor signs AIS_VESSEL with the team key (the key
every boat shares: the daemons sign their team link with their boat's key), so a signed simulation runs
without --accept-unsigned-ais. Sans-IO: the actor's datagrams are fed to the daemon's own team-link
class set up exactly as the daemon sets it up (signed, link id 1, only RADIO_STATUS unsigned)."""


from mav_bridge.daemon.links import MavLink, mavlink2, parse_connection
from sitl_mock.intruder import IntruderActor, IntruderSpec, team_signing_key
from sitl_mock.world import BoatSpec, IntruderSetup, World, WorldConfig

KEY = bytes(range(1, 33))
OTHER = bytes(range(50, 82))
from mock_site import MMSI, R, S, to_local, to_lonlat  # noqa: E402


def _actor(key):
    sent = []
    actor = IntruderActor([IntruderSpec(MMSI, to_lonlat(60.0, 100.0), "straight")], region=R, boundary=S,
                          to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=5.0,
                          true_boats=lambda: {"b1": to_lonlat(60.0, 0.0)}, boat_sysids={1: "b1"}, knows="true",
                          send=sent.append, signing_key=key)
    return actor, sent


def _team_link(key):
    """A boat's team link as the daemon opens it with a signing key (app.Daemon.run)."""
    got = []
    link = MavLink(parse_connection("udpout:127.0.0.1:9"), 2, 191, name="team", on_message=lambda m, _l: got.append(m))
    link.setup_signing(key, link_id=1, accept_unsigned=lambda mid: mid == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS)
    return link, got


def _ais_heard(actor, sent, link, got, n=5):
    t = 0.0
    for _ in range(n):
        t += actor.ais_period_s
        actor.update(t, actor.ais_period_s, moving=True)
    assert sent, "the actor broadcast nothing"
    for d in sent:
        link.feed(d, datagram=True)
    return [m for m in got if m.get_type() == "AIS_VESSEL"], len(sent)


def test_signed_actor_ais_is_accepted_by_a_signed_daemon_team_link():
    actor, sent = _actor(KEY)
    link, got = _team_link(KEY)
    ais, n_sent = _ais_heard(actor, sent, link, got)
    assert len(ais) == n_sent and {m.MMSI for m in ais} == {MMSI}
    assert all(m.get_signed() for m in ais)
    assert link.parse_errors == 0


def test_unsigned_or_wrongly_signed_actor_ais_is_refused_by_a_signed_team_link():
    """The control: what the daemon did before (AIS unsigned) and a gateway with another key."""
    for key in (None, OTHER):
        actor, sent = _actor(key)
        link, got = _team_link(KEY)
        ais, n_sent = _ais_heard(actor, sent, link, got)
        assert n_sent > 0 and ais == [], key


def test_signed_actor_refuses_unsigned_boat_positions_on_the_radio():
    """With the key, the adversary's picture (boats heard on the radio) takes only signed positions."""
    actor, _ = _actor(KEY)
    stranger = mavlink2.MAVLink(None, 1, 1)
    actor.on_radio(stranger.global_position_int_encode(0, -338500000, 1513000000, 0, 0, 0, 0, 0, 0).pack(stranger))
    assert actor.heard == {}
    signer = mavlink2.MAVLink(None, 1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = KEY, True, 1
    signer.signing.timestamp = actor.codec.mav.signing.timestamp
    actor.on_radio(signer.global_position_int_encode(0, -338500000, 1513000000, 0, 0, 0, 0, 0, 0).pack(signer))
    assert set(actor.heard) == {"b1"}


def test_team_signing_key_is_the_shared_key_of_the_boats_on_the_team_link():
    assert team_signing_key([KEY, KEY, KEY]) == KEY
    assert team_signing_key([KEY, None]) is None        # a mixed team: the team link is not signed
    assert team_signing_key([KEY, OTHER]) is None       # no key verifies on every boat
    assert team_signing_key([]) is None


def test_world_gives_the_actor_the_team_key():
    def world(keys):
        boats = [BoatSpec(f"b{i}", i, 0, *to_lonlat(60.0 * i, 0.0), team_port=0, gps_lock_s=0.0, signing_key=k)
                 for i, k in enumerate(keys, start=1)]
        intr = IntruderSetup(specs=[IntruderSpec(MMSI, to_lonlat(60.0, 100.0), "straight")], region=R, boundary=S,
                             to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=5.0,
                             knows="true")
        return World(WorldConfig(boats=boats, intruders=intr, intruder_go="immediate"))

    assert world([KEY, KEY]).actor.codec.key == KEY
    assert world([None, None]).actor.codec.key is None
