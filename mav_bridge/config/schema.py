"""The team file's schema reader: tables with defaults, types, ranges and unknown keys refused;
connection strings; the small helpers every loader of ours shares (reading a file or TOML
with an error that names it, "did you mean")."""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from pathlib import Path

from ..errors import ConfigError
from .hull import (DEFAULT_ACCEL_M_S2, DEFAULT_LATENCY_S, DEFAULT_TURN_RATE_DEG_S, check_accel, check_latency,
                   check_turn_rate)

LAWS = ("certified", "paper")
FLAVOURS = ("ardupilot", "px4")
ENGAGE_MODES = ("manual", "auto")
#: what the autopilot does at a fence breach: report it, hold position, or return to launch
FENCE_ACTIONS = ("report", "hold", "rtl")


def did_you_mean(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def fmt_ll(lon: float, lat: float) -> str:
    return f"(lon {lon:.6f}, lat {lat:.6f})"


def read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} does not exist", file=path) from None
    except IsADirectoryError:
        raise ConfigError(f"{what} is a directory, not a file", file=path) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"cannot read {what} ({exc})", file=path) from None


def read_toml(path: Path) -> dict:
    text = read_text(path, "team file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", file=path) from None
    except RecursionError:
        raise ConfigError("invalid TOML: arrays or tables nested too deeply", file=path) from None



# -- a small schema reader: defaults, types, unknown keys -----------------------

REQUIRED = object()


class Field:
    def __init__(self, kind, default=REQUIRED, check=None):
        self.kind = kind          # "float", "int", "str", "bool", "any"
        self.default = default
        self.check = check        # callable(value) -> error text or None


def positive(v):
    return None if v > 0 else "must be > 0"


def non_negative(v):
    return None if v >= 0 else "must be >= 0"


def within(lo, hi, why: str, *, lo_open: bool = True):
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


#: plausibility bounds (see within)
MAX_SPEED_M_S = 200.0
_SPEED = within(0, MAX_SPEED_M_S, "m/s; 200 m/s is about 390 kn: km/h or knots given as m/s?")
_EPS = within(0.01, 1e6, "metres; below GPS resolution or beyond any site", lo_open=False)
_TIMEOUT = (lambda v: positive(v) or within(0.05, 3600.0, "seconds", lo_open=False)(v))
_GAP_TOLERANCE = (lambda v: positive(v) or within(
    0.02, 3.0, "seconds; ArduPilot stops a boat whose velocity target is 3 s old (GUID_TIMEOUT)",
    lo_open=False)(v))
_SETPOINT_RATE = (lambda v: positive(v) or within(
    2.0, 100.0, "Hz; PX4 leaves OFFBOARD below 2 Hz, and a link carries at most about 50 Hz of setpoints",
    lo_open=False)(v))
_RATE = (lambda v: positive(v) or within(0.1, 100.0, "Hz", lo_open=False)(v))
_LENGTH = within(0, 1e6, "metres", lo_open=False)
_GAIN = within(0, 100.0, "per second", lo_open=False)


def one_of(choices):
    def check(v):
        if v in choices:
            return None
        return f"must be one of {', '.join(repr(c) for c in choices)}{did_you_mean(v, choices)}"
    return check


