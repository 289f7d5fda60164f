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
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon

from guidance import Boundary, GuidanceError, Region

from .errors import ConfigError
from .geo import GEOD, LocalFrame

__all__ = [
    "TeamConfig", "Site", "Threat", "Team", "Boat", "Mock",
    "load_site", "load_team", "validate_connection",
    "SNAP_TOLERANCE_M", "CONVEX_TOLERANCE_M", "LAWS", "FLAVOURS", "ENGAGE_MODES",
]

#: how far (metres) S may be from R's boundary and still be snapped onto it
SNAP_TOLERANCE_M = 0.5
#: a water polygon (no holes, no keep-out) this close (metres) to its convex hull is taken as convex
CONVEX_TOLERANCE_M = 0.1
#: largest distortion of frame distances we accept anywhere on R (0.1 %)
MAX_SCALE_ERROR = 1e-3
#: S farther than this from the water (and farther than R's size) is "far outside R"
FAR_OUTSIDE_M = 1000.0

LAWS = ("certified", "paper")
FLAVOURS = ("ardupilot", "px4")
ENGAGE_MODES = ("manual", "auto")
ROLES = ("water", "guarded", "keep_out")


# ----------------------------------------------------------------------------
# dataclasses (docs/INTERFACES.md, "Team file")
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Threat:
    """``[threat]``: what we assume about the intruder."""

    v_i_m_s: float                      #: assumed intruder maximum speed, m/s
    eps_m: float                        #: interception tolerance, m
    track_timeout_s: float = 5.0        #: an AIS track older than this is stale


@dataclass(frozen=True)
class Team:
    """``[team]``: our boats and the law they run."""

    v_r_m_s: float                      #: our boats' maximum speed (what the law uses), m/s
    law: str = "certified"              #: "certified" | "paper"
    delta_m: float = 1.0                #: paper-law boundary layer, m (0 = the paper's sign law)
    engage: str = "manual"              #: "manual" (field) | "auto" (simulation)
    setpoint_rate_hz: float = 10.0
    #: the longest interval between two setpoints the stream may show while the daemon commands, s.
    #: A longer one is a missed period beyond tolerance (logged, counted). Default 0.5 s: half of
    #: PX4's COM_OF_LOSS_T default (1 s), a sixth of ArduPilot's GUID_TIMEOUT (3 s)
    setpoint_gap_tolerance_s: float = 0.5
    publish_rate_hz: float = 5.0        #: own GLOBAL_POSITION_INT on the team link
    own_timeout_s: float = 1.0          #: own position older than this: send nothing
    mate_timeout_s: float = 3.0         #: a silent team-mate leaves the ranking
    min_spacing_m: float = 5.0
    cross_track_gain_per_s: float = 0.5
    allow_nonconvex: bool = False       #: let law = "paper" run on a non-convex R (unproven there)
    #: predict own and team-mate positions forward by their measured age before ranking and the law
    predict_input_age: bool = True
    #: the boats track the line this far into the water from S, m (None: one turn radius,
    #: v_r / 45 deg/s, so a hull that overshoots while turning stays in R)
    standoff_m: float | None = None
    #: aim points and holds stay at least this far from the coast (R's boundary less S), m
    shore_clearance_m: float = 5.0
    #: how far a boat's GNSS fix may be off, m: a margin where the daemon decides how near S it may swing
    position_error_m: float = 2.0


@dataclass(frozen=True)
class Boat:
    """One ``[[boat]]`` table."""

    id: str
    sysid: int                          #: MAVLink system id (autopilot comp 1, daemon comp 191)
    autopilot: str                      #: pymavlink-style connection string
    team_link: str
    flavour: str = "ardupilot"          #: "ardupilot" | "px4"
    signing_key_file: Path | None = None  #: absolute path (relative ones resolved to the team file)

    def signing_key(self) -> bytes | None:
        """The 32-byte MAVLink 2 signing key, or None when no key file is set.

        The file holds either 64 hexadecimal characters (the key itself) or a
        passphrase (key = SHA-256 of its UTF-8 bytes); surrounding whitespace
        is ignored. Raises ``ConfigError`` naming the file if it cannot be read
        or is empty.
        """
        if self.signing_key_file is None:
            return None
        path = self.signing_key_file
        key = f"boat {self.id!r} signing_key_file"
        try:
            text = path.read_text(encoding="utf-8").strip()
        except FileNotFoundError:
            raise ConfigError("signing key file does not exist", file=path, key=key) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"cannot read signing key file ({exc})", file=path, key=key) from None
        if not text:
            raise ConfigError("signing key file is empty (want 64 hex characters or a passphrase)",
                              file=path, key=key)
        if re.fullmatch(r"[0-9a-fA-F]{64}", text):
            return bytes.fromhex(text)
        return hashlib.sha256(text.encode("utf-8")).digest()


@dataclass(frozen=True)
class Mock:
    """``[mock]``: read only by ``usv-intercept mock`` and the demo.

    ``intruder_start`` and ``boat_start`` are always tuples of (lon_deg,
    lat_deg) pairs here, whatever form the file used.
    """

    speedup: float = 1.0
    attacker: str = "greedy"
    intruder_start: tuple[tuple[float, float], ...] = ()   #: default: see ``load_team``
    intruder_mmsi: int = 503000001      #: first MMSI; further intruders count up
    ground_station: str = ""            #: optional connection string for a GCS on the radio
    boat_start: tuple[tuple[float, float], ...] = ()       #: default: static-barrier points of S
    faults: Path | None = None          #: the mock's faults file (absolute; given relative to the team file)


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
        i = np.arange(1, n + 1)
        return (2 * i - 1) * self.boundary.length_m / (2 * n)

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


