"""Reading the site's GeoJSON (RFC 7946: WGS 84, longitude first): features by role, positions,
rings and polygons, each defect a ``ConfigError`` naming the feature and the value."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import ConfigError
from ..geo import LocalFrame
from .schema import did_you_mean, fmt_ll, read_text

ROLES = ("water", "guarded", "keep_out")


class Feature:
    def __init__(self, index: int, role: str, geometry: dict, name: str | None):
        self.index = index
        self.role = role
        self.geometry = geometry
        self.name = name

    @property
    def label(self) -> str:
        text = f"feature {self.index} (role {self.role!r}"
        if self.name:
            text += f", name {self.name!r}"
        return text + ")"


def read_geojson(path: Path) -> list[Feature]:
    text = read_text(path, "GeoJSON file")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"invalid JSON: {exc.msg} (at line {exc.lineno}, column {exc.colno})",
                          file=path) from None
    except RecursionError:
        raise ConfigError("invalid JSON: arrays or objects nested too deeply", file=path) from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        got = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise ConfigError("top level must be a GeoJSON FeatureCollection", file=path, key="type", value=got)
    feats = doc.get("features")
    if not isinstance(feats, list):
        raise ConfigError("'features' must be a list", file=path, key="features", value=type(feats).__name__)
    out = []
    for i, f in enumerate(feats):
        where = f"feature {i}"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise ConfigError("must be a GeoJSON Feature", file=path, key=where,
                              value=f.get("type") if isinstance(f, dict) else f)
        props = f.get("properties")
        if not isinstance(props, dict) or "role" not in props:
            raise ConfigError(f"has no 'role' property (one of {', '.join(ROLES)})", file=path, key=where)
        role = props["role"]
        if role not in ROLES:
            raise ConfigError(f"unknown role (known: {', '.join(ROLES)}){did_you_mean(role, ROLES)}",
                              file=path, key=f"{where}.properties.role", value=role)
        geom = f.get("geometry")
        name = props.get("name") if isinstance(props.get("name"), str) else None
        feat = Feature(i, role, geom, name)
        if not isinstance(geom, dict) or "type" not in geom or "coordinates" not in geom:
            raise ConfigError("has no geometry with 'type' and 'coordinates'", file=path, key=feat.label)
        out.append(feat)
    return out


def positions(coords, *, file: Path, feat: Feature, what: str) -> np.ndarray:
    """A list of GeoJSON positions -> (N, 2) [lon, lat], with range and swap checks."""
    if not isinstance(coords, list) or not coords:
        raise ConfigError(f"{what}: must be a non-empty list of [lon, lat] positions", file=file,
                          key=feat.label, value=coords if not isinstance(coords, list) else [])
    rows = []
    for j, p in enumerate(coords):
        if (not isinstance(p, list) or len(p) not in (2, 3)
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in p)):
            raise ConfigError(f"{what}, position {j}: must be [lon, lat] (or [lon, lat, alt]) numbers",
                              file=file, key=feat.label, value=p)
        try:
            lon, lat = float(p[0]), float(p[1])
        except OverflowError:           # a JSON integer beyond any float
            lon = lat = math.inf
        if not (math.isfinite(lon) and math.isfinite(lat)):
            raise ConfigError(f"{what}, position {j}: not finite", file=file, key=feat.label, value=p)
        if abs(lat) > 90.0:
            hint = (" : this looks like [lat, lon]; GeoJSON positions are [longitude, latitude]"
                    if abs(lon) <= 90.0 else "")
            raise ConfigError(f"{what}, position {j}: latitude {lat} is out of range [-90, 90]{hint}",
                              file=file, key=feat.label, value=p)
        if abs(lon) > 180.0:
            raise ConfigError(f"{what}, position {j}: longitude {lon} is out of range [-180, 180]",
                              file=file, key=feat.label, value=p)
        rows.append((lon, lat))
    return np.asarray(rows, dtype=float)


def rings(coords, *, file: Path, feat: Feature, what: str) -> list[np.ndarray]:
    """Polygon coordinates -> closed rings as (N, 2) arrays (exterior first)."""
    if not isinstance(coords, list) or not coords:
        raise ConfigError(f"{what}: a Polygon needs at least one ring", file=file, key=feat.label)
    rings = []
    for r, ring_coords in enumerate(coords):
        rname = f"{what}, {'exterior ring' if r == 0 else f'hole {r}'}"
        ring = positions(ring_coords, file=file, feat=feat, what=rname)
        if ring.shape[0] < 4:
            raise ConfigError(f"{rname}: a ring needs at least 4 positions (first = last), got {ring.shape[0]}",
                              file=file, key=feat.label)
        if not np.array_equal(ring[0], ring[-1]):
            raise ConfigError(
                f"{rname}: the ring is open: its last position {fmt_ll(*ring[-1])} is not its first "
                f"{fmt_ll(*ring[0])} (GeoJSON rings repeat the first position at the end)",
                file=file, key=feat.label)
        rings.append(ring)
    return rings


def polygon_rings(feat: Feature, *, file: Path, allow_multi: bool) -> list[list[np.ndarray]]:
    gtype = feat.geometry.get("type")
    coords = feat.geometry.get("coordinates")
    if gtype == "Polygon":
        return [rings(coords, file=file, feat=feat, what="Polygon")]
    if gtype == "MultiPolygon" and allow_multi:
        if not isinstance(coords, list) or not coords:
            raise ConfigError("MultiPolygon: needs at least one polygon", file=file, key=feat.label)
        return [rings(c, file=file, feat=feat, what=f"polygon {i}") for i, c in enumerate(coords)]
    want = "a Polygon or MultiPolygon" if allow_multi else "one Polygon (holes allowed)"
    hint = ""
    if feat.role == "water" and gtype == "MultiPolygon":
        hint = ": R must be one connected piece of water; split the site or join the pieces"
    if feat.role == "water" and gtype == "LineString":
        hint = ": did you give the shoreline instead of the water area?"
    raise ConfigError(f"geometry must be {want}{hint}", file=file, key=f"{feat.label}.geometry.type", value=gtype)


def projected_polygon(rings_ll: list[np.ndarray], frame: LocalFrame, *, file: Path, feat: Feature,
                       what: str) -> Polygon:
    rings_m = [frame.points_to_local(r) for r in rings_ll]
    poly = Polygon(rings_m[0], rings_m[1:])
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        m = re.match(r"([A-Za-z -]+)\[([-0-9.eE+]+) ([-0-9.eE+]+)\]", reason)
        if m:
            lon, lat = frame.to_lonlat(float(m.group(2)), float(m.group(3)))
            kind = m.group(1).strip()
            text = {"Self-intersection": "a ring crosses itself",
                    "Ring Self-intersection": "a ring touches itself",
                    "Hole lies outside shell": "a hole lies outside the exterior ring",
                    "Interior is disconnected": "the holes cut the polygon into pieces",
                    "Nested holes": "a hole lies inside another hole",
                    "Too few points": "a ring has too few distinct points"}.get(kind, kind.lower())
            raise ConfigError(f"{what}: invalid polygon: {text} near {fmt_ll(float(lon), float(lat))}",
                              file=file, key=feat.label)
        raise ConfigError(f"{what}: invalid polygon ({reason})", file=file, key=feat.label)
    if poly.area <= 0:
        raise ConfigError(f"{what}: polygon has zero area", file=file, key=feat.label)
    return poly


