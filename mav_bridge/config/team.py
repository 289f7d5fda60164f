"""The team file (docs/INTERFACES.md, "Team file"): the threat, the team and its boats, read and
checked against their site (``load_team``). The ``[mock]`` table is the simulated world's
(``sitl_mock.teamfile``): a boat accepts it and does not read it."""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import ConfigError, UsageError
from .params import load_autopilot_params
from .sensing import take_detection_range
from .realtime import check_realtime
from .hull import DEFAULT_ACCEL_M_S2, DEFAULT_LATENCY_S, DEFAULT_TURN_RATE_DEG_S
from .schema import TABLES, TOP_LEVEL, did_you_mean, read_table, read_toml, validate_connection
from .site import Site, load_site_files

__all__ = ["Threat", "Team", "Boat", "FenceConfig", "TeamConfig", "load_team", "resolve_site", "REPO_CONFIGS",
           "effective_standoff_m", "default_standoff_m", "DEFAULT_TURN_RATE_DEG_S"]

#: the repository's shipped sites: a bare site name is looked up here
REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@dataclass(frozen=True)
class Threat:
    """``[threat]``: what we assume about the intruder."""

    v_i_m_s: float                      #: assumed intruder maximum speed, m/s
    eps_m: float                        #: interception tolerance, m
    track_timeout_s: float = 5.0        #: an AIS track older than this is stale
    lat_accel_m_s2: float | None = None  #: the intruder's turn limit (radius v^2 / a), m/s^2; None: none
    accel_m_s2: float | None = None     #: the intruder's speed-change limit, m/s^2; None: none
    detection_range_m: float | None = None  #: first tracked this far from S, m; None: seen anywhere (config.sensing)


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
    #: the hull envelope of every boat (a [[boat]] table may override each; mav_bridge.config.hull)
    accel_m_s2: float = DEFAULT_ACCEL_M_S2     #: how fast a boat gains speed, m/s^2
    brake_m_s2: float | None = None            #: how fast it sheds speed, m/s^2; None: as accel_m_s2
    turn_rate_deg_s: float = DEFAULT_TURN_RATE_DEG_S   #: how fast its heading turns, deg/s
    latency_s: float = DEFAULT_LATENCY_S       #: intruder report to the hull answering, s


@dataclass(frozen=True)
class Boat:
    """One ``[[boat]]`` table."""

    id: str
    sysid: int                          #: MAVLink system id (autopilot comp 1, daemon comp 191)
    autopilot: str                      #: pymavlink-style connection string
    team_link: str
    flavour: str = "ardupilot"          #: "ardupilot" | "px4"
    signing_key_file: Path | None = None  #: absolute path (relative ones resolved to the team file)
    #: this boat's hull where it differs from [team]'s (None: the team's; mav_bridge.config.hull.boat_hull)
    accel_m_s2: float | None = None
    brake_m_s2: float | None = None
    turn_rate_deg_s: float | None = None
    latency_s: float | None = None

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
class FenceConfig:
    """``[fence]``: the autopilot geofence made from the site (``mav_bridge.fence``)."""

    margin_m: float = 0.5               #: the inclusion polygon lies this far inside R (exclusions grow by it), m
    action: str = "hold"                #: at a breach: "report" | "hold" | "rtl"
    max_vertices: int = 100             #: the autopilot's fence storage, vertices in all polygons
    require: bool = False               #: the daemon does not engage unless the autopilot holds this fence


@dataclass(frozen=True, eq=False)
class TeamConfig:
    """A loaded, validated team file and its site."""

    path: Path
    site: Site
    threat: Threat
    team: Team
    boats: tuple[Boat, ...]
    fence: FenceConfig | None = None    #: None: the team file has no [fence] table
    #: ``[autopilot_params]``: NAME -> value the tools set on every autopilot (mav_bridge.config.params)
    autopilot_params: dict | None = None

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
        raise ConfigError(f"no boat with this id (boats: {', '.join(ids)}){did_you_mean(boat_id, ids)}",
                          file=self.path, key="boat", value=boat_id)


