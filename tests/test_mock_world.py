"""The world: intruder outcomes judged on TRUE positions, AIS on the radio, the radio-heard picture,
autopilot link cuts, results and trace files."""

import json
import math
import socket
import time

import numpy as np
import pytest

from guidance.geometry import Boundary, Region
from sitl_mock.dynamics import LocalTangentFrame
from sitl_mock.harness import BackgroundWorld
from sitl_mock.intruder import IntruderSpec
from sitl_mock.mav import Codec, mavlink2 as ml
from sitl_mock.world import BoatSpec, IntruderSetup, WorldConfig
from waiting import wait_for as _wait

LAT0, LON0 = -33.85, 151.30
FRAME = LocalTangentFrame(LAT0, LON0)      # x east, y north (metres)


def to_local(lon, lat):
    lon, lat = np.broadcast_arrays(np.asarray(lon, float), np.asarray(lat, float))
    ne = [FRAME.to_ne(la, lo) for la, lo in zip(lat.ravel(), lon.ravel())]
    e = np.array([p[1] for p in ne]).reshape(lat.shape)
    n = np.array([p[0] for p in ne]).reshape(lat.shape)
    return e, n


def to_lonlat(x, y):
    lat, lon = FRAME.to_latlon(float(y), float(x))
    return lon, lat


def lonlat(x, y):
    return to_lonlat(x, y)


S = Boundary([[0.0, 0.0], [200.0, 0.0]])
R = Region([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]], [[0.0, 0.0], [200.0, 0.0]])


def _world(boat_xs, *, eps_m, gps_noise_m=0.0, knows="true", go="immediate", t_max_s=math.inf, tmp=None,
           attacker="straight", start=(60.0, 100.0), team_ports=False, **kw):
    boats = [BoatSpec(f"b{i + 1}", i + 1, 0, *lonlat(x, 0.0), gps_lock_s=0.0, gps_noise_m=gps_noise_m,
                      team_port=0 if team_ports else None) for i, x in enumerate(boat_xs)]
    intr = IntruderSetup(specs=[IntruderSpec(503000001, lonlat(*start), attacker)], region=R, boundary=S,
                         to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=eps_m,
                         knows=knows)
    return WorldConfig(boats=boats, speedup=20.0, intruders=intr, intruder_go=go, t_max_s=t_max_s,
                       exit_when_done=False, results_path=None if tmp is None else tmp / "results.json",
                       trace_path=None if tmp is None else tmp / "trace.jsonl", **kw)




def _outcome(bw):
    return bw.call(lambda w: w.actor.results()[0] if w.actor.done else None)


def test_escape_is_judged_on_true_positions_not_the_noisy_reports(tmp_path):
    """One boat at s = 50 m; the straight attacker runs to the worst point (the far end of S). GPS noise
    of 30 m garbles what the boat reports; the miss is still |s_cross - c_true|."""
    with BackgroundWorld(_world([50.0], eps_m=5.0, gps_noise_m=30.0, tmp=tmp_path)) as bw:
        rec = _wait(lambda: _outcome(bw), 30, "an outcome")
        c_true = bw.call(lambda w: float(S.arclength_of(np.column_stack(to_local(*w.true_positions()["b1"])))[0]))
        reported = bw.call(lambda w: w.autopilots["b1"].reported_latlon())
    assert rec["outcome"] == "escaped" and rec["nearest_boat"] == "b1"
    assert rec["s_cross_m"] == pytest.approx(200.0, abs=0.5)        # worst point: the far end
    assert rec["miss_m"] == pytest.approx(abs(rec["s_cross_m"] - c_true), abs=1e-9)
    assert c_true == pytest.approx(50.0, abs=1e-6)
    rep_x, rep_y = to_local(reported[1], reported[0])
    # the report is off (P(error < 0.5 m) ~ 1e-4 at sigma 30 m); the judge is not
    assert math.hypot(float(rep_x) - 50.0, float(rep_y)) > 0.5
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["intruders"][0]["outcome"] == "escaped"
    assert set(results) >= {"intruders", "radio", "boats", "harness"}
    # the harness figures (no setpoints were sent here: no delay to grow; steps within the clock's cap,
    # max(0.25, 0.05 x speedup) = 1 s at 20x)
    h = results["harness"]
    assert h["speedup"] == 20.0 and h["setpoint_delay_growth_s"] == 0 and h["clock_lag_s"] >= 0
    assert 0 < h["step_max_s"] <= 1.0
    trace = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert len(trace) >= 3 and set(trace[-1]) == {"t_s", "boats", "intruders"}
    lon, lat, vn, ve, mode, armed = trace[-1]["boats"]["b1"]
    assert (mode, armed) == ("MANUAL", False)
    assert "503000001" in trace[-1]["intruders"]


def test_interception_when_a_boat_covers_every_point_within_eps():
    """Boats at 50 and 150 with eps 50: wherever the intruder crosses, a boat is within eps."""
    with BackgroundWorld(_world([50.0, 150.0], eps_m=50.0)) as bw:
        rec = _wait(lambda: _outcome(bw), 30, "an outcome")
    assert rec["outcome"] == "intercepted" and rec["miss_m"] <= 50.0
    assert rec["t_cross_s"] > 5.0          # ~100 m or more at 10 m/s


