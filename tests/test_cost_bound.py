"""Issue 17: every decide call has a cost bound, counted, not timed.

- The loader refuses, with one line naming the setting and what to change, every combination whose
  decide step does more work than fits the real-time budget (mav_bridge.config.realtime): one case each.
- On the worst combination each shipped site accepts (v_r above v_i, the paper law with
  allow_nonconvex, the most boats, more than 3 live tracks, the telemetry margin on every call) a
  decide call does at most the work ``decide_work`` counts: segments tested in R, (piece, side end)
  pairs, shortest-path targets. The dense 20,001-sample margin it replaced did 20,001 targets.
- The exact non-convex margin against the dense oracle (tests/margin_oracle.py) on a few cases, within
  its stated error.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import guidance._kernels as kernels
import guidance.margin as margin
from guidance.geometry import Region
from lab.cli import main
from margin_oracle import brute, danger
from mav_bridge.config import load_team
from mav_bridge.config.realtime import (MAX_ANSWERED_TRACKS, MAX_BOATS, MAX_PIECE_ELEMENTS, MAX_PLAN_ELEMENTS,
                                        MAX_VISIBILITY_TESTS, SETPOINT_TESTS, decide_work)
from mav_bridge.daemon.decision import MAX_ANSWERED_TRACKS as DAEMON_MAX_TRACKS
from mav_bridge.daemon.decision import Fix, Inputs, Track, decide
from mav_bridge.daemon.settings import decision_config
from mav_bridge.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
LON0, LAT0 = 150.9, -34.4


def _lonlat(x_m, y_m):
    return [LON0 + x_m / (111_320.0 * math.cos(math.radians(LAT0))), LAT0 + y_m / 110_574.0]


def _boats(n: int) -> str:
    return "".join(f'\n[[boat]]\nid = "u{i}"\nsysid = {i}\nautopilot = "udpout:127.0.0.1:{20000 + i}"\n'
                   f'team_link = "udpout:127.0.0.1:{21000 + i}"\n' for i in range(1, n + 1))


def _team(folder: Path, *, geojson: str, v_i: float, v_r: float, law: str, n: int, eps: float = 15.0) -> Path:
    extra = "allow_nonconvex = true\n" if law == "paper" else ""
    text = (f'[site]\ngeojson = "{geojson}"\n\n[threat]\nv_i_m_s = {v_i}\neps_m = {eps}\n\n'
            f'[team]\nv_r_m_s = {v_r}\nlaw = "{law}"\n{extra}' + _boats(n))
    path = folder / "team.toml"
    path.write_text(text)
    return path


def _comb_site(folder: Path, teeth: int) -> str:
    """A 1 km harbour front S under a pier-lined quay: ``teeth`` piers hang from the far shore into R."""
    ring = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 600.0)]
    for i in range(teeth):
        x0 = 1000.0 - (i + 0.5) * 1000.0 / teeth
        ring += [(x0 + 5.0, 600.0), (x0 + 5.0, 350.0), (x0 - 5.0, 350.0), (x0 - 5.0, 600.0)]
    ring += [(0.0, 600.0), (0.0, 0.0)]
    coords = ",".join(f"[{lo:.9f},{la:.9f}]" for lo, la in (_lonlat(x, y) for x, y in ring))
    s = ",".join(f"[{lo:.9f},{la:.9f}]" for lo, la in (_lonlat(0.0, 0.0), _lonlat(1000.0, 0.0)))
    (folder / "site.geojson").write_text(
        '{"type": "FeatureCollection", "features": ['
        f'{{"type": "Feature", "properties": {{"role": "water"}}, "geometry": {{"type": "Polygon", "coordinates": [[{coords}]]}}}},'
        f'{{"type": "Feature", "properties": {{"role": "guarded"}}, "geometry": {{"type": "LineString", "coordinates": [{s}]}}}}'
        ']}')
    return "site.geojson"


def _refusal(path: Path, capsys) -> str:
    """The loader's message, and the CLI's: one line, exit 2."""
    with pytest.raises(ConfigError) as err:
        load_team(path)
    assert main(["site", "show", str(path)]) == 2
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1, out.err
    return str(err.value)


# -- the refusals, one per combination -------------------------------------------------------
def test_refused_too_many_boats(tmp_path, capsys):
    geo = str(ROOT / "configs" / "sydney-heads" / "site.geojson")
    msg = _refusal(_team(tmp_path, geojson=geo, v_i=15.0, v_r=10.0, law="paper", n=MAX_BOATS + 1), capsys)
    assert "boat" in msg and f"{MAX_BOATS + 1} boats cannot be served in real time" in msg
    assert f"use at most {MAX_BOATS} [[boat]] tables" in msg


def test_refused_certified_plan_for_too_many_boats(tmp_path, capsys):
    """The certified law's several-intruder plan prices 3 n * n (n + 1) / 2 combinations: 31 boats is over."""
    geo = str(ROOT / "configs" / "sydney-heads" / "site.geojson")
    msg = _refusal(_team(tmp_path, geojson=geo, v_i=15.0, v_r=10.0, law="certified", n=31), capsys)
    assert "boat: 31 boats with law \"certified\" cannot be served in real time" in msg
    assert "46,128" in msg and f"{MAX_PLAN_ELEMENTS:,}" in msg
    assert "use at most 30 [[boat]] tables" in msg and "law = \"paper\"" in msg
    # the same team at 30 boats, and the paper law at 31, are accepted
    load_team(_team(tmp_path, geojson=geo, v_i=15.0, v_r=10.0, law="certified", n=30))
    load_team(_team(tmp_path, geojson=geo, v_i=15.0, v_r=10.0, law="paper", n=31))


