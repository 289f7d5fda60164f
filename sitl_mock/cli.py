"""``usv-intercept mock TEAM_CONFIG``: the whole mock world for a site's team in one process.

Reads the team file with ``mav_bridge.config.load_team`` (and its ``[mock]`` table
with ``sitl_mock.teamfile.load_mock``), turns it into plain ``WorldConfig`` parameters,
and runs the world until SIGINT/SIGTERM (exit 0, every socket closed) or,
with ``--exit-when-done``, until every intruder has an outcome. Faults and
other mock knobs come from command-line flags and an optional ``--faults``
TOML file (docs/INTERFACES.md, section "Mock"). One log line per notable
event goes to stderr.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import signal
import sys
import tomllib
from pathlib import Path

from mav_bridge.errors import ConfigError, UsageError

from .radio import parse_bound, window_ok

__all__ = ["add_arguments", "run", "build_world_config", "load_faults", "parse_window_spec"]

LOG = logging.getLogger("sitl_mock")

_FAULT_KEYS = {
    "seed": int, "gps_lock_s": float, "gps_noise_m": float, "intruder_knows": str, "intruder_go": str,
    "intruder_delay_s": float, "intruder_wait_max_s": float, "attacker_params": dict, "boat": dict,
    "radio": dict, "partition": list, "link_cut": list, "boats": dict, "ais": dict, "soak": dict,
}
_BOUND = "bound"            # a window bound: a number (absolute s) or a string "+N" (N s after the go)
_HULL_KEYS = {"max_speed_m_s": float, "max_reverse_speed_m_s": float, "max_accel_m_s2": float,
              "max_brake_m_s2": float, "max_turn_rate_deg_s": float, "current_north_m_s": float, "current_east_m_s": float,
              "guided_timeout_s": float, "offboard_loss_timeout_s": float, "ekf_origin_auto": bool,
              "cruise_speed_m_s": float}
_RADIO_KEYS = {"loss": float, "latency_s": float, "jitter_s": float, "duplicate": float,
               "start_s": _BOUND, "end_s": _BOUND}
_AIS_KEYS = {"jump_at_s": float, "jump_m": float, "jump_duration_s": float, "jump_bearing_deg": float,
             "stale_at_s": float}
_SOAK_KEYS = {"respawn": bool, "delay_s": list, "min_distance_m": float}
_BOAT_KEYS = {"gps_noise_m": float, "gps_lock_s": float, "heading_deg": float, "udpout": str, **_HULL_KEYS}


def _port_base(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= v <= 65000:
        raise argparse.ArgumentTypeError(f"must be 0 (free ports) or a port up to 65000 (got {v})")
    return v


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    from guidance.attackers import ATTACKERS

    from .world import GCS_TCP_BASE

    parser.description = (
        (parser.description or "") + ". Each boat's autopilot listens on its UDP port from the team file (the "
        f"daemon's link) and, for ground stations beside the daemon, on TCP {GCS_TCP_BASE} + 10 N and "
        f"{GCS_TCP_BASE + 1} + 10 N for boat N (0, 1, ... in team-file order), as ArduPilot SITL numbers its extra "
        f"ports: e.g. mavproxy.py --master tcp:127.0.0.1:{GCS_TCP_BASE}, or a QGroundControl TCP link. Every link "
        "gets the telemetry and its own replies; commands from any of them act on the one autopilot. The ports "
        "are printed at start-up.")
    parser.add_argument("team_config", metavar="TEAM_CONFIG", help="team TOML file (or a site folder holding team.toml)")
    parser.add_argument("--flavour", choices=("ardupilot", "px4"), default=None,
                        help="autopilot flavour for every boat: ardupilot or px4 (default: each boat's 'flavour' "
                             "in the team file)")
    parser.add_argument("--speedup", type=float, default=None, metavar="X",
                        help="simulated seconds per wall second, in (0, 1000] (default: [mock] speedup)")
    # checked (with the choices named) in build_world_config, before any socket opens: one line, exit 2
    parser.add_argument("--attacker", default=None, metavar="POLICY",
                        help=f"intruder policy: {', '.join(ATTACKERS)} (default: [mock] attacker)")
    parser.add_argument("--results", type=Path, default=None, metavar="FILE",
                        help="write outcomes and counters as JSON here (default: none)")
    parser.add_argument("--trace", type=Path, default=None, metavar="FILE",
                        help="write TRUE states as JSON lines at 5 Hz here (default: none)")
    parser.add_argument("--tlog-dir", type=Path, default=None, metavar="DIR",
                        help="write one <boat id>.tlog per autopilot here (default: none)")
    parser.add_argument("--gcs-tcp-base", type=_port_base, default=None, metavar="PORT",
                        help=f"first ground-station TCP port: boat N listens on PORT + 10 N and PORT + 1 + 10 N; "
                             f"0 = free ports (default: {GCS_TCP_BASE}; a default port in use is replaced by a "
                             "free one, and the start-up lines say which)")
    parser.add_argument("--no-gcs-tcp", action="store_true",
                        help="no ground-station TCP ports (only the autopilot UDP ports)")
    parser.add_argument("--exit-when-done", action="store_true",
                        help="exit 0 about 1 s (simulated) after every intruder has an outcome")
    parser.add_argument("--t-max", type=float, default=None, metavar="S",
                        help="simulated seconds after the intruders set off; undecided ones get 'timeout' "
                             "(default: no limit)")
    g = parser.add_argument_group("faults and knobs (override the --faults file)")
    g.add_argument("--faults", type=Path, default=None, metavar="FILE",
                   help="TOML file of mock knobs (docs/INTERFACES.md 'Mock'; default: [mock] faults, else none)")
    g.add_argument("--seed", type=int, default=None, metavar="N", help="seed of every random choice (default 0)")
    g.add_argument("--gps-lock", type=float, default=None, metavar="S",
                   help="cold start: seconds until a boat has a position and can arm (default 43)")
    g.add_argument("--gps-noise", type=float, default=None, metavar="M",
                   help="GPS error sigma per axis, m (default 0)")
    g.add_argument("--radio-loss", type=float, default=None, metavar="P",
                   help="loss probability per hop, every link (default 0)")
    g.add_argument("--radio-latency", type=float, default=None, metavar="S",
                   help="delay per hop, every link, s (default 0)")
    g.add_argument("--radio-jitter", type=float, default=None, metavar="S",
                   help="extra delay U(0, S) per hop, s (default 0)")
    g.add_argument("--radio-duplicate", type=float, default=None, metavar="P",
                   help="duplication probability (default 0)")
    g.add_argument("--partition", action="append", default=[], metavar="SPEC",
                   help="cut groups of links apart: 'b1,b2/b3@T0-T1' (repeatable; '@T0-' means to the end; "
                        "'+T' = T s after the intruders set off)")
    g.add_argument("--link-cut", action="append", default=[], metavar="SPEC",
                   help="cut a boat's autopilot link: 'b1@T0-T1' (repeatable; '+T' = T s after the intruders "
                        "set off, e.g. 'b2@+15-+20')")
    g.add_argument("--intruder-knows", choices=("radio", "true"), default=None,
                   help="what the intruder policy sees of the boats: radio or true (default radio)")
    g.add_argument("--intruder-go", choices=("engaged", "immediate"), default=None,
                   help="when intruders set off: engaged (once every boat is armed in GUIDED/OFFBOARD, the "
                        "default) or immediate")


# ---------------------------------------------------------------------------- parsing helpers
def parse_window_spec(text: str, *, what: str) -> tuple[str, object, object]:
    """'NAMES@T0-T1' -> (NAMES, t0, t1); '@T0-' or no window: open-ended.

    A bound written '+T' is T simulated seconds after the intruders set off (``AfterGo(T)``).

    >>> parse_window_spec("b1,b2/b3@10-20.5", what="--partition")
    ('b1,b2/b3', 10.0, 20.5)
    >>> parse_window_spec("b1", what="--link-cut")
    ('b1', 0.0, inf)
    >>> parse_window_spec("b2@+15-+20", what="--link-cut")
    ('b2', AfterGo(offset_s=15.0), AfterGo(offset_s=20.0))
    """
    names, _, window = text.partition("@")
    if not names.strip():
        raise UsageError(f"{what} {text!r}: no link names before '@'")
    t0, t1 = 0.0, math.inf
    if window:
        a, sep, b = window.partition("-")
        try:
            t0 = parse_bound(a) if a.strip() else 0.0
            t1 = parse_bound(b) if b.strip() else math.inf
        except ValueError:
            raise UsageError(f"{what} {text!r}: the window must be T0-T1 in simulated seconds "
                             "('+T' = T s after the intruders set off)") from None
        if not sep or not window_ok(t0, t1) or (isinstance(t0, float) and t0 < 0):
            raise UsageError(f"{what} {text!r}: the window must be T0-T1 with 0 <= T0 <= T1")
    return names.strip(), t0, t1


def _typed(table: dict, keys: dict, *, file, where: str) -> dict:
    out = {}
    for k, v in table.items():
        if k not in keys:
            raise ConfigError(f"unknown key (known: {', '.join(keys)})", file=file, key=f"{where}{k}")
        want = keys[k]
        if want is _BOUND:
            try:
                v = parse_bound(v)
                if isinstance(v, float) and not (math.isfinite(v) and v >= 0):
                    raise ValueError
            except ValueError:
                raise ConfigError("must be a number of simulated seconds >= 0, or a string '+N' (N s after the "
                                  "intruders set off)", file=file, key=f"{where}{k}", value=v) from None
        elif want is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError("must be a finite number", file=file, key=f"{where}{k}", value=v)
            v = float(v)
        elif not isinstance(v, want) or (want is int and isinstance(v, bool)):
            raise ConfigError(f"must be a {want.__name__}", file=file, key=f"{where}{k}", value=v)
        out[k] = v
    return out


def log_to_stderr(prefix: str) -> logging.Handler:
    """The world's log on stderr, each line led by ``prefix`` (a world process's own log, not its
    parent's); returns the handler, for a caller that removes it again."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{prefix} %(message)s"))
    LOG.addHandler(handler)
    LOG.setLevel(logging.INFO)
    LOG.propagate = False
    return handler