@dataclass(frozen=True, eq=False)
class TeamConfig:
    """A loaded, validated team file and its site."""

    path: Path
    site: Site
    threat: Threat
    team: Team
    boats: tuple[Boat, ...]
    mock: Mock

    @property
    def n(self) -> int:
        return len(self.boats)

    @property
    def k(self) -> float:
        """Speed ratio k = V_R / V_I."""
        return self.team.v_r_m_s / self.threat.v_i_m_s

    def boat(self, boat_id: str) -> Boat:
        """The boat with this id; ``ConfigError`` (with a "did you mean") if there is none."""
        for b in self.boats:
            if b.id == boat_id:
                return b
        ids = [b.id for b in self.boats]
        raise ConfigError(f"no boat with this id (boats: {', '.join(ids)}){_did_you_mean(boat_id, ids)}",
                          file=self.path, key="boat", value=boat_id)


# ----------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------

def _did_you_mean(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _fmt_ll(lon: float, lat: float) -> str:
    return f"(lon {lon:.6f}, lat {lat:.6f})"


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} does not exist", file=path) from None
    except IsADirectoryError:
        raise ConfigError(f"{what} is a directory, not a file", file=path) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"cannot read {what} ({exc})", file=path) from None


def _read_toml(path: Path) -> dict:
    text = _read_text(path, "team file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", file=path) from None
    except RecursionError:
        raise ConfigError("invalid TOML: arrays or tables nested too deeply", file=path) from None


# -- a small schema reader: defaults, types, unknown keys -----------------------

_REQUIRED = object()


class _Field:
    def __init__(self, kind, default=_REQUIRED, check=None):
        self.kind = kind          # "float", "int", "str", "bool", "any"
        self.default = default
        self.check = check        # callable(value) -> error text or None


def _positive(v):
    return None if v > 0 else "must be > 0"


def _non_negative(v):
    return None if v >= 0 else "must be >= 0"


def _within(lo, hi, why: str, *, lo_open: bool = True):
    """A plausibility range: ``lo < v <= hi`` (``lo <= v`` when ``lo_open`` is false).

    The lower bound 0 keeps the "must be > 0" / "must be >= 0" wording; the other bounds
    say why (a huge or tiny value is a typo or a unit mix-up, and some hang or break the
    daemon: a rate of 1e-300 Hz never sends, an eps of 1e-300 m asks for 1e300 boats).
    """
    def check(v):
        if lo_open and not v > lo:
            return "must be > 0" if lo == 0 else f"must be > {lo:g} ({why})"
        if not lo_open and not v >= lo:
            return "must be >= 0" if lo == 0 else f"must be >= {lo:g} ({why})"
        if not v <= hi:
            return f"must be <= {hi:g} ({why})"
        return None
    return check


#: plausibility bounds (see _within)
MAX_SPEED_M_S = 200.0
_SPEED = _within(0, MAX_SPEED_M_S, "m/s; 200 m/s is about 390 kn: km/h or knots given as m/s?")
_EPS = _within(0.01, 1e6, "metres; below GPS resolution or beyond any site", lo_open=False)
_TIMEOUT = (lambda v: _positive(v) or _within(0.05, 3600.0, "seconds", lo_open=False)(v))
_GAP_TOLERANCE = (lambda v: _positive(v) or _within(
    0.02, 3.0, "seconds; ArduPilot stops a boat whose velocity target is 3 s old (GUID_TIMEOUT)",
    lo_open=False)(v))
_SETPOINT_RATE = (lambda v: _positive(v) or _within(
    2.0, 100.0, "Hz; PX4 leaves OFFBOARD below 2 Hz, and a link carries at most about 50 Hz of setpoints",
    lo_open=False)(v))
_RATE = (lambda v: _positive(v) or _within(0.1, 100.0, "Hz", lo_open=False)(v))
_LENGTH = _within(0, 1e6, "metres", lo_open=False)
_GAIN = _within(0, 100.0, "per second", lo_open=False)
_SPEEDUP = (lambda v: _positive(v) or _within(0.01, 1000.0, "times real time", lo_open=False)(v))


def _one_of(choices):
    def check(v):
        if v in choices:
            return None
        return f"must be one of {', '.join(repr(c) for c in choices)}{_did_you_mean(v, choices)}"
    return check


def _check_attacker(name):
    try:
        from guidance.attackers import ATTACKERS
    except ImportError:          # the attacker module is optional for loading a site
        return None if name.strip() else "must not be empty"
    return _one_of(tuple(ATTACKERS))(name)


