"""The mock's fault-campaign knobs (docs/INTERFACES.md "Fault campaign"): windows relative to the
intruders' set-off, the AIS spoof (jump) and stale track, and the soak (respawning intruders until
--t-max). Loopback only, seeded, on the mock's own clock with a speedup; assertions on outcomes and on
simulated timestamps, never on wall-clock timings."""

import argparse
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sitl_mock.teamfile import load_mock
from mav_bridge.errors import ConfigError, UsageError
from sitl_mock.harness import BackgroundWorld
from sitl_mock.intruder import AisFaults, IntruderSpec
from sitl_mock.mav import Codec, mavlink2 as ml
from sitl_mock.radio import AfterGo, Partition, RadioRouter
from sitl_mock.world import BoatSpec, IntruderSetup, WorldConfig
from waiting import wait_for as _wait

ROOT = Path(__file__).resolve().parent.parent
from mock_site import DEMO  # noqa: E402
LAT0, LON0 = -33.85, 151.30
from mock_site import MMSI, R, S, demo_team_on_free_ports, to_local, to_lonlat  # noqa: E402


def _world(*, ais=None, link_cuts=(), delay_s=0.0, start=(60.0, 100.0), boat_x=60.0, speedup=10.0):
    boats = [BoatSpec("b1", 1, 0, *to_lonlat(boat_x, 0.0), gps_lock_s=0.0, link_cuts=link_cuts)]
    intr = IntruderSetup(specs=[IntruderSpec(MMSI, to_lonlat(*start), "straight")], region=R, boundary=S,
                         to_local=to_local, to_lonlat=to_lonlat, v_i_m_s=10.0, v_r_m_s=3.0, eps_m=5.0,
                         knows="true", ais=ais)
    return WorldConfig(boats=boats, speedup=speedup, intruders=intr, intruder_go="immediate",
                       intruder_delay_s=delay_s)




def _ais_probe(bw):
    """Listen on the radio hub as one more link: every AIS_VESSEL heard, with the simulated time and the
    intruder's TRUE local position at that instant (a clean link delivers synchronously on the world's loop)."""
    heard = []
    codec = Codec(255, 190)

    def install(w):
        def cb(data):
            for m in codec.decode(data):
                if m.get_type() == "AIS_VESSEL":
                    it = next(i for i in w.actor.intruders if i.spec.mmsi == m.MMSI)
                    x, y = to_local(m.lon / 1e7, m.lat / 1e7)
                    heard.append((w.clock.now_s(), m.MMSI, np.array([float(x), float(y)]), it.x.copy(), it.go_s))
        w.hub.attach("probe", cb)
    bw.call(install)
    return heard


# ---------------------------------------------------------------------------- relative windows
def test_router_partition_relative_to_the_go_is_inactive_until_the_go_is_known():
    """A partition 'intruder@+15-+20' cuts nothing before the world knows when the intruders set off,
    and then exactly [t_go + 15, t_go + 20)."""
    r = RadioRouter(["b1", "intruder"], partitions=(Partition([["intruder"]], AfterGo(15.0), AfterGo(20.0)),))
    assert [d for d, _ in r.route("intruder", 17.0)] == ["b1"]          # go unknown yet
    r.go_s = 30.0
    got = {t: [d for d, _ in r.route("intruder", t)] for t in (44.9, 45.0, 49.9, 50.0)}
    assert got == {44.9: ["b1"], 45.0: [], 49.9: [], 50.0: ["b1"]}
    assert r.stats["b1"].partitioned == 2


