"""The autopilot's geofence computed from the site: an independent safety net under the daemon.

The fence is one inclusion polygon (the water area R's outline shrunk by ``margin_m``) and one
exclusion polygon per hole of R (an island, a keep-out area inside the water) and per keep-out
area that cuts into R's outline, each grown by ``margin_m``. Autopilots store a limited number of
fence vertices, so the polygons are simplified to ``max_vertices`` in all, in the one direction
that is safe: the inclusion polygon only ever shrinks (it lies inside R shrunk by the margin), an
exclusion polygon only ever grows (it covers its area grown by the margin). The vertices are then
rounded to the 1e-7 degree of MAVLink's ``MISSION_ITEM_INT`` (about 1 cm) and the direction is
checked again on the rounded polygons. ``Fence.deviation_m`` is the largest distance between a
fence polygon's edge and the exact offset edge it stands for: how much farther inward (or
outward) than the margin the fence reaches.

The fence goes to the autopilot with the MAVLink mission protocol (``mav_bridge.mission``) as
mission_type FENCE items ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` / ``_EXCLUSION``
(param1 = the polygon's vertex count, x = lat degE7, y = lon degE7, frame global).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from .config import Site

__all__ = ["FencePolygon", "FenceItem", "Fence", "site_fence", "compare_items", "FenceGeometryError",
           "fence_parameters", "fence_param_problems", "FENCE_PARAM_PREFIX", "fence_exchange", "CMD_INCLUSION", "CMD_EXCLUSION", "MAV_FRAME_GLOBAL",
           "AVOID_MARGIN_M"]

#: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION
CMD_INCLUSION = 5001
CMD_EXCLUSION = 5002
#: the frame ArduPilot reports fence vertices in (measured on a Rover SITL, DESIGN sec. 7)
MAV_FRAME_GLOBAL = 0
#: ArduPilot's AVOID_MARGIN default: Rover's avoidance slows a boat this far (m) before a fence
AVOID_MARGIN_M = 2.0
#: the rounding of MISSION_ITEM_INT coordinates, degrees
_DEG_E7 = 1e-7
#: extra inward / outward offset (m) that absorbs the degE7 rounding (1e-7 deg <= 1.12 cm)
_ROUNDING_ALLOWANCE_M = 0.02
#: simplification tolerances tried, m (0 drops collinear vertices only)
_TOLERANCES_M = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 50.0, 80.0, 120.0, 200.0)


class FenceGeometryError(ValueError):
    """The site's fence cannot be made (the margin closes the water, or too few vertices)."""


@dataclass(frozen=True)
class FencePolygon:
    """One fence polygon: ``kind`` "inclusion" | "exclusion"; vertices as integer degE7
    (lat, lon) pairs, not closed; ``deviation_m`` from the exact offset outline."""

    kind: str
    lat_e7: tuple[int, ...]
    lon_e7: tuple[int, ...]
    deviation_m: float

    @property
    def n(self) -> int:
        return len(self.lat_e7)

    def lonlat(self) -> np.ndarray:
        """(n, 2) [lon_deg, lat_deg]."""
        return np.column_stack([np.asarray(self.lon_e7) * _DEG_E7, np.asarray(self.lat_e7) * _DEG_E7])


@dataclass(frozen=True)
class FenceItem:
    """One fence vertex as the mission protocol carries it (MISSION_ITEM_INT)."""

    command: int
    vertex_count: int          #: param1: the vertex count of the polygon this vertex belongs to
    lat_e7: int                #: x
    lon_e7: int                #: y
    frame: int = MAV_FRAME_GLOBAL


@dataclass(frozen=True)
class Fence:
    """A site's fence: ``polygons[0]`` is the inclusion polygon, the rest exclusions."""

    polygons: tuple[FencePolygon, ...]
    margin_m: float
    max_vertices: int
    tolerance_m: float          #: the simplification tolerance that fitted max_vertices

    @property
    def n_vertices(self) -> int:
        return sum(p.n for p in self.polygons)

    @property
    def deviation_m(self) -> float:
        """The largest distance of a fence edge from the exact offset edge it stands for."""
        return max(p.deviation_m for p in self.polygons)

    def items(self) -> list[FenceItem]:
        """The mission-protocol items, polygon after polygon, vertices in ring order."""
        out = []
        for p in self.polygons:
            cmd = CMD_INCLUSION if p.kind == "inclusion" else CMD_EXCLUSION
            out.extend(FenceItem(cmd, p.n, la, lo) for la, lo in zip(p.lat_e7, p.lon_e7))
        return out

    def summary(self) -> dict:
        return {
            "margin_m": self.margin_m,
            "max_vertices": self.max_vertices,
            "vertices": self.n_vertices,
            "tolerance_m": self.tolerance_m,
            "deviation_m": self.deviation_m,
            "polygons": [{"kind": p.kind, "vertices": p.n, "deviation_m": p.deviation_m,
                          "lonlat": p.lonlat().tolist()} for p in self.polygons],
        }