_TABLES: dict[str, dict[str, _Field]] = {
    "site": {"geojson": _Field("str", "site.geojson")},
    "frame": {"crs": _Field("str", None)},
    "threat": {
        "v_i_m_s": _Field("float", check=_SPEED),
        "eps_m": _Field("float", check=lambda v: _positive(v) or _EPS(v)),
        "track_timeout_s": _Field("float", 5.0, _TIMEOUT),
    },
    "team": {
        "v_r_m_s": _Field("float", check=_SPEED),
        "law": _Field("str", "certified", _one_of(LAWS)),
        "delta_m": _Field("float", 1.0, _LENGTH),
        "engage": _Field("str", "manual", _one_of(ENGAGE_MODES)),
        "setpoint_rate_hz": _Field("float", 10.0, _SETPOINT_RATE),
        "setpoint_gap_tolerance_s": _Field("float", 0.5, _GAP_TOLERANCE),
        "publish_rate_hz": _Field("float", 5.0, _RATE),
        "own_timeout_s": _Field("float", 1.0, _TIMEOUT),
        "mate_timeout_s": _Field("float", 3.0, _TIMEOUT),
        "min_spacing_m": _Field("float", 5.0, _LENGTH),
        "cross_track_gain_per_s": _Field("float", 0.5, _GAIN),
        "allow_nonconvex": _Field("bool", False),
        "predict_input_age": _Field("bool", True),
        "standoff_m": _Field("float", None, _within(0, 1e4, "metres", lo_open=False)),
        "shore_clearance_m": _Field("float", 5.0, _within(0, 1e3, "metres", lo_open=False)),
        "position_error_m": _Field("float", 2.0, _within(0, 100, "metres", lo_open=False)),
    },
    "boat": {
        "id": _Field("str", check=lambda v: None if re.fullmatch(r"[A-Za-z0-9_.-]+", v)
                     else "must be letters, digits, '_', '-' or '.' (it names files and log lines)"),
        "sysid": _Field("int", check=lambda v: None if 1 <= v <= 254
                        else "must be a MAVLink system id in 1..254 (0 is broadcast, 255 is for ground stations)"),
        "autopilot": _Field("str"),
        "team_link": _Field("str"),
        "flavour": _Field("str", "ardupilot", _one_of(FLAVOURS)),
        "signing_key_file": _Field("str", None),
    },
    "mock": {
        "speedup": _Field("float", 1.0, _SPEEDUP),
        "attacker": _Field("str", "greedy", lambda v: _check_attacker(v)),
        "intruder_start": _Field("any", None),
        "intruder_mmsi": _Field("int", 503000001, lambda v: None if 100000000 <= v <= 999999999
                                else "must be a 9-digit MMSI"),
        "ground_station": _Field("str", ""),
        "boat_start": _Field("any", None),
        "faults": _Field("str", ""),
    },
}

_TOP_LEVEL = ("site", "frame", "threat", "team", "boat", "mock")


def _read_table(raw, fields: dict[str, _Field], *, file: Path, where: str) -> dict:
    """Check one TOML table against its fields; return a dict with defaults filled in."""
    if not isinstance(raw, dict):
        raise ConfigError("must be a table", file=file, key=where, value=raw)
    for key in raw:
        if key not in fields:
            raise ConfigError(f"unknown key (known: {', '.join(fields)}){_did_you_mean(key, fields)}",
                              file=file, key=f"{where}.{key}")
    out = {}
    for name, f in fields.items():
        key = f"{where}.{name}"
        if name not in raw:
            if f.default is _REQUIRED:
                raise ConfigError("missing key (it has no default)", file=file, key=key)
            out[name] = f.default
            continue
        v = raw[name]
        if f.kind == "float":
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError("must be a number", file=file, key=key, value=v)
            try:
                v = float(v)
            except OverflowError:       # a TOML integer beyond any float
                raise ConfigError("must be a finite number", file=file, key=key, value=v) from None
            if not math.isfinite(v):
                raise ConfigError("must be a finite number", file=file, key=key, value=v)
        elif f.kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError("must be an integer", file=file, key=key, value=v)
        elif f.kind == "str":
            if not isinstance(v, str):
                raise ConfigError("must be a string", file=file, key=key, value=v)
            if any(ord(c) < 32 or ord(c) == 127 for c in v):
                raise ConfigError("must not contain control characters (NUL, newline, ...)", file=file, key=key,
                                  value=v)
        elif f.kind == "bool":
            if not isinstance(v, bool):
                raise ConfigError("must be true or false", file=file, key=key, value=v)
        if f.check is not None:
            problem = f.check(v)
            if problem:
                raise ConfigError(problem, file=file, key=key, value=v)
        out[name] = v
    return out


# -- connection strings -----------------------------------------------------------

_NET_PREFIXES = ("udpout", "udpin", "udp", "tcp", "tcpin")
_HOST_RE = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.\-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:]+\]")
_SERIAL_RE = re.compile(r"(/dev/[^\s,:]+|COM[0-9]+|\\\\\.\\COM[0-9]+)(,([0-9]+))?")


