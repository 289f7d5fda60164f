"""The blind posture and the patrol posture by detection range (issue 17.4-5; guidance/blind.py), in the
daemon's decision step, the team file, the scenario file and the mock's AIS gateway. All cheap: no
processes, no sockets."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from guidance.blind import (BlindPlan, blind_guarantee, blind_targets, blind_velocities, patrol_guarantee,
                            patrol_plan, patrol_targets, reachable_stretch)
from guidance.certified import certified_patrol_targets, dynamic_certificate, formation_targets
from guidance.geometry import Region
from guidance.hull import Hull
from guidance.team import static_barrier
from mav_bridge.config import load_team
from mav_bridge.daemon.decision import DecisionState, Fix, Inputs, Track, decide, law_functions
from mav_bridge.daemon.model import DecisionConfig, LawConfig, TimingConfig
from mav_bridge.errors import ConfigError
from mav_bridge.geo import LocalFrame

ROOT = Path(__file__).resolve().parents[1]
SQUARE = Region([[0, 0], [1000, 0], [1000, 800], [0, 800]], [[0, 0], [1000, 0]])
HULL = Hull(1.0, turn_rate_deg_s=45.0, latency_s=0.3)
V_R, V_I = 10.0, 15.0


# -- guidance.blind ----------------------------------------------------------------------

def test_reachable_stretch_grows_at_v_i_from_the_last_sighting():
    """Straight S, convex R: the stretch within r of x0 = (s0, h) is s0 -+ sqrt(r^2 - h^2), never narrower,
    at most that of r + h/2 widened by h/2 (samples h apart); nothing before r reaches h."""
    x0 = [400.0, 300.0]
    assert reachable_stretch(SQUARE, x0, 298.0) is None
    prev = 0.0
    for r in (310.0, 400.0, 600.0, 900.0):
        lo, hi = reachable_stretch(SQUARE, x0, r)
        half = math.sqrt(r * r - 300.0 ** 2)
        assert lo <= max(400.0 - half, 0.0) + 1e-9 and hi >= min(400.0 + half, 1000.0) - 1e-9
        wide = math.sqrt((r + 1.0) ** 2 - 300.0 ** 2) + 1.0      # samples 2 m apart: r + h/2, then h/2 more
        assert lo >= max(400.0 - wide, 0.0) - 1e-9 and hi <= min(400.0 + wide, 1000.0) + 1e-9
        assert hi - lo >= prev
        prev = hi - lo


def test_blind_targets_go_from_the_loss_to_the_static_barrier_together():
    c0 = [300.0, 350.0, 400.0, 450.0, 500.0]
    g = blind_guarantee(SQUARE, 5, V_R, V_I, HULL, c0_m=c0, x0=[400.0, 500.0], elapsed_s=3.0)
    plan, b = g.plan, static_barrier(1000.0, 5)
    np.testing.assert_allclose(blind_targets(plan, 0.0), c0)
    np.testing.assert_allclose(blind_targets(plan, plan.duration_s + 1.0), b)
    mid = blind_targets(plan, 0.5 * plan.duration_s)
    np.testing.assert_allclose(mid, 0.5 * (np.array(c0) + b))
    assert np.all(np.abs(blind_velocities(plan, 1.0)) <= plan.speed_m_s + 1e-9)
    assert np.max(np.abs(blind_velocities(plan, 1.0))) == pytest.approx(plan.speed_m_s)
    assert np.all(blind_velocities(plan, plan.duration_s + 1.0) == 0.0)
    # the terms add up; never below the static barrier's L / (2n)
    assert g.value_m == pytest.approx(g.geometric_m + g.lag_m + g.latency_m + g.sampling_m)
    assert g.geometric_m >= 100.0 - 1e-9


@pytest.mark.parametrize("seed", [0, 1])
def test_blind_geometric_guarantee_is_the_worst_crossing_of_the_blind_targets(seed):
    """Brute force: for each s, every crossing time t >= tau(s) on a fine grid; the miss against boats
    exactly on the blind targets never exceeds G_geo + its sampling term, and comes within 1 % of it."""
    rng = np.random.default_rng(seed)
    c0 = np.sort(rng.uniform(0.0, 1000.0, 4))
    x0 = np.array([rng.uniform(0, 1000), rng.uniform(50, 700)])
    g = blind_guarantee(SQUARE, 4, V_R, V_I, None, c0_m=c0, x0=x0, elapsed_s=2.0)
    s = np.linspace(0.0, 1000.0, 401)
    tau = np.maximum(np.hypot(s - x0[0], x0[1]) / V_I - 2.0, 0.0)
    t = np.linspace(0.0, max(g.plan.duration_s, float(tau.max())) + 1.0, 1201)
    pos = np.array([blind_targets(g.plan, ti) for ti in t])                         # (T, n)
    miss = np.min(np.abs(pos[:, None, :] - s[None, :, None]), axis=2)              # (T, K)
    brute = np.max(np.where(t[:, None] >= tau[None, :], miss, -np.inf))
    assert brute <= g.geometric_m + g.sampling_m + 1e-6
    assert brute >= 0.98 * g.geometric_m


def test_blind_guarantee_holds_against_straight_runs_in_a_kinematic_simulation():
    """Boats (kinematic) on the blind targets, an intruder from x0 straight at full speed to each point of S:
    the miss at its crossing is within the guarantee computed at the loss."""
    c0 = [520.0, 600.0, 680.0]
    x0 = np.array([600.0, 250.0])
    elapsed = 3.0
    g = blind_guarantee(SQUARE, 3, V_R, V_I, None, c0_m=c0, x0=x0, elapsed_s=elapsed)
    worst = 0.0
    for s in np.linspace(0.0, 1000.0, 201):
        t_cross = math.hypot(s - x0[0], x0[1]) / V_I - elapsed
        c = blind_targets(g.plan, max(t_cross, 0.0))
        worst = max(worst, float(np.min(np.abs(c - s))))
    assert 0.0 < worst <= g.value_m


def test_patrol_plan_goes_from_static_barrier_to_centred_formation_as_detection_range_grows():
    dyn = dynamic_certificate(SQUARE, 5, V_R, V_I, HULL)
    none = patrol_plan(SQUARE, 5, V_R, V_I, HULL)
    assert none.gain == dyn.gain and math.isnan(none.value_m)
    np.testing.assert_allclose(patrol_targets(1000.0, 5, none.gain),
                               certified_patrol_targets(SQUARE, 5, V_R, V_I, gain=dyn.gain))
    plans = [patrol_plan(SQUARE, 5, V_R, V_I, HULL, detection_range_m=d) for d in (0.0, 100.0, 300.0, 3000.0)]
    assert plans[0].gain == 0.0 and plans[-1].gain == pytest.approx(dyn.gain)
    values = [p.value_m for p in plans]
    assert values == sorted(values, reverse=True)
    # seen far out, the patrol guarantee is the in-formation dynamic certificate (+ the sampling term)
    assert plans[-1].value_m == pytest.approx(dyn.value_m, abs=1.0)
    # the choice is the minimum of the family at that range
    for p in plans:
        for g in (0.0, 0.5 * dyn.gain, dyn.gain):
            assert p.value_m <= patrol_guarantee(SQUARE, 5, V_R, V_I, HULL, detection_range_m=p.detection_range_m,
                                                 gain=g) + 1e-9


# -- the daemon's decision step ------------------------------------------------------------

@pytest.fixture(scope="module")
def daemon_cfg():
    """A certified-law DecisionConfig on the square (a frame centred on it), one boat of 3 (sysid 2,
    rank 2), kinematic law hull, its team-mates fixed."""
    frame = LocalFrame.centred(151.3, -33.85)
    fns = law_functions("certified", SQUARE, V_R, V_I, dt_s=0.5, n_max=3)
    return DecisionConfig(region=SQUARE, frame=frame, own_sysid=2, v_r_m_s=V_R, v_i_m_s=V_I,
                          law=LawConfig(**fns._asdict(), tau_s=0.5), timing=TimingConfig(track_predict_s=3.0))


def _fix(frame, x, y, t):
    lon, lat = frame.to_lonlat(x, y)
    return Fix(float(lon), float(lat), 0.0, 0.0, t)


def _inputs(cfg, t, own_s, tracks=()):
    f = cfg.frame
    mates = {1: _fix(f, 100.0, 10.0, t), 3: _fix(f, 900.0, 10.0, t)}
    return Inputs(t, _fix(f, own_s, 10.0, t), mates, {tr.mmsi: tr for tr in tracks}, want_margin=False)


def _track(cfg, x, y, t):
    lon, lat = cfg.frame.to_lonlat(x, y)
    return Track(77, float(lon), float(lat), 0.0, 0.0, t)


def test_daemon_patrols_before_any_track_then_blind_after_a_loss_then_the_law(daemon_cfg):
    cfg = daemon_cfg
    # no track ever seen: the patrol posture (the centred formation, no detection range)
    d = decide(cfg, _inputs(cfg, 0.0, 500.0))
    assert d.command.posture == "patrol" and d.state.blind is None
    # a track at (200, 400): the law's formation
    st = d.state
    for t in (1.0, 1.5, 2.0):
        d = decide(cfg, _inputs(cfg, t, 500.0, [_track(cfg, 200.0, 400.0, t)]), st)
        st = d.state
    assert d.command.posture == "intercept" and d.command.target_mmsi == 77
    assert st.last_seen is not None and st.last_seen.mmsi == 77
    # within the hold-over: still the law (predicted track)
    last = [_track(cfg, 200.0, 400.0, 2.0)]
    d = decide(cfg, _inputs(cfg, 4.5, 500.0, last), st)
    assert d.command.posture == "intercept"
    st = d.state
    # beyond it: the blind posture, its guarantee in the track_lost text
    d = decide(cfg, _inputs(cfg, 5.2, 500.0, last), st)
    assert d.command.posture == "blind"
    lost = [e for e in d.events if e.kind == "track_lost"]
    assert len(lost) == 1 and "blind posture" in lost[0].text and "guarantee_m=" in ("b2: " + lost[0].text)[:50]
    plan = d.state.blind.plan
    assert plan.c0_m[1] == pytest.approx(500.0, abs=1.0) and plan.b_m[1] == pytest.approx(500.0)
    np.testing.assert_allclose(plan.b_m, static_barrier(1000.0, 3))
    # later: the targets moved toward the static barrier, no new event, the same plan
    st = d.state
    d2 = decide(cfg, _inputs(cfg, 5.2 + 0.5 * plan.duration_s, 500.0, last), st)
    assert d2.command.posture == "blind" and not [e for e in d2.events if e.kind == "track_lost"]
    assert d2.state.blind is st.blind
    mid = blind_targets(plan, 0.5 * plan.duration_s)
    assert abs(mid[0] - plan.b_m[0]) < abs(plan.c0_m[0] - plan.b_m[0])
    # the track back: the law again, the blind posture forgotten
    d3 = decide(cfg, _inputs(cfg, 40.0, 500.0, [_track(cfg, 800.0, 400.0, 40.0)]), d2.state)
    assert d3.command.posture == "intercept" and d3.state.blind is None


def test_the_paper_law_has_no_blind_posture(daemon_cfg):
    fns = law_functions("paper", SQUARE, V_R, V_I)
    assert fns.blind_fn is None
    cfg = DecisionConfig(region=SQUARE, frame=daemon_cfg.frame, own_sysid=2, v_r_m_s=V_R, v_i_m_s=V_I,
                         law=LawConfig(**fns._asdict(), name="paper"))
    st = decide(cfg, _inputs(cfg, 1.0, 500.0, [_track(cfg, 200.0, 400.0, 1.0)])).state
    d = decide(cfg, _inputs(cfg, 9.0, 500.0), st)
    assert d.command.posture == "patrol" and [e.text for e in d.events if e.kind == "track_lost"] == \
        ["track 77 lost: patrol"]


def test_detection_range_sets_the_daemons_patrol_posture():
    near = law_functions("certified", SQUARE, V_R, V_I, n_max=5, hull=HULL, detection_range_m=50.0)
    far = law_functions("certified", SQUARE, V_R, V_I, n_max=5, hull=HULL, detection_range_m=5000.0)
    plain = law_functions("certified", SQUARE, V_R, V_I, n_max=5, hull=HULL)
    np.testing.assert_allclose(near.patrol_fn(5), static_barrier(1000.0, 5))
    np.testing.assert_allclose(far.patrol_fn(5), plain.patrol_fn(5))
    k = plain.gain_fn(5)
    np.testing.assert_allclose(plain.patrol_fn(5), formation_targets(1000.0, 5, k, 500.0))


# -- configuration, scenario, mock -------------------------------------------------------------

def _team_copy(tmp_path, extra_threat: str) -> Path:
    src = ROOT / "configs" / "sydney-heads"
    shutil.copy(src / "site.geojson", tmp_path / "site.geojson")
    text = (src / "team.toml").read_text().replace("[threat]\n", "[threat]\n" + extra_threat, 1)
    (tmp_path / "team.toml").write_text(text)
    return tmp_path / "team.toml"


def test_team_file_detection_range(tmp_path):
    assert load_team(ROOT / "configs" / "sydney-heads").threat.detection_range_m is None
    assert load_team(_team_copy(tmp_path, "detection_range_m = 600\n")).threat.detection_range_m == 600.0
    for bad in ("0", "-5.0", "\"far\"", "2e7"):
        with pytest.raises(ConfigError) as e:
            load_team(_team_copy(tmp_path, f"detection_range_m = {bad}\n"))
        assert "threat.detection_range_m" in str(e.value) and "team.toml" in str(e.value)


def test_scenario_detection_range(tmp_path):
    from lab.cmd_scenario import check_report
    from lab.scenario import load_scenario

    text = (ROOT / "configs" / "scenarios" / "straight.toml").read_text()
    p = tmp_path / "s.toml"
    p.write_text(text.replace("[intruder]\n", "[intruder]\ndetection_range_m = 20.0\n", 1))
    rep = check_report(load_scenario(p))
    assert rep["detection_range_m"] == 20.0 and rep["patrol_guarantee_m"] >= rep["certificate_dynamic_m"]
    p.write_text(text.replace("[intruder]\n", "[intruder]\ndetection_range_m = -1\n", 1))
    with pytest.raises(ConfigError, match="intruder.detection_range_m"):
        load_scenario(p)


def test_mock_ais_gateway_reports_only_within_the_detection_range():
    from mock_site import MMSI, R, S, to_local, to_lonlat
    from sitl_mock.intruder import IntruderActor, IntruderSpec

    def actor(rng):
        sent = []
        a = IntruderActor([IntruderSpec(MMSI, to_lonlat(60.0, 100.0), "straight")], region=R, boundary=S,
                          to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=5.0,
                          true_boats=lambda: {"b1": to_lonlat(60.0, 0.0)}, boat_sysids={1: "b1"}, knows="true",
                          send=sent.append, detection_range_m=rng)
        return a, sent

    far, near = actor(50.0)[0], actor(150.0)[0]
    it = far.intruders[0]
    assert far._ais_position(it, 0.0) is None                   # 100 m from S, range 50 m
    assert near._ais_position(near.intruders[0], 0.0) is not None
    it.x = np.array([60.0, 40.0])
    assert far._ais_position(it, 0.0) is not None               # now within 50 m


def test_site_blind_guarantee_is_the_worst_loss_point_of_its_grid():
    from guidance.blind import site_blind_guarantee

    value, x0, g = site_blind_guarantee(SQUARE, 4, V_R, V_I, None, elapsed_s=5.0, grid_m=200.0)
    assert value == g.value_m >= 1000.0 / 8
    k = V_R / V_I
    for x in ([100.0, 100.0], [500.0, 700.0], [900.0, 300.0]):           # grid points (spacing 200 from 100)
        a = float(x[0])
        mine = blind_guarantee(SQUARE, 4, V_R, V_I, None, c0_m=formation_targets(1000.0, 4, k, a), x0=x,
                               elapsed_s=5.0)
        assert mine.value_m <= value + 1e-9


def test_site_show_prints_the_blind_and_patrol_guarantees(tmp_path):
    from lab.cmd_site import _sensing, _sensing_lines

    cfg = load_team(_team_copy(tmp_path, "detection_range_m = 300\n"))
    t = _sensing(cfg)
    assert t["blind_guarantee_m"] >= cfg.site.length_m / (2 * cfg.n)
    assert t["detection_range_m"] == 300.0 and t["patrol_guarantee_m"] > 0 and 0.0 <= t["patrol_gain"] < 0.667
    lines = _sensing_lines({**t, "static_barrier_miss_m": 186.67, "gain": 0.667, "certificate_dynamic_m": 120.65})
    assert "blind posture guarantees" in lines[0] and "detection range 300 m" in lines[1]