TABLES: dict[str, dict[str, Field]] = {
    "site": {"geojson": Field("str", "site.geojson")},
    "frame": {"crs": Field("str", None)},
    "threat": {
        "v_i_m_s": Field("float", check=_SPEED),
        "eps_m": Field("float", check=lambda v: positive(v) or _EPS(v)),
        "track_timeout_s": Field("float", 5.0, _TIMEOUT),
        # the intruder's limits (mav_bridge.config.hull); absent: kinematic, the worst case
        "lat_accel_m_s2": Field("float", None, check_accel),
        "accel_m_s2": Field("float", None, check_accel),
    },
    "team": {
        "v_r_m_s": Field("float", check=_SPEED),
        "law": Field("str", "certified", one_of(LAWS)),
        "delta_m": Field("float", 1.0, _LENGTH),
        "engage": Field("str", "manual", one_of(ENGAGE_MODES)),
        "setpoint_rate_hz": Field("float", 10.0, _SETPOINT_RATE),
        "setpoint_gap_tolerance_s": Field("float", 0.5, _GAP_TOLERANCE),
        "publish_rate_hz": Field("float", 5.0, _RATE),
        "own_timeout_s": Field("float", 1.0, _TIMEOUT),
        "mate_timeout_s": Field("float", 3.0, _TIMEOUT),
        "min_spacing_m": Field("float", 5.0, _LENGTH),
        "cross_track_gain_per_s": Field("float", 0.5, _GAIN),
        "allow_nonconvex": Field("bool", False),
        "predict_input_age": Field("bool", True),
        "standoff_m": Field("float", None, within(0, 1e4, "metres", lo_open=False)),
        "shore_clearance_m": Field("float", 5.0, within(0, 1e3, "metres", lo_open=False)),
        "position_error_m": Field("float", 2.0, within(0, 100, "metres", lo_open=False)),
        # the hull envelope (mav_bridge.config.hull); brake_m_s2 None: as accel_m_s2
        "accel_m_s2": Field("float", DEFAULT_ACCEL_M_S2, check_accel),
        "brake_m_s2": Field("float", None, check_accel),
        "turn_rate_deg_s": Field("float", DEFAULT_TURN_RATE_DEG_S, check_turn_rate),
        "latency_s": Field("float", DEFAULT_LATENCY_S, check_latency),
    },
    "boat": {
        "id": Field("str", check=lambda v: None if re.fullmatch(r"[A-Za-z0-9_.-]+", v)
                     else "must be letters, digits, '_', '-' or '.' (it names files and log lines)"),
        "sysid": Field("int", check=lambda v: None if 1 <= v <= 254
                        else "must be a MAVLink system id in 1..254 (0 is broadcast, 255 is for ground stations)"),
        "autopilot": Field("str"),
        "team_link": Field("str"),
        "flavour": Field("str", "ardupilot", one_of(FLAVOURS)),
        "signing_key_file": Field("str", None),
        # a boat's own hull (mav_bridge.config.hull); None: the [team] value
        "accel_m_s2": Field("float", None, check_accel),
        "brake_m_s2": Field("float", None, check_accel),
        "turn_rate_deg_s": Field("float", None, check_turn_rate),
        "latency_s": Field("float", None, check_latency),
    },
    "fence": {
        "margin_m": Field("float", 0.5, within(0, 1e3, "metres", lo_open=False)),
        "action": Field("str", "hold", one_of(FENCE_ACTIONS)),
        "max_vertices": Field("int", 100, lambda v: None if 3 <= v <= 10_000
                              else "must be in 3..10000 (the autopilot's fence storage, in vertices)"),
        "require": Field("bool", False),
    },
}

#: the team file's top-level tables; ``[mock]`` belongs to the simulated world (``sitl_mock.teamfile``)
TOP_LEVEL = ("site", "frame", "threat", "team", "boat", "fence", "mock")


def read_table(raw, fields: dict[str, Field], *, file: Path, where: str) -> dict:
    """Check one TOML table against its fields; return a dict with defaults filled in."""
    if not isinstance(raw, dict):
        raise ConfigError("must be a table", file=file, key=where, value=raw)
    for key in raw:
        if key not in fields:
            raise ConfigError(f"unknown key (known: {', '.join(fields)}){did_you_mean(key, fields)}",
                              file=file, key=f"{where}.{key}")
    out = {}
    for name, f in fields.items():
        key = f"{where}.{name}"
        if name not in raw:
            if f.default is REQUIRED:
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
                f"{did_you_mean(prefix, _NET_PREFIXES)}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        return f"want {prefix}:HOST:PORT"
    if not _HOST_RE.fullmatch(host):
        return f"bad host {host!r}"
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"port must be an integer in 1..65535, got {port!r}"
    return None


