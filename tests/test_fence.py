"""The autopilot geofence made from the site (mav_bridge.fence) and the [fence] table.

Invariants (issue: fences from the site): the inclusion polygon lies inside R's outline shrunk by
the margin (it only ever errs inwards), each exclusion polygon covers its hole or keep-out area
grown by the margin (it only ever errs outwards), the vertices fit the autopilot's limit, and the
stated deviation bounds how far beyond the margin the fence edge lies.
"""

from __future__ import annotations

import pathlib
import shutil

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from mav_bridge.config import load_team
from mav_bridge.config.team import fence_config
from mav_bridge.errors import ConfigError
from mav_bridge.fence import (CMD_EXCLUSION, CMD_INCLUSION, FenceGeometryError, FenceItem, compare_items,
                              site_fence)

ROOT = pathlib.Path(__file__).resolve().parent.parent
SITES = [ROOT / "configs" / "sydney-heads", ROOT / "configs" / "harbour-breakwater",
         ROOT / "tests" / "data" / "demo-site", ROOT / "tests" / "data" / "two-intruders-site"]
_TEAMS = {}


def _team(folder):
    if folder not in _TEAMS:
        _TEAMS[folder] = load_team(folder)
    return _TEAMS[folder]


def _local(site, poly):
    x, y = site.frame.to_local(poly.lonlat()[:, 0], poly.lonlat()[:, 1])
    return Polygon(np.column_stack([x, y]))


def _check(site, fence):
    region = site.region.polygon
    outline = Polygon(region.exterior)
    inner = outline.buffer(-fence.margin_m, quad_segs=64)
    inc = _local(site, fence.polygons[0])
    assert fence.polygons[0].kind == "inclusion"
    assert outline.covers(inc)
    # inside R shrunk by the margin, to the 64-gon's chord error of that exact offset
    assert inc.difference(inner).area <= 1e-3 * max(fence.margin_m, 1e-3) * inc.length
    d = shapely.distance(region.exterior, shapely.points(np.asarray(inc.exterior.coords)))
    assert d.min() >= fence.margin_m * (1 - 2e-3) - 1e-9
    assert d.min() <= fence.margin_m + fence.deviation_m + 1e-6
    for p in fence.polygons[1:]:
        assert p.kind == "exclusion"
        ex = _local(site, p)
        assert ex.is_valid
    holes = [Polygon(h) for h in region.interiors]
    for h in holes:
        grown = h.buffer(fence.margin_m * (1 - 2e-3), quad_segs=64)
        assert any(_local(site, p).covers(grown) for p in fence.polygons[1:]), "a hole of R is not excluded"
    assert fence.n_vertices <= fence.max_vertices
    # the stated deviation is the measured one: the inclusion edge against the exact offset edge
    exact = outline.buffer(-fence.margin_m, quad_segs=16)
    exact = max(getattr(exact, "geoms", [exact]), key=lambda g: g.area)
    measured = shapely.hausdorff_distance(inc.exterior, exact.exterior, densify=0.1)
    assert measured <= fence.polygons[0].deviation_m * 1.05 + 0.01


@pytest.mark.parametrize("folder", SITES, ids=lambda p: p.name)
def test_shipped_sites_fence_errs_inwards_and_outwards(folder):
    site = _team(folder).site
    fence = site_fence(site, 0.5, 100)
    _check(site, fence)
    assert fence.deviation_m < 0.2          # the shipped limit needs almost no simplification
    assert len(fence.polygons) == 1 + len(site.region.polygon.interiors)
    items = fence.items()
    assert len(items) == fence.n_vertices
    for p, start in zip(fence.polygons, np.cumsum([0] + [q.n for q in fence.polygons])):
        cmd = CMD_INCLUSION if p.kind == "inclusion" else CMD_EXCLUSION
        assert all(it.command == cmd and it.vertex_count == p.n for it in items[start:start + p.n])


def test_harbour_fence_simplified_to_a_small_autopilot_limit_keeps_its_directions():
    site = _team(SITES[1]).site
    wide = site_fence(site, 1.0, 1000)
    tight = site_fence(site, 1.0, 15)
    assert tight.n_vertices <= 15 < wide.n_vertices
    assert tight.tolerance_m > wide.tolerance_m
    _check(site, tight)


@settings(max_examples=15, deadline=None)
@given(margin_m=st.floats(0.0, 30.0), max_vertices=st.integers(9, 200), which=st.sampled_from(range(len(SITES))))
def test_fence_invariants_hold_for_any_margin_and_limit(margin_m, max_vertices, which):
    site = _team(SITES[which]).site
    try:
        fence = site_fence(site, margin_m, max_vertices)
    except FenceGeometryError:
        return              # a limit too small for the polygons is refused, never bent
    _check(site, fence)


def test_too_few_vertices_is_refused_with_why():
    with pytest.raises(FenceGeometryError, match="max_vertices = 5"):
        site_fence(_team(SITES[1]).site, 0.5, 5)


def test_compare_items_names_what_differs():
    site = _team(SITES[0]).site
    want = site_fence(site, 0.5, 100).items()
    assert compare_items(want, list(want)) == []
    assert "holds 3 fence items" in compare_items(want, want[:3])[0]
    moved = list(want)
    moved[1] = FenceItem(want[1].command, want[1].vertex_count, want[1].lat_e7 + 90, want[1].lon_e7)
    [diff] = compare_items(want, moved, site.frame)
    assert diff.startswith("item 1: vertex") and "m off" in diff
    wrong = list(want)
    wrong[0] = FenceItem(CMD_EXCLUSION, want[0].vertex_count, want[0].lat_e7, want[0].lon_e7)
    assert "command 5002" in compare_items(want, wrong)[0]


def _site_with(tmp_path, text):
    folder = tmp_path / "site"
    shutil.copytree(SITES[0], folder)
    (folder / "team.toml").write_text((SITES[0] / "team.toml").read_text() + "\n" + text)
    return folder


def test_fence_table_is_read_and_checked(tmp_path):
    cfg = load_team(_site_with(tmp_path, '[fence]\nmargin_m = 0.8\naction = "rtl"\nmax_vertices = 50\n'))
    assert (cfg.fence.margin_m, cfg.fence.action, cfg.fence.max_vertices, cfg.fence.require) == (0.8, "rtl", 50, False)
    assert load_team(SITES[0]).fence is None
    assert fence_config(load_team(SITES[0])).margin_m == 0.5


@pytest.mark.parametrize("text, key", [
    ('[fence]\naction = "land"\n', "fence.action"),
    ("[fence]\nmargin_m = -1\n", "fence.margin_m"),
    ("[fence]\nmax_vertices = 2\n", "fence.max_vertices"),
    ("[fence]\nrequire = 1\n", "fence.require"),
    ("[fence]\nmargins_m = 1\n", "fence.margins_m"),
])
def test_bad_fence_values_are_one_line_errors(tmp_path, text, key):
    with pytest.raises(ConfigError) as e:
        load_team(_site_with(tmp_path, text))
    assert e.value.key == key and "\n" not in str(e.value)


def test_a_fence_that_could_stop_a_boat_where_the_daemon_sends_it_is_refused(tmp_path):
    """margin + deviation + AVOID_MARGIN (2 m) + position_error_m (2 m) must fit in shore_clearance_m (5 m)."""
    with pytest.raises(ConfigError, match="could stop a boat") as e:
        load_team(_site_with(tmp_path, "[fence]\nmargin_m = 1.5\n"))
    assert e.value.key == "fence.margin_m" and "shore_clearance_m" in str(e.value)