def site_fence(site: Site, margin_m: float, max_vertices: int) -> Fence:
    """The fence of ``site`` (see the module's docstring).

    Raises
    ------
    FenceGeometryError
        When the margin leaves no water, or no tolerance fits ``max_vertices``.
    """
    region = site.region.polygon
    outline = Polygon(region.exterior)
    inner = _largest(outline.buffer(-margin_m, quad_segs=16))
    if inner is None:
        raise FenceGeometryError(f"a margin of {margin_m:g} m leaves no water inside R's outline")
    holes = [Polygon(h) for h in region.interiors]
    keep_outs = [Polygon(site.frame.points_to_local(rings[0]), [site.frame.points_to_local(r) for r in rings[1:]])
                 for rings in site.keep_out_lonlat]
    # a keep-out area inside the water is a hole of R already; one that cuts R's outline is not
    grown_holes = [h.buffer(margin_m, quad_segs=16) for h in holes]
    for ko in keep_outs:
        if not any(h.buffer(1e-6).covers(ko.intersection(outline)) for h in holes):
            grown_holes.append(ko.buffer(margin_m, quad_segs=16))
    for tol in _TOLERANCES_M:
        shapes = [_simplified(inner, tol, grow=False)] + [_simplified(h, tol, grow=True) for h in grown_holes]
        if any(s is None for s in shapes):
            continue
        total = sum(len(s.exterior.coords) - 1 for s in shapes)
        if total > max_vertices:
            continue
        polys = [_rounded("inclusion", shapes[0], inner, site)]
        polys += [_rounded("exclusion", s, h, site) for s, h in zip(shapes[1:], grown_holes)]
        if all(p is not None for p in polys):
            return Fence(tuple(polys), float(margin_m), int(max_vertices), float(tol))
    need = 3 * (1 + len(grown_holes))
    raise FenceGeometryError(f"no simplification of the fence fits max_vertices = {max_vertices} "
                             f"(it needs at least {need} for {1 + len(grown_holes)} polygons)")


def compare_items(want: list[FenceItem], got: list[FenceItem], frame=None) -> list[str]:
    """What differs between the fence we want and the one an autopilot holds ([] when they match);
    with the site's ``frame`` (``LocalFrame``) a moved vertex says by how many metres."""
    if len(want) != len(got):
        return [f"the autopilot holds {len(got)} fence items, the site's fence has {len(want)}"]
    out = []
    for i, (a, b) in enumerate(zip(want, got)):
        if (a.command, a.vertex_count) != (b.command, b.vertex_count):
            out.append(f"item {i}: command {b.command} with vertex count {b.vertex_count}, want "
                       f"{a.command} with {a.vertex_count}")
        elif (a.lat_e7, a.lon_e7) != (b.lat_e7, b.lon_e7):
            where = ""
            if frame is not None:
                pa = np.asarray(frame.to_local(a.lon_e7 * _DEG_E7, a.lat_e7 * _DEG_E7), dtype=float)
                pb = np.asarray(frame.to_local(b.lon_e7 * _DEG_E7, b.lat_e7 * _DEG_E7), dtype=float)
                where = f" ({float(np.hypot(*(pa - pb))):.2f} m off)"
            out.append(f"item {i}: vertex at lat {b.lat_e7 * _DEG_E7:.7f}, lon {b.lon_e7 * _DEG_E7:.7f}, want "
                       f"lat {a.lat_e7 * _DEG_E7:.7f}, lon {a.lon_e7 * _DEG_E7:.7f}{where}")
    return out


# -- geometry -----------------------------------------------------------------------------------

def _largest(geom) -> Polygon | None:
    """The largest polygon of ``geom``, without holes (None when empty)."""
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon) and not g.is_empty]
    if not parts:
        return None
    return Polygon(max(parts, key=lambda g: g.area).exterior)


