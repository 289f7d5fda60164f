"""Daemon hardening (issue 9): the AIS plausibility gate, the bounded constant-velocity prediction of a
track across gaps, input-age compensation of own and team-mate fixes, and the standoff that keeps a
turning hull in the water. Pure decision-step tests (no sockets) plus the daemon's AIS and team-mate
handlers fed message objects on a hand-driven clock."""

import dataclasses
import logging
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance import Region
from sitl_mock.teamfile import load_mock
from mav_bridge.config import load_team
from mav_bridge.daemon.app import Daemon, decision_config, settings_from_team
from mav_bridge.daemon.links import make_link
from mav_bridge.daemon.decision import (DecisionConfig, Fix, Inputs, Track, aim_point, decide,
                                        default_standoff_m, gate_track, inward_normal, make_setpoint,
                                        track_fresh_s)
from mav_bridge.daemon.links import mavlink2
from mav_bridge.daemon.model import GateConfig, HullConfig, LawConfig, MarginsConfig, TimingConfig
from mav_bridge.errors import ConfigError
from mav_bridge.geo import LocalFrame

ROOT = Path(__file__).resolve().parent.parent
SYDNEY = ROOT / "configs" / "sydney-heads"
V_R, V_I = 10.0, 15.0
MMSI = 503000001


@pytest.fixture(scope="module")
def site():
    """S along the x axis from (0, 0) to (1000, 0); R the rectangle north of it (y in [0, 800])."""
    frame = LocalFrame.centred(151.3, -33.83)
    region = Region([[0, 0], [1000, 0], [1000, 800], [0, 800]], [[0, 0], [1000, 0]])
    return frame, region


def _cfg(frame, region, *, u=0.0, law_params=None, **groups):
    """A DecisionConfig on (frame, region): every boat asked for ``u``, patrol at the static barrier;
    ``law_params`` the rest of its LawConfig, ``groups`` the other groups (hull=, margins=, ...)."""
    L = region.boundary.length_m
    law = LawConfig(speeds_fn=lambda c, x: np.full(len(c), u),
                    patrol_fn=lambda n: (2 * np.arange(1, n + 1) - 1) * L / (2 * n), **(law_params or {}))
    return DecisionConfig(region=region, frame=frame, own_sysid=1, v_r_m_s=V_R, v_i_m_s=V_I, law=law, **groups)


def _ll(frame, xy):
    lon, lat = frame.to_lonlat(float(xy[0]), float(xy[1]))
    return float(lon), float(lat)


def _track(frame, xy, t, vx=0.0, vy=0.0, *, has_velocity=True, mmsi=MMSI):
    lon, lat = _ll(frame, xy)
    vn, ve = frame.grid_to_true(lon, lat, vx, vy)
    return Track(mmsi, lon, lat, float(vn), float(ve), t, has_velocity)


def _fix(frame, xy, t, vx=0.0, vy=0.0):
    lon, lat = _ll(frame, xy)
    vn, ve = frame.grid_to_true(lon, lat, vx, vy)
    return Fix(lon, lat, float(vn), float(ve), t)


def _xy(frame, t: Track):
    return np.array([float(v) for v in frame.to_local(t.lon_deg, t.lat_deg)])


# -- 1. plausibility gate ------------------------------------------------------------------

def test_gate_accepts_a_track_moving_at_v_i_and_rejects_a_400_m_jump(site):
    """The campaign's spoof: 400 m in one AIS period (0.5 s) is 800 m/s, far above 1.5 v_i."""
    frame, region = site
    cfg = _cfg(frame, region)
    g = gate_track(cfg, None, _track(frame, (500, 400), 0.0, 0, -V_I))
    assert g.verdict == "new"
    g = gate_track(cfg, g.gate, _track(frame, (500, 400 - 0.5 * V_I), 0.5, 0, -V_I))
    assert g.verdict == "accepted" and g.implied_speed_m_s == pytest.approx(V_I, rel=0.01)
    good = g.gate.track
    g = gate_track(cfg, g.gate, _track(frame, (500, 792.5), 1.0, 0, -V_I))     # 400 m further out
    assert g.verdict == "rejected" and g.gate.track == good
    assert g.implied_speed_m_s == pytest.approx(800.0, rel=0.01) and g.allowed_m < 30.0