def load_faults(path: Path | None) -> dict:
    """Read and check a --faults TOML file (every key named on error)."""
    if path is None:
        return {}
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("faults file does not exist", file=path) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read faults file ({exc})", file=path) from None
    out = _typed(doc, _FAULT_KEYS, file=path, where="")
    if "boat" in out:
        out["boat"] = _typed(out["boat"], _HULL_KEYS, file=path, where="boat.")
    if "radio" in out:
        radio = dict(out["radio"])
        links = radio.pop("link", {})
        if not isinstance(links, dict):
            raise ConfigError("must be a table of link name -> faults", file=path, key="radio.link")
        out["radio"] = _typed(radio, _RADIO_KEYS, file=path, where="radio.")
        out["radio_links"] = {name: _typed(t if isinstance(t, dict) else {"?": t}, _RADIO_KEYS, file=path,
                                           where=f"radio.link.{name}.") for name, t in links.items()}
    if "boats" in out:
        out["boats"] = {bid: _typed(t if isinstance(t, dict) else {"?": t}, _BOAT_KEYS, file=path,
                                    where=f"boats.{bid}.") for bid, t in out["boats"].items()}
    if "ais" in out:
        out["ais"] = _typed(out["ais"], _AIS_KEYS, file=path, where="ais.")
        for k, v in out["ais"].items():
            if k != "jump_bearing_deg" and v < 0:
                raise ConfigError("must be >= 0", file=path, key=f"ais.{k}", value=v)
    if "soak" in out:
        soak = out["soak"] = _typed(out["soak"], _SOAK_KEYS, file=path, where="soak.")
        if "delay_s" in soak:
            d = soak["delay_s"]
            if (len(d) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                                   for x in d) or not 0 <= d[0] <= d[1]):
                raise ConfigError("must be [lo, hi] seconds with 0 <= lo <= hi", file=path, key="soak.delay_s",
                                  value=d)
        if soak.get("min_distance_m", 0.0) < 0:
            raise ConfigError("must be >= 0 metres", file=path, key="soak.min_distance_m",
                              value=soak["min_distance_m"])
    for key, fields in (("partition", {"groups": list, "start_s": _BOUND, "end_s": _BOUND}),
                        ("link_cut", {"boat": str, "start_s": _BOUND, "end_s": _BOUND})):
        rows = []
        for i, t in enumerate(out.get(key, [])):
            if not isinstance(t, dict):
                raise ConfigError("must be an array of tables ([[%s]])" % key, file=path, key=f"{key}[{i}]")
            row = _typed(t, fields, file=path, where=f"{key}[{i}].")
            if not window_ok(row.get("start_s", 0.0), row.get("end_s", math.inf)):
                raise ConfigError("the window ends before it starts", file=path, key=f"{key}[{i}].end_s",
                                  value=str(row["end_s"]))
            rows.append(row)
        out[key] = rows
    return out