def test_refused_intricate_water_region(tmp_path, capsys):
    """45 piers: the paper law's 3 tracks and the margin test 4 x (m + (W + 1) E) + 16 segments > 1000."""
    geo = _comb_site(tmp_path, 45)
    msg = _refusal(_team(tmp_path, geojson=geo, v_i=12.0, v_r=13.0, law="paper", n=3), capsys)
    assert "site.geojson: the water region of site.geojson is too intricate for real time" in msg
    assert "law \"paper\", 3 intruders) tests up to 1,116 segments in R" in msg
    assert "simplify the water polygon" in msg and "law = \"certified\"" not in msg   # it does not fit either
    load_team(_team(tmp_path, geojson=_comb_site(tmp_path, 40), v_i=12.0, v_r=13.0, law="paper", n=3))


def test_refused_too_many_boats_for_the_pieces(tmp_path, capsys):
    """20 piers: the visibility tests fit, but 50 boats' side ends against every piece do not."""
    geo = _comb_site(tmp_path, 20)
    path = _team(tmp_path, geojson=geo, v_i=12.0, v_r=13.0, law="paper", n=50)
    msg = _refusal(path, capsys)
    assert "boat: 50 boats on the water region of site.geojson cannot be served in real time" in msg
    assert f"more than the {MAX_PIECE_ELEMENTS:,}" in msg and "use at most" in msg
    n_max = int(msg.split("use at most ")[1].split(" ")[0])
    load_team(_team(tmp_path, geojson=geo, v_i=12.0, v_r=13.0, law="paper", n=n_max))


def test_shipped_sites_and_their_fast_variants_are_accepted(tmp_path):
    """v_r above v_i, the paper law with 50 boats and the certified law with 30 stay accepted."""
    for site in ("sydney-heads", "harbour-breakwater"):
        src = load_team(ROOT / "configs" / site)
        geo = str(src.site.geojson_path)
        for law, n in (("paper", 50), ("certified", 30)):
            load_team(_team(tmp_path, geojson=geo, v_i=src.threat.v_i_m_s, v_r=13 / 12 * src.threat.v_i_m_s,
                            law=law, n=n))