def test_a_short_spoof_is_never_taken_and_the_true_track_is_accepted_after_it(site):
    """Two spoofed reports (1 s at 2 Hz, as the campaign's cell) < track_confirm_n = 3."""
    frame, region = site
    cfg = _cfg(frame, region)
    gate, y, t, kept = None, 400.0, 0.0, None
    for k in range(10):
        spoof = 2 <= k <= 3
        g = gate_track(cfg, gate, _track(frame, (500, y + (400 if spoof else 0)), t, 0, -V_I))
        assert g.verdict == ("rejected" if spoof else ("new" if k == 0 else "accepted")), k
        gate = g.gate
        if not spoof:
            kept = y                           # the last true report
        assert _xy(frame, gate.track)[1] == pytest.approx(kept, abs=0.01)
        y -= 0.5 * V_I
        t += 0.5


def test_a_real_jump_is_confirmed_after_n_consistent_reports_so_the_lock_out_is_bounded(site):
    """If the accepted track was the wrong one (or the intruder reappears elsewhere), the new position
    is taken after track_confirm_n reports that agree with each other; not before."""
    frame, region = site
    cfg = _cfg(frame, region, gate=GateConfig(confirm_n=3))
    g = gate_track(cfg, None, _track(frame, (100, 400), 0.0))
    verdicts = []
    for k in range(1, 5):
        g = gate_track(cfg, g.gate, _track(frame, (800, 400 - 5 * k), 0.5 * k, 0, -10))
        verdicts.append(g.verdict)
    assert verdicts == ["rejected", "rejected", "confirmed", "accepted"]
    assert _xy(frame, g.gate.track)[0] == pytest.approx(800, abs=0.01)


def test_scattered_implausible_reports_do_not_confirm_each_other(site):
    frame, region = site
    cfg = _cfg(frame, region)
    g = gate_track(cfg, None, _track(frame, (100, 400), 0.0))
    for k, x in enumerate((900, 500, 900, 500, 900, 500), start=1):
        g = gate_track(cfg, g.gate, _track(frame, (x, 700), 0.5 * k))
        assert g.verdict == "rejected"
    assert _xy(frame, g.gate.track)[0] == pytest.approx(100, abs=0.01)


def test_after_a_long_gap_the_allowance_grows_and_a_forgotten_track_starts_anew(site):
    frame, region = site
    cfg = _cfg(frame, region, timing=TimingConfig(track_timeout_s=5.0))
    g0 = gate_track(cfg, None, _track(frame, (500, 600), 0.0))
    g = gate_track(cfg, g0.gate, _track(frame, (500, 600 - 4.0 * V_I), 4.0))      # 4 s at v_i: plausible
    assert g.verdict == "accepted"
    g = gate_track(cfg, g0.gate, _track(frame, (100, 100), 6.0))                  # older than the timeout
    assert g.verdict == "new"


def test_a_report_without_velocity_gets_it_from_the_last_two_reports(site):
    frame, region = site
    cfg = _cfg(frame, region)
    g = gate_track(cfg, None, _track(frame, (500, 600), 0.0, has_velocity=False))
    g = gate_track(cfg, g.gate, _track(frame, (503, 596), 0.5, has_velocity=False))
    t = g.gate.track
    ve, vn = frame.true_to_grid(t.lon_deg, t.lat_deg, t.vn_m_s, t.ve_m_s)
    assert (float(ve), float(vn)) == pytest.approx((6.0, -8.0), abs=0.05)


@settings(max_examples=100, deadline=None)
@given(dt=st.floats(0.05, 4.0), speed=st.floats(0.0, V_I), heading=st.floats(0, 2 * math.pi),
       noise=st.floats(0.0, 4.0), jump=st.floats(60.0, 2000.0))
def test_gate_property(site, dt, speed, heading, noise, jump):
    """DESIGN sec. 2 threat model: an intruder never exceeds v_i. A report consistent with that (plus
    a few metres of noise) is always accepted; one farther than 1.5 v_i dt + noise allowance is
    never taken on its own."""
    frame, region = site
    cfg = _cfg(frame, region)
    g0 = gate_track(cfg, None, _track(frame, (500, 400), 0.0)).gate
    d = np.array([math.cos(heading), math.sin(heading)])
    ok = gate_track(cfg, g0, _track(frame, np.array([500, 400]) + (speed * dt + noise) * d, dt))
    assert ok.verdict == "accepted"
    far = 1.5 * V_I * dt + cfg.gate.noise_m + jump
    bad = gate_track(cfg, g0, _track(frame, np.array([500, 400]) + far * d, dt))
    assert bad.verdict == "rejected" and bad.gate.track == g0.track


# -- 2. prediction across gaps --------------------------------------------------------------