def test_relative_link_cut_drops_both_ways_only_from_t_go_plus_offset():
    """The intruders set off at t_go (3 s after the start); the cut 'b1@+2-+4' must silence the autopilot
    link both ways in [t_go + 2, t_go + 4) and nowhere else. Downlink: GLOBAL_POSITION_INT carries its
    simulated send time; uplink: the endpoint's drop counter, read with the simulated time. The partition
    'intruder@+2-+4' in the same run keeps the intruder's AIS off the rest of the radio in that window."""
    cfg = _world(link_cuts=((AfterGo(2.0), AfterGo(4.0)),), delay_s=3.0, speedup=5.0)   # the cut: 0.4 s wall
    cfg.partitions = (Partition([["intruder"]], AfterGo(2.0), AfterGo(4.0)),)
    with BackgroundWorld(cfg) as bw:
        heard = _ais_probe(bw)
        port = bw.autopilot_port("b1")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.01)
        gcs = Codec(255, 190)
        heard_at, drops = [], []
        try:
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end:
                t, go, dropped = bw.call(lambda w: (w.clock.now_s(), w._go_at_s, w.endpoints["b1"].dropped_link_cut))
                drops.append((t, dropped))
                if go is not None and t > go + 6.0:
                    break
                sock.sendto(gcs.encode(ml.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
                try:
                    t_drain = time.monotonic() + 0.2         # a stream that never pauses cannot hold us
                    while time.monotonic() < t_drain:
                        data, _ = sock.recvfrom(4096)
                        heard_at += [m.time_boot_ms / 1000 for m in gcs.decode(data)
                                     if m.get_type() == "GLOBAL_POSITION_INT"]
                except socket.timeout:
                    pass
            res = bw.call(lambda w: w.results())
        finally:
            sock.close()
    go = res["t_go_s"]
    assert go is not None and go >= 3.0
    a, b = go + 2.0, go + 4.0
    assert res["windows"]["link_cut"]["b1"] == [[pytest.approx(a, abs=1e-3), pytest.approx(b, abs=1e-3)]]
    assert not [t for t in heard_at if a + 1e-3 <= t < b - 1e-3], "telemetry got out during the cut"
    assert any(t < a for t in heard_at) and any(t >= b for t in heard_at)
    assert any(t >= b + 0.5 for t in heard_at)
    # uplink: nothing dropped before the window, something during it, nothing more after it
    before = max(d for t, d in drops if t < a - 0.5)
    after = [d for t, d in drops if t >= b + 0.5]
    assert before == 0 and after and after[0] > 0 and after[-1] == after[0]
    assert res["boats"]["b1"]["link_cut_dropped"] == after[-1]
    # the relative partition: AIS reaches the other links before and after the window, never in it
    ais_t = [t for t, *_ in heard]
    assert any(t < a for t in ais_t) and any(t >= b for t in ais_t)
    # the probe stamps a message when it runs, a little after the router decided on it (at 5x a couple
    # of ms of wall time is ~10 ms simulated: CI saw one routed before a stamped at a + 0.011)
    assert not [t for t in ais_t if a + 0.05 <= t < b]
    assert res["radio"]["probe"]["partitioned"] >= 3
    assert res["windows"]["partition"] == [{"groups": [["intruder"]], "start_s": pytest.approx(a, abs=1e-3),
                                            "end_s": pytest.approx(b, abs=1e-3)}]


# ---------------------------------------------------------------------------- AIS faults
def test_ais_jump_is_jump_m_off_the_truth_in_its_window_only_and_truth_is_unchanged():
    """From t_go + 2 s for 3 s, the AIS position is 50 m from the TRUE one, perpendicular to S and away from
    it (+y here); before and after it is the TRUE position. The intruder's TRUE track is a straight run
    (the straight attacker), so the spoof did not move it; the outcome is judged as usual."""
    with BackgroundWorld(_world(ais=AisFaults(jump_at_s=2.0, jump_m=50.0, jump_duration_s=3.0))) as bw:
        heard = _ais_probe(bw)
        rec = _wait(lambda: bw.call(lambda w: w.actor.results()[0] if w.actor.done else None), 30, "an outcome")
    mine = [h for h in heard if h[1] == MMSI and h[4] is not None]
    inside = [(a - x) for t, _, a, x, go in mine if 2.0 <= t - go < 5.0]
    outside = [(a - x) for t, _, a, x, go in mine if not 2.0 <= t - go < 5.0]
    assert len(inside) >= 4 and len(outside) >= 4          # AIS at 2 Hz
    for d in inside:
        assert np.hypot(*d) == pytest.approx(50.0, abs=0.05)
        assert d[1] == pytest.approx(50.0, abs=0.05)        # away from S (S is y = 0, R above it)
    assert max(np.hypot(*d) for d in outside) < 0.05
    # TRUE motion unchanged: the same crossing, at the same time after the set-off, as without the spoof
    with BackgroundWorld(_world()) as bw:
        ref = _wait(lambda: bw.call(lambda w: w.actor.results()[0] if w.actor.done else None), 30, "an outcome")
    assert rec["outcome"] == ref["outcome"] and rec["outcome"] in ("intercepted", "escaped")
    assert rec["s_cross_m"] == pytest.approx(ref["s_cross_m"], abs=1e-6)
    assert rec["t_cross_s"] - rec["t_go_s"] == pytest.approx(ref["t_cross_s"] - ref["t_go_s"], abs=2e-3)
    assert ref["ais_faults"] == []
    [jump] = rec["ais_faults"]
    go = rec["t_go_s"]
    assert jump["fault"] == "jump" and jump["jump_m"] == 50.0 and jump["reports"] == len(inside)
    assert (jump["start_s"], jump["end_s"]) == (pytest.approx(go + 2.0, abs=2e-3), pytest.approx(go + 5.0, abs=2e-3))
    assert jump["bearing_deg"] == pytest.approx(0.0, abs=0.1)     # north


def test_ais_stale_stops_the_broadcast_and_the_outcome_is_still_decided():
    """From t_go + 2 s no AIS_VESSEL for the intruder; it keeps going and reaches S (TRUE positions)."""
    with BackgroundWorld(_world(ais=AisFaults(stale_at_s=2.0))) as bw:
        heard = _ais_probe(bw)
        rec = _wait(lambda: bw.call(lambda w: w.actor.results()[0] if w.actor.done else None), 30, "an outcome")
    go = rec["t_go_s"]
    times = [t for t, mmsi, *_ in heard if mmsi == MMSI]
    assert any(go <= t < go + 2.0 for t in times)
    assert not [t for t in times if t >= go + 2.0 - 1e-9]
    assert rec["outcome"] in ("intercepted", "escaped") and rec["t_cross_s"] > go + 2.0
    assert rec["s_cross_m"] is not None and 0.0 <= rec["s_cross_m"] <= 200.0
    assert rec["ais_faults"] == [{"fault": "stale", "start_s": pytest.approx(go + 2.0, abs=2e-3)}]
    # every AIS before the go and in its first 2 s (2 Hz; the probe joined the hub a moment after the start)
    assert len(times) <= rec["ais_sent"] <= (go + 2.0) / 0.5 + 1


# ---------------------------------------------------------------------------- the CLI
@pytest.fixture
def team(tmp_path):
    return demo_team_on_free_ports(tmp_path)[0]


def _build(team, faults_text, *argv, tmp):
    from mav_bridge.config import load_team
    from sitl_mock.cli import add_arguments, build_world_config, load_faults

    faults = None
    if faults_text is not None:
        faults = tmp / "faults.toml"
        faults.write_text(faults_text)
    parser = argparse.ArgumentParser()
    add_arguments(parser, "mock")
    args = parser.parse_args([str(team), *(["--faults", str(faults)] if faults else []), *argv])
    return build_world_config(load_team(team), args, load_faults(faults))


def test_cli_relative_windows_from_flags_and_faults_file(team, tmp_path):
    cfg = _build(team, '[[link_cut]]\nboat = "b1"\nstart_s = "+15"\nend_s = 40\n'
                       '[[partition]]\ngroups = [["intruder"]]\nstart_s = "+1"\nend_s = "+2.5"\n'
                       '[radio.link.b3]\nloss = 0.5\nstart_s = "+60"\n',
                 "--link-cut", "b2@+15-+20", "--partition", "intruder@+15-", tmp=tmp_path)
    boats = {b.id: b for b in cfg.boats}
    assert boats["b1"].link_cuts == ((AfterGo(15.0), 40.0),)
    assert boats["b2"].link_cuts == ((AfterGo(15.0), AfterGo(20.0)),)
    assert [(p.start_s, p.end_s) for p in cfg.partitions] == [(AfterGo(1.0), AfterGo(2.5)), (AfterGo(15.0), math.inf)]
    assert cfg.radio_links["b3"].start_s == AfterGo(60.0) and cfg.radio_links["b3"].loss == 0.5


@pytest.mark.parametrize("text,argv,needle", [
    ('[[link_cut]]\nboat = "b1"\nstart_s = "soon"\n', (), "link_cut[0].start_s"),
    ('[[partition]]\ngroups = [["b1"]]\nstart_s = "+20"\nend_s = "+10"\n', (), "partition[0].end_s"),
    ('[ais]\njump_m = -5\n', (), "ais.jump_m"),
    ('[ais]\nspoof = true\n', (), "ais.spoof"),
    ('[soak]\nrespawn = true\ndelay_s = [5, 1]\n', (), "soak.delay_s"),
    ('[soak]\nrespawn = true\nmin_distance_m = 5000\n', (), "soak.min_distance_m"),
    ('[soak]\ndelay_s = [1, 2]\n', (), "soak.delay_s"),
    (None, ("--link-cut", "b1@+5-+1"), "T0 <= T1"),
    (None, ("--link-cut", "b1@+x-"), "simulated seconds"),
])
def test_cli_rejects_bad_fault_knobs_naming_the_key(team, tmp_path, text, argv, needle):
    with pytest.raises((ConfigError, UsageError)) as exc:
        _build(team, text, *argv, tmp=tmp_path)
    assert needle in str(exc.value)


def test_documented_fault_campaign_example_loads(team, tmp_path):
    """The [ais] / [soak] example in docs/INTERFACES.md ("Fault campaign") is valid and means what it says."""
    doc = (ROOT / "docs" / "INTERFACES.md").read_text()
    section = doc[doc.index("## Fault campaign"):]
    example = section[section.index("```toml") + len("```toml"):]
    example = example[:example.index("```")]
    example = example.replace("min_distance_m = 300.0", "min_distance_m = 50.0")   # the demo site is small
    cfg = _build(team, example, tmp=tmp_path)
    ais, soak = cfg.intruders.ais, cfg.intruders.respawn
    assert (ais.jump_at_s, ais.jump_m, ais.jump_duration_s, ais.stale_at_s) == (20.0, 400.0, 1.0, 30.0)
    assert soak.delay_s == (10.0, 60.0) and soak.min_distance_m == 50.0


def test_soak_respawns_until_t_max_and_exits_zero(team, tmp_path):
    """`usv-intercept mock --exit-when-done --t-max 150` with [soak] respawn at 100x: no daemons (the boats
    sit at their start), intruders set off at once; at least two intruders get a decided outcome, every
    respawned one starts in the water at least min_distance_m from S with the next MMSI, the world exits 0
    at t_max with every intruder's outcome in results.json, and the trace follows the changing set."""
    from mav_bridge.config import load_team

    faults = tmp_path / "soak.toml"
    faults.write_text('intruder_go = "immediate"\ngps_lock_s = 0.0\n'
                      '[soak]\nrespawn = true\ndelay_s = [1.0, 3.0]\nmin_distance_m = 50.0\n')
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "lab", "mock", str(team), "--faults", str(faults),
                        "--speedup", "100", "--seed", "3", "--exit-when-done", "--t-max", "150",
                        "--results", str(out / "results.json"), "--trace", str(out / "trace.jsonl")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads((out / "results.json").read_text())
    recs = res["intruders"]
    decided = [r for r in recs if r["outcome"] in ("intercepted", "escaped")]
    assert len(decided) >= 2, [r["outcome"] for r in recs]
    assert all(r["outcome"] is not None for r in recs)                    # undecided at t_max: timeout
    assert [r["mmsi"] for r in recs] == list(range(503000001, 503000001 + len(recs)))
    go = res["t_go_s"]
    assert res["t_s"] >= go + 150.0 - 1e-6
    assert all(r["t_cross_s"] <= go + 150.0 + 1e-6 for r in decided)
    site = load_team(team).site
    for prev, r in zip(recs, recs[1:]):            # each one appears when its predecessor is decided
        assert prev["outcome"] in ("intercepted", "escaped")
        assert r["t_spawn_s"] == pytest.approx(prev["t_cross_s"], abs=1e-3)
        assert 1.0 - 1e-3 <= r["t_go_s"] - r["t_spawn_s"] <= 3.0 + 1e-3
        x, y = site.to_local(r["start_lon_deg"], r["start_lat_deg"])
        _, d = site.boundary.project([[float(x), float(y)]])
        assert float(d[0]) >= 50.0 - 0.01 and bool(site.contains_lonlat(r["start_lon_deg"], r["start_lat_deg"]))
    trace = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    sets = [frozenset(rec["intruders"]) for rec in trace]
    assert str(recs[1]["mmsi"]) in set().union(*sets)
    assert any(str(recs[0]["mmsi"]) not in s and str(recs[1]["mmsi"]) in s for s in sets)
    assert "appears at" in p.stderr


def test_team_file_mock_faults_key_is_resolved_checked_and_used_by_the_mock(team, tmp_path):
    """[mock] faults = "faults.toml" (relative to the team file): load_mock gives the absolute path, a missing
    file is a ConfigError naming mock.faults, and `usv-intercept mock` without --faults uses it (its [ais]
    stale_at_s = 0 shows in results.json)."""
    from mav_bridge.config import load_team

    text = team.read_text().replace("[mock]\n", '[mock]\nfaults = "knobs/faults.toml"\n')
    team.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_mock(load_team(team))
    assert "mock.faults" in str(exc.value) and "knobs/faults.toml" in str(exc.value)
    (tmp_path / "knobs").mkdir()
    (tmp_path / "knobs" / "faults.toml").write_text('intruder_go = "immediate"\ngps_lock_s = 0.0\n'
                                                    '[ais]\nstale_at_s = 0.0\n')
    assert load_mock(load_team(team)).faults == (tmp_path / "knobs" / "faults.toml").resolve()
    assert load_mock(load_team(DEMO / "team.toml")).faults is None
    res = tmp_path / "results.json"
    p = subprocess.run([sys.executable, "-m", "lab", "mock", str(team), "--speedup", "50",
                        "--exit-when-done", "--t-max", "3", "--results", str(res)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    [rec] = json.loads(res.read_text())["intruders"]
    assert [f["fault"] for f in rec["ais_faults"]] == ["stale"] and rec["outcome"] == "timeout"
