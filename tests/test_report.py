"""The demo report reads on its own (issue 16, point 5), from synthetic runs: no processes.

summary.md says what the certificate is, why runs escape when eps is below it, and
which certified runs are not within it (TRUE miss > certificate + (v_i + v_r) x
setpoint period) and why; map.png has the tracks along S, a complete legend and
boat colours apart from S's red; timeline.png names the ends of S, draws an eps
band and puts every run on one time axis. The figures are inspected as
matplotlib objects.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from lab import report
from mav_bridge.config import load_team

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "tests" / "data" / "demo-site"      # 3 boats, straight S of 199.7 m, v_r 3, v_i 4.2, eps 5


@pytest.fixture(scope="module")
def cfg():
    return load_team(SITE / "team.toml")


def _lonlat(site, xy):
    lon, lat = site.frame.to_lonlat(np.asarray(xy)[..., 0], np.asarray(xy)[..., 1])
    return np.column_stack([np.atleast_1d(lon), np.atleast_1d(lat)])


def _run(cfg, attack, law, miss_m, *, t_go_s=2.0):
    """A synthetic trace (boats on S's barrier points, 4 m into the water, the middle one
    drifting toward the intruder; an intruder running straight in to S at 20 % of L) and
    the mock's results for it."""
    site = cfg.site
    bd = site.boundary
    L = bd.length_m
    t = np.arange(0.0, 30.0, 0.5)
    tan = bd.tangent_at(L / 2)
    normal = report._water_side(site) * np.array([-tan[1], tan[0]])
    start = bd.point_at(0.2 * L) + 80.0 * normal
    cross = bd.point_at(0.2 * L)
    trace = []
    for tk in t:
        f = min(tk / t[-1], 1.0)
        s_b = (2 * np.arange(1, 4) - 1) * L / 6 - np.array([0.0, 20.0 * f, 0.0])
        boats = bd.point_at(s_b) + 4.0 * normal
        ll = _lonlat(site, boats)
        il = _lonlat(site, start + f * (cross - start))[0]
        trace.append({"t_s": float(tk),
                      "boats": {f"b{i + 1}": [*map(float, ll[i]), 0.0, 0.0, "GUIDED", True] for i in range(3)},
                      "intruders": {"503000001": [float(il[0]), float(il[1])]}})
    cl = _lonlat(site, cross)[0]
    results = {"intruders": [{"mmsi": 503000001, "outcome": "escaped", "miss_m": miss_m, "t_cross_s": float(t[-1]),
                              "s_cross_m": 0.2 * L, "lon_deg": float(cl[0]), "lat_deg": float(cl[1]),
                              "nearest_boat": "b1"}],
               "radio": {"b1": {"lost_uplink": 0, "lost_downlink": 0}}, "boats": {}}
    row = report.summarise_run(cfg, attack, law, results, trace, t_go_s=t_go_s)
    return row, trace


def _bound(cfg):
    """The certificate of a synthetic run (:func:`_run`): the team's dynamic certificate plus the
    formation error at t0."""
    return _run(cfg, "greedy", "certified", 0.0)[0]["certificate_dynamic_m"]


def test_within_certificate_is_miss_against_certificate_plus_one_setpoint_period(cfg):
    from mav_bridge.config import team_certificate

    cert = _bound(cfg)
    d = team_certificate(cfg)
    tol = report.certificate_tolerance_m(cfg)
    assert tol == pytest.approx((4.2 + 3.0) / 10.0)            # (v_i + v_r) x 0.1 s
    inside, _ = _run(cfg, "greedy", "certified", cert + 0.9 * tol)
    outside, _ = _run(cfg, "slide", "certified", cert + tol + 1.0)
    paper, _ = _run(cfg, "slide", "paper", cert + 50.0)
    assert inside["within_certificate"] is True and inside["certificate_tolerance_m"] == pytest.approx(tol)
    assert outside["within_certificate"] is False
    assert paper["within_certificate"] is None and paper["certificate_tolerance_m"] is None
    assert paper["certificate_dynamic_m"] is None
    # the run's bound: the dynamic certificate plus the formation error at t0 (here the boats sit on the
    # static barrier, so the error is k' |a(x0) - L/2|-ish and positive)
    assert inside["formation_error_t0_m"] > 0.0
    assert cert == pytest.approx(d.value_m + inside["formation_error_t0_m"])
    assert inside["certificate_kinematic_m"] == pytest.approx(d.kinematic_m) == pytest.approx(inside["certificate_m"])
    assert inside["gain"] == pytest.approx(d.gain)
    assert inside["certificate_kind"] == "kinematic"
    assert inside["formation_lag_at_crossing_m"] > 0.0 and paper["formation_lag_at_crossing_m"] is None
    json.dumps(inside)                                           # JSON-ready


def test_reading_says_what_the_certificate_is_and_why_runs_escape(cfg):
    from mav_bridge.config import team_certificate

    cert = _bound(cfg)
    d = team_certificate(cfg)
    rows = [_run(cfg, "greedy", "certified", cert)[0], _run(cfg, "greedy", "paper", cert + 3)[0]]
    text = "\n".join(report.reading(cfg, rows))
    for phrase in ("eps* = (1 - k) L / (2n)", f"= {d.kinematic_m:.1f} m", "in formation", "kinematic",
                   f"**dynamic certificate** for them is {d.value_m:.1f} m", f"k' = {d.gain:.3f}",
                   "1 m/s^2", "latency 0.3 s", "formation error",
                   "Why the runs 'escape'", "eps = 5 m is the operator's tolerance", "below the certificate",
                   "within the certificate", "is within it", "no certificate"):
        assert phrase in text, phrase
    assert "Not within" not in text