def test_track_is_predicted_at_constant_velocity_across_a_lost_packet_then_stale(site):
    """A lost AIS report must not freeze the law on a 1-s-old position: the certified targets keep
    moving with the dead-reckoned intruder up to track_predict_s; after that: track_lost, patrol."""
    frame, region = site
    cfg = _cfg(frame, region, u=0.0, timing=TimingConfig(track_timeout_s=5.0, track_predict_s=3.0), law_params=dict(margin_fn=lambda c, x: (float(x[0]), float(x[1]))))     # echo the placed intruder
    own = _fix(frame, (500, 0), 0.0)
    tr = {MMSI: _track(frame, (300, 500), 0.0, 10.0, 0.0)}           # 10 m/s along +x
    placed = {}
    state = None
    for t in (0.0, 1.0, 2.0, 2.9):
        d = decide(cfg, Inputs(t, own.__class__(own.lon_deg, own.lat_deg, 0, 0, t), {}, tr), state)
        state = d.state
        assert d.command.posture == "intercept"
        placed[t] = d.command.margin_m
    for t in (1.0, 2.0, 2.9):
        assert placed[t] == pytest.approx(300 + 10 * t, abs=0.5)
    d = decide(cfg, Inputs(3.1, Fix(own.lon_deg, own.lat_deg, 0, 0, 3.1), {}, tr), state)
    assert d.command.posture == "patrol" and [e.kind for e in d.events] == ["track_lost"]
    assert track_fresh_s(cfg) == 3.0 and track_fresh_s(_cfg(frame, region, timing=TimingConfig(track_timeout_s=1.0))) == 1.0


# -- 3. input-age compensation --------------------------------------------------------------

def test_input_age_compensation_moves_own_and_mates_forward_and_can_be_switched_off(site):
    """Boats at s = 400 (own, moving +10 m/s) and 420 (mate, moving -10 m/s), both fixes 0.3 s old:
    predicted, own is at 403 and the mate at 417 (order kept); unpredicted, as reported."""
    frame, region = site
    own = _fix(frame, (400, 20), 0.0, 10.0, 0.0)
    mate = _fix(frame, (420, 20), 0.0, -10.0, 0.0)
    for predict, want in ((True, 403.0), (False, 400.0)):
        cfg = _cfg(frame, region, timing=TimingConfig(predict_input_age=predict))
        d = decide(cfg, Inputs(0.3, own, {2: mate}, {}))
        assert d.command.s_m == pytest.approx(want, abs=0.05)
        assert d.command.n_boats == 2 and d.command.neighbours == (None, 2)
    # a 1.5 m/s-fast own boat 0.9 s old vs a mate 0.3 m ahead: ranking changes only with prediction
    own = _fix(frame, (400, 20), 0.0, 1.5, 0.0)
    mate = _fix(frame, (401, 20), 0.6, 0.0, 0.0)
    assert decide(_cfg(frame, region), Inputs(0.9, own, {2: mate}, {})).command.rank == 2
    assert decide(_cfg(frame, region, timing=TimingConfig(predict_input_age=False)), Inputs(0.9, own, {2: mate}, {})).command.rank == 1


class _HandClock:
    scale = 1.0

    def __init__(self, t=100.0, offset=1_000.0):
        self.t, self.offset = t, offset

    def now(self):
        return self.t

    def shared_offset_s(self):
        return self.offset


def _daemon(*, predict_input_age=True):
    team = load_team(SYDNEY)
    boat = team.boats[0]
    dcfg = decision_config(team, boat)
    if not predict_input_age:
        dcfg = dataclasses.replace(dcfg, timing=dataclasses.replace(dcfg.timing, predict_input_age=False))
    d = Daemon(settings_from_team(team, boat), dcfg, clock=_HandClock(), make_link=make_link)
    return d, team


def _gpi(d, team, sysid, stamp_ms, s_m=500.0):
    lon, lat = team.site.lonlat_at(s_m)
    m = mavlink2.MAVLink_global_position_int_message(stamp_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                      0, 0, 0, 0, 0, 0)
    m._header = mavlink2.MAVLink_header(m.id, srcSystem=sysid, srcComponent=191)
    return m


def test_team_mate_fix_is_aged_by_its_measured_transit():
    """The publisher stamps time_boot_ms with the fix's time on the shared clock; the receiver keeps the
    arrival time (the mate's silence counts from it) and the measured transit (0.3 s here), over which
    the position is predicted. Unbelievable stamps (negative, > 2 s) count as no transit."""
    d, team = _daemon()
    now = d.clock.now()
    sent_ms = d._shared_ms(now - 0.3)
    d._on_team(_gpi(d, team, 2, sent_ms), None)
    assert d.mates[2].t_s == now and d.mates[2].transit_s == pytest.approx(0.3, abs=2e-3)
    d._on_team(_gpi(d, team, 3, d._shared_ms(now + 5.0)), None)         # sender's clock ahead
    d._on_team(_gpi(d, team, 4, d._shared_ms(now - 30.0)), None)        # far behind / wrapped boot time
    assert d.mates[3].transit_s == 0.0 and d.mates[4].transit_s == 0.0
    off, _ = _daemon(predict_input_age=False)
    off._on_team(_gpi(off, team, 2, off._shared_ms(now - 0.3)), None)
    assert off.mates[2].t_s == now and off.mates[2].transit_s == 0.0


