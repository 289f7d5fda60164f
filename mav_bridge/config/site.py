"""The site: a GeoJSON water area R and guarded line S, projected into a local frame and handed to
the guidance core as a ``Region`` and a ``Boundary`` in metres (``load_site``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Point, Polygon

from guidance import Boundary, GuidanceError, Region, static_barrier

from ..errors import ConfigError
from ..geo import GEOD, LocalFrame
from .geojson import ROLES, Feature, polygon_rings, positions, projected_polygon, read_geojson
from .schema import TABLES, fmt_ll, read_table, read_toml
from .snap import beyond, gap_m, snap_guarded

__all__ = ["Site", "load_site", "load_site_files", "SNAP_TOLERANCE_M", "CONVEX_TOLERANCE_M", "MAX_SCALE_ERROR"]

#: how far (metres) S may be from R's boundary and still be snapped onto it
SNAP_TOLERANCE_M = 0.5
#: a water polygon (no holes, no keep-out) this close (metres) to its convex hull is taken as convex
CONVEX_TOLERANCE_M = 0.1
#: largest distortion of frame distances we accept anywhere on R (0.1 %)
MAX_SCALE_ERROR = 1e-3


@dataclass(frozen=True, eq=False)
class Site:
    """A site in its local frame.

    ``region`` and ``boundary`` are the guidance core's geometry in frame
    metres; ``boundary`` is S after snapping onto R's boundary and
    ``guarded_lonlat`` holds the same vertices in lon/lat (row i of one is row
    i of the other). ``water_lonlat`` is the water polygon as given: a tuple of
    rings (exterior first, then holes), each an (N, 2) array of [lon, lat];
    ``keep_out_lonlat`` a tuple of such polygons. ``scenarios`` lists the
    scenario files in the site's ``scenarios/`` folder (sorted).
    """

    folder: Path
    geojson_path: Path
    frame: LocalFrame
    region: Region
    boundary: Boundary
    water_lonlat: tuple
    guarded_lonlat: np.ndarray
    keep_out_lonlat: tuple
    scenarios: tuple = ()
    snap_m: float = 0.0                 #: how far S was moved onto R's boundary (max, m)
    convexified_m: float = 0.0          #: R was replaced by its convex hull, at most this far off (m)
    team_path: Path | None = None       #: the team file that chose the frame, if any

    # -- conversions --------------------------------------------------------
    def to_local(self, lon_deg, lat_deg):
        """(lon_deg, lat_deg) -> frame (x_m, y_m); vectorised."""
        return self.frame.to_local(lon_deg, lat_deg)

    def to_lonlat(self, x_m, y_m):
        """Frame (x_m, y_m) -> (lon_deg, lat_deg); vectorised."""
        return self.frame.to_lonlat(x_m, y_m)

    def lonlat_at(self, s_m):
        """(lon_deg, lat_deg) of the point of S at arc length ``s_m`` (clamped to [0, L]); vectorised."""
        p = self.boundary.point_at(np.asarray(s_m, dtype=float))
        return self.frame.to_lonlat(p[..., 0], p[..., 1])

    def s_of_lonlat(self, lon_deg, lat_deg):
        """Arc length c(P) (m) of the projection onto S of the point(s) at (lon, lat); vectorised."""
        x, y = self.frame.to_local(lon_deg, lat_deg)
        return self.boundary.arclength_of(np.stack([x, y], axis=-1))

    def static_barrier_s(self, n: int) -> np.ndarray:
        """Arc lengths (2i - 1) L / (2n), i = 1..n, of the static barrier (paper sec. 4.3)."""
        if n < 1:
            raise ValueError(f"static barrier needs n >= 1 boats, got {n}")
        return np.asarray(static_barrier(self.boundary.length_m, n), dtype=float)

    def static_barrier_lonlat(self, n: int) -> np.ndarray:
        """The static-barrier points as an (n, 2) array of [lon, lat]."""
        lon, lat = self.lonlat_at(self.static_barrier_s(n))
        return np.column_stack([lon, lat])

    def contains_lonlat(self, lon_deg, lat_deg):
        """True where (lon, lat) lies in R (keep-out areas excluded); vectorised."""
        x, y = self.frame.to_local(lon_deg, lat_deg)
        return self.region.contains(np.stack([x, y], axis=-1))

    # -- summaries --------------------------------------------------------------
    @property
    def length_m(self) -> float:
        """L, the length of S in the frame."""
        return self.boundary.length_m

    @property
    def geodesic_length_m(self) -> float:
        """The WGS 84 geodesic length of S (sum over its edges)."""
        g = self.guarded_lonlat
        return float(GEOD.line_length(g[:, 0], g[:, 1]))

    @property
    def area_m2(self) -> float:
        return float(self.region.polygon.area)

    @property
    def is_convex(self) -> bool:
        return self.region.is_convex

    @property
    def nonconvex_reason(self) -> str:
        """Why R is not convex ("" when it is): holes, keep-out areas, a bent shoreline."""
        if self.region.is_convex:
            return ""
        reasons = []
        holes = len(self.water_lonlat) - 1
        if holes:
            reasons.append(f"{holes} hole{'s' if holes > 1 else ''} in the water polygon")
        if self.keep_out_lonlat:
            n = len(self.keep_out_lonlat)
            reasons.append(f"{n} keep-out area{'s' if n > 1 else ''}")
        if not reasons:
            reasons.append("the water polygon's outline is not convex")
        return ", ".join(reasons)


def _site_paths(path: Path) -> tuple[Path, Path, Path | None]:
    """(folder, geojson, team file or None) for a folder, a .geojson or a team .toml."""
    if path.is_dir():
        team = path / "team.toml"
        if team.is_file():
            return path, *_site_from_team(team)
        gj = path / "site.geojson"
        return path, gj, None
    if path.suffix.lower() == ".toml":
        return path.parent, *_site_from_team(path)
    return path.parent, path, None


def _site_from_team(team_path: Path) -> tuple[Path, Path]:
    doc = read_toml(team_path)
    raw = doc.get("site", {})
    site = read_table(raw, TABLES["site"], file=team_path, where="site")
    gj = Path(site["geojson"]).expanduser()
    return (gj if gj.is_absolute() else team_path.parent / gj), team_path


def _frame_crs(team_path: Path | None) -> str | None:
    if team_path is None:
        return None
    doc = read_toml(team_path)
    frame = read_table(doc.get("frame", {}), TABLES["frame"], file=team_path, where="frame")
    return frame["crs"]


def load_site(path, *, crs: str | None = None) -> Site:
    """Load and validate a site.

    Parameters
    ----------
    path : str or Path
        A site folder (``site.geojson``, and ``team.toml`` if present for
        ``[site] geojson`` and ``[frame] crs``), a ``.geojson`` file, or a team
        ``.toml`` file.
    crs : str, optional
        Projected CRS for the frame; overrides the team file's ``frame.crs``.
        Default: azimuthal equidistant centred on the water polygon's centroid.

    Raises
    ------
    ConfigError
        For every defect, naming the file, the feature and the value.
    """
    folder, gj_path, team_path = _site_paths(Path(path))
    if crs is None:
        crs = _frame_crs(team_path)
    return load_site_files(folder, gj_path, team_path, crs)


def load_site_files(folder: Path, gj_path: Path, team_path: Path | None, crs: str | None) -> Site:
    """``load_site`` once the paths are known (``team_path`` names the file that chose the frame).

    The steps: features by role, the frame, R and S in metres, R less the keep-out areas, a
    near-convex R taken as its hull, S snapped onto R's boundary, the core's geometry.
    """
    water_f, guard_f, keep_out_fs = _features_by_role(gj_path)
    water_rings = polygon_rings(water_f, file=gj_path, allow_multi=False)[0]
    guarded_ll = _guarded_positions(guard_f, gj_path)
    keep_polys_ll = [(f, rings) for f in keep_out_fs for rings in polygon_rings(f, file=gj_path, allow_multi=True)]
    frame = _site_frame(water_rings[0], crs, gj_path=gj_path, team_path=team_path, water_f=water_f)
    water = projected_polygon(water_rings, frame, file=gj_path, feat=water_f, what="Polygon")
    s_m = _guarded_in_frame(guarded_ll, frame, gj_path, guard_f)
    region_poly = _water_less_keep_out(water, LineString(s_m), keep_polys_ll, frame, gj_path)
    convexified_m = 0.0
    if not region_poly.interiors and not keep_polys_ll:
        region_poly, convexified_m = _convexified(region_poly)
    snapped, snap_m = snap_guarded(s_m, region_poly, frame, file=gj_path, feat=guard_f, water=water,
                                   tol_m=SNAP_TOLERANCE_M)
    try:
        boundary = Boundary(snapped)
        region = Region(region_poly, boundary)
    except GuidanceError as exc:
        raise ConfigError(f"the guidance core rejects the geometry: {exc}", file=gj_path,
                          key=guard_f.label) from None
    scen_dir = folder / "scenarios"
    return Site(
        folder=folder.resolve(),
        geojson_path=gj_path.resolve(),
        frame=frame,
        region=region,
        boundary=boundary,
        water_lonlat=tuple(_frozen(r) for r in water_rings),
        guarded_lonlat=_frozen(frame.points_to_lonlat(boundary.vertices)),
        keep_out_lonlat=tuple(tuple(_frozen(r) for r in rings) for _, rings in keep_polys_ll),
        scenarios=tuple(sorted(scen_dir.glob("*.toml"))) if scen_dir.is_dir() else (),
        snap_m=float(snap_m),
        convexified_m=float(convexified_m),
        team_path=None if team_path is None else team_path.resolve(),
    )


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _features_by_role(gj_path: Path) -> tuple[Feature, Feature, list[Feature]]:
    """(water, guarded, keep-out features): exactly one water and one guarded feature."""
    by_role: dict[str, list[Feature]] = {r: [] for r in ROLES}
    for f in read_geojson(gj_path):
        by_role[f.role].append(f)
    for role in ("water", "guarded"):
        if not by_role[role]:
            raise ConfigError(f"no feature with role {role!r} (a site needs one 'water' Polygon and one "
                              "'guarded' LineString)", file=gj_path, key="features")
        if len(by_role[role]) > 1:
            idx = ", ".join(str(f.index) for f in by_role[role])
            raise ConfigError(f"more than one feature with role {role!r} (features {idx}); a site has exactly one",
                              file=gj_path, key="features")
    return by_role["water"][0], by_role["guarded"][0], by_role["keep_out"]


def _guarded_positions(guard_f: Feature, gj_path: Path) -> np.ndarray:
    """S's positions [lon, lat], exact repeats of a position dropped (common in GIS exports)."""
    if guard_f.geometry.get("type") != "LineString":
        raise ConfigError("geometry must be one LineString (S, P1 first)", file=gj_path,
                          key=f"{guard_f.label}.geometry.type", value=guard_f.geometry.get("type"))
    guarded_ll = positions(guard_f.geometry.get("coordinates"), file=gj_path, feat=guard_f, what="LineString")
    keep = np.concatenate([[True], np.any(np.diff(guarded_ll, axis=0) != 0, axis=1)])
    guarded_ll = guarded_ll[keep]
    if guarded_ll.shape[0] < 2:
        raise ConfigError("LineString: needs at least 2 distinct positions", file=gj_path, key=guard_f.label)
    return guarded_ll