def validate_connection(text: str) -> str | None:
    """Why a pymavlink-style connection string is wrong, or None if it is fine.

    Accepted: ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``udp:HOST:PORT``,
    ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` (port 1..65535), or a serial device
    ``/dev/ttyUSB0`` / ``COM3`` with an optional ``,BAUD``.

    Examples
    --------
    >>> validate_connection("udpout:127.0.0.1:14550") is None
    True
    >>> validate_connection("/dev/ttyUSB0,57600") is None
    True
    >>> validate_connection("udpin://0.0.0.0:14540")
    "'udpin://...' is MAVSDK's URL form; pymavlink wants 'udpin:HOST:PORT'"
    """
    if not isinstance(text, str) or not text:
        return "empty connection string"
    if text != text.strip():
        return "has leading or trailing spaces"
    m = _SERIAL_RE.fullmatch(text)
    if m:
        if m.group(3) is not None and int(m.group(3)) <= 0:
            return "serial baud rate must be > 0"
        return None
    if text.startswith(("/", "COM")):
        return "serial device must look like /dev/ttyUSB0 or COM3, optionally followed by ,BAUD (e.g. ',57600')"
    prefix, sep, rest = text.partition(":")
    if not sep:
        return ("not a connection string: want udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, "
                "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device[,BAUD]")
    if rest.startswith("//"):
        return f"{prefix + '://...'!r} is MAVSDK's URL form; pymavlink wants {prefix + ':HOST:PORT'!r}"
    if prefix not in _NET_PREFIXES:
        return (f"unknown transport {prefix!r} (known: {', '.join(_NET_PREFIXES)}, or a serial device)"
                f"{_did_you_mean(prefix, _NET_PREFIXES)}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        return f"want {prefix}:HOST:PORT"
    if not _HOST_RE.fullmatch(host):
        return f"bad host {host!r}"
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"port must be an integer in 1..65535, got {port!r}"
    return None


# ----------------------------------------------------------------------------
# GeoJSON
# ----------------------------------------------------------------------------

class _Feature:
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


def _read_geojson(path: Path) -> list[_Feature]:
    text = _read_text(path, "GeoJSON file")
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
            raise ConfigError(f"unknown role (known: {', '.join(ROLES)}){_did_you_mean(role, ROLES)}",
                              file=path, key=f"{where}.properties.role", value=role)
        geom = f.get("geometry")
        name = props.get("name") if isinstance(props.get("name"), str) else None
        feat = _Feature(i, role, geom, name)
        if not isinstance(geom, dict) or "type" not in geom or "coordinates" not in geom:
            raise ConfigError("has no geometry with 'type' and 'coordinates'", file=path, key=feat.label)
        out.append(feat)
    return out


def _positions(coords, *, file: Path, feat: _Feature, what: str) -> np.ndarray:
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


def _rings(coords, *, file: Path, feat: _Feature, what: str) -> list[np.ndarray]:
    """Polygon coordinates -> closed rings as (N, 2) arrays (exterior first)."""
    if not isinstance(coords, list) or not coords:
        raise ConfigError(f"{what}: a Polygon needs at least one ring", file=file, key=feat.label)
    rings = []
    for r, ring_coords in enumerate(coords):
        rname = f"{what}, {'exterior ring' if r == 0 else f'hole {r}'}"
        ring = _positions(ring_coords, file=file, feat=feat, what=rname)
        if ring.shape[0] < 4:
            raise ConfigError(f"{rname}: a ring needs at least 4 positions (first = last), got {ring.shape[0]}",
                              file=file, key=feat.label)
        if not np.array_equal(ring[0], ring[-1]):
            raise ConfigError(
                f"{rname}: the ring is open: its last position {_fmt_ll(*ring[-1])} is not its first "
                f"{_fmt_ll(*ring[0])} (GeoJSON rings repeat the first position at the end)",
                file=file, key=feat.label)
        rings.append(ring)
    return rings


def _polygon_rings(feat: _Feature, *, file: Path, allow_multi: bool) -> list[list[np.ndarray]]:
    gtype = feat.geometry.get("type")
    coords = feat.geometry.get("coordinates")
    if gtype == "Polygon":
        return [_rings(coords, file=file, feat=feat, what="Polygon")]
    if gtype == "MultiPolygon" and allow_multi:
        if not isinstance(coords, list) or not coords:
            raise ConfigError("MultiPolygon: needs at least one polygon", file=file, key=feat.label)
        return [_rings(c, file=file, feat=feat, what=f"polygon {i}") for i, c in enumerate(coords)]
    want = "a Polygon or MultiPolygon" if allow_multi else "one Polygon (holes allowed)"
    hint = ""
    if feat.role == "water" and gtype == "MultiPolygon":
        hint = ": R must be one connected piece of water; split the site or join the pieces"
    if feat.role == "water" and gtype == "LineString":
        hint = ": did you give the shoreline instead of the water area?"
    raise ConfigError(f"geometry must be {want}{hint}", file=file, key=f"{feat.label}.geometry.type", value=gtype)


def _projected_polygon(rings_ll: list[np.ndarray], frame: LocalFrame, *, file: Path, feat: _Feature,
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
            raise ConfigError(f"{what}: invalid polygon: {text} near {_fmt_ll(float(lon), float(lat))}",
                              file=file, key=feat.label)
        raise ConfigError(f"{what}: invalid polygon ({reason})", file=file, key=feat.label)
    if poly.area <= 0:
        raise ConfigError(f"{what}: polygon has zero area", file=file, key=feat.label)
    return poly


# -- S onto R's boundary -------------------------------------------------------

def _dense(line, step_m: float) -> np.ndarray:
    """Points along a (Multi)LineString at most ``step_m`` apart, its vertices included."""
    parts = getattr(line, "geoms", [line])
    pts = [np.asarray(shapely.segmentize(g, step_m).coords)[:, :2] for g in parts if not g.is_empty]
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _beyond(a, b, tol_m: float, *, where: bool = True) -> tuple[float, np.ndarray | None] | None:
    """None if every point of line ``a`` lies within ``tol_m`` of line ``b``; else how far and where.

    The decision is exact (``a`` covered by ``b`` grown by tol_m; the round
    joins of the buffer are 64-gons, so at most 0.03 % of tol_m is lost); only
    the reported distance is sampled (about 2000 points, at least every 5 cm
    on short pieces) along the parts of ``a`` that stick out.
    """
    zone = b.buffer(tol_m, quad_segs=16)
    if zone.covers(a):
        return None
    if not where:
        return math.inf, None
    out = a.difference(zone)
    if out.is_empty:          # numerically on the buffer's edge
        out = a
    pts = _dense(out, max(out.length / 2000.0, 0.05))
    d = shapely.distance(b, shapely.points(pts))
    i = int(np.argmax(d))
    return max(float(d[i]), tol_m), pts[i]


def _gap_m(a: LineString, b: LineString) -> float:
    """Hausdorff distance of two nearly coincident polylines (vertices of each to the other)."""
    va = np.asarray(a.coords)[:, :2]
    vb = np.asarray(b.coords)[:, :2]
    return float(max(shapely.distance(b, shapely.points(va)).max(), shapely.distance(a, shapely.points(vb)).max()))


def _ring_portion(ring: np.ndarray, t1: float, t2: float, forward: bool) -> np.ndarray:
    """The stretch of a closed ring from arc position t1 to t2, going forward or backward."""
    seg = np.hypot(*np.diff(ring, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    perim = float(cum[-1])
    line = LineString(ring)

    def at(t):
        return np.asarray(line.interpolate(t % perim).coords[0][:2])

    if not forward:
        rev = ring[::-1].copy()
        return _ring_portion(rev, perim - t1, perim - t2, True)
    span = (t2 - t1) % perim
    pts = [at(t1)]
    # ring vertices strictly between t1 and t1 + span (going forward, wrapping)
    rel = (cum[:-1] - t1) % perim
    order = np.argsort(rel)
    for i in order:
        if 1e-6 < rel[i] < span - 1e-6:
            pts.append(ring[i])
    pts.append(at(t2))
    out = np.asarray(pts)
    # drop vertices within 1 cm of the previous one (snapped ends next to ring vertices)
    keep = [0]
    for i in range(1, len(out)):
        if np.hypot(*(out[i] - out[keep[-1]])) > 0.01:
            keep.append(i)
    if keep[-1] != len(out) - 1:
        keep[-1] = len(out) - 1
    return out[keep]


def _snap_guarded(s_m: np.ndarray, region: Polygon, frame: LocalFrame, *, file: Path, feat: _Feature,
                  water: Polygon, tol_m: float) -> tuple[np.ndarray, float]:
    """S (metres) -> the stretch of R's boundary it follows, and how far it was moved."""
    s_line = LineString(s_m)
    rings = [np.asarray(region.exterior.coords)] + [np.asarray(h.coords) for h in region.interiors]
    # the ring S follows: the one it lies within tol_m of (else the nearest, for the message)
    ring, worst = None, None
    for r in sorted(rings, key=lambda r: LineString(r).distance(Point(s_m[0]))):
        off = _beyond(s_line, LineString(r), tol_m)
        if off is None:
            ring = r
            break
        if worst is None:
            worst = off
    if ring is None:
        d_max, where = worst
        # Far outside the water: most likely swapped coordinates or the wrong file.
        gap = float(shapely.distance(water, s_line))
        size = float(np.hypot(*(np.asarray(water.bounds[2:]) - np.asarray(water.bounds[:2]))))
        if gap > max(FAR_OUTSIDE_M, size):
            raise ConfigError(
                f"the guarded line lies {gap / 1000:.1f} km from the water polygon (R is {size / 1000:.1f} km "
                "across): are longitude and latitude swapped? GeoJSON positions are [longitude, latitude]",
                file=file, key=feat.label)
        lon, lat = frame.to_lonlat(where[0], where[1])
        ends = shapely.distance(region.boundary, shapely.points(s_m[[0, -1]]))
        raise ConfigError(
            f"the guarded line is not on the water polygon's boundary: {d_max:.2f} m off at "
            f"{_fmt_ll(float(lon), float(lat))} (P1 is {ends[0]:.2f} m off, P2 {ends[1]:.2f} m; "
            f"snapping tolerance {tol_m} m)",
            file=file, key=feat.label)
    rline = LineString(ring)
    t1 = rline.project(Point(s_m[0]))
    t2 = rline.project(Point(s_m[-1]))
    if abs(t1 - t2) < 1e-6:
        raise ConfigError("the guarded line starts and ends at the same point of the water's boundary",
                          file=file, key=feat.label)
    fails = []
    for forward in (True, False):
        portion = _ring_portion(ring, t1, t2, forward)
        if portion.shape[0] < 2:
            continue
        p_line = LineString(portion)
        # S along the boundary, and the boundary between P1 and P2 along S (S must not cut a bay)
        off = _beyond(p_line, s_line, tol_m) or _beyond(s_line, p_line, tol_m)
        if off is None:
            return portion, _gap_m(s_line, p_line)
        fails.append(off)
    gap, at = min(fails, key=lambda f: f[0])
    lon, lat = frame.to_lonlat(at[0], at[1])
    raise ConfigError(
        f"the guarded line leaves the water polygon's boundary between P1 and P2: the boundary is "
        f"{gap:.2f} m from S at {_fmt_ll(float(lon), float(lat))} (snapping tolerance {tol_m} m)",
        file=file, key=feat.label)


# -- the site ----------------------------------------------------------------------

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
    doc = _read_toml(team_path)
    raw = doc.get("site", {})
    site = _read_table(raw, _TABLES["site"], file=team_path, where="site")
    gj = Path(site["geojson"]).expanduser()
    return (gj if gj.is_absolute() else team_path.parent / gj), team_path


def _frame_crs(team_path: Path | None) -> str | None:
    if team_path is None:
        return None
    doc = _read_toml(team_path)
    frame = _read_table(doc.get("frame", {}), _TABLES["frame"], file=team_path, where="frame")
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
    return _load_site(folder, gj_path, team_path, crs)


def _load_site(folder: Path, gj_path: Path, team_path: Path | None, crs: str | None) -> Site:
    feats = _read_geojson(gj_path)
    by_role: dict[str, list[_Feature]] = {r: [] for r in ROLES}
    for f in feats:
        by_role[f.role].append(f)
    for role in ("water", "guarded"):
        if not by_role[role]:
            raise ConfigError(f"no feature with role {role!r} (a site needs one 'water' Polygon and one "
                              "'guarded' LineString)", file=gj_path, key="features")
        if len(by_role[role]) > 1:
            idx = ", ".join(str(f.index) for f in by_role[role])
            raise ConfigError(f"more than one feature with role {role!r} (features {idx}); a site has exactly one",
                              file=gj_path, key="features")
    water_f = by_role["water"][0]
    guard_f = by_role["guarded"][0]
    water_rings = _polygon_rings(water_f, file=gj_path, allow_multi=False)[0]
    if guard_f.geometry.get("type") != "LineString":
        raise ConfigError("geometry must be one LineString (S, P1 first)", file=gj_path,
                          key=f"{guard_f.label}.geometry.type", value=guard_f.geometry.get("type"))
    guarded_ll = _positions(guard_f.geometry.get("coordinates"), file=gj_path, feat=guard_f, what="LineString")
    keep_polys_ll = []       # (feature, rings) per polygon
    for f in by_role["keep_out"]:
        for rings in _polygon_rings(f, file=gj_path, allow_multi=True):
            keep_polys_ll.append((f, rings))

    # drop exact repeats of a position in S (common in GIS exports)
    keep = np.concatenate([[True], np.any(np.diff(guarded_ll, axis=0) != 0, axis=1)])
    guarded_ll = guarded_ll[keep]
    if guarded_ll.shape[0] < 2:
        raise ConfigError("LineString: needs at least 2 distinct positions", file=gj_path, key=guard_f.label)

    # the frame
    where_key = "frame.crs"
    if crs is None:
        ext = water_rings[0]
        c = Polygon(ext).centroid
        frame = LocalFrame.centred(c.x, c.y)
    else:
        try:
            frame = LocalFrame(crs)
        except ValueError as exc:
            raise ConfigError(str(exc), file=team_path, key=where_key, value=crs) from None
    all_ll = water_rings[0]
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
               f"{_fmt_ll(*all_ll[worst])} (limit {100 * MAX_SCALE_ERROR:.1f} %)")
        if crs:
            raise ConfigError(msg + "; choose a CRS whose zone covers the site, or remove frame.crs",
                              file=team_path, key=where_key, value=crs)
        raise ConfigError(msg + "; the site is too large for one local frame", file=gj_path, key=water_f.label)

    water = _projected_polygon(water_rings, frame, file=gj_path, feat=water_f, what="Polygon")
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
        raise ConfigError(f"LineString: the guarded line crosses itself near {_fmt_ll(float(lon), float(lat))}",
                          file=gj_path, key=guard_f.label)

    # R = water minus keep-out areas
    region_poly = water
    for f, rings in keep_polys_ll:
        ko = _projected_polygon(rings, frame, file=gj_path, feat=f, what="Polygon")
        if not ko.intersects(water) or ko.intersection(water).area <= 1e-9 * ko.area:
            c = frame.to_lonlat(*ko.representative_point().coords[0])
            raise ConfigError(f"keep-out area at {_fmt_ll(float(c[0]), float(c[1]))} does not overlap the water "
                              "polygon (wrong coordinates?)", file=gj_path, key=f.label)
        # S inside a keep-out area, or along its edge (then the water beside S is gone): both cut S.
        # Touching S at a point (a breakwater's root at P1 or P2) is fine.
        cut = s_line.intersection(ko)
        if not cut.is_empty and cut.length > 2 * SNAP_TOLERANCE_M:
            s_in = s_line.project(Point(cut.representative_point()))
            c = frame.to_lonlat(*cut.representative_point().coords[0])
            raise ConfigError(f"keep-out area cuts the guarded line: {cut.length:.1f} m of S lie inside it, "
                              f"around s = {s_in:.0f} m {_fmt_ll(float(c[0]), float(c[1]))}",
                              file=gj_path, key=f.label)
        region_poly = region_poly.difference(ko)
    if region_poly.is_empty or region_poly.area <= 0:
        raise ConfigError("the keep-out areas cover all of the water", file=gj_path, key="keep_out")
    if isinstance(region_poly, MultiPolygon) or region_poly.geom_type != "Polygon":
        parts = len(getattr(region_poly, "geoms", [region_poly]))
        raise ConfigError(f"the keep-out areas cut the water into {parts} separate pieces; R must be one "
                          "connected piece of water", file=gj_path, key="keep_out")

    # Rounded GIS coordinates make a straight shore wiggle by millimetres; a polygon that close
    # to its convex hull is taken as convex (its hull), as S is snapped onto R's boundary.
    convexified_m = 0.0
    if not region_poly.interiors and not keep_polys_ll:
        hull = region_poly.convex_hull
        if hull.area - region_poly.area > 1e-9 * hull.area:
            ring_l = LineString(region_poly.exterior.coords)
            hull_l = LineString(hull.exterior.coords)
            if _beyond(ring_l, hull_l, CONVEX_TOLERANCE_M, where=False) is None:
                region_poly = Polygon(hull.exterior.coords)
                convexified_m = _gap_m(ring_l, hull_l)
    snapped, snap_m = _snap_guarded(s_m, region_poly, frame, file=gj_path, feat=guard_f, water=water,
                                    tol_m=SNAP_TOLERANCE_M)
    try:
        boundary = Boundary(snapped)
        region = Region(region_poly, boundary)
    except GuidanceError as exc:
        raise ConfigError(f"the guidance core rejects the geometry: {exc}", file=gj_path,
                          key=guard_f.label) from None
    s_ll = frame.points_to_lonlat(boundary.vertices)

    def frozen(a):
        a = np.array(a, dtype=float)
        a.setflags(write=False)
        return a

    scen_dir = folder / "scenarios"
    scenarios = tuple(sorted(scen_dir.glob("*.toml"))) if scen_dir.is_dir() else ()
    return Site(
        folder=folder.resolve(),
        geojson_path=gj_path.resolve(),
        frame=frame,
        region=region,
        boundary=boundary,
        water_lonlat=tuple(frozen(r) for r in water_rings),
        guarded_lonlat=frozen(s_ll),
        keep_out_lonlat=tuple(tuple(frozen(r) for r in rings) for _, rings in keep_polys_ll),
        scenarios=scenarios,
        snap_m=float(snap_m),
        convexified_m=float(convexified_m),
        team_path=None if team_path is None else team_path.resolve(),
    )


# ----------------------------------------------------------------------------
# the team file
# ----------------------------------------------------------------------------

def _pairs(value, *, file: Path, key: str) -> tuple[tuple[float, float], ...]:
    """[lon, lat] or [[lon, lat], ...] -> tuple of pairs."""
    def is_num(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        try:
            return math.isfinite(v)
        except OverflowError:           # an integer beyond any float
            return False

    if isinstance(value, list) and len(value) == 2 and all(is_num(v) for v in value):
        value = [value]
    if not isinstance(value, list) or not value or not all(
            isinstance(p, list) and len(p) == 2 and all(is_num(v) for v in p) for p in value):
        raise ConfigError("must be [lon_deg, lat_deg] or a list of such pairs", file=file, key=key, value=value)
    out = []
    for j, (lon, lat) in enumerate(value):
        if abs(lat) > 90 or abs(lon) > 180:
            hint = "; this looks like [lat, lon]: the order is [lon_deg, lat_deg]" if abs(lat) > 90 >= abs(lon) else ""
            raise ConfigError(f"position {j} is out of range{hint}", file=file, key=key, value=[lon, lat])
        out.append((float(lon), float(lat)))
    return tuple(out)


def _default_intruder_start(site: Site) -> tuple[float, float]:
    """A point of R far from S: the exterior vertex of R farthest from S, pulled 10 % toward S's midpoint."""
    ext = np.asarray(site.region.polygon.exterior.coords)[:-1]
    d = shapely.distance(site.boundary.line, shapely.points(ext))
    far = ext[int(np.argmax(d))]
    mid = site.boundary.point_at(site.length_m / 2)
    p = far + 0.1 * (mid - far)
    if not site.region.contains(p):
        p = np.asarray(site.region.polygon.point_on_surface().coords[0])
    lon, lat = site.frame.to_lonlat(p[0], p[1])
    return (float(lon), float(lat))


def load_team(path, *, crs: str | None = None) -> TeamConfig:
    """Load and validate a team file and its site.

    Parameters
    ----------
    path : str or Path
        The team TOML file, or a site folder holding ``team.toml``.
    crs : str, optional
        Projected CRS for the frame; overrides the file's ``frame.crs``.

    Returns
    -------
    TeamConfig
        Everything checked: keys, types, ranges, connection strings, signing
        key files, boat ids and system ids, the site's geometry, and the team
        against the site (min spacing times n fits on S; the paper law only on
        a convex R unless ``team.allow_nonconvex``; mock start points in the
        water).

    Raises
    ------
    ConfigError
        For every defect, naming the file, the key and the value.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "team.toml"
    doc = _read_toml(path)
    for key in doc:
        if key not in _TOP_LEVEL:
            raise ConfigError(f"unknown table or key (known: {', '.join(_TOP_LEVEL)}){_did_you_mean(key, _TOP_LEVEL)}",
                              file=path, key=key)
    site_t = _read_table(doc.get("site", {}), _TABLES["site"], file=path, where="site")
    frame_t = _read_table(doc.get("frame", {}), _TABLES["frame"], file=path, where="frame")
    for name in ("threat", "team"):
        if name not in doc:
            raise ConfigError(f"missing table [{name}]", file=path, key=name)
    threat = Threat(**_read_table(doc["threat"], _TABLES["threat"], file=path, where="threat"))
    team = Team(**_read_table(doc["team"], _TABLES["team"], file=path, where="team"))
    if team.setpoint_gap_tolerance_s < 1.5 / team.setpoint_rate_hz:
        raise ConfigError(f"must be at least 1.5 setpoint periods ({1.5 / team.setpoint_rate_hz:g} s at "
                          f"setpoint_rate_hz = {team.setpoint_rate_hz:g}): every normal period would count "
                          "as missed", file=path, key="team.setpoint_gap_tolerance_s",
                          value=team.setpoint_gap_tolerance_s)

    raw_boats = doc.get("boat")
    if raw_boats is None:
        raise ConfigError("no [[boat]] tables: the team needs at least one boat", file=path, key="boat")
    if not isinstance(raw_boats, list):
        raise ConfigError("must be an array of tables: write [[boat]], not [boat]", file=path, key="boat")
    boats = []
    seen_id: dict[str, int] = {}
    seen_sysid: dict[int, int] = {}
    seen_link: dict[str, tuple[int, str]] = {}
    for i, raw in enumerate(raw_boats):
        label = f"boat[{i}]"
        if isinstance(raw, dict) and isinstance(raw.get("id"), str):
            label = f"boat[{i}] (id {raw['id']!r})"
        b = _read_table(raw, _TABLES["boat"], file=path, where=label)
        if b["id"] in seen_id:
            raise ConfigError(f"duplicate boat id (also boat[{seen_id[b['id']]}])", file=path,
                              key=f"{label}.id", value=b["id"])
        seen_id[b["id"]] = i
        if b["sysid"] in seen_sysid:
            raise ConfigError(f"duplicate MAVLink system id (also boat[{seen_sysid[b['sysid']]}])", file=path,
                              key=f"{label}.sysid", value=b["sysid"])
        seen_sysid[b["sysid"]] = i
        for name in ("autopilot", "team_link"):
            problem = validate_connection(b[name])
            if problem:
                raise ConfigError(f"bad connection string: {problem}", file=path, key=f"{label}.{name}",
                                  value=b[name])
            if b[name] in seen_link:
                j, other = seen_link[b[name]]
                raise ConfigError(f"connection string already used by boat[{j}].{other}", file=path,
                                  key=f"{label}.{name}", value=b[name])
            seen_link[b[name]] = (i, name)
        if b["signing_key_file"] is not None:
            kp = Path(b["signing_key_file"]).expanduser()
            b["signing_key_file"] = (kp if kp.is_absolute() else path.parent / kp).resolve()
        boat = Boat(**b)
        boat.signing_key()          # fail now, not when the daemon opens its link
        boats.append(boat)

    mock_raw = _read_table(doc.get("mock", {}), _TABLES["mock"], file=path, where="mock")
    if mock_raw["faults"]:
        fp = Path(mock_raw["faults"]).expanduser()
        fp = (fp if fp.is_absolute() else path.parent / fp).resolve()
        if not fp.is_file():
            raise ConfigError(f"the mock's faults file {fp} does not exist (the path is relative to the team file)",
                              file=path, key="mock.faults", value=mock_raw["faults"])
        mock_raw["faults"] = fp
    else:
        mock_raw["faults"] = None
    if mock_raw["ground_station"]:
        problem = validate_connection(mock_raw["ground_station"])
        if problem:
            raise ConfigError(f"bad connection string: {problem}", file=path, key="mock.ground_station",
                              value=mock_raw["ground_station"])

    gj = Path(site_t["geojson"]).expanduser()
    gj = gj if gj.is_absolute() else path.parent / gj
    site = _load_site(gj.parent, gj, path, crs if crs is not None else frame_t["crs"])

    # the team against the site
    n = len(boats)
    L = site.length_m
    if team.min_spacing_m * n > L:
        raise ConfigError(
            f"the guarded line is too short for the team: {n} boats x min_spacing_m {team.min_spacing_m:g} m "
            f"= {team.min_spacing_m * n:g} m > L = {L:.1f} m", file=path, key="team.min_spacing_m",
            value=team.min_spacing_m)
    if team.law == "paper" and not site.is_convex and not team.allow_nonconvex:
        raise ConfigError(
            f"law 'paper' is proven only for a convex water region (paper eq. 11, Theorem 1), and this site is "
            f"non-convex ({site.nonconvex_reason}); use law = \"certified\" (it takes the shortest-path "
            "distance in R), or set team.allow_nonconvex = true to run the paper law unproven",
            file=path, key="team.law", value=team.law)
    if mock_raw["intruder_start"] is None:
        intr = (_default_intruder_start(site),)
    else:
        intr = _pairs(mock_raw["intruder_start"], file=path, key="mock.intruder_start")
    if mock_raw["boat_start"] is None:
        bstart = tuple((float(a), float(b)) for a, b in site.static_barrier_lonlat(n))
    else:
        bstart = _pairs(mock_raw["boat_start"], file=path, key="mock.boat_start")
        if len(bstart) != n:
            raise ConfigError(f"needs one [lon, lat] per boat ({n}), got {len(bstart)}", file=path,
                              key="mock.boat_start")
    for key, pts in (("mock.intruder_start", intr), ("mock.boat_start", bstart)):
        for j, (lon, lat) in enumerate(pts):
            if not bool(site.contains_lonlat(lon, lat)):
                x, y = site.to_local(lon, lat)
                d = float(shapely.distance(site.region.polygon, Point(float(x), float(y))))
                raise ConfigError(f"position {j} is not in the water ({d:.0f} m outside R, keep-out areas "
                                  "excluded)", file=path, key=key, value=[lon, lat])
    mock_raw["intruder_start"] = intr
    mock_raw["boat_start"] = bstart
    mock = Mock(**mock_raw)
    return TeamConfig(path=path.resolve(), site=site, threat=threat, team=team, boats=tuple(boats), mock=mock)