# -- the daemon's AIS handler ---------------------------------------------------------------

def _ais(team, xy, *, mmsi=MMSI, speed_m_s=0.0, cog_deg=0.0, flags=None):
    lon, lat = team.site.to_lonlat(float(xy[0]), float(xy[1]))
    if flags is None:
        flags = mavlink2.AIS_FLAGS_VALID_COG | mavlink2.AIS_FLAGS_VALID_VELOCITY
    return mavlink2.MAVLink_ais_vessel_message(mmsi, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                               int(cog_deg * 100) % 36000, 0, int(speed_m_s * 100), 0, 0, 0, 0, 0,
                                               0, 0, b"", b"X", 0, flags)


def test_daemon_flags_an_implausible_ais_jump_and_keeps_the_previous_track(caplog):
    """What the fault campaign's jump cell looks for: event=track_rejected (message 'implausible') with
    the MMSI and the implied speed; the track used by the law does not move."""
    d, team = _daemon()
    start = np.array(team.site.to_local(*load_mock(team).intruder_start[0]), dtype=float)
    caplog.set_level(logging.INFO, logger="mav_bridge.daemon")
    d._on_ais(_ais(team, start))
    kept = d.tracks[MMSI]
    d.clock.t += 0.5
    d._on_ais(_ais(team, start + [400.0, 0.0]))
    assert d.tracks[MMSI] == kept and d.stats.tracks_rejected == 1
    rec = [r for r in caplog.records if r.fields.get("event") == "track_rejected"]
    assert len(rec) == 1 and "implausib" in rec[0].getMessage()
    assert rec[0].fields["mmsi"] == MMSI and rec[0].fields["implied_speed_m_s"] == pytest.approx(800, rel=0.02)
    d.clock.t += 0.5
    d._on_ais(_ais(team, start + [5.0, 0.0]))
    assert d.tracks[MMSI] != kept and d.stats.tracks_rejected == 1


def test_an_ais_report_is_aged_by_the_radio_s_measured_transit():
    """AIS_VESSEL has no sample time; it comes over the same radio as the team-mates' fixes, whose transit
    is measured. The track's age on arrival is the median transit of the mates heard lately (0.4 s of
    0.3 / 0.4 / 0.6 here); a mate gone silent no longer counts; without input-age compensation, or
    with no mate heard, it is 0. Freshness still counts from arrival."""
    d, team = _daemon()
    now = d.clock.now()
    start = np.array(team.site.to_local(*load_mock(team).intruder_start[0]), dtype=float)
    d._on_ais(_ais(team, start))
    assert d.tracks[MMSI].t_s == now and d.tracks[MMSI].transit_s == 0.0   # no mate heard yet
    for sysid, transit in ((2, 0.3), (3, 0.4), (4, 0.6)):
        d._on_team(_gpi(d, team, sysid, d._shared_ms(now - transit)), None)
    d.clock.t += 0.5
    d._on_ais(_ais(team, start + [3.0, 0.0]))
    assert d.tracks[MMSI].t_s == d.clock.t                              # freshness counts from arrival
    assert d.tracks[MMSI].transit_s == pytest.approx(0.4, abs=2e-3)
    d.clock.t += d.dcfg.timing.mate_timeout_s - 0.2                            # mates' fixes now ~mate_timeout old
    d._on_team(_gpi(d, team, 4, d._shared_ms(d.clock.t - 0.6)), None)   # only mate 4 is still heard
    d._on_ais(_ais(team, start + [6.0, 0.0]))
    assert d.tracks[MMSI].transit_s == pytest.approx(0.6, abs=2e-3)
    # a mate's transit includes its publishing lag (1.8 s is still believed): a track's is capped
    d._on_team(_gpi(d, team, 4, d._shared_ms(d.clock.t - 1.8)), None)
    d._on_ais(_ais(team, start + [9.0, 0.0]))
    assert d.tracks[MMSI].transit_s == d.dcfg.timing.max_extrapolation_s == 1.0
    off, _ = _daemon(predict_input_age=False)
    off._on_team(_gpi(off, team, 2, off._shared_ms(now - 0.3)), None)
    off._on_ais(_ais(team, start))
    assert off.tracks[MMSI].transit_s == 0.0