def _site_frame(ext_ll: np.ndarray, crs: str | None, *, gj_path: Path, team_path: Path | None,
                water_f: Feature) -> LocalFrame:
    """The local frame: ``crs`` if given, else azimuthal equidistant at R's centroid; checked to cover
    the site with at most ``MAX_SCALE_ERROR`` distortion."""
    where_key = "frame.crs"
    if crs is None:
        c = Polygon(ext_ll).centroid
        frame = LocalFrame.centred(c.x, c.y)
    else:
        try:
            frame = LocalFrame(crs)
        except ValueError as exc:
            raise ConfigError(str(exc), file=team_path, key=where_key, value=crs) from None
    all_ll = ext_ll
    try:
        err = frame.scale_error(all_ll[:, 0], all_ll[:, 1])
        xy = frame.points_to_local(all_ll)
    except Exception as exc:  # pyproj raises ProjError for points outside the CRS's domain
        detail = " ".join(str(exc).split())
        raise ConfigError(f"cannot project the site into the frame {frame.description}: {detail}",
                          file=team_path if crs else gj_path, key=where_key if crs else water_f.label) from None
    if not np.all(np.isfinite(xy)) or not np.all(np.isfinite(err)):
        raise ConfigError(f"the site lies outside the area of the frame {frame.description}",
                          file=team_path if crs else gj_path, key=where_key if crs else water_f.label, value=crs)
    worst = int(np.argmax(err))
    if err[worst] > MAX_SCALE_ERROR:
        msg = (f"the frame {frame.description} distorts distances by {100 * err[worst]:.2f} % at "
               f"{fmt_ll(*all_ll[worst])} (limit {100 * MAX_SCALE_ERROR:.1f} %)")
        if crs:
            raise ConfigError(msg + "; choose a CRS whose zone covers the site, or remove frame.crs",
                              file=team_path, key=where_key, value=crs)
        raise ConfigError(msg + "; the site is too large for one local frame", file=gj_path, key=water_f.label)

    return frame