def load_team(path, *, crs: str | None = None) -> TeamConfig:
    """Load and validate a team file and its site.

    Parameters
    ----------
    path : str or Path
        The team TOML file, a site folder holding ``team.toml``, or the bare name of a site under
        the repository's ``configs/`` (when no such file or folder exists here).
    crs : str, optional
        Projected CRS for the frame; overrides the file's ``frame.crs``.

    Returns
    -------
    TeamConfig
        Everything checked: keys, types, ranges, connection strings, signing
        key files, boat ids and system ids, the site's geometry, and the team
        against the site (min spacing times n fits on S; the paper law only on
        a convex R unless ``team.allow_nonconvex``). The ``[mock]`` table is
        left to the world (``sitl_mock.teamfile.load_mock``).

    Raises
    ------
    ConfigError
        For every defect, naming the file, the key and the value.
    """
    path = Path(path)
    if not path.exists() and _shipped_site(path) is not None:
        path = _shipped_site(path)              # a bare site name: the shipped site of that name
    if path.is_dir():
        path = path / "team.toml"
    doc = read_toml(path)
    autopilot_params = load_autopilot_params(doc, path)      # [autopilot_params], taken out of doc
    detection_range_m = take_detection_range(doc, path)      # [threat] detection_range_m, taken out of doc
    for key in doc:
        if key not in TOP_LEVEL:
            raise ConfigError(f"unknown table or key (known: {', '.join(TOP_LEVEL)}){did_you_mean(key, TOP_LEVEL)}",
                              file=path, key=key)
    site_t = read_table(doc.get("site", {}), TABLES["site"], file=path, where="site")
    frame_t = read_table(doc.get("frame", {}), TABLES["frame"], file=path, where="frame")
    threat, team = _threat_and_team(doc, path)
    threat = replace(threat, detection_range_m=detection_range_m)
    boats = _boats(doc.get("boat"), path)
    gj = Path(site_t["geojson"]).expanduser()
    gj = gj if gj.is_absolute() else path.parent / gj
    site = load_site_files(gj.parent, gj, path, crs if crs is not None else frame_t["crs"])
    _check_team_on_site(team, len(boats), site, path)
    check_realtime(team, len(boats), site, path)         # issue 17: every decide call within its cost bound
    fence = None
    if "fence" in doc:
        fence = FenceConfig(**read_table(doc["fence"], TABLES["fence"], file=path, where="fence"))
        _check_fence(fence, team, site, path)
    check_fence_params(autopilot_params, fence, boats, path)
    return TeamConfig(path=path.resolve(), site=site, threat=threat, team=team, boats=tuple(boats), fence=fence,
                      autopilot_params=autopilot_params)


def check_fence_params(table: dict, fence: FenceConfig | None, boats, path: Path) -> None:
    """``[autopilot_params]`` and ``[fence]`` say the same: the fence parameters in the table
    (FENCE_* on ArduPilot, GF_* on PX4, set by the fence commands with the fence) do not
    contradict ``[fence] action`` (default "hold") or switch the polygon fence off, for every
    flavour in the team. ``ConfigError`` naming the parameter otherwise."""
    from ..fence import FENCE_PARAM_PREFIX, fence_param_problems

    action = fence.action if fence is not None else FenceConfig().action
    for flavour in sorted({str(b.flavour) for b in boats}):
        for problem in fence_param_problems(flavour, action, table):
            name = problem.split(" ", 1)[0]
            raise ConfigError(f"{problem}; the fence commands set {FENCE_PARAM_PREFIX[flavour]}* from this table "
                              f"together with [fence]: change one of them", file=path, key=f"autopilot_params.{name}",
                              value=table.get(name))


def resolve_site(site: str | Path) -> Path:
    """A site argument: a folder holding ``team.toml``, or the name of a site under the
    repository's ``configs/``. ``UsageError`` naming both places when neither holds one."""
    p = Path(site)
    if (p / "team.toml").is_file():
        return p.resolve()
    shipped = _shipped_site(p)
    if shipped is not None:
        return shipped
    raise UsageError(f"site {str(site)!r}: no team.toml in {p} or {REPO_CONFIGS / p}")


def _shipped_site(name: Path) -> Path | None:
    """The shipped site folder of a bare name (``configs/<name>/team.toml`` exists), else None."""
    if len(name.parts) != 1:
        return None
    folder = REPO_CONFIGS / name
    return folder.resolve() if (folder / "team.toml").is_file() else None