# -- 4. standoff ----------------------------------------------------------------------------

def test_default_standoff_is_one_turn_radius():
    assert default_standoff_m(10.0) == pytest.approx(10.0 / math.radians(45.0))
    team = load_team(SYDNEY)
    assert decision_config(team, team.boats[0]).margins.standoff_m == pytest.approx(12.73, abs=0.01)


def test_cross_track_aims_at_the_standoff_line_in_the_water(site):
    frame, region = site
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    assert inward_normal(cfg, 500.0) == pytest.approx([0.0, 1.0])
    assert aim_point(cfg, 500.0) == pytest.approx([500.0, 12.0])
    # a boat on S moving along S is pulled into the water, never toward the land
    kind, v, _, _ = make_setpoint(cfg, (500.0, 0.0), 500.0, 5.0)
    assert kind == "velocity" and v[1] > 0 and v[0] == pytest.approx(5.0)
    # at the standoff line, no cross-track component
    kind, v, _, _ = make_setpoint(cfg, (500.0, 12.0), 500.0, 5.0)
    assert v == pytest.approx([5.0, 0.0])
    # a hold is at the standoff line too
    kind, _, hold, _ = make_setpoint(cfg, (500.0, 3.0), 500.0, 0.0, force_hold=True)
    assert kind == "position" and hold == pytest.approx([500.0, 12.0])
    # no standoff: the line itself
    assert aim_point(_cfg(frame, region), 500.0) == pytest.approx([500.0, 0.0])


def _coast(region):
    return region.polygon.boundary.difference(region.boundary.line.buffer(1e-6))


@pytest.mark.parametrize("folder", [SYDNEY, ROOT / "configs" / "harbour-breakwater", ROOT / "tests" / "data" / "demo-site"])
def test_aim_points_keep_the_shore_clearance_at_the_ends_of_S(folder):
    """[team] shore_clearance_m (5 m): at S's ends the standoff line meets a headland. Every aim point
    (hence every hold, every cross-track pull) is in R and at least the clearance from the coast,
    where R is that wide; on sydney-heads the end of S used to aim 0.06 m from the coast, and with
    2 m of GPS noise a boat went 1.19 m onto land in the faults campaign."""
    team = load_team(folder)
    cfg = decision_config(team, team.boats[0])
    assert cfg.margins.shore_clearance_m == 5.0
    region, L = cfg.region, cfg.region.boundary.length_m
    coast = _coast(region)
    for s_m in np.linspace(0.0, L, 101):
        q = aim_point(cfg, float(s_m))
        assert bool(region.contains(q))
        assert coast.distance(shapely.Point(*q)) >= 5.0 - 1e-6, (folder.name, s_m)
    kind, _, hold, _ = make_setpoint(cfg, region.boundary.point_at(L), L, 0.0, force_hold=True)
    assert kind == "position" and coast.distance(shapely.Point(*hold)) >= 5.0 - 1e-6
    # off, the old behaviour: on sydney-heads the end of S aims (almost) at the coast
    if folder == SYDNEY:
        bare = dataclasses.replace(cfg, margins=dataclasses.replace(cfg.margins, shore_clearance_m=0.0))
        assert coast.distance(shapely.Point(*aim_point(bare, L))) < 0.5
    # in mid-S, far from any coast, the clearance changes nothing
    assert aim_point(cfg, L / 2) == pytest.approx(aim_point(dataclasses.replace(cfg, margins=dataclasses.replace(cfg.margins, shore_clearance_m=0.0)), L / 2))


def test_shore_clearance_gives_way_where_the_water_is_too_narrow(site):
    """Water 4 m wide off S has no point 5 m from the coast: the aim point falls back to the standoff
    rule (in R); 8 m wide, the standoff line is pulled to 5 m from the far shore."""
    frame, _ = site
    narrow = Region([[0, 0], [1000, 0], [1000, 4], [0, 4]], [[0, 0], [1000, 0]])
    cfg = _cfg(frame, narrow, margins=MarginsConfig(standoff_m=3.0, shore_clearance_m=5.0))
    assert aim_point(cfg, 500.0) == pytest.approx([500.0, 3.0])
    assert bool(narrow.contains(aim_point(cfg, 0.0)))
    wider = Region([[0, 0], [1000, 0], [1000, 8], [0, 8]], [[0, 0], [1000, 0]])
    cfg = _cfg(frame, wider, margins=MarginsConfig(standoff_m=4.0, shore_clearance_m=5.0))
    assert aim_point(cfg, 500.0) == pytest.approx([500.0, 3.0])
    assert aim_point(cfg, 0.0) == pytest.approx([5.0, 3.0])