# -- the cost bound, counted --------------------------------------------------------------------
class _Counter:
    """Counts, during decide calls only, the segments tested in R, the shortest-path targets and the
    (piece, point) pairs evaluated."""

    def __init__(self, monkeypatch):
        self.segments = self.path_targets = self.piece_elements = 0
        seg, paths, pieces = Region.segments_inside, Region.path_lengths, kernels.alpha_pieces

        def segments_inside(region, a, b):
            self.segments += max(np.asarray(a).reshape(-1, 2).shape[0], np.asarray(b).reshape(-1, 2).shape[0])
            return seg(region, a, b)

        def path_lengths(region, X, targets):
            self.path_targets += np.asarray(targets).size // 2
            return paths(region, X, targets)

        def alpha_pieces(region, pc, s_m):
            self.piece_elements += pc.lo_m.size * np.asarray(s_m).shape[-1]
            return pieces(region, pc, s_m)

        monkeypatch.setattr(Region, "segments_inside", segments_inside)
        monkeypatch.setattr(Region, "path_lengths", path_lengths)
        monkeypatch.setattr(kernels, "alpha_pieces", alpha_pieces)
        monkeypatch.setattr(margin, "alpha_pieces", alpha_pieces)

    def reset(self):
        self.segments = self.path_targets = self.piece_elements = 0


def _worst_calls(team, counter, ticks: int, tracks: int = 5, seed: int = 0, moving: bool = True):
    """``ticks`` decide calls (each with the telemetry margin), every boat fresh, ``tracks`` intruders at
    seeded points of R (new points every call if ``moving``); yields (decision, segments, path targets,
    piece elements) per call."""
    site = team.site
    region = site.region
    cfg = decision_config(team, team.boats[0])
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = region.polygon.bounds
    pts = rng.uniform([minx, miny], [maxx, maxy], (400, 2))
    pts = pts[region.contains(pts)]
    lon, lat = site.lonlat_at(site.static_barrier_s(team.n))
    state = None
    for t in range(ticks):
        now = 100.0 + 0.1 * t
        fixes = {i + 1: Fix(float(lon[i]), float(lat[i]), 0.0, 0.0, now) for i in range(team.n)}
        tr = {}
        for j in range(tracks):
            x, y = pts[((t if moving else 0) * tracks + j) % len(pts)]
            tlon, tlat = site.to_lonlat(x, y)
            tr[503000001 + j] = Track(503000001 + j, float(tlon), float(tlat), 3.0, -4.0, now)
        own = fixes.pop(1)
        counter.reset()
        d = decide(cfg, Inputs(now, own, fixes, tr, want_margin=True), state)
        state = d.state
        yield d, counter.segments, counter.path_targets, counter.piece_elements


@pytest.mark.parametrize("site, law, n", [("harbour-breakwater", "paper", 50), ("harbour-breakwater", "certified", 30),
                                          ("sydney-heads", "paper", 50), ("sydney-heads", "certified", 30)])
def test_decide_work_is_bounded_on_the_worst_accepted_combination(site, law, n, tmp_path, monkeypatch):
    src = load_team(ROOT / "configs" / site)
    team = load_team(_team(tmp_path, geojson=str(src.site.geojson_path), v_i=src.threat.v_i_m_s,
                           v_r=13 / 12 * src.threat.v_i_m_s, law=law, n=n))
    work = decide_work(team.site.region, law, n)
    counter = _Counter(monkeypatch)
    seen = []
    for d, segments, targets, elements in _worst_calls(team, counter, ticks=5):
        assert d.command.posture == "intercept" and math.isfinite(d.command.margin_m)
        assert len(d.state.left_out) == 5 - MAX_ANSWERED_TRACKS
        assert segments <= work["visibility_tests"], (segments, work)
        assert elements <= work["piece_elements"], (elements, work)
        assert targets <= 4 * MAX_ANSWERED_TRACKS, targets         # threat points: P1 and P2 per track
        seen.append((segments, targets, elements))
    print(site, law, n, "per call (segments, path targets, piece elements):", max(seen), "bound", work)
    if team.site.is_convex:
        assert max(s for s, _, _ in seen) <= SETPOINT_TESTS and max(e for _, _, e in seen) == 0
    else:
        assert max(e for _, _, e in seen) > 0                      # the pieces did the margin
    assert DAEMON_MAX_TRACKS == MAX_ANSWERED_TRACKS