def _simplified(target: Polygon, tol: float, *, grow: bool) -> Polygon | None:
    """A simplification of ``target`` that lies inside it (``grow`` False) or covers it (True).

    Douglas-Peucker moves an edge at most ``tol``, so simplifying the polygon shrunk (grown) by
    ``tol`` stays inside (outside) ``target``; the degE7 rounding allowance is added on top."""
    offset = tol + _ROUNDING_ALLOWANCE_M
    moved = _largest(target.buffer(offset if grow else -offset, quad_segs=16))
    if moved is None:
        return None
    s = _largest(moved.simplify(tol, preserve_topology=True) if tol > 0 else moved.simplify(0))
    if s is None or not s.is_valid or len(s.exterior.coords) < 4:
        return None
    return s


def _rounded(kind: str, shape: Polygon, exact: Polygon, site: Site) -> FencePolygon | None:
    """``shape`` with its vertices rounded to degE7; None when the rounded polygon breaks the rule
    (inclusion: inside the exact offset ``exact``; exclusion: covering it)."""
    ring = np.asarray(shape.exterior.coords)[:-1]
    lon, lat = site.frame.to_lonlat(ring[:, 0], ring[:, 1])
    lat_e7 = np.rint(np.asarray(lat) / _DEG_E7).astype(np.int64)
    lon_e7 = np.rint(np.asarray(lon) / _DEG_E7).astype(np.int64)
    x, y = site.frame.to_local(lon_e7 * _DEG_E7, lat_e7 * _DEG_E7)
    poly = Polygon(np.column_stack([x, y]))
    if not poly.is_valid:
        return None
    if kind == "inclusion" and not exact.covers(poly):
        return None
    if kind == "exclusion" and not poly.covers(exact):
        return None
    deviation = float(shapely.hausdorff_distance(poly.exterior, exact.exterior, densify=0.25))
    if not math.isfinite(deviation):
        return None
    return FencePolygon(kind, tuple(int(v) for v in lat_e7), tuple(int(v) for v in lon_e7), deviation)


# -- the fence on the autopilot -------------------------------------------------------------

#: ArduPilot FENCE_ACTION for Rover, PX4 GF_ACTION
_ARDUPILOT_ACTION = {"report": 0, "rtl": 1, "hold": 2}
_PX4_ACTION = {"report": 1, "hold": 2, "rtl": 3}
#: ArduPilot FENCE_TYPE bit of the polygon fence
_FENCE_TYPE_POLYGON = 4


#: the fence parameters' names by flavour: a team file's ``[autopilot_params]`` entries with this prefix
#: belong to the fence commands (``fence upload`` sets them with the fence; the SITL backend does not)
FENCE_PARAM_PREFIX = {"ardupilot": "FENCE_", "px4": "GF_"}
#: PX4 geofence parameters PX4 declares INT32 (the rest, GF_MAX_HOR_DIST ..., are FLOAT)
_PX4_INT32_FENCE = frozenset({"GF_ACTION", "GF_SOURCE", "GF_PREDICT", "GF_COUNT"})


def fence_parameters(flavour: str, action: str, table=None) -> list[tuple[str, float, bool]]:
    """(name, value, int32) of the fence parameters to set, in the order to set them.

    The ones the fence needs (ArduPilot: FENCE_TYPE with the polygon bit, FENCE_ACTION for
    ``action``, FENCE_ENABLE 1; PX4: GF_ACTION), then every other entry of ``table`` (the team
    file's ``[autopilot_params]``) with the flavour's fence prefix (:data:`FENCE_PARAM_PREFIX`),
    in the table's order: one table holds every parameter the tools set. A table entry for a
    needed parameter replaces its value; the team loader has checked that it agrees with
    ``[fence]`` (``mav_bridge.config.team.check_fence_params``).

    >>> fence_parameters("ardupilot", "hold", {"FENCE_MARGIN": 3.0, "WP_SPEED": 8.0, "FENCE_TYPE": 6.0})
    [('FENCE_TYPE', 6.0, False), ('FENCE_ACTION', 2, False), ('FENCE_ENABLE', 1, False), ('FENCE_MARGIN', 3.0, False)]
    """
    if flavour == "px4":
        need = [("GF_ACTION", _PX4_ACTION[action], True)]
    else:
        need = [("FENCE_TYPE", _FENCE_TYPE_POLYGON, False), ("FENCE_ACTION", _ARDUPILOT_ACTION[action], False),
                ("FENCE_ENABLE", 1, False)]
    table = dict(table or {})
    prefix = FENCE_PARAM_PREFIX.get(flavour, "FENCE_")
    out = [(name, table.get(name, value), int32) for name, value, int32 in need]
    names = {name for name, _, _ in need}
    out += [(name, float(value), flavour == "px4" and name in _PX4_INT32_FENCE)
            for name, value in table.items() if name.startswith(prefix) and name not in names]
    return out