def test_at_a_sharp_headland_the_aim_point_keeps_its_standoff_from_S(site):
    """Review finding: S ends in a 60 deg corner. The nearest point 5 m from the coast is on S itself
    (-5.77, 0); the aim point now is the nearest one that is also a standoff from S."""
    frame, _ = site
    corner = Region([[-1000, 0], [0, 0], [-400, 692.8], [-1000, 692.8]], [[-1000, 0], [0, 0]])
    cfg = _cfg(frame, corner, margins=MarginsConfig(standoff_m=12.0, shore_clearance_m=5.0))
    coast = _coast(corner)
    L = corner.boundary.length_m
    for s_m in (L, L - 3.0, L - 10.0):
        q = aim_point(cfg, s_m)
        assert q[1] >= 0.99 * 12.0 and coast.distance(shapely.Point(*q)) >= 5.0 - 1e-6, (s_m, q)


def test_an_aim_point_is_never_across_land(site):
    """Review finding: a 2 m strip of land (an island, R's hole) 8 m off S. The standoff point 12 m out
    is in R but behind the island; a hold there would drive the boat through it. The standoff is
    halved until the straight way to it is water (6 m), and the clearance move only moves within
    the water on this side (3 m: 5 m from the island)."""
    frame, _ = site
    shell = [[0, 0], [100, 0], [100, 50], [0, 50]]
    island = [[10, 8], [90, 8], [90, 10], [10, 10]]
    region = Region(shapely.Polygon(shell, [island]), [[0, 0], [100, 0]])
    bare = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    assert aim_point(bare, 50.0) == pytest.approx([50.0, 6.0])
    q = aim_point(_cfg(frame, region, margins=MarginsConfig(standoff_m=12.0, shore_clearance_m=5.0)), 50.0)
    assert q == pytest.approx([50.0, 3.0]) and bool(region.segments_inside([50.0, 0.0], q)[0])


def test_standoff_shrinks_where_the_water_is_narrower(site):
    frame, _ = site
    narrow = Region([[0, 0], [1000, 0], [1000, 5], [0, 5]], [[0, 0], [1000, 0]])
    cfg = _cfg(frame, narrow, margins=MarginsConfig(standoff_m=12.0))
    a = aim_point(cfg, 500.0)
    assert bool(narrow.contains(a)) and 0.0 < a[1] < 5.0


# -- team-file keys -------------------------------------------------------------------------

def _team_copy(tmp_path, extra: str) -> Path:
    d = tmp_path / "site"
    shutil.copytree(SYDNEY, d)
    text = (d / "team.toml").read_text().replace('law = "certified"', 'law = "certified"\n' + extra, 1)
    (d / "team.toml").write_text(text)
    return d


def test_team_keys_predict_input_age_and_standoff(tmp_path):
    team = load_team(_team_copy(tmp_path, "predict_input_age = false\nstandoff_m = 4.5"))
    assert team.team.predict_input_age is False and team.team.standoff_m == 4.5
    dcfg = decision_config(team, team.boats[0])
    assert dcfg.timing.predict_input_age is False and dcfg.margins.standoff_m == 4.5
    d = load_team(SYDNEY)
    assert d.team.predict_input_age is True and d.team.standoff_m is None


@pytest.mark.parametrize("line, key", [("standoff_m = -1.0", "team.standoff_m"),
                                       ("standoff_m = 1e9", "team.standoff_m"),
                                       ('standoff_m = "wide"', "team.standoff_m"),
                                       ('predict_input_age = "yes"', "team.predict_input_age")])
def test_bad_team_keys_are_refused_naming_the_key(tmp_path, line, key):
    with pytest.raises(ConfigError) as exc:
        load_team(_team_copy(tmp_path, line))
    assert key in str(exc.value)


# -- 4b. turns near S -----------------------------------------------------------------------

def test_landward_sweep_of_a_turn():
    """A U-turn along S toward the land swings 2 r across; the same U-turn through the water, none;
    a boat heading out to sea that turns back sweeps nothing landward during the turn."""
    from mav_bridge.daemon.setpoint import _landward_sweep_m

    class C:
        hull = HullConfig(turn_rate_deg_s=45.0)
    r = 10.0 / math.radians(45.0)
    n = np.array([0.0, 1.0])
    assert _landward_sweep_m(C, np.array([1.0, 0.0]), n, -math.pi, 10.0) == pytest.approx(2 * r, rel=1e-3)
    assert _landward_sweep_m(C, np.array([1.0, 0.0]), n, math.pi, 10.0) == pytest.approx(0.0, abs=1e-9)
    assert _landward_sweep_m(C, np.array([0.0, 1.0]), n, -2.5, 10.0) == pytest.approx(0.0, abs=1e-9)