def test_reading_flags_a_run_outside_the_certificate_and_says_why(cfg):
    cert = _bound(cfg)
    bad, _ = _run(cfg, "slide", "certified", cert + 12.0)
    good, _ = _run(cfg, "greedy", "certified", cert - 1.0)
    lines = report.reading(cfg, [good, bad], notes=["comparison with the paper law skipped: refused"])
    text = "\n".join(lines)
    assert "**Not within the certificate** (1 of 2)" in text
    (item,) = [ln for ln in lines if ln.startswith("- slide / certified")]
    assert f"TRUE miss {cert + 12.0:.1f} m > {cert:.1f} + {report.certificate_tolerance_m(cfg):.1f} m" in item
    assert "v_r^2 / (2a)" in item and "(b1) was" in item and "from its place in the certified formation" in item
    assert not any(ln.startswith("- greedy") for ln in lines)
    assert "- comparison with the paper law skipped: refused" in lines


def test_report_files_and_summary_paragraph(cfg, tmp_path):
    cert = _bound(cfg)
    runs = [_run(cfg, "slide", "certified", cert + 10.0)]
    summary = report.write_report(tmp_path, cfg, SITE, 4.0, 12.3, runs, notes=["x skipped: why"])
    for name in ("summary.json", "summary.md", "map.png", "timeline.png"):
        assert (tmp_path / name).stat().st_size > 0
    md = (tmp_path / "summary.md").read_text()
    assert "## Reading" in md and "**NO**" in md and "Not within the certificate" in md
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["runs"][0]["within_certificate"] is False and on_disk["notes"] == ["x skipped: why"]
    assert summary["runs"][0]["certificate_tolerance_m"] == pytest.approx(0.72)


def _legend_texts(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def test_map_has_the_panel_along_s_a_complete_legend_and_boats_apart_from_s(cfg):
    runs = [_run(cfg, "greedy", "certified", 20.0), _run(cfg, "greedy", "paper", 25.0)]
    fig = report.figures(cfg, runs)["map.png"]
    axes = fig.get_axes()
    assert len(axes) == 4                                      # per run: the site, and the panel along S
    site_ax, along = axes[0], axes[1]
    legend = _legend_texts(along)
    for entry in ("water R", "guarded line S", "boat b1", "boat b2", "boat b3", "intruder track",
                  "boat start", "intruder start", "nearest boat at the crossing", "boat at the crossing (right panel)"):
        assert entry in legend, entry
    assert any(t.startswith("crossing (escaped, TRUE miss 20.0 m)") for t in legend)
    # the panel along S: P1 at 0 and P2 at L, the boats' tracks a few metres off S, not squeezed
    L = cfg.site.boundary.length_m
    labels = [t.get_text() for t in along.get_xticklabels()]
    assert labels[0].startswith("P1") and labels[-1] == f"P2  {L:.0f}"
    lo, hi = along.get_ylim()
    assert hi <= 200.0 and lo < 0.0 < hi                       # metres off S, not the site's extent
    boat_lines = [ln for ln in site_ax.get_lines() if ln.get_label().startswith("boat ")]
    s_red = to_rgb(report.S_COLOUR)
    colours = [to_rgb(ln.get_color()) for ln in boat_lines]
    assert len(set(colours)) == 3 and s_red not in colours
    for c in colours:                                           # not near any red either
        assert not (c[0] > 0.6 and c[1] < 0.35 and c[2] < 0.35), c


def test_timeline_names_the_ends_of_s_has_an_eps_band_and_one_time_axis(cfg):
    runs = [_run(cfg, "greedy", "certified", 20.0), _run(cfg, "slide", "certified", 25.0)]
    runs[1][1][:] = runs[1][1][:40]                            # the second run ends earlier
    fig = report.figures(cfg, runs)["timeline.png"]
    axes = fig.get_axes()
    assert len(axes) == 2
    assert axes[0].get_shared_x_axes().joined(axes[0], axes[1])
    assert axes[0].get_xlim() == axes[1].get_xlim()
    L = cfg.site.boundary.length_m
    for ax in axes:
        ticks = [t.get_text() for t in ax.get_yticklabels()]
        assert ticks[0] == "P1  0" and ticks[-1] == f"P2  {L:.0f}"
        assert "threat point a(x) +/- eps (5 m)" in _legend_texts(ax)
        (band,) = [c for c in ax.collections if "eps" in c.get_label()]
        ys = band.get_paths()[0].vertices[:, 1]
        assert ys.max() - ys.min() >= 2 * 5.0 - 1e-6
        assert "intruder sets off (t0)" in _legend_texts(ax)
    assert axes[-1].get_xlabel().startswith("simulated time (s)")


def test_runs_with_several_intruders_are_not_judged_against_the_one_intruder_certificate(cfg):
    row, trace = _run(cfg, "greedy", "certified", 90.0)
    results = {"intruders": [dict(row["intruders"][0]), dict(row["intruders"][0], mmsi=503000002, miss_m=95.0)]}
    two = report.summarise_run(cfg, "greedy", "certified", results, trace, t_go_s=2.0)
    assert two["within_certificate"] is None and two["certificate_tolerance_m"] is None
    text = "\n".join(report.reading(cfg, [two]))
    assert "sends 2 intruders at once" in text and "not judged" in text
    assert "Not within" not in text and "No certified run finished" not in text