def _udp(text: str, *, file, key: str) -> tuple[str, str, int]:
    """'udpout:H:P' / 'udpin:H:P' / 'udp:H:P' -> (kind, host, port)."""
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpout", "udpin", "udp") or not host or not port.isdigit():
        raise ConfigError("the mock world speaks UDP only: want 'udpout:HOST:PORT' (or udpin:/udp:)",
                          file=file, key=key, value=text)
    return kind, host.strip("[]"), int(port)


# ---------------------------------------------------------------------------- building the world
def _startup_params(team) -> dict:
    """The team file's ``[autopilot_params]`` a mock autopilot starts with: what the SITL backend sets
    on a SITL (``lab.sitl.autopilot_params``), less the fence's FENCE_* (those go with the fence upload,
    ``mav_bridge.fence.FENCE_PARAM_PREFIX``, which the world may not import)."""
    table = dict(getattr(team, "autopilot_params", None) or {})
    return {k: v for k, v in table.items() if not k.startswith("FENCE_")}


def build_world_config(team, args, faults: dict, mock=None):
    """Plain ``WorldConfig`` from a loaded team file, the parsed arguments and the faults dict.

    ``mock`` is the team file's ``[mock]`` table (``sitl_mock.teamfile.load_mock``; read here when not given).
    """
    import numpy as np

    from guidance.attackers import ATTACKERS

    from .dynamics import BoatParams
    from .intruder import IntruderSpec
    from .radio import LinkFaults, Partition
    from .world import BoatSpec, IntruderSetup, WorldConfig

    from mav_bridge.config import team_threat

    from .teamfile import boat_params, load_mock

    path = team.path
    mock = load_mock(team) if mock is None else mock
    speedup = args.speedup if args.speedup is not None else mock.speedup
    if not (math.isfinite(speedup) and 0 < speedup <= 1000):
        raise UsageError(f"--speedup must be a number in (0, 1000] (got {speedup})")
    attacker = args.attacker or mock.attacker
    if attacker not in ATTACKERS:
        raise UsageError(f"--attacker {attacker!r} is not a policy (choose from {', '.join(ATTACKERS)})")
    if args.t_max is not None and not args.t_max > 0:
        raise UsageError(f"--t-max must be > 0 simulated seconds (got {args.t_max})")
    seed = args.seed if args.seed is not None else faults.get("seed", 0)
    gps_lock = args.gps_lock if args.gps_lock is not None else faults.get("gps_lock_s", 43.0)
    gps_noise = args.gps_noise if args.gps_noise is not None else faults.get("gps_noise_m", 0.0)
    if gps_lock < 0 or gps_noise < 0:
        raise UsageError("--gps-lock and --gps-noise must be >= 0")
    hull = dict(faults.get("boat", {}))
    per_boat = faults.get("boats", {})
    unknown = sorted(set(per_boat) - {b.id for b in team.boats})
    if unknown:
        raise ConfigError(f"names unknown boats {unknown}", file=args.faults, key="boats")
    hosts = set()
    boats = []
    for b, (lon, lat) in zip(team.boats, mock.boat_start):
        kind, host, port = _udp(b.autopilot, file=path, key=f"boat {b.id!r} autopilot")
        tkind, thost, tport = _udp(b.team_link, file=path, key=f"boat {b.id!r} team_link")
        hosts |= {host if kind == "udpout" else "127.0.0.1", thost if tkind == "udpout" else "127.0.0.1"}
        over = {**hull, **per_boat.get(b.id, {})}
        boat_kw = {k: over.pop(k) for k in list(over) if k in BoatParams.__dataclass_fields__}
        try:        # the team file's hull ([mock.hull] over it); a worse one than the team file's is a hull_fault
            params, hull_fault = boat_params(team, b.id, boat_kw, mock.hull)
        except ValueError as exc:
            raise ConfigError(str(exc), file=args.faults, key=f"boats.{b.id}") from None
        udpout = None
        if kind != "udpout":           # the daemon listens: the mock sends to it
            udpout = (host, port)
            port = 0
        if "udpout" in over:
            _, h2, p2 = _udp(over.pop("udpout"), file=args.faults, key=f"boats.{b.id}.udpout")
            if udpout is not None:
                raise ConfigError("the autopilot link already sends to the daemon's udpin port",
                                  file=args.faults, key=f"boats.{b.id}.udpout")
            udpout = (h2, p2)
        cuts = tuple((c.get("start_s", 0.0), c.get("end_s", math.inf)) for c in faults.get("link_cut", [])
                     if c.get("boat") == b.id)
        for spec in args.link_cut:
            name, t0, t1 = parse_window_spec(spec, what="--link-cut")
            if name not in {x.id for x in team.boats}:
                raise UsageError(f"--link-cut {spec!r}: no boat {name!r} (boats: {', '.join(x.id for x in team.boats)})")
            if name == b.id:
                cuts += ((t0, t1),)
        boats.append(BoatSpec(
            id=b.id, sysid=b.sysid, autopilot_port=port, lon_deg=lon, lat_deg=lat,
            team_port=tport if tkind == "udpout" else 0, flavour=args.flavour or b.flavour,
            heading_deg=over.pop("heading_deg", 0.0), signing_key=b.signing_key(), udpout=udpout,
            boat=params, hull_fault=hull_fault, cruise_speed_m_s=over.pop("cruise_speed_m_s", None),
            gps_noise_m=over.pop("gps_noise_m", gps_noise), gps_lock_s=over.pop("gps_lock_s", gps_lock),
            guided_timeout_s=over.pop("guided_timeout_s", 3.0),
            offboard_loss_timeout_s=over.pop("offboard_loss_timeout_s", 1.0),
            ekf_origin_auto=over.pop("ekf_origin_auto", True), link_cuts=cuts,
            autopilot_params=_startup_params(team),
            team_peer=None if tkind == "udpout" else (thost, tport)))
    if len(hosts) > 1:
        raise ConfigError(f"the mock world runs on one host; the team file names {sorted(hosts)}", file=path,
                          key="boat.autopilot/team_link")
    radio = dict(faults.get("radio", {}))
    for flag, key in (("radio_loss", "loss"), ("radio_latency", "latency_s"), ("radio_jitter", "jitter_s"),
                      ("radio_duplicate", "duplicate")):
        v = getattr(args, flag)
        if v is not None:
            radio[key] = v
    try:
        default = LinkFaults(**radio)
        links = {name: LinkFaults(**{**radio, **t}) for name, t in faults.get("radio_links", {}).items()}
        partitions = [Partition(p["groups"], p.get("start_s", 0.0), p.get("end_s", math.inf))
                      for p in faults.get("partition", [])]
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc), file=args.faults, key="radio/partition") from None
    for spec in args.partition:
        names, t0, t1 = parse_window_spec(spec, what="--partition")
        groups = [[n.strip() for n in g.split(",") if n.strip()] for g in names.split("/")]
        try:
            partitions.append(Partition(groups, t0, t1))
        except ValueError as exc:
            raise UsageError(f"--partition {spec!r}: {exc}") from None
    known_links = {b.id for b in boats} | {"intruder", "gcs"}
    for p in partitions:
        bad = sorted({n for g in p.groups for n in g} - known_links)
        if bad:
            raise UsageError(f"partition names unknown links {bad} (links: {', '.join(sorted(known_links))})")
    bad = sorted(set(links) - known_links)
    if bad:
        raise ConfigError(f"names unknown links {bad}", file=args.faults, key="radio.link")
    gcs = None
    if mock.ground_station:
        kind, host, port = _udp(mock.ground_station, file=path, key="mock.ground_station")
        if kind != "udpout":
            raise ConfigError("the mock's radio sends to the ground station: want 'udpout:HOST:PORT' (the GCS "
                              "listens there, as QGroundControl does on 14550)", file=path,
                              key="mock.ground_station", value=mock.ground_station)
        gcs = (host, port)
    site = team.site
    params = dict(faults.get("attacker_params", {}))
    if "waypoints_lonlat" in params:
        ll = np.asarray(params.pop("waypoints_lonlat"), dtype=float).reshape(-1, 2)
        x, y = site.frame.to_local(ll[:, 0], ll[:, 1])
        params["waypoints"] = np.column_stack([x, y]).tolist()
    specs = [IntruderSpec(mmsi=mock.intruder_mmsi + k, start_lonlat=start, attacker=attacker, params=params,
                          seed=seed + k) for k, start in enumerate(mock.intruder_start)]

    def to_local(lon, lat):
        x, y = site.frame.to_local(lon, lat)
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lonlat(x, y):
        lon, lat = site.frame.to_lonlat(x, y)
        return float(lon), float(lat)

    from .intruder import AisFaults, Respawn, sample_spawn

    try:
        ais = AisFaults(**faults["ais"]) if faults.get("ais") else None
    except ValueError as exc:
        raise ConfigError(str(exc), file=args.faults, key="ais") from None
    respawn = None
    soak = faults.get("soak", {})
    if soak.get("respawn", False):
        respawn = Respawn(delay_s=tuple(soak.get("delay_s", (10.0, 60.0))),
                          min_distance_m=soak.get("min_distance_m", 300.0), seed=seed)
        try:        # fail now, not an hour into a soak
            sample_spawn(site.region, site.boundary, respawn.min_distance_m, np.random.default_rng(seed))
        except ValueError as exc:
            raise ConfigError(str(exc), file=args.faults, key="soak.min_distance_m",
                              value=respawn.min_distance_m) from None
    elif set(soak) - {"respawn"}:
        raise ConfigError("has no effect without respawn = true", file=args.faults,
                          key=f"soak.{sorted(set(soak) - {'respawn'})[0]}")
    intr = IntruderSetup(specs=specs, region=site.region, boundary=site.boundary, to_local=to_local,
                         to_lonlat=to_lonlat, v_i_m_s=team.threat.v_i_m_s, v_r_m_s=team.team.v_r_m_s,
                         eps_m=team.threat.eps_m,
                         knows=args.intruder_knows or faults.get("intruder_knows", "radio"), ais=ais,
                         respawn=respawn, threat=team_threat(team),
                         detection_range_m=getattr(team.threat, "detection_range_m", None))
    go = args.intruder_go or faults.get("intruder_go", "engaged")
    from .world import GCS_TCP_BASE

    gcs_base = getattr(args, "gcs_tcp_base", None)
    gcs_strict = gcs_base is not None
    if getattr(args, "no_gcs_tcp", False):
        gcs_base = None
    elif gcs_base is None:
        gcs_base = GCS_TCP_BASE
    try:
        return WorldConfig(
            boats=boats, speedup=speedup, host=hosts.pop() if hosts else "127.0.0.1", radio_default=default,
            radio_links=links, partitions=tuple(partitions), ground_station=gcs, seed=seed, intruders=intr,
            results_path=args.results, trace_path=args.trace, tlog_dir=args.tlog_dir,
            t_max_s=args.t_max if args.t_max is not None else math.inf, exit_when_done=args.exit_when_done,
            intruder_go=go, intruder_delay_s=faults.get("intruder_delay_s", 0.0),
            intruder_wait_max_s=faults.get("intruder_wait_max_s", 120.0), gcs_tcp_base=gcs_base,
            gcs_tcp_strict=gcs_strict)
    except ValueError as exc:
        raise ConfigError(str(exc), file=args.faults or path) from None