def test_more_than_three_tracks_answers_the_nearest_and_says_so(tmp_path, monkeypatch):
    src = load_team(ROOT / "configs" / "sydney-heads")
    team = load_team(_team(tmp_path, geojson=str(src.site.geojson_path), v_i=15.0, v_r=10.0, law="paper", n=5))
    calls = list(_worst_calls(team, _Counter(monkeypatch), ticks=3, tracks=5, moving=False))
    kinds = [[e.kind for e in d.events] for d, *_ in calls]
    assert "tracks_capped" in kinds[0] and "tracks_capped" not in kinds[1] + kinds[2]     # once, on the change
    first = calls[0][0]
    assert len(first.state.left_out) == 2 and calls[2][0].state.left_out == first.state.left_out
    text = next(e.text for e in first.events if e.kind == "tracks_capped")
    assert "answering the 3 nearest S" in text and all(str(m) in text for m in first.state.left_out)
    assert first.command.target_mmsi not in first.state.left_out


# -- the exact non-convex margin against the dense oracle -----------------------------------------
@pytest.mark.parametrize("k, n, seed", [(13 / 12, 3, 0), (13 / 12, 50, 1), (2.0, 5, 2), (8 / 12, 5, 3)])
def test_nonconvex_margin_within_its_stated_error_of_the_dense_oracle(k, n, seed):
    """harbour-breakwater (breakwater, island, headland): escape margin and side maxima within
    [brute, brute + sampling bound + margin_error_bound_m], the worst point's danger within the stated error."""
    region = load_team(ROOT / "configs" / "harbour-breakwater").site.region
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = region.polygon.bounds
    pts = rng.uniform([minx, miny], [maxx, maxy], (50, 2))
    x = pts[region.contains(pts)][0]
    c = np.sort(rng.uniform(0.0, region.boundary.length_m, n))
    w, s = margin.escape_margin(region, c, x, k, 1.0)
    m_minus, m_plus = margin.side_maxima(region, c, x, k, 1.0)
    w_b, sides_b, bound = brute(region, c, x, k, samples=4001)
    err = margin.margin_error_bound_m(region, k, 1.0)
    assert 0.0 < err < 0.1 * k                                       # 2 k (1e-9 L + 0.032 m)
    tol = 1e-9 * max(1.0, abs(w_b))
    assert w_b - tol <= w <= w_b + bound + err + tol, (w, w_b, bound, err)
    sides = np.ravel(np.column_stack([m_minus, m_plus]))
    assert np.all(sides >= sides_b - tol) and np.all(sides <= sides_b + bound + err + tol)
    assert w - err - tol <= danger(region, c, x, k, s) <= w + tol


def test_most_threatening_keeps_the_three_nearest_s_in_mmsi_order():
    from types import SimpleNamespace

    from mav_bridge.daemon.decision import PlacedTrack, most_threatening
    cfg = SimpleNamespace(region=Region([(0, 0), (100, 0), (100, 100), (0, 100)], [(0, 0), (100, 0)]))
    tracks = [PlacedTrack(m, None, np.array(xy, dtype=float))
              for m, xy in ((5, (10, 90)), (6, (50, 20)), (7, (20, 20)), (8, (80, 5)), (9, (30, 60)))]
    kept, left_out = most_threatening(cfg, tracks)
    assert [t.mmsi for t in kept] == [6, 7, 8] and left_out == (5, 9)
    assert most_threatening(cfg, tracks[:3]) == (tracks[:3], ())