def test_timeout_outcome_and_engaged_wait():
    """With go = engaged and nobody engaging, the intruders wait (max 3 s) then run; t_max decides."""
    cfg = _world([50.0], eps_m=5.0, go="engaged", t_max_s=2.0, start=(100.0, 140.0))
    cfg.intruder_wait_max_s = 3.0
    with BackgroundWorld(cfg) as bw:
        rec = _wait(lambda: _outcome(bw), 30, "an outcome")
        x = bw.call(lambda w: w.actor.intruders[0].x.copy())
    assert rec["outcome"] == "timeout" and rec["miss_m"] is None
    assert math.hypot(x[0] - 100.0, x[1] - 140.0) == pytest.approx(20.0, abs=0.6)   # 2 s at 10 m/s, no more


def test_ais_on_the_radio_and_the_radio_heard_picture():
    """A daemon on b1's team link hears AIS_VESSEL from 250/1 at 2 Hz; what it publishes is what an
    adaptive intruder sees."""
    cfg = _world([50.0], eps_m=5.0, knows="radio", go="engaged", team_ports=True)
    cfg.intruder_wait_max_s = 1e9
    with BackgroundWorld(cfg) as bw:
        port = bw.team_port("b1")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.1)
        daemon = Codec(1, 191)
        try:
            fake_lon, fake_lat = lonlat(123.0, 5.0)
            pos = ml.MAVLink_global_position_int_message(0, int(round(fake_lat * 1e7)), int(round(fake_lon * 1e7)),
                                                         0, 0, 0, 0, 0, 0)
            sock.sendto(daemon.encode(pos), ("127.0.0.1", port))
            ais, t_end = [], time.monotonic() + 20
            t0 = bw.call(lambda w: w.clock.now_s())
            t_sim = t0
            while t_sim < t0 + 10.0 and time.monotonic() < t_end:
                try:
                    data, _ = sock.recvfrom(4096)
                    ais += [m for m in daemon.decode(data) if m.get_type() == "AIS_VESSEL"]
                except socket.timeout:
                    pass
                t_sim = bw.call(lambda w: w.clock.now_s())
            heard = bw.call(lambda w: dict(w.actor.heard))
        finally:
            sock.close()
    m = ais[-1]
    assert (m.get_srcSystem(), m.get_srcComponent(), m.MMSI) == (250, 1, 503000001)
    lon, lat = lonlat(60.0, 100.0)
    assert m.lat == pytest.approx(lat * 1e7, abs=2) and m.lon == pytest.approx(lon * 1e7, abs=2)
    rate_hz = len(ais) / (t_sim - t0)
    assert 1.7 < rate_hz < 2.3, f"{len(ais)} AIS_VESSEL in {t_sim - t0:.2f} s simulated"
    assert heard["b1"][:2] == pytest.approx((fake_lon, fake_lat), abs=1e-7)


def test_autopilot_link_cut_window():
    """During the cut nothing gets through in either direction; before and after it does. Send times are
    read from GLOBAL_POSITION_INT.time_boot_ms (simulated), not from when the test got round to reading."""
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, LON0, LAT0, gps_lock_s=0.0, link_cuts=((2.0, 4.0),))],
                      speedup=10.0)
    with BackgroundWorld(cfg) as bw:
        port = bw.autopilot_port("b1")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.02)
        gcs = Codec(255, 190)
        sent_at = []
        heard_at = []
        try:
            t_end = time.monotonic() + 15
            while time.monotonic() < t_end:
                t = bw.call(lambda w: w.clock.now_s())
                if t > 6.0:
                    break
                sock.sendto(gcs.encode(ml.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
                sent_at.append(t)
                try:
                    # drain what came, but for at most 0.2 s wall: a stream that never pauses for the
                    # 20 ms socket timeout (a slow host, a fast world) must not keep the test here
                    t_drain = time.monotonic() + 0.2
                    while time.monotonic() < t_drain:
                        data, _ = sock.recvfrom(4096)
                        heard_at += [m.time_boot_ms / 1000 for m in gcs.decode(data)
                                     if m.get_type() == "GLOBAL_POSITION_INT"]
                except socket.timeout:
                    pass
            dropped = bw.call(lambda w: w.endpoints["b1"].dropped_link_cut)
        finally:
            sock.close()
    during = [t for t in heard_at if 2.0 <= t < 4.0]
    assert not during, f"sent at {during[:5]} during the cut"
    assert any(t < 2.0 for t in heard_at) and any(t >= 4.0 for t in heard_at)
    assert dropped > 0 and any(2.0 < t < 4.0 for t in sent_at)


def test_several_intruders_each_get_an_outcome():
    """Two intruders from either side; the right one heads for the end of S at a corner of R (a step that
    grazes the end of S counts as reaching it)."""
    cfg = _world([50.0, 150.0], eps_m=60.0)
    s = cfg.intruders
    s.specs = [IntruderSpec(503000001 + k, lonlat(x, 120.0), "straight", seed=k) for k, x in enumerate((20.0, 180.0))]
    with BackgroundWorld(cfg) as bw:
        recs = _wait(lambda: bw.call(lambda w: w.actor.results() if w.actor.done else None), 30, "two outcomes")
    assert [r["mmsi"] for r in recs] == [503000001, 503000002]
    assert all(r["outcome"] == "intercepted" and r["miss_m"] <= 50.0 + 1e-6 for r in recs), recs