# ---------------------------------------------------------------------------- running
async def _serve(config) -> int:
    from .world import World

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    world = World(config, log=LOG)
    try:
        await world.start()
    except OSError as exc:
        LOG.error("cannot start the mock world: %s", exc.strerror or exc)
        return 1
    LOG.info("t=%8.2f world: %d boat(s), speedup %gx, %s; SIGINT/SIGTERM to stop", 0.0, len(config.boats),
             config.speedup, f"{len(config.intruders.specs)} intruder(s)" if config.intruders else "no intruders")
    try:
        await world.run(stop)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    LOG.info("t=%8.2f world: stopped%s", world.clock.now_s(), " (signal)" if stop.is_set() else "")
    return 0


def run(args) -> int:
    from mav_bridge.config import load_team

    if args.faults is not None and not Path(args.faults).is_file():
        raise ConfigError("faults file does not exist", file=args.faults)
    from .teamfile import load_mock

    team = load_team(args.team_config)
    mock = load_mock(team)
    if args.faults is None and mock.faults is not None:       # [mock] faults, resolved against the team file
        args.faults = mock.faults
    faults = load_faults(args.faults)
    config = build_world_config(team, args, faults, mock)
    handler = log_to_stderr("mock")
    try:
        return asyncio.run(_serve(config))
    finally:
        LOG.removeHandler(handler)