def test_a_u_turn_on_the_standoff_line_is_commanded_through_the_water(site):
    """Boat at the standoff line (12 m out, S along +x, water +y) heading +x at 10 m/s, asked to go -x.
    Heading (1, -1e-3) makes the shortest turn the landward (clockwise) one: 2 r = 25 m > 12 m, so the
    command turns it toward the water (+y) first; the same boat far out is left alone."""
    frame, region = site
    from mav_bridge.daemon.setpoint import shape_turn
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    h = np.array([1.0, -1e-3]) / np.hypot(1.0, 1e-3)
    v = shape_turn(cfg, (500.0, 12.0), 500.0, np.array([-10.0, 0.0]), h, 10.0)
    assert v[1] > 9.0 and abs(v[0]) < 1.0 and np.hypot(*v) == pytest.approx(10.0)
    far = shape_turn(cfg, (500.0, 100.0), 500.0, np.array([-10.0, 0.0]), h, 10.0)
    assert far == pytest.approx([-10.0, 0.0])
    # heading already toward the water side: the direct turn is left alone
    v2 = shape_turn(cfg, (500.0, 12.0), 500.0, np.array([-10.0, 0.0]), np.array([1.0, 1e-3]), 10.0)
    assert v2 == pytest.approx([-10.0, 0.0])
    # a slow boat (r small) may take the short way: its sweep fits in the standoff; it may not speed
    # up in the turn beyond the speed whose U-turn still fits: omega d / 2 = 4.7 m/s
    v3 = shape_turn(cfg, (500.0, 12.0), 500.0, np.array([-10.0, 0.0]), h, 2.0)
    assert v3 == pytest.approx([-math.radians(45.0) * 12.0 / 2.0, 0.0])
    # heading straight at the land: no side is better, the direct turn is left to the hull (rule 2 slows
    # it only within half a standoff); before, the side test flipped the command every period
    for tilt in (1e-3, -1e-3):
        hl = np.array([tilt, -1.0]) / np.hypot(1.0, tilt)
        v4 = shape_turn(cfg, (500.0, 12.0), 500.0, np.array([-10.0, 1.0]), hl, 4.0)
        assert v4 == pytest.approx([-10.0, 1.0])                            # the same, direct, both ways


def test_a_turn_from_rest_or_with_an_uncertain_fix_goes_through_the_water(site):
    """A boat at rest still turns on a circle: it accelerates to the speed floor while it turns, so the
    sweep counts at least that speed (the mock's engage: boats on S, at rest, asked to U-turn). And the
    fix may be ``position_error_m`` off: a boat that believes itself 1.5 m from S, at 0.5 m/s, may take
    the short (landward) way round with a perfect fix (2 r = 1.27 m), not with 2 m of GNSS error (the
    faults campaign's 2 m GPS-noise cell went 1.05 m onto land before)."""
    frame, region = site
    from mav_bridge.daemon.setpoint import shape_turn
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    h = np.array([1.0, -1e-3]) / np.hypot(1.0, 1e-3)                      # along S, a hair landward
    at_rest = shape_turn(cfg, (500.0, 0.2), 500.0, np.array([-10.0, 0.0]), h, 0.0)
    assert at_rest[1] > 0.4 and abs(at_rest[0]) < 0.1                    # turned toward the water first
    exact = shape_turn(cfg, (500.0, 1.5), 500.0, np.array([-0.5, 0.0]), h, 0.5)
    assert exact == pytest.approx([-0.5, 0.0])                            # 1.27 m sweep fits in 1.5 m
    unsure = shape_turn(dataclasses.replace(cfg, margins=dataclasses.replace(cfg.margins, position_error_m=2.0)), (500.0, 1.5), 500.0,
                        np.array([-0.5, 0.0]), h, 0.5)
    assert unsure[1] > 0.45 and abs(unsure[0]) < 0.05
    team = load_team(SYDNEY)
    assert decision_config(team, team.boats[0]).margins.position_error_m == 2.0