def _guarded_in_frame(guarded_ll: np.ndarray, frame: LocalFrame, gj_path: Path, guard_f: Feature) -> np.ndarray:
    """S in frame metres; a line that crosses itself is refused with where."""
    s_m = frame.points_to_local(guarded_ll)
    if not np.all(np.isfinite(s_m)):
        raise ConfigError(f"the guarded line lies outside the area of the frame {frame.description}: "
                          "are longitude and latitude swapped?", file=gj_path, key=guard_f.label)
    s_line = LineString(s_m)
    if not s_line.is_simple:
        segs = [LineString(s_m[i:i + 2]) for i in range(len(s_m) - 1)]
        at = None
        for i in range(len(segs)):
            for j in range(i + 1, len(segs)):
                inter = segs[i].intersection(segs[j])
                if not inter.is_empty and (j > i + 1 or inter.geom_type != "Point"):
                    at = np.asarray(inter.representative_point().coords[0])
                    break
            if at is not None:
                break
        lon, lat = frame.to_lonlat(*(at if at is not None else s_m[0]))
        raise ConfigError(f"LineString: the guarded line crosses itself near {fmt_ll(float(lon), float(lat))}",
                          file=gj_path, key=guard_f.label)

    return s_m


def _water_less_keep_out(water: Polygon, s_line: LineString, keep_polys_ll, frame: LocalFrame,
                         gj_path: Path) -> Polygon:
    """R = the water polygon less the keep-out areas: one connected piece, S not cut."""
    region_poly = water
    for f, rings in keep_polys_ll:
        ko = projected_polygon(rings, frame, file=gj_path, feat=f, what="Polygon")
        if not ko.intersects(water) or ko.intersection(water).area <= 1e-9 * ko.area:
            c = frame.to_lonlat(*ko.representative_point().coords[0])
            raise ConfigError(f"keep-out area at {fmt_ll(float(c[0]), float(c[1]))} does not overlap the water "
                              "polygon (wrong coordinates?)", file=gj_path, key=f.label)
        # S inside a keep-out area, or along its edge (then the water beside S is gone): both cut S.
        # Touching S at a point (a breakwater's root at P1 or P2) is fine.
        cut = s_line.intersection(ko)
        if not cut.is_empty and cut.length > 2 * SNAP_TOLERANCE_M:
            s_in = s_line.project(Point(cut.representative_point()))
            c = frame.to_lonlat(*cut.representative_point().coords[0])
            raise ConfigError(f"keep-out area cuts the guarded line: {cut.length:.1f} m of S lie inside it, "
                              f"around s = {s_in:.0f} m {fmt_ll(float(c[0]), float(c[1]))}",
                              file=gj_path, key=f.label)
        region_poly = region_poly.difference(ko)
    if region_poly.is_empty or region_poly.area <= 0:
        raise ConfigError("the keep-out areas cover all of the water", file=gj_path, key="keep_out")
    if isinstance(region_poly, MultiPolygon) or region_poly.geom_type != "Polygon":
        parts = len(getattr(region_poly, "geoms", [region_poly]))
        raise ConfigError(f"the keep-out areas cut the water into {parts} separate pieces; R must be one "
                          "connected piece of water", file=gj_path, key="keep_out")

    return region_poly


def _convexified(region_poly: Polygon) -> tuple[Polygon, float]:
    """Rounded GIS coordinates make a straight shore wiggle by millimetres: a polygon within
    ``CONVEX_TOLERANCE_M`` of its convex hull is taken as its hull, as S is snapped onto R's
    boundary. Returns (polygon, how far it moved, m)."""
    hull = region_poly.convex_hull
    if hull.area - region_poly.area <= 1e-9 * hull.area:
        return region_poly, 0.0
    ring_l = LineString(region_poly.exterior.coords)
    hull_l = LineString(hull.exterior.coords)
    if beyond(ring_l, hull_l, CONVEX_TOLERANCE_M, where=False) is not None:
        return region_poly, 0.0
    return Polygon(hull.exterior.coords), gap_m(ring_l, hull_l)