def fence_param_problems(flavour: str, action: str, table) -> list[str]:
    """Why ``[autopilot_params]`` ``table`` contradicts a ``[fence]`` with ``action`` on a ``flavour``
    autopilot ([] when it does not): FENCE_ACTION / GF_ACTION for another action, FENCE_ENABLE
    not 1, FENCE_TYPE without the polygon bit (4).

    >>> fence_param_problems("ardupilot", "hold", {"FENCE_ACTION": 1.0, "FENCE_TYPE": 2.0})
    ['FENCE_ACTION = 1 is not [fence] action "hold" (2 on ardupilot)', 'FENCE_TYPE = 2 has no polygon bit (4)']
    """
    table = dict(table or {})
    out = []
    name, codes = ("GF_ACTION", _PX4_ACTION) if flavour == "px4" else ("FENCE_ACTION", _ARDUPILOT_ACTION)
    if name in table and table[name] != codes[action]:
        out.append(f'{name} = {table[name]:g} is not [fence] action "{action}" ({codes[action]} on {flavour})')
    if flavour != "px4":
        if "FENCE_ENABLE" in table and table["FENCE_ENABLE"] != 1:
            out.append(f"FENCE_ENABLE = {table['FENCE_ENABLE']:g}: the fence commands enable the fence (1)")
        if "FENCE_TYPE" in table and not int(table["FENCE_TYPE"]) & _FENCE_TYPE_POLYGON:
            out.append(f"FENCE_TYPE = {table['FENCE_TYPE']:g} has no polygon bit ({_FENCE_TYPE_POLYGON})")
    return out


async def fence_exchange(client, action: str, fence: Fence, fence_action: str, flavour: str, *, frame=None,
                         autopilot_type: int | None = None, params_table=None) -> dict:
    """Upload (``action`` "upload") or only read back (any other action) the fence and its
    parameters over a :class:`mav_bridge.mission.MissionClient`, and compare them with ``fence``.

    The report: ``differences`` lists what does not match (empty: the autopilot holds this fence
    and these parameters), ``error`` which transfer failed, ``autopilot_items`` and ``parameters``
    what the autopilot holds. ``frame`` (the site's ``LocalFrame``) lets a difference say how many
    metres a vertex moved; ``params_table`` is the team file's ``[autopilot_params]``
    (:func:`fence_parameters`). The fence commands and the daemon (at start, on its own link) use it.
    """
    from pymavlink.dialects.v20 import common as mavlink2

    from .mission import MISSION_TYPES, MissionError, MissionItem

    report = {"action": action, "flavour": flavour, "fence": fence.summary(), "differences": []}
    ap = {mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mavlink2.MAV_AUTOPILOT_PX4: "px4"}.get(autopilot_type)
    if ap is not None and ap != flavour:
        report.update(error=f"the autopilot is {ap}, the team file says flavour {flavour!r}")
        return report
    want = fence.items()
    params = fence_parameters(flavour, fence_action, params_table)
    bytewise = flavour == "px4"
    try:
        if action == "upload":
            items = [MissionItem(command=i.command, frame=i.frame, param1=float(i.vertex_count), x=i.lat_e7,
                                 y=i.lon_e7, autocontinue=0) for i in want]
            await client.upload(items, MISSION_TYPES["fence"])
            for name, value, int32 in params:
                await client.set_param(name, value, int32=int32, bytewise=bytewise)
        got_items = await client.download(MISSION_TYPES["fence"])
        got = [FenceItem(int(m.command), int(round(m.param1)), int(m.x), int(m.y), int(m.frame)) for m in got_items]
        report["autopilot_items"] = [{"command": g.command, "vertex_count": g.vertex_count, "lat_e7": g.lat_e7,
                                      "lon_e7": g.lon_e7, "frame": g.frame} for g in got]
        report["differences"] = compare_items(want, got, frame)
        report["parameters"] = {}
        for name, value, int32 in params:
            have = await client.get_param(name, int32=int32, bytewise=bytewise)
            report["parameters"][name] = have
            if name == "FENCE_TYPE":
                if not int(have) & _FENCE_TYPE_POLYGON:
                    report["differences"].append(f"FENCE_TYPE {have:g} has no polygon bit ({_FENCE_TYPE_POLYGON})")
            elif abs(have - value) > 1e-6:
                report["differences"].append(f"{name} is {have:g}, want {value:g}")
    except MissionError as exc:
        report["error"] = str(exc)
    report["resent"] = client.resent
    return report
