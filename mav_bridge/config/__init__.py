"""Sites (GeoJSON) and team files (TOML), validated strictly, once (DESIGN sec. 5).

A site is a folder with ``site.geojson`` (RFC 7946: WGS 84, longitude first)
and ``team.toml``. The GeoJSON FeatureCollection holds one feature per role
(the ``role`` property):

- ``water``: one Polygon, the region R (holes allowed: islands, piers);
- ``guarded``: one LineString, the guarded line S, P1 first;
- ``keep_out``: optional Polygons or MultiPolygons removed from R.

``load_site`` projects it into a ``LocalFrame`` and hands the guidance core a
``Region`` and a ``Boundary`` in metres. ``load_team`` reads the team file (the
schema is docs/INTERFACES.md, "Team file"), loads its site and checks the two
together. Every problem is a ``ConfigError`` that names the file, the feature
or key, and the value, raised before anything starts.

Snapping. Real GIS files have rounded coordinates, so S rarely lies on R's
boundary to the 1e-6-of-size tolerance of ``guidance.Region``. We accept S when
every point of it is within ``SNAP_TOLERANCE_M`` (0.5 m) of R's boundary and
R's boundary between P1 and P2 is within the same distance of S, and then
replace S by that stretch of R's boundary (so S lies on it exactly; its length
changes by at most about a metre). Farther off is an error that says how far
and where.

Modules: ``schema`` (the table reader, value checks, connection strings),
``geojson`` (features and rings), ``snap`` (S onto R's boundary), ``site``
(``Site``, ``load_site``), ``team`` (``TeamConfig``, ``load_team``, ``resolve_site``), ``hull``
(the hull and threat defaults and ranges; ``team_hull``, ``boat_hull``, ``team_threat`` give the
``guidance.hull`` values the guidance takes).
"""

from .hull import (DEFAULT_ACCEL_M_S2, DEFAULT_LATENCY_S, HULL_KEYS, boat_hull, team_certificate, team_hull,
                   team_size_dynamic, team_threat)
from .schema import ENGAGE_MODES, FENCE_ACTIONS, FLAVOURS, LAWS, validate_connection
from .site import CONVEX_TOLERANCE_M, MAX_SCALE_ERROR, SNAP_TOLERANCE_M, Site, load_site
from .team import (DEFAULT_TURN_RATE_DEG_S, REPO_CONFIGS, Boat, FenceConfig, Team, TeamConfig, Threat,
                   default_standoff_m, effective_standoff_m, load_team, resolve_site)

__all__ = [
    "TeamConfig", "Site", "Threat", "Team", "Boat", "FenceConfig", "effective_standoff_m", "default_standoff_m", "DEFAULT_TURN_RATE_DEG_S",
    "load_site", "load_team", "resolve_site", "validate_connection",
    "SNAP_TOLERANCE_M", "CONVEX_TOLERANCE_M", "MAX_SCALE_ERROR", "LAWS", "FLAVOURS", "ENGAGE_MODES", "FENCE_ACTIONS",
    "REPO_CONFIGS", "team_hull", "boat_hull", "team_threat", "team_certificate", "team_size_dynamic", "HULL_KEYS", "DEFAULT_ACCEL_M_S2", "DEFAULT_LATENCY_S",
]