def _threat_and_team(doc: dict, path: Path) -> tuple[Threat, Team]:
    for name in ("threat", "team"):
        if name not in doc:
            raise ConfigError(f"missing table [{name}]", file=path, key=name)
    threat = Threat(**read_table(doc["threat"], TABLES["threat"], file=path, where="threat"))
    team = Team(**read_table(doc["team"], TABLES["team"], file=path, where="team"))
    if team.setpoint_gap_tolerance_s < 1.5 / team.setpoint_rate_hz:
        raise ConfigError(f"must be at least 1.5 setpoint periods ({1.5 / team.setpoint_rate_hz:g} s at "
                          f"setpoint_rate_hz = {team.setpoint_rate_hz:g}): every normal period would count "
                          "as missed", file=path, key="team.setpoint_gap_tolerance_s",
                          value=team.setpoint_gap_tolerance_s)
    return threat, team


def _boats(raw_boats, path: Path) -> list[Boat]:
    """The ``[[boat]]`` tables: ids, system ids and connection strings unique, key files readable."""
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
        b = read_table(raw, TABLES["boat"], file=path, where=label)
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
    return boats


def _check_team_on_site(team: Team, n: int, site: Site, path: Path) -> None:
    """The team against its site: n boats fit on S at min_spacing_m; the paper law only where proven."""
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


def fence_config(cfg: TeamConfig) -> FenceConfig:
    """The team's ``[fence]`` table, or the defaults checked against the site when it has none."""
    if cfg.fence is not None:
        return cfg.fence
    fence = FenceConfig()
    _check_fence(fence, cfg.team, cfg.site, cfg.path)
    return fence


def _check_fence(fence: FenceConfig, team: Team, site: Site, path: Path) -> None:
    """The fence can be made, and it cannot stop a boat where the daemon sends it: a boat keeps
    ``shore_clearance_m`` from the coast and ``standoff_m`` from S, and the autopilot's avoidance
    (AVOID_MARGIN) slows it that far before the fence, so margin + the fence's deviation + the
    avoidance margin + ``position_error_m`` must fit in the smaller of the two."""
    from ..fence import AVOID_MARGIN_M, FenceGeometryError, site_fence

    try:
        f = site_fence(site, fence.margin_m, fence.max_vertices)
    except FenceGeometryError as exc:
        raise ConfigError(str(exc), file=path, key="fence") from None
    room = min(team.shore_clearance_m, effective_standoff_m(team))
    need = fence.margin_m + f.deviation_m + AVOID_MARGIN_M + team.position_error_m
    if need > room + 1e-9:
        which = "team.shore_clearance_m" if team.shore_clearance_m <= effective_standoff_m(team) else "team.standoff_m"
        raise ConfigError(
            f"the fence could stop a boat where the daemon sends it: margin {fence.margin_m:g} m + fence deviation "
            f"{f.deviation_m:.2f} m + the autopilot's avoidance margin {AVOID_MARGIN_M:g} m + team.position_error_m "
            f"{team.position_error_m:g} m = {need:.2f} m > {which} {room:.2f} m; lower fence.margin_m or raise "
            f"{which}", file=path, key="fence.margin_m", value=fence.margin_m)


def default_standoff_m(v_r_m_s: float, turn_rate_deg_s: float = DEFAULT_TURN_RATE_DEG_S) -> float:
    """The default standoff: one turn radius r = v_r / omega of a hull at full speed.

    A boat turning at omega from a heading across S onto S's tangent sweeps up to r
    sideways; aiming at the line r into the water keeps that sweep inside R.

    >>> round(default_standoff_m(10.0), 2)
    12.73
    """
    return float(v_r_m_s) / math.radians(turn_rate_deg_s)


def effective_standoff_m(team: Team, turn_rate_deg_s: float | None = None) -> float:
    """How far into the water from S the boats track: ``team.standoff_m``, or :func:`default_standoff_m`
    at the hull's turn rate (``turn_rate_deg_s``; default the team's ``[team] turn_rate_deg_s``: pass a
    boat's own, ``boat_hull(cfg, id).turn_rate_deg_s``, where a ``[[boat]]`` table overrides it)."""
    if team.standoff_m is not None:
        return float(team.standoff_m)
    rate = team.turn_rate_deg_s if turn_rate_deg_s is None else turn_rate_deg_s
    return default_standoff_m(team.v_r_m_s, rate)