def test_the_dead_man_bound_counts_the_position_error(site):
    """A boat believed 4 m into the water may head for the land at most (d - e) / (deadman_s + v / 2a)."""
    frame, region = site
    from mav_bridge.daemon.setpoint import _deadman_bound
    cfg = _cfg(frame, region)
    v = np.array([0.0, -5.0])
    exact = _deadman_bound(cfg, np.array([500.0, 4.0]), 500.0, v)
    unsure = _deadman_bound(dataclasses.replace(cfg, margins=dataclasses.replace(cfg.margins, position_error_m=2.0)), np.array([500.0, 4.0]), 500.0, v)
    assert -exact[1] == pytest.approx(4.0 / (3.0 + 2.5), rel=1e-6)
    assert -unsure[1] == pytest.approx(2.0 / (3.0 + 2.5), rel=1e-6)


def test_a_boat_on_S_facing_the_land_turns_before_it_accelerates(site):
    """The demo's engage: boats start on S facing north, the land. Asked for the water at 10 m/s, the
    command is cut to the floor speed until the heading has come round (cos of the heading error)."""
    frame, region = site
    from mav_bridge.daemon.setpoint import TURN_SPEED_FLOOR_M_S, shape_turn
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    v = shape_turn(cfg, (500.0, 0.5), 500.0, np.array([0.0, 10.0]), np.array([0.0, -1.0]), 0.0)
    assert np.hypot(*v) == pytest.approx(TURN_SPEED_FLOOR_M_S)
    half = shape_turn(cfg, (500.0, 0.5), 500.0, np.array([0.0, 10.0]), np.array([1.0, -1.0]) / math.sqrt(2), 0.0)
    assert np.hypot(*half) == pytest.approx(TURN_SPEED_FLOOR_M_S)          # 135 deg off: cos < 0
    ok = shape_turn(cfg, (500.0, 0.5), 500.0, np.array([0.0, 10.0]), np.array([0.0, 1.0]), 0.0)
    assert ok == pytest.approx([0.0, 10.0])
    off = shape_turn(_cfg(frame, region), (500.0, 0.5), 500.0, np.array([0.0, 10.0]), np.array([0.0, -1.0]), 0.0)
    assert off == pytest.approx([0.0, 10.0])                              # no standoff: no shaping


def test_decide_uses_the_reported_heading(site):
    """GLOBAL_POSITION_INT hdg reaches the decision step: facing land on S, the command is slow."""
    frame, region = site
    cfg = _cfg(frame, region, margins=MarginsConfig(standoff_m=12.0))
    lon, lat = _ll(frame, (100.0, 0.5))                  # patrol target s = 500: it has to move
    base = dict(lon_deg=lon, lat_deg=lat, vn_m_s=0.0, ve_m_s=0.0, t_s=0.0)
    true_north_of_grid_south = (math.degrees(math.atan2(*frame.grid_to_true(lon, lat, 0.0, -1.0)[::-1])) % 360)
    slow = decide(cfg, Inputs(0.0, Fix(**base, hdg_deg=true_north_of_grid_south), {}, {})).command
    fast = decide(cfg, Inputs(0.0, Fix(**base), {}, {})).command
    assert math.hypot(slow.vn_m_s, slow.ve_m_s) <= TURN_FLOOR + 1e-6 < math.hypot(fast.vn_m_s, fast.ve_m_s)


TURN_FLOOR = 0.5


def test_own_position_at_zero_zero_is_no_fix_yet_not_a_rejected_input(caplog):
    """ArduPilot sends GLOBAL_POSITION_INT at lat = lon = 0 until its GPS fix (measured on SITL; the mock
    copies it): the daemon takes no position from it, counts it as no_fix_reports, logs one INFO line
    (no WARNING, not inputs_rejected); an out-of-range report is still rejected, and a real one is used."""
    d, team = _daemon()
    caplog.set_level(logging.INFO, logger="mav_bridge.daemon")
    zero = mavlink2.MAVLink_global_position_int_message(1000, 0, 0, 0, 0, 0, 0, 0, 65535)
    zero._header = mavlink2.MAVLink_header(zero.id, srcSystem=team.boats[0].sysid, srcComponent=1)
    for _ in range(30):
        d._on_autopilot(zero, None)
    assert d.own is None and d.stats.no_fix_reports == 30 and d.stats.inputs_rejected == 0
    assert [r.levelname for r in caplog.records if r.fields.get("event") in ("position", "rejected")] == ["INFO"]
    bad = mavlink2.MAVLink_global_position_int_message(1000, 950_000_000, 10, 0, 0, 0, 0, 0, 65535)
    bad._header = zero._header
    d._on_autopilot(bad, None)
    assert d.own is None and d.stats.inputs_rejected == 1
    good = _gpi(d, team, team.boats[0].sysid, 1000)
    good._header = mavlink2.MAVLink_header(good.id, srcSystem=team.boats[0].sysid, srcComponent=1)
    d._on_autopilot(good, None)
    assert d.own is not None and d.stats.no_fix_reports == 30
