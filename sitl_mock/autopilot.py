"""A mock boat autopilot that speaks MAVLink 2 like ArduPilot Rover (boat frame) or PX4.

One module: the two flavours are one state machine (modes, arming, setpoint handling, telemetry
scheduling, parameters) that differs in a few rules, each written where the shared step takes it.

The core, ``Autopilot``, is sans-IO: ``receive(data) -> [datagrams]`` answers
what a client sent, ``update(dt_s) -> [datagrams]`` advances the boat's
true state with ``dynamics.step``, runs the autopilot's own timeouts and
emits the telemetry streams that are due. The world serves it through
``sitl_mock.links`` (one link per UDP peer, each with its own replies and
stream rates, and TCP listeners for ground stations). ``AutopilotEndpoint`` is
a simpler single-link UDP transport that answers the address it last heard
from, like pymavlink's ``udpin:``; only the lab's fuzzer still uses it.

Behaviours copied from the real autopilots (DESIGN sec. 7; read in ArduPilot
Rover's ``GCS_Mavlink.cpp``/``mode_guided.cpp`` and PX4's commander):

ArduPilot flavour
    HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = Rover mode
    number (MANUAL 0, HOLD 4, LOITER 5, AUTO 10, RTL 11, GUIDED 15).
    SET_POSITION_TARGET_* is used only in GUIDED (silently ignored in other
    modes). A type_mask that does not ignore acceleration is dropped with
    STATUSTEXT "Ignoring SET_POSITION_TARGET_...; set ACC_IGNORE in mask".
    Velocity only: heading atan2(vy, vx), speed |v| capped by WP_SPEED; a
    zero velocity therefore means "stop and turn to face north". A used yaw
    replaces that heading and a negative vx then means reverse. A position
    target (no timeout) is approached as Rover's GUIDED does with
    GUID_OPTIONS 0 and, once within WP_RADIUS, the boat loiters
    (``sitl_mock.rover_nav``: the approach keeps a forward turn speed while
    the target is behind, so a fast boat loops round; the loiter keeps within
    LOIT_RADIUS of its stopping point). A velocity target not renewed for
    GUID_TIMEOUT (3 s) -> STATUSTEXT "target not received last 3secs,
    stopping" and the boat loiters at its stopping point while the heartbeat
    still says GUIDED (``ModeGuided::update``: a boat ``start_loiter``s rather
    than ``stop_vehicle``); entering GUIDED or LOITER loiters likewise.
    Before the position is valid GLOBAL_POSITION_INT is sent with lat = lon =
    0, altitudes 0, velocity 0 and the true heading (GCS_Common
    ``send_global_position_int`` sends the AHRS location whatever its state;
    the compass gives the heading).
    SET_POSITION_TARGET_LOCAL_NED is dropped silently while the EKF origin is
    not set. The mock sets the origin by itself at GPS lock (as ArduPilot's
    EKF does once it uses the GPS) unless ``ekf_origin_auto=False``; then only
    SET_GPS_GLOBAL_ORIGIN sets it.
PX4 flavour
    HEARTBEAT autopilot MAV_AUTOPILOT_PX4, custom_mode = main << 16 | sub << 24
    (OFFBOARD 6, Hold = AUTO(4)/LOITER(3), RTL = AUTO/RTL(5), MANUAL 1,
    POSCTL 3). Setpoints are recorded in every mode (they keep the offboard
    signal alive) and obeyed only in OFFBOARD. OFFBOARD can be entered only
    while the signal is alive (a setpoint within COM_OF_LOSS_T, 1 s);
    otherwise the mode change is TEMPORARILY_REJECTED with a STATUSTEXT.
    In OFFBOARD, no setpoint for COM_OF_LOSS_T while armed -> POSCTL, system_status CRITICAL,
    still armed, "Failsafe activated" (COM_OBL_RC_ACT 0, as measured on PX4 SITL).
    The yaw of a setpoint is ignored (a boat goes where its velocity
    points; zero velocity = stop, heading kept).
Both
    Cold start: no position (GPS_RAW_INT fix 1, no HOME_POSITION; PX4: no
    GLOBAL_POSITION_INT, ArduPilot: one at lat = lon = 0) for ``gps_lock_s``; arming and the position-needing modes
    are refused with a reason (COMMAND_ACK FAILED for ArduPilot,
    TEMPORARILY_REJECTED for PX4, plus STATUSTEXT). Messages addressed to
    another system id are ignored. Every COMMAND_LONG/COMMAND_INT gets a
    COMMAND_ACK (UNSUPPORTED for what the mock does not do). With a signing
    key, unsigned or wrongly signed messages (other than HEARTBEAT and
    RADIO_STATUS) are refused and counted.
"""

from __future__ import annotations

import asyncio
import math
import struct
from dataclasses import dataclass, field

from . import dynamics, rover_nav
from .dynamics import BoatParams, BoatState, Command, GpsNoise, wrap_pi
from .fence import EMPTY as _NO_FENCE, Fence, moves_out, violation_m
from .mav import Codec, mavlink2 as ml
from .mission import EVERYONE, FENCE, Item, MissionServer, polygon_runs

__all__ = ["AutopilotConfig", "Autopilot", "AutopilotEndpoint", "ARDUPILOT_MODES", "PX4_MODES",
           "px4_custom_mode", "FLAVOURS", "ALL_LINKS", "FENCE_CHECK_PERIOD_S"]

FLAVOURS = ("ardupilot", "px4")

#: ArduPilot Rover mode numbers the mock implements
ARDUPILOT_MODES = {"MANUAL": 0, "HOLD": 4, "LOITER": 5, "AUTO": 10, "RTL": 11, "GUIDED": 15}
#: ArduPilot Rover mode numbers the mock knows but refuses (need RC or a mission)
_ARDUPILOT_KNOWN = {1: "ACRO", 3: "STEERING", 6: "FOLLOW", 7: "SIMPLE", 8: "DOCK", 9: "CIRCLE",
                    12: "SMART_RTL", 16: "INITIALISING"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode for (main, sub) mode numbers.

    >>> hex(px4_custom_mode(6)), hex(px4_custom_mode(4, 3))
    ('0x60000', '0x3040000')
    """
    return (main << 16) | (sub << 24)


#: PX4 modes the mock implements: name -> (main, sub)
PX4_MODES = {"MANUAL": (1, 0), "POSCTL": (3, 0), "HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5),
             "OFFBOARD": (6, 0)}
_PX4_BY_NUM = {v: k for k, v in PX4_MODES.items()}

# MAVLink constants used below
_ACC_IGNORE = 64 | 128 | 256
_POS_IGNORE = 1 | 2 | 4
_VEL_IGNORE = 8 | 16 | 32
_YAW_IGNORE = 1024
_YAW_RATE_IGNORE = 2048
_GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}
_LOCAL_FRAMES = {1, 7, 8, 9}
_UNSIGNED_OK = frozenset({ml.MAVLINK_MSG_ID_HEARTBEAT, ml.MAVLINK_MSG_ID_RADIO_STATUS})
_SENSOR_GPS = ml.MAV_SYS_STATUS_SENSOR_GPS
_SENSORS = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | ml.MAV_SYS_STATUS_SENSOR_3D_MAG | _SENSOR_GPS | ml.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | ml.MAV_SYS_STATUS_AHRS)
_CAPABILITIES = (ml.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                 | ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                 | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                 | ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

#: default telemetry streams: message id -> interval in simulated seconds
DEFAULT_STREAMS_S = {
    ml.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    ml.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    ml.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    ml.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    ml.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    ml.MAVLINK_MSG_ID_VFR_HUD: 1.0,
    ml.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 0.25,     # only in GUIDED / OFFBOARD with a target
    ml.MAVLINK_MSG_ID_FENCE_STATUS: 1.0,                    # only while a fence is enabled
}
_MAX_RATE_HZ = 50.0
#: the breach check runs at this period (simulated s; ArduPilot Rover checks its fence at 10 Hz)
FENCE_CHECK_PERIOD_S = 0.1
#: destination of a message every open link gets
ALL_LINKS = object()
_PREARM = ml.MAV_SYS_STATUS_PREARM_CHECK
_GEOFENCE = ml.MAV_SYS_STATUS_GEOFENCE
#: POSITION_TARGET_GLOBAL_INT type_mask of a position target (ArduPilot Rover's: position only)
_POSITION_ONLY_MASK = 0xFFF8
_MISSION_IDS = (ml.MAVLINK_MSG_ID_MISSION_COUNT, ml.MAVLINK_MSG_ID_MISSION_ITEM_INT, ml.MAVLINK_MSG_ID_MISSION_ITEM,
                ml.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, ml.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                ml.MAVLINK_MSG_ID_MISSION_REQUEST, ml.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, ml.MAVLINK_MSG_ID_MISSION_ACK)


class _Link:
    """One client connection of the autopilot: its own codec (sequence numbers, signing streams)
    and its own telemetry schedule (SET_MESSAGE_INTERVAL acts on the link it came on)."""

    __slots__ = ("codec", "streams_s", "next_due_s")

    def __init__(self, codec: Codec, now_s: float):
        self.codec = codec
        self.streams_s = dict(DEFAULT_STREAMS_S)
        self.next_due_s = {mid: now_s for mid in self.streams_s}

_SUBSTEP_S = 0.05


#: a gap in the accepted setpoint stream longer than this (simulated s) is recorded (1.5 periods at 10 Hz)
LONG_GAP_S = 0.15


#: the hull of an autopilot built without one (test rigs, benchmarks; a world built from a team file
#: gives every boat its own, sitl_mock.teamfile.boat_params): the team file's default hull
#: (mav_bridge.config.hull, kept equal by tests/test_hull_config.py) at 5 m/s
RIG_BOAT = BoatParams(max_speed_m_s=5.0, max_accel_m_s2=1.0, max_turn_rate_deg_s=45.0)


@dataclass
class AutopilotConfig:
    """Plain settings of one mock autopilot (no file parsing here)."""

    sysid: int = 1
    flavour: str = "ardupilot"
    boat: BoatParams = RIG_BOAT
    cruise_speed_m_s: float | None = None     # WP_SPEED / RO_SPEED_LIM; default: the hull's maximum
    guided_timeout_s: float = 3.0             # ArduPilot: velocity target lifetime in GUIDED
    offboard_loss_timeout_s: float = 1.0      # PX4 COM_OF_LOSS_T
    gps_lock_s: float = 43.0                  # cold start: seconds until the position is valid
    ekf_origin_auto: bool = True              # ArduPilot: set the EKF origin at GPS lock
    signing_key: bytes | None = None          # 32 bytes: enforce MAVLink 2 signing
    gps_noise_m: float = 0.0                  # GPS error sigma per axis (seeded Gauss-Markov)
    seed: int = 0
    mission_max_items: dict | None = None     # mission_type -> items per store (default mission.DEFAULT_MAX_ITEMS)
    #: initial parameter values (ArduPilot names, e.g. the team file's [autopilot_params]); the ArduPilot
    #: flavour takes those it has, the others are ignored
    params: dict | None = None

    def __post_init__(self):
        if self.flavour not in FLAVOURS:
            raise ValueError(f"flavour must be one of {', '.join(FLAVOURS)} (got {self.flavour!r})")
        if not 1 <= int(self.sysid) <= 255:
            raise ValueError(f"sysid must be 1..255 (got {self.sysid!r})")
        for name in ("guided_timeout_s", "offboard_loss_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)!r})")
        if not self.gps_lock_s >= 0:
            raise ValueError(f"gps_lock_s must be >= 0 (got {self.gps_lock_s!r})")


#: the mock's PX4 parameters that PX4 declares INT32 (sent and read "bytewise" in the float field)
PX4_INT32_PARAMS = frozenset({"MAV_SYS_ID", "MAV_TYPE", "GF_ACTION", "GF_PREDICT", "GF_SOURCE"})


def _int_bits_as_float(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", int(v)))[0]


def _int_from_float_bits(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", float(f)))[0]


def _f(x, default=0.0) -> float:
    """A command parameter as float, NaN (PX4's 'unused') and infinities mapped to ``default``."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def _clamp_int(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return hi
    return int(min(max(round(v), lo), hi))


class Autopilot:
    """One boat: true state, autopilot state machine and MAVLink codec (sans-IO).

    Parameters
    ----------
    config : AutopilotConfig
    start : BoatState
        True initial state (its ``frame`` is also the frame of LOCAL_NED
        positions until the EKF origin is set).
    clock : object with ``now_s()``
        Simulated time; the world advances it and then calls ``update``.
    on_event : callable(str) or None
        Called with one line for every notable event (mode change, arming,
        STATUSTEXT sent, refusals).
    """

    def __init__(self, config: AutopilotConfig, start: BoatState, clock, *, on_event=None, default_link: bool = True):
        self.config = config
        self.clock = clock
        self.state = start
        self._on_event = on_event
        self.codec = Codec(config.sysid, 1, key=config.signing_key, allow_unsigned=_UNSIGNED_OK)
        self.flavour = config.flavour
        self.armed = False
        self.mode = "HOLD" if self.flavour == "px4" else "MANUAL"
        self.position_valid = config.gps_lock_s == 0
        self.home: tuple[float, float] | None = None
        self.ekf_origin: tuple[float, float] | None = None
        self._gps = GpsNoise(config.gps_noise_m, seed=config.seed)
        self._gps_err = (0.0, 0.0)
        self._t0_s = clock.now_s()
        self._cmd: Command = dynamics.STOP
        self._target_kind: str | None = None     # "velocity" | "position" | None
        self._target_t_s = -math.inf
        self._last_setpoint_t_s = -math.inf       # any setpoint (PX4 offboard signal)
        #: open client links: key -> _Link. The key None is the single link of ``receive``/``update``
        self.links: dict[object, _Link] = {}
        if default_link:
            self.links[None] = _Link(self.codec, self._t0_s)
        self._out: list[tuple[object, object]] = []      # (link key or ALL_LINKS, message) to encode
        self._stash: list[tuple[object, bytes]] = []     # encoded for other links during receive()
        self._dest: object = ALL_LINKS                   # where _send goes (the requester during handle)
        self._link: object = None                        # the link the message being handled came on
        self.params = self._default_params()
        if self.flavour == "ardupilot":
            for name, value in (config.params or {}).items():
                if name in self.params and isinstance(value, (int, float)) and math.isfinite(value):
                    self.params[name] = float(value)
        #: ArduPilot GUIDED / LOITER navigation (sitl_mock.rover_nav): None, "wp" (approaching a position
        #: target) or "loiter"; while set, the hull command is recomputed at every substep
        self._nav: str | None = None
        self._wp_dest: tuple[float, float] | None = None
        self._carrot: rover_nav.Carrot | None = None
        self._wp_last_s = -math.inf                      # the approach last ran (its carrot is kept 0.1 s)
        self._loiter: rover_nav.Loiter | None = None
        self.mission = MissionServer(self.flavour, send=lambda link, msg: self._out.append((link, msg)),
                                     text=self._link_text, home_item=self._home_item,
                                     on_stored=self._on_mission_stored, max_items=config.mission_max_items,
                                     mission_running=lambda: self.armed and self.mode == "AUTO")
        #: the fence as the autopilot enforces it (local north/east metres of the boat's frame)
        self.fence: Fence = _NO_FENCE
        self.fence_breached = False                      # the last breach check found the boat outside
        self.fence_breaches = 0
        self._fence_next_s = self._t0_s
        self._px4_failsafe = False                       # PX4: a failsafe is active (HEARTBEAT CRITICAL)
        self._told = None                                # the last accepted setpoint, as POSITION_TARGET_GLOBAL_INT says
        self.counters = {
            "messages_in": 0, "setpoints_received": 0, "setpoints_accepted": 0,
            "setpoints_ignored_mode": 0, "setpoints_dropped_mask": 0, "setpoints_dropped_no_origin": 0,
            "setpoints_dropped_frame": 0, "setpoints_dropped_invalid": 0, "commands": 0, "handler_errors": 0, "ignored_other_target": 0,
            "refused_unsigned": 0, "refused_bad_signature": 0, "statustext": 0,
            "setpoint_gap_max_ms": 0, "setpoint_gaps_long": 0, "setpoint_delay_growth_ms": 0,
            "setpoints_refused_fence": 0,
        }
        #: harness self-check: how much older than the first ones setpoints are when handled. A
        #: setpoint's sender stamp (time_boot_ms) against the simulated clock (plus the time the
        #: clock lost to stalls) has an unknown fixed offset; its growth is queueing: the mock
        #: reading its socket late (a starved host), which no real autopilot does for seconds
        self._delay_base_s: float | None = None
        self._delay_stamp_ms = -1
        #: the setpoint stream as this autopilot saw it: gaps (simulated s) between two accepted
        #: setpoints in one GUIDED / OFFBOARD session longer than LONG_GAP_S (the first 1000)
        self.setpoint_gaps_long_s: list[float] = []
        self._stream_prev_t_s: float | None = None
        #: every STATUSTEXT sent, in order
        self.statustexts: list[str] = []
        self._pending_offboard = None
        if self.position_valid:
            self._gain_position()

    # ------------------------------------------------------------------ params
    def _default_params(self) -> dict[str, float]:
        b = self.config.boat
        cruise = self.config.cruise_speed_m_s or b.max_speed_m_s
        if self.flavour == "ardupilot":
            # fence: Rover's defaults (FENCE_TYPE 6 = circle + polygon, FENCE_ACTION 1 = RTL, else Hold);
            # FENCE_TOTAL counts the stored fence items (set by a fence upload, read-only in practice)
            return {"SYSID_THISMAV": float(self.config.sysid), "WP_SPEED": cruise,
                    "CRUISE_SPEED": cruise, "ATC_ACCEL_MAX": b.max_accel_m_s2,
                    "ACRO_TURN_RATE": b.max_turn_rate_deg_s, "GUID_TIMEOUT": self.config.guided_timeout_s,
                    "FRAME_CLASS": 2.0, "FENCE_ENABLE": 0.0, "FENCE_TYPE": 6.0, "FENCE_ACTION": 1.0,
                    "FENCE_MARGIN": 2.0, "FENCE_RADIUS": 300.0, "FENCE_TOTAL": 0.0, "AVOID_ENABLE": 3.0,
                    "AVOID_MARGIN": 2.0,
                    # GUIDED's position target and the boat loiter (sitl_mock.rover_nav), Rover's defaults
                    "WP_RADIUS": 2.0, "LOIT_RADIUS": 2.0, "LOIT_SPEED_GAIN": 0.5, "LOIT_TYPE": 0.0,
                    "ATC_TURN_MAX_G": 0.6, "ATC_DECEL_MAX": 0.0, "TURN_RADIUS": 0.9}
        # geofence: GF_ACTION 2 = Hold (0 none, 1 warning, 3 Return); GF_MAX_HOR_DIST 0 = no limit from home
        return {"MAV_SYS_ID": float(self.config.sysid), "RO_SPEED_LIM": cruise,
                "RO_ACCEL_LIM": b.max_accel_m_s2, "RO_YAW_RATE_LIM": b.max_turn_rate_deg_s,
                "COM_OF_LOSS_T": self.config.offboard_loss_timeout_s, "MAV_TYPE": 11.0,
                "GF_ACTION": 2.0, "GF_MAX_HOR_DIST": 0.0, "GF_PREDICT": 1.0, "GF_SOURCE": 0.0}

    @property
    def cruise_speed_m_s(self) -> float:
        key = "WP_SPEED" if self.flavour == "ardupilot" else "RO_SPEED_LIM"
        return max(0.0, min(self.params[key], self.config.boat.max_speed_m_s))

    @property
    def guided_timeout_s(self) -> float:
        return self.params.get("GUID_TIMEOUT", self.config.guided_timeout_s)

    @property
    def offboard_loss_timeout_s(self) -> float:
        return self.params.get("COM_OF_LOSS_T", self.config.offboard_loss_timeout_s)

    # ------------------------------------------------------------------ helpers
    def _now(self) -> float:
        return self.clock.now_s()

    def _event(self, text: str) -> None:
        if self._on_event is not None:
            self._on_event(text)

    def _send(self, msg) -> None:
        """Queue ``msg`` for the current destination (the requester while a message is handled)."""
        self._out.append((self._dest, msg))

    def _broadcast(self, msg) -> None:
        self._out.append((ALL_LINKS, msg))

    def _flush(self) -> list[tuple[object, bytes]]:
        """Encode the queued messages, each with the codec of the link it goes to."""
        out, self._out = self._out, []
        res: list[tuple[object, bytes]] = []
        for dest, msg in out:
            if dest is ALL_LINKS:
                for key, link in self.links.items():
                    res.append((key, link.codec.encode(msg)))
            else:
                link = self.links.get(dest)
                if link is not None:
                    res.append((dest, link.codec.encode(msg)))
        return res

    # ------------------------------------------------------------------ links
    def open_link(self, key) -> None:
        """A new client link (a TCP connection, a UDP peer): own codec, default telemetry streams."""
        if key not in self.links:
            codec = self.codec if key is None else Codec(self.config.sysid, 1, key=self.config.signing_key,
                                                         allow_unsigned=_UNSIGNED_OK)
            self.links[key] = _Link(codec, self._now())

    def close_link(self, key) -> None:
        self.links.pop(key, None)

    def statustext(self, text: str, severity: int = ml.MAV_SEVERITY_INFO, *, link=ALL_LINKS) -> None:
        """Send a STATUSTEXT to every link (or only to ``link``), and log it as an event."""
        self.counters["statustext"] += 1
        self.statustexts.append(text)
        raw = text.encode()
        if len(raw) <= 50:
            self._out.append((link, ml.MAVLink_statustext_message(severity, raw)))
        else:
            # MAVLink 2: a long text goes out in 50-byte chunks sharing a non-zero id
            self._text_id = self._text_id % 65535 + 1
            chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
            for seq, chunk in enumerate(chunks):
                self._out.append((link, ml.MAVLink_statustext_message(severity, chunk, self._text_id, seq)))
        self._event(f"STATUSTEXT {text!r}")

    def _link_text(self, link, text: str, severity: int) -> None:
        self.statustext(text, severity, link=ALL_LINKS if link is EVERYONE else link)

    _text_id = 0

    def _boot_ms(self) -> int:
        return int((self._now() - self._t0_s) * 1000) & 0xFFFFFFFF

    def _set_mode(self, mode: str) -> None:
        if mode == self.mode:
            return
        old, self.mode = self.mode, mode
        self._event(f"mode {old} -> {mode}")
        self._target_kind = None
        self._stream_prev_t_s = None              # a new session: its first setpoint is no gap
        self._nav = None
        if self.flavour == "ardupilot" and mode in ("GUIDED", "LOITER"):
            self._start_loiter()                  # Rover: a boat enters GUIDED / LOITER loitering at its stopping point
        elif mode in ("GUIDED", "LOITER") or (self.flavour == "px4" and mode in ("HOLD", "POSCTL", "OFFBOARD")):
            # hold where we are until a target arrives (Rover GUIDED enters at its stopping point)
            self._cmd = Command(target_north_m=self.state.north_m, target_east_m=self.state.east_m)
        elif mode == "RTL" and self.home is not None:
            hn, he = self.state.frame.to_ne(*self.home)
            self._cmd = Command(speed_m_s=self.cruise_speed_m_s, target_north_m=hn, target_east_m=he)
        else:
            self._cmd = dynamics.STOP

    # ------------------------------------------------------------------ Rover navigation
    def _nav_params(self) -> rover_nav.NavParams:
        p = self.params
        accel = p["ATC_ACCEL_MAX"] if p["ATC_ACCEL_MAX"] > 0 else self.config.boat.max_accel_m_s2
        decel = p["ATC_DECEL_MAX"] if p["ATC_DECEL_MAX"] > 0 else accel
        return rover_nav.NavParams(
            wp_speed_m_s=max(self.cruise_speed_m_s, 0.05), accel_m_s2=min(accel, decel),
            turn_max_g=p["ATC_TURN_MAX_G"], turn_radius_m=max(p["TURN_RADIUS"], 0.0),
            wp_radius_m=max(p["WP_RADIUS"], 0.0), loit_radius_m=max(p["LOIT_RADIUS"], 0.0),
            loit_speed_gain=max(p["LOIT_SPEED_GAIN"], 0.0), loit_type=int(p["LOIT_TYPE"]), decel_m_s2=decel)

    def _start_loiter(self) -> None:
        """Rover's boat loiter (``ModeLoiter::_enter``): at the stopping point, heading kept."""
        s = self.state
        vn, ve = s.velocity_ne(self.config.boat)
        self._loiter = rover_nav.start_loiter(s.north_m, s.east_m, s.heading_rad, vn, ve, self._nav_params())
        self._nav = "loiter"
        self._cmd = dynamics.STOP

    def _start_approach(self, target: tuple[float, float], now: float) -> None:
        """A position target (``set_desired_location_expect_fast_update``): the carrot carries on while
        the approach is running (it ran within the last 0.1 s), else starts at the boat."""
        if self._nav != "wp" or now - self._wp_last_s >= 0.1 or self._carrot is None:
            self._carrot = self._fresh_carrot()
        self._wp_dest = target
        self._nav = "wp"
        self._cmd = dynamics.STOP

    def _fresh_carrot(self) -> rover_nav.Carrot:
        s = self.state
        vn, ve = s.velocity_ne(self.config.boat)
        return rover_nav.start_carrot(s.north_m, s.east_m, vn, ve)

    def _nav_command(self, t_s: float, dt_s: float) -> Command:
        """The hull command of the running navigation for the next ``dt_s`` (and the switch from the
        approach to the loiter once the target is reached)."""
        p = self._nav_params()
        s = self.state
        if self._nav == "wp":
            if t_s - self._wp_last_s >= 0.1 + 1e-9:
                self._carrot = self._fresh_carrot()        # the approach had stopped (disarmed): start afresh
            self._wp_last_s = t_s
            vn, ve = s.velocity_ne(self.config.boat)
            self._carrot, cmd, reached = rover_nav.approach(self._carrot, self._wp_dest, s.north_m, s.east_m,
                                                            s.heading_rad, s.speed_m_s, vn, ve, p, dt_s)
            if not reached:
                return cmd
            self._event("position target reached: loitering")
            self._start_loiter()
        self._loiter, cmd = rover_nav.loiter_command(self._loiter, s.north_m, s.east_m, s.heading_rad, p)
        return cmd

    def _nav_target(self) -> tuple[float, float] | None:
        if self._nav == "wp":
            return self._wp_dest
        if self._nav == "loiter" and self._loiter is not None:
            return (self._loiter.north_m, self._loiter.east_m)
        return None

    def _gain_position(self) -> None:
        self.position_valid = True
        self.home = (self.state.lat_deg, self.state.lon_deg)
        if self.flavour == "px4" or self.config.ekf_origin_auto:
            self.ekf_origin = self.home
        self._event("position valid: home set" + (", EKF origin set" if self.ekf_origin else ""))
        if self.flavour == "ardupilot":
            self.statustext("EKF3 IMU0 is using GPS")
        if self.ekf_origin is not None and self.flavour == "ardupilot":
            self._send_gps_global_origin()

    def reported_latlon(self) -> tuple[float, float]:
        """What the GPS says (true position plus GPS error)."""
        n = self.state.north_m + self._gps_err[0]
        e = self.state.east_m + self._gps_err[1]
        return self.state.frame.to_latlon(n, e)

    # ------------------------------------------------------------------ stepping
    def update(self, dt_s: float) -> list[bytes]:
        """Advance by ``dt_s`` simulated seconds (the clock already shows the new time); return what
        the single link (key None) gets. With several links use ``step``."""
        return [d for key, d in self.step(dt_s) if key is None]

    def step(self, dt_s: float) -> list[tuple[object, bytes]]:
        """Advance by ``dt_s`` simulated seconds; return (link key, datagram) for every open link."""
        now = self._now()
        self._dest = ALL_LINKS
        if not self.position_valid and now - self._t0_s >= self.config.gps_lock_s:
            self._gain_position()
        self._check_timeouts(now)
        self.mission.update(now)
        if now + 1e-9 >= self._fence_next_s:
            self._fence_next_s = max(self._fence_next_s + FENCE_CHECK_PERIOD_S, now)
            self._check_fence()
        cmd = self._cmd if self.armed else dynamics.STOP
        remaining = dt_s
        t = now - dt_s
        while remaining > 1e-12:
            h = min(_SUBSTEP_S, remaining)
            if self._nav is not None and self.armed:
                cmd = self._nav_command(t, h)
            self.state = dynamics.step(self.state, cmd, h, self.config.boat)
            remaining -= h
            t += h
        self._gps_err = self._gps.sample(dt_s)
        self._emit_streams(now)
        stash, self._stash = self._stash, []
        return stash + self._flush()

    def _check_timeouts(self, now: float) -> None:
        if self.flavour == "ardupilot":
            if (self.mode == "GUIDED" and self._target_kind == "velocity"
                    and now - self._target_t_s > self.guided_timeout_s):
                self._target_kind = None
                self._start_loiter()         # Rover's ModeGuided::update: a boat loiters (start_loiter)
                secs = int(round(self.guided_timeout_s))
                self.statustext(f"target not received last {secs}secs, stopping", ml.MAV_SEVERITY_WARNING)
        else:
            # PX4 (measured): offboard signal lost for COM_OF_LOSS_T while armed -> "Failsafe activated",
            # POSCTL (COM_OBL_RC_ACT 0), system_status CRITICAL, still armed. Disarmed it stays OFFBOARD.
            if (self.mode == "OFFBOARD" and self.armed
                    and now - self._last_setpoint_t_s > self.offboard_loss_timeout_s):
                self._px4_failsafe_to("POSCTL")

    def _px4_failsafe_to(self, mode: str) -> None:
        self.statustext("Failsafe activated", ml.MAV_SEVERITY_CRITICAL)
        self._px4_failsafe = True
        self._set_mode(mode)

    def _emit_streams(self, now: float) -> None:
        for key, link in self.links.items():
            self._dest = key
            for mid, interval in link.streams_s.items():
                if interval <= 0:
                    continue
                due = link.next_due_s.get(mid, now)
                if now + 1e-9 >= due:
                    self._emit(mid)
                    nxt = due + interval
                    link.next_due_s[mid] = nxt if nxt > now else now + interval
        self._dest = ALL_LINKS

    # ------------------------------------------------------------------ fence
    def _fence_active(self) -> bool:
        """ArduPilot: FENCE_ENABLE; PX4: a fence is stored (or GF_MAX_HOR_DIST) and GF_ACTION is not 0."""
        if self.flavour == "ardupilot":
            return self.params["FENCE_ENABLE"] >= 0.5
        return self.params["GF_ACTION"] >= 0.5 and (not self.fence.empty or self.params["GF_MAX_HOR_DIST"] > 0)

    def _enforced_fence(self) -> Fence:
        """The geometry the breach rule uses now: the stored fence (ArduPilot: if FENCE_TYPE has the
        polygon bit 4), plus the circle about home (ArduPilot: FENCE_TYPE bit 2 and FENCE_RADIUS;
        PX4: GF_MAX_HOR_DIST > 0)."""
        f = self.fence
        circles = ()
        home = self.state.frame.to_ne(*self.home) if self.home is not None else None
        if self.flavour == "ardupilot":
            ftype = int(self.params["FENCE_TYPE"])
            if not ftype & 4:
                f = _NO_FENCE
            if ftype & 2 and home is not None and self.params["FENCE_RADIUS"] > 0:
                circles = ((home, float(self.params["FENCE_RADIUS"])),)
        elif self.params["GF_MAX_HOR_DIST"] > 0 and home is not None:
            circles = ((home, float(self.params["GF_MAX_HOR_DIST"])),)
        if circles:
            f = Fence(f.inclusions, f.exclusions, f.circle_inclusions + circles, f.circle_exclusions,
                      f.return_point, f.require_all_inclusions)
        return f

    def fence_violation_m(self, north_m: float | None = None, east_m: float | None = None) -> float:
        """How far (m) the TRUE position (or the given point) is outside what the active fence allows."""
        if not self._fence_active() or not self.position_valid:
            return 0.0
        p = (self.state.north_m if north_m is None else north_m, self.state.east_m if east_m is None else east_m)
        return violation_m(self._enforced_fence(), p)

    def _check_fence(self) -> None:
        """The fixed-rate breach check (ArduPilot Rover's fence_check; PX4's geofence): the breach state
        always, the STATUSTEXT and the action only for a new breach while armed."""
        breached = self.fence_violation_m() > 0
        new = breached and not self.fence_breached
        self.fence_breached = breached
        if not breached or not self.armed:
            return
        if new:
            self.fence_breaches += 1
            self._on_breach()
        # as Rover's avoidance: a breached boat keeps no command that takes it further out
        if self.mode in ("GUIDED", "OFFBOARD") and self._cmd_moves_out():
            self.counters["setpoints_refused_fence"] += 1
            self._cmd = Command(target_north_m=self.state.north_m, target_east_m=self.state.east_m)
            self._target_kind = None
            self._nav = None

    def _on_breach(self) -> None:
        if self.flavour == "ardupilot":
            f = self._enforced_fence()
            p = (self.state.north_m, self.state.east_m)
            names = []
            if f.circle_inclusions and any(math.hypot(p[0] - c[0], p[1] - c[1]) > r for c, r in f.circle_inclusions):
                names.append("Circle")
            if violation_m(Fence(f.inclusions, f.exclusions, (), f.circle_exclusions, None,
                                 f.require_all_inclusions), p) > 0:
                names.append("Polygon")
            names = names or ["Polygon"]
            text = " and ".join(names) + (" fences" if len(names) > 1 else " fence") + " breached"
            self.statustext(text, ml.MAV_SEVERITY_NOTICE)
            action = int(self.params["FENCE_ACTION"])
            if action == 0:
                return
            if action in (1, 3, 4) and self.home is not None:     # RTL (SmartRTL: not in the mock: RTL)
                self._set_mode("RTL")
            else:                                                 # Hold, or RTL not possible
                self._set_mode("HOLD")
            self._event(f"fence breach: FENCE_ACTION {action} -> {self.mode}")
            return
        self.statustext("Geofence: approaching or outside geofence", ml.MAV_SEVERITY_CRITICAL)
        action = int(self.params["GF_ACTION"])
        if action <= 1:
            return                                                # none / warning only
        self._px4_failsafe_to("RTL" if action == 3 and self.home is not None else "HOLD")
        self._event(f"geofence breach: GF_ACTION {action} -> {self.mode}")

    def _cmd_moves_out(self) -> bool:
        c = self._cmd
        f = self._enforced_fence()
        p = (self.state.north_m, self.state.east_m)
        nav = self._nav_target()
        if nav is not None:
            return violation_m(f, nav) > violation_m(f, p) + 1e-6
        if c.target_north_m is not None:
            return violation_m(f, (c.target_north_m, c.target_east_m)) > violation_m(f, p) + 1e-6
        if c.speed_m_s and c.heading_rad is not None:
            v = (c.speed_m_s * math.cos(c.heading_rad), c.speed_m_s * math.sin(c.heading_rad))
            return moves_out(f, p, v)
        return False

    def _setpoint_moves_out(self, target, vn: float, ve: float) -> bool:
        """While armed and breached: a setpoint that would take the boat further out (refused)."""
        if not (self.fence_breached and self.armed and self._fence_active()):
            return False
        f = self._enforced_fence()
        p = (self.state.north_m, self.state.east_m)
        if target is not None:
            return violation_m(f, target) > violation_m(f, p) + 1e-6
        return moves_out(f, p, (vn, ve))

    def _on_mission_stored(self, mission_type: int) -> None:
        if mission_type != FENCE:
            return
        items = self.mission.items(FENCE)
        to_ne = self.state.frame.to_ne
        incl, excl, cin, cex, ret = [], [], [], [], None
        for cmd, run in polygon_runs(items) or []:
            poly = tuple(to_ne(it.x / 1e7, it.y / 1e7) for it in run)
            (incl if cmd == ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION else excl).append(poly)
        for it in items:
            if it.command == ml.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION:
                cin.append((to_ne(it.x / 1e7, it.y / 1e7), float(it.param1)))
            elif it.command == ml.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION:
                cex.append((to_ne(it.x / 1e7, it.y / 1e7), float(it.param1)))
            elif it.command == ml.MAV_CMD_NAV_FENCE_RETURN_POINT:
                ret = to_ne(it.x / 1e7, it.y / 1e7)
        self.fence = Fence(tuple(incl), tuple(excl), tuple(cin), tuple(cex), ret,
                           require_all_inclusions=self.flavour == "ardupilot")
        self._event(f"fence stored: {len(items)} items, {len(incl)} inclusion and {len(excl)} exclusion polygons")
        if self.flavour == "ardupilot":
            self.params["FENCE_TOTAL"] = float(len(items))
            self._broadcast(self._param_msg("FENCE_TOTAL"))

    def _home_item(self):
        if self.home is None:
            return None
        lat, lon = self.home
        return Item(0, ml.MAV_FRAME_GLOBAL, ml.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                    int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, 0)

    # ------------------------------------------------------------------ arming
    def arming_refusal(self) -> str | None:
        """Why an arm command would be refused now (the STATUSTEXT), or None if it would be accepted."""
        if not self.position_valid:
            return ("PreArm: Need Position Estimate" if self.flavour == "ardupilot"
                    else "Arming denied: no valid global position")
        if self.flavour == "ardupilot":
            if self._fence_active() and self.fence_violation_m() > 0:
                return "PreArm: vehicle outside fence"
            return None
        if self.mode == "OFFBOARD" and self._now() - self._last_setpoint_t_s > self.offboard_loss_timeout_s:
            return "Arming denied: Resolve system health failures first"
        return None

    def _emit(self, mid: int) -> bool:
        """Send message ``mid`` now if the mock can produce it; False if it cannot."""
        fn = _EMITTERS.get(mid)
        if fn is None:
            return False
        return fn(self) is not False

    # ------------------------------------------------------------------ telemetry
    def _custom_mode(self) -> int:
        if self.flavour == "ardupilot":
            return ARDUPILOT_MODES[self.mode]
        return px4_custom_mode(*PX4_MODES[self.mode])

    def _send_heartbeat(self):
        base = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= ml.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in ("GUIDED", "AUTO", "RTL", "LOITER", "OFFBOARD", "HOLD", "MISSION"):
            base |= ml.MAV_MODE_FLAG_GUIDED_ENABLED | ml.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.flavour == "ardupilot":
            base |= ml.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        status = ml.MAV_STATE_ACTIVE if self.armed else ml.MAV_STATE_STANDBY
        if self._px4_failsafe:
            status = ml.MAV_STATE_CRITICAL
        ap = ml.MAV_AUTOPILOT_ARDUPILOTMEGA if self.flavour == "ardupilot" else ml.MAV_AUTOPILOT_PX4
        self._send(ml.MAVLink_heartbeat_message(ml.MAV_TYPE_SURFACE_BOAT, ap, base, self._custom_mode(), status, 3))

    def _send_global_position(self):
        if not self.position_valid:
            if self.flavour == "px4":
                return
            # ArduPilot sends the AHRS location whatever its state: zeros before the fix, compass heading
            hdg = int(round(math.degrees(self.state.heading_rad) * 100)) % 36000
            self._send(ml.MAVLink_global_position_int_message(self._boot_ms(), 0, 0, 0, 0, 0, 0, 0, hdg))
            return
        lat, lon = self.reported_latlon()
        vn, ve = self.state.velocity_ne(self.config.boat)
        hdg = int(round(math.degrees(self.state.heading_rad) * 100)) % 36000
        self._send(ml.MAVLink_global_position_int_message(
            self._boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0,
            _clamp_int(vn * 100, -32768, 32767), _clamp_int(ve * 100, -32768, 32767), 0, hdg))

    def _send_attitude(self):
        self._send(ml.MAVLink_attitude_message(self._boot_ms(), 0.0, 0.0, wrap_pi(self.state.heading_rad),
                                               0.0, 0.0, self.state.turn_rate_rad_s))

    def _send_sys_status(self):
        """Sensors; the pre-arm check (healthy exactly when an arm command would be accepted); the
        geofence (present once a fence is stored or enabled, enabled while active, unhealthy while
        breached)."""
        present = enabled = _SENSORS | _PREARM
        health = _SENSORS if self.position_valid else (_SENSORS & ~_SENSOR_GPS)
        if self.arming_refusal() is None:
            health |= _PREARM
        active = self._fence_active()
        if active or not self.fence.empty:
            present |= _GEOFENCE
        if active:
            enabled |= _GEOFENCE
        if not (active and self.fence_breached):
            health |= _GEOFENCE
        self._send(ml.MAVLink_sys_status_message(present, enabled, health, 100, 12600, -1, 100,
                                                 0, 0, 0, 0, 0, 0))

    def _send_position_target(self):
        """In GUIDED / OFFBOARD: the setpoint being followed (a position target as Rover reports it:
        MAV_FRAME_GLOBAL, position-only mask; a velocity setpoint as it was received)."""
        if self.mode not in ("GUIDED", "OFFBOARD") or self._target_kind is None or self._told is None:
            return False
        frame, mask, lat_int, lon_int, vx, vy, yaw, yaw_rate = self._told
        self._send(ml.MAVLink_position_target_global_int_message(
            self._boot_ms(), frame, mask, lat_int, lon_int, 0.0, vx, vy, 0.0, 0.0, 0.0, 0.0, yaw, yaw_rate))

    def _send_fence_status(self):
        if not self._fence_active():
            return False
        self._send(ml.MAVLink_fence_status_message(
            1 if self.fence_breached else 0, min(self.fence_breaches, 65535),
            ml.FENCE_BREACH_BOUNDARY if self.fence_breached else ml.FENCE_BREACH_NONE, 0))

    def _param_msg(self, name: str, index: int | None = None):
        """PARAM_VALUE of ``name``: ArduPilot sends every value as a float (C-cast); PX4 carries an
        INT32 parameter's bits in the float field ("bytewise", its param_type INT32)."""
        index = list(self.params).index(name) if index is None else index
        value = float(self.params[name])
        if self.flavour == "px4" and name in PX4_INT32_PARAMS:
            return ml.MAVLink_param_value_message(name.encode(), _int_bits_as_float(int(value)),
                                                  ml.MAV_PARAM_TYPE_INT32, len(self.params), index)
        return ml.MAVLink_param_value_message(name.encode(), value, ml.MAV_PARAM_TYPE_REAL32, len(self.params), index)

    def _send_gps_raw(self):
        if self.position_valid:
            lat, lon = self.reported_latlon()
            vn, ve = self.state.velocity_ne(self.config.boat)
            speed = math.hypot(vn, ve)
            cog = (int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000) if speed > 0.05 else 65535
            eph = max(self.config.gps_noise_m, 0.5) * 100
            self._send(ml.MAVLink_gps_raw_int_message(
                int(self._now() * 1e6), ml.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
                0, _clamp_int(eph, 0, 65534), _clamp_int(eph * 1.5, 0, 65534),
                _clamp_int(speed * 100, 0, 65534), cog, 12))
        else:
            self._send(ml.MAVLink_gps_raw_int_message(int(self._now() * 1e6), ml.GPS_FIX_TYPE_NO_FIX,
                                                      0, 0, 0, 65535, 65535, 0, 65535, 0))

    def _send_extended_sys_state(self):
        self._send(ml.MAVLink_extended_sys_state_message(ml.MAV_VTOL_STATE_UNDEFINED, ml.MAV_LANDED_STATE_ON_GROUND))

    def _send_home(self):
        if self.home is None:
            return False
        lat, lon = self.home
        hn, he = self.state.frame.to_ne(lat, lon)
        o = self.ekf_origin or self.home
        on, oe = self.state.frame.to_ne(*o)
        self._send(ml.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                                                    hn - on, he - oe, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                    0.0, 0.0, 0.0, int(self._now() * 1e6)))

    def _send_vfr_hud(self):
        vn, ve = self.state.velocity_ne(self.config.boat)
        hdg = int(round(math.degrees(self.state.heading_rad))) % 360
        thr = int(round(100 * abs(self.state.speed_m_s) / self.config.boat.max_speed_m_s))
        self._send(ml.MAVLink_vfr_hud_message(0.0, math.hypot(vn, ve), hdg, min(thr, 100), 0.0, 0.0))

    def _send_gps_global_origin(self):
        if self.ekf_origin is None:
            return False
        lat, lon = self.ekf_origin
        self._send(ml.MAVLink_gps_global_origin_message(int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                                                        int(self._now() * 1e6)))

    def _send_autopilot_version(self):
        if self.flavour == "ardupilot":
            sw = (4 << 24) | (7 << 16) | (0 << 8) | ml.FIRMWARE_VERSION_TYPE_DEV
        else:
            sw = (1 << 24) | (15 << 16) | (0 << 8) | ml.FIRMWARE_VERSION_TYPE_OFFICIAL
        self._send(ml.MAVLink_autopilot_version_message(_CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                        0, 0, self.config.sysid))

    # ------------------------------------------------------------------ receiving
    def receive(self, data: bytes) -> list[bytes]:
        """Handle one datagram from the single client (link None); return the datagrams for it.
        What other open links get meanwhile is returned by the next ``step``."""
        out = self.handle(data, None)
        self._stash += [(k, d) for k, d in out if k is not None]
        return [d for k, d in out if k is None]

    def handle(self, data: bytes, link=None, *, stream: bool = False) -> list[tuple[object, bytes]]:
        """Handle bytes from the client on ``link`` (a datagram, or with ``stream`` the next bytes
        of a TCP connection). Replies go to that link, STATUSTEXT and parameter changes to every
        link. Returns (link key, datagram) pairs."""
        lk = self.links.get(link)
        codec = lk.codec if lk is not None else self.codec
        before_u, before_b = codec.rejected_unsigned, codec.rejected_bad_signature
        msgs = codec.decode(data, stream=stream)
        du = codec.rejected_unsigned - before_u
        db = codec.rejected_bad_signature - before_b
        if du or db:
            self.counters["refused_unsigned"] += du
            self.counters["refused_bad_signature"] += db
            if (self.counters["refused_unsigned"] + self.counters["refused_bad_signature"]) in (1, 10, 100, 1000):
                self._event(f"signing: refused {self.counters['refused_unsigned']} unsigned and "
                            f"{self.counters['refused_bad_signature']} badly signed messages so far")
        self._link, self._dest = link, link
        try:
            for m in msgs:
                self.counters["messages_in"] += 1
                handler = _HANDLERS.get(m.get_msgId())
                if handler is not None:
                    try:
                        handler(self, m)
                    except Exception as exc:       # a malformed message must not stop the autopilot
                        self.counters["handler_errors"] += 1
                        if self.counters["handler_errors"] in (1, 10, 100, 1000):
                            self._event(f"{m.get_type()} not handled ({type(exc).__name__}: {exc}); "
                                        f"{self.counters['handler_errors']} so far")
        finally:
            self._link, self._dest = None, ALL_LINKS
        return self._flush()

    def _for_me(self, m, comp_field: str | None = "target_component") -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, comp_field, 0) if comp_field else 0
        if ts not in (0, self.config.sysid) or tc not in (0, 1):
            self.counters["ignored_other_target"] += 1
            return False
        return True

    def _ack(self, m, command: int, result: int) -> None:
        self._send(ml.MAVLink_command_ack_message(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    # --- commands
    def _on_command_long(self, m):
        if not self._for_me(m):
            return
        self._command(m, m.command, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7])

    def _on_command_int(self, m):
        if not self._for_me(m):
            return
        self._command(m, m.command, [m.param1, m.param2, m.param3, m.param4, m.x / 1e7, m.y / 1e7, m.z])

    def _command(self, m, cmd: int, p: list) -> None:
        self.counters["commands"] += 1
        handler = _COMMANDS.get(cmd)
        if handler is None:
            self._ack(m, cmd, ml.MAV_RESULT_UNSUPPORTED)
            return
        result = handler(self, m, p)
        if result is not None:
            self._ack(m, cmd, result)

    def _refused(self) -> int:
        return ml.MAV_RESULT_FAILED if self.flavour == "ardupilot" else ml.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_arm(self, m, p):
        arm = _f(p[0]) >= 0.5
        if not arm:
            if self.armed:
                self.armed = False
                self._event("disarmed")
            return ml.MAV_RESULT_ACCEPTED
        if self.armed:
            return ml.MAV_RESULT_ACCEPTED
        why = self.arming_refusal()
        if why is not None:
            self.statustext(why, ml.MAV_SEVERITY_CRITICAL)
            self._event(f"arming refused: {why}")
            return self._refused()
        self.armed = True
        self._event(f"armed in {self.mode}")
        return ml.MAV_RESULT_ACCEPTED

    def _cmd_set_mode(self, m, p):
        if not int(_f(p[0])) & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return ml.MAV_RESULT_UNSUPPORTED
        if self.flavour == "ardupilot":
            return self._request_mode_ardupilot(int(_f(p[1])))
        return self._request_mode_px4(int(_f(p[1])), int(_f(p[2])))

    def _request_mode_ardupilot(self, number: int) -> int:
        name = next((k for k, v in ARDUPILOT_MODES.items() if v == number), None)
        if name is None:
            label = _ARDUPILOT_KNOWN.get(number)
            if label is not None:
                self.statustext(f"Mode change to {label} failed: not available in the mock")
            self._event(f"mode {number} refused: unknown or not available")
            return ml.MAV_RESULT_FAILED
        if name in ("GUIDED", "AUTO", "RTL", "LOITER") and not self.position_valid:
            self.statustext(f"Mode change to {name} failed: requires position")
            return ml.MAV_RESULT_FAILED
        if name == "AUTO":
            self.statustext("Mode change to AUTO failed: no mission")
            return ml.MAV_RESULT_FAILED
        self._set_mode(name)
        return ml.MAV_RESULT_ACCEPTED

    def _request_mode_px4(self, main: int, sub: int) -> int:
        if main != 4:
            sub = 0
        name = _PX4_BY_NUM.get((main, sub))
        if name is None:
            self._event(f"PX4 mode main={main} sub={sub} refused: not available")
            return ml.MAV_RESULT_TEMPORARILY_REJECTED if main in range(1, 9) else ml.MAV_RESULT_DENIED
        if name != "MANUAL" and not self.position_valid:
            self.statustext(f"Switching to {name} is currently not possible: no position")
            return ml.MAV_RESULT_TEMPORARILY_REJECTED
        if name == "MISSION":
            self.statustext("Switching to Mission is currently not possible: no mission")
            return ml.MAV_RESULT_TEMPORARILY_REJECTED
        if name == "OFFBOARD" and self._now() - self._last_setpoint_t_s > self.offboard_loss_timeout_s:
            self.statustext("Switching to Offboard is currently not possible: no setpoint stream")
            self._event("OFFBOARD refused: no live setpoint stream")
            return ml.MAV_RESULT_TEMPORARILY_REJECTED
        self._px4_failsafe = False                 # a mode chosen by a client ends the failsafe
        self._set_mode(name)
        if name == "OFFBOARD" and self._pending_offboard is not None:
            self._apply_setpoint(*self._pending_offboard)
        return ml.MAV_RESULT_ACCEPTED

    def _cmd_set_message_interval(self, m, p):
        """Acts on the link the command came on (each link has its own telemetry rates)."""
        mid, interval_us = int(_f(p[0])), _f(p[1])
        if mid not in _EMITTERS:
            return ml.MAV_RESULT_UNSUPPORTED
        link = self.links.get(self._link)
        if link is None:
            return ml.MAV_RESULT_ACCEPTED
        if interval_us < 0:
            link.streams_s[mid] = 0.0
        elif interval_us == 0:
            link.streams_s[mid] = DEFAULT_STREAMS_S.get(mid, 0.0)
        else:
            link.streams_s[mid] = max(interval_us / 1e6, 1.0 / _MAX_RATE_HZ)
        link.next_due_s[mid] = self._now()
        return ml.MAV_RESULT_ACCEPTED

    def _cmd_get_message_interval(self, m, p):
        mid = int(_f(p[0]))
        if mid not in _EMITTERS:
            return ml.MAV_RESULT_UNSUPPORTED
        link = self.links.get(self._link)
        iv = link.streams_s.get(mid, 0.0) if link is not None else DEFAULT_STREAMS_S.get(mid, 0.0)
        self._ack(m, ml.MAV_CMD_GET_MESSAGE_INTERVAL, ml.MAV_RESULT_ACCEPTED)
        self._send(ml.MAVLink_message_interval_message(mid, int(iv * 1e6) if iv > 0 else -1))
        return None

    def _cmd_request_message(self, m, p):
        mid = int(_f(p[0]))
        if mid not in _EMITTERS:
            return ml.MAV_RESULT_UNSUPPORTED
        if mid == ml.MAVLINK_MSG_ID_HOME_POSITION and self.home is None:
            return ml.MAV_RESULT_FAILED
        if mid == ml.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN and self.ekf_origin is None:
            return ml.MAV_RESULT_FAILED
        self._ack(m, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAV_RESULT_ACCEPTED)
        self._emit(mid)
        return None

    def _cmd_request_capabilities(self, m, p):
        self._ack(m, ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, ml.MAV_RESULT_ACCEPTED)
        self._send_autopilot_version()
        return None

    def _cmd_rtl(self, m, p):
        if self.flavour == "ardupilot":
            return self._request_mode_ardupilot(ARDUPILOT_MODES["RTL"])
        return self._request_mode_px4(4, 5)

    def _cmd_change_speed(self, m, p):
        speed = _f(p[1], -1.0)
        if speed <= 0:
            return ml.MAV_RESULT_ACCEPTED          # -1: no change
        key = "WP_SPEED" if self.flavour == "ardupilot" else "RO_SPEED_LIM"
        self.params[key] = min(speed, self.config.boat.max_speed_m_s)
        return ml.MAV_RESULT_ACCEPTED

    def _cmd_fence_enable(self, m, p):
        """MAV_CMD_DO_FENCE_ENABLE (ArduPilot): p1 1 enable, 0 disable (FENCE_ENABLE follows)."""
        if self.flavour != "ardupilot":
            return ml.MAV_RESULT_UNSUPPORTED
        v = _f(p[0], -1.0)
        if v not in (0.0, 1.0):
            return ml.MAV_RESULT_DENIED
        self.params["FENCE_ENABLE"] = v
        self._event("fence " + ("enabled" if v else "disabled") + " by command")
        self._broadcast(self._param_msg("FENCE_ENABLE"))
        return ml.MAV_RESULT_ACCEPTED

    def _cmd_set_home(self, m, p):
        if _f(p[0]) >= 0.5:
            if not self.position_valid:
                return ml.MAV_RESULT_FAILED
            self.home = (self.state.lat_deg, self.state.lon_deg)
        else:
            lat, lon = _f(p[4]), _f(p[5])
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
                return ml.MAV_RESULT_DENIED
            self.home = (lat, lon)
        self._event(f"home set to {self.home[0]:.7f}, {self.home[1]:.7f}")
        self._send_home()
        return ml.MAV_RESULT_ACCEPTED

    # --- other messages
    def _on_set_mode(self, m):
        if m.target_system != self.config.sysid:
            self.counters["ignored_other_target"] += 1
            return
        if not m.base_mode & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = ml.MAV_RESULT_UNSUPPORTED
        elif self.flavour == "ardupilot":
            result = self._request_mode_ardupilot(int(m.custom_mode))
        else:
            result = self._request_mode_px4((m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF)
        # ArduPilot acknowledges SET_MODE with the message id as the command
        self._ack(m, ml.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_ping(self, m):
        if m.target_system == 0 and m.target_component == 0:
            self._send(ml.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()))

    def _on_timesync(self, m):
        if m.tc1 == 0:
            self._send(ml.MAVLink_timesync_message(int(self._now() * 1e9) or 1, m.ts1))

    def _on_param_request_list(self, m):
        if not self._for_me(m):
            return
        for i, name in enumerate(self.params):
            self._send_param(name, i)

    def _on_param_request_read(self, m):
        if not self._for_me(m):
            return
        names = list(self.params)
        pid = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
        if m.param_index >= 0:
            if m.param_index < len(names):
                self._send_param(names[m.param_index], m.param_index)
        elif pid in self.params:
            self._send_param(pid, names.index(pid))

    def _on_param_set(self, m):
        if not self._for_me(m):
            return
        pid = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
        if pid not in self.params:
            return          # unknown parameter: no answer, as the real autopilots
        value = float(m.param_value)
        if self.flavour == "px4" and pid in PX4_INT32_PARAMS and m.param_type == ml.MAV_PARAM_TYPE_INT32:
            value = float(_int_from_float_bits(m.param_value))      # bytewise, as PX4 reads it
        if not math.isfinite(value):
            return
        if pid in ("GUID_TIMEOUT", "COM_OF_LOSS_T") and value <= 0:
            value = self.params[pid]
        self.params[pid] = value
        self._event(f"param {pid} = {value:g}" + (" (takes effect after a reboot: not in the mock)"
                                                  if pid in ("SYSID_THISMAV", "MAV_SYS_ID") else ""))
        self._broadcast(self._param_msg(pid))              # every link hears a parameter change

    def _send_param(self, name: str, index: int):
        self._send(self._param_msg(name, index))

    def _on_mission(self, m):
        """The mission microservice (sitl_mock.mission), for us or for our mission component (190)."""
        ts, tc = getattr(m, "target_system", 0), getattr(m, "target_component", 0)
        if ts not in (0, self.config.sysid) or tc not in (0, 1, ml.MAV_COMP_ID_MISSIONPLANNER):
            self.counters["ignored_other_target"] += 1
            return
        self.mission.handle(m, self._link, self._now())

    def _on_set_gps_global_origin(self, m):
        if m.target_system != self.config.sysid:
            self.counters["ignored_other_target"] += 1
            return
        if self.ekf_origin is None:
            self.ekf_origin = (m.latitude / 1e7, m.longitude / 1e7)
            self._event(f"EKF origin set by SET_GPS_GLOBAL_ORIGIN to {self.ekf_origin[0]:.7f}, "
                        f"{self.ekf_origin[1]:.7f}")
            self._send_gps_global_origin()

    # --- setpoints
    def _on_position_target_global(self, m):
        if not self._for_me(m):
            return
        self.counters["setpoints_received"] += 1
        if m.coordinate_frame not in _GLOBAL_FRAMES:
            self.counters["setpoints_dropped_frame"] += 1
            return
        lat, lon = m.lat_int / 1e7, m.lon_int / 1e7
        target = None
        if not m.type_mask & _POS_IGNORE:
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                self.counters["setpoints_dropped_frame"] += 1
                return
            target = self.state.frame.to_ne(lat, lon)
        self._setpoint(m, "SET_POSITION_TARGET_GLOBAL_INT", target, m.vx, m.vy, body=False)

    def _on_position_target_local(self, m):
        if not self._for_me(m):
            return
        self.counters["setpoints_received"] += 1
        if m.coordinate_frame not in _LOCAL_FRAMES:
            self.counters["setpoints_dropped_frame"] += 1
            return
        if self.flavour == "ardupilot" and self.mode != "GUIDED":
            self.counters["setpoints_ignored_mode"] += 1
            return
        if self.ekf_origin is None:
            # ArduPilot: "need ekf origin"; PX4: no local position yet
            self.counters["setpoints_dropped_no_origin"] += 1
            return
        target = None
        if not m.type_mask & _POS_IGNORE:
            h = self.state.heading_rad
            if m.coordinate_frame == ml.MAV_FRAME_LOCAL_NED:
                on, oe = self.state.frame.to_ne(*self.ekf_origin)
                target = (on + m.x, oe + m.y)
            elif m.coordinate_frame == ml.MAV_FRAME_LOCAL_OFFSET_NED:
                target = (self.state.north_m + m.x, self.state.east_m + m.y)
            else:
                target = (self.state.north_m + m.x * math.cos(h) - m.y * math.sin(h),
                          self.state.east_m + m.x * math.sin(h) + m.y * math.cos(h))
        body = m.coordinate_frame in (ml.MAV_FRAME_BODY_NED, ml.MAV_FRAME_BODY_OFFSET_NED)
        self._setpoint(m, "SET_POSITION_TARGET_LOCAL_NED", target, m.vx, m.vy, body=body)

    def restart_window(self) -> None:
        """Start the stream and harness measurements afresh (a benchmark's window): the longest gap,
        the gaps over LONG_GAP_S, and the setpoint delay's baseline and growth. The gap that spans the
        restart still counts (the stream's last setpoint is kept)."""
        self.counters["setpoint_gap_max_ms"] = 0
        self.counters["setpoint_gaps_long"] = 0
        self.counters["setpoint_delay_growth_ms"] = 0
        self.setpoint_gaps_long_s = []
        self._delay_base_s = None
        self._delay_stamp_ms = -1

    def _note_stream(self, now: float) -> None:
        """Measure the accepted-setpoint stream: its longest gap, and every gap over LONG_GAP_S."""
        prev, self._stream_prev_t_s = self._stream_prev_t_s, now
        if prev is None:
            return
        gap = now - prev
        self.counters["setpoint_gap_max_ms"] = max(self.counters["setpoint_gap_max_ms"], int(round(gap * 1e3)))
        if gap > LONG_GAP_S:
            self.counters["setpoint_gaps_long"] += 1
            if len(self.setpoint_gaps_long_s) < 1000:
                self.setpoint_gaps_long_s.append(round(gap, 4))

    def _note_delay(self, now: float, stamp_ms: int) -> None:
        """Track the growth of (simulated clock + its stall lag - sender stamp) over the run."""
        o = now + float(getattr(self.clock, "lag_s", 0.0)) - stamp_ms / 1000.0
        if self._delay_base_s is None or stamp_ms + 1000 < self._delay_stamp_ms:
            self._delay_base_s = o                  # first setpoint, or a sender that rebooted
        self._delay_stamp_ms = stamp_ms
        self._delay_base_s = min(self._delay_base_s, o)
        grow_ms = int(round((o - self._delay_base_s) * 1e3))
        if grow_ms > self.counters["setpoint_delay_growth_ms"]:
            self.counters["setpoint_delay_growth_ms"] = grow_ms

    def _setpoint(self, m, name: str, target, vx: float, vy: float, *, body: bool) -> None:
        now = self._now()
        self._note_delay(now, int(m.time_boot_ms))
        mask = m.type_mask
        pos_used = target is not None
        # as in ArduPilot: any bit of a group set means the whole group is ignored
        vel_used = not mask & _VEL_IGNORE
        yaw_used = not mask & _YAW_IGNORE
        yaw_rate_used = not mask & _YAW_RATE_IGNORE
        used = ([vx, vy] if vel_used else []) + (list(target) if pos_used else [])
        used += ([m.yaw] if yaw_used else []) + ([m.yaw_rate] if yaw_rate_used else [])
        if not all(math.isfinite(v) for v in used):
            self.counters["setpoints_dropped_invalid"] += 1    # NaN/inf: never let it reach the physics
            return
        vn, ve = self._velocity_ne(vx, vy, body) if vel_used else (0.0, 0.0)
        if self.flavour == "px4":
            self._last_setpoint_t_s = now          # any setpoint keeps the offboard signal alive
            if not (pos_used or vel_used):
                return
            args = (target, vx, vy, body)
            if self.mode != "OFFBOARD":
                self._pending_offboard = args
                self._told = self._told_of(m, target, vn, ve)
                self.counters["setpoints_ignored_mode"] += 1
                return
            if self._setpoint_moves_out(target, vn, ve):
                self.counters["setpoints_refused_fence"] += 1
                return
            self._told = self._told_of(m, target, vn, ve)
            self.counters["setpoints_accepted"] += 1
            self._note_stream(now)
            self._apply_setpoint(*args)
            return
        # ArduPilot
        if self.mode != "GUIDED":
            self.counters["setpoints_ignored_mode"] += 1
            return
        if not mask & _ACC_IGNORE:
            self.counters["setpoints_dropped_mask"] += 1
            self.statustext(f"Ignoring {name}; set ACC_IGNORE in mask")
            return
        if not (pos_used or vel_used or yaw_used or yaw_rate_used):
            return
        if self._setpoint_moves_out(target, vn, ve):
            self.counters["setpoints_refused_fence"] += 1    # Rover's avoidance: not further out
            return
        self._told = self._told_of(m, target, vn, ve)
        self.counters["setpoints_accepted"] += 1
        self._note_stream(now)
        self._last_setpoint_t_s = now
        if pos_used:
            self._start_approach(target, now)
            self._target_kind = "position"
            self._target_t_s = now
            return
        self._nav = None
        cap = self.cruise_speed_m_s
        speed = min(math.hypot(vx, vy), cap) if vel_used else 0.0
        heading = math.atan2(vy, vx) if vel_used else self.state.heading_rad
        if body and vel_used:
            heading = wrap_pi(heading + self.state.heading_rad)
        if vel_used and (yaw_used or yaw_rate_used) and vx < 0:
            speed = -speed
        if yaw_used:
            heading = m.yaw + (self.state.heading_rad if body else 0.0)
            self._cmd = Command(speed_m_s=speed, heading_rad=wrap_pi(heading))
        elif yaw_rate_used:
            self._cmd = Command(speed_m_s=speed, turn_rate_rad_s=m.yaw_rate)
        else:
            self._cmd = Command(speed_m_s=speed, heading_rad=wrap_pi(heading))
        self._target_kind = "velocity"
        self._target_t_s = now

    def _velocity_ne(self, vx: float, vy: float, body: bool) -> tuple[float, float]:
        if not body:
            return vx, vy
        h = self.state.heading_rad
        return vx * math.cos(h) - vy * math.sin(h), vx * math.sin(h) + vy * math.cos(h)

    def _told_of(self, m, target, vn: float, ve: float):
        """POSITION_TARGET_GLOBAL_INT fields for an accepted setpoint (frame, mask, lat, lon, vx, vy, yaw, rate)."""
        if target is not None:
            lat, lon = self.state.frame.to_latlon(*target)
            return (ml.MAV_FRAME_GLOBAL, _POSITION_ONLY_MASK, int(round(lat * 1e7)), int(round(lon * 1e7)),
                    0.0, 0.0, 0.0, 0.0)
        frame = m.coordinate_frame if m.coordinate_frame in _GLOBAL_FRAMES else ml.MAV_FRAME_GLOBAL_INT
        return (frame, int(m.type_mask) | _POS_IGNORE, 0, 0, float(vn), float(ve), float(m.yaw), float(m.yaw_rate))

    def _apply_setpoint(self, target, vx: float, vy: float, body: bool) -> None:
        """PX4 OFFBOARD: position target, else the velocity vector (yaw ignored, never reverses)."""
        self._pending_offboard = None
        if target is not None:
            self._cmd = Command(speed_m_s=self.cruise_speed_m_s, target_north_m=target[0], target_east_m=target[1])
            self._target_kind = "position"
            return
        speed = min(math.hypot(vx, vy), self.cruise_speed_m_s)
        if speed < 1e-3:
            self._cmd = Command(speed_m_s=0.0, heading_rad=None)
        else:
            heading = math.atan2(vy, vx)
            if body:
                heading += self.state.heading_rad
            self._cmd = Command(speed_m_s=speed, heading_rad=wrap_pi(heading))
        self._target_kind = "velocity"


_EMITTERS = {
    ml.MAVLINK_MSG_ID_HEARTBEAT: Autopilot._send_heartbeat,
    ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Autopilot._send_global_position,
    ml.MAVLINK_MSG_ID_ATTITUDE: Autopilot._send_attitude,
    ml.MAVLINK_MSG_ID_SYS_STATUS: Autopilot._send_sys_status,
    ml.MAVLINK_MSG_ID_GPS_RAW_INT: Autopilot._send_gps_raw,
    ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Autopilot._send_extended_sys_state,
    ml.MAVLINK_MSG_ID_HOME_POSITION: Autopilot._send_home,
    ml.MAVLINK_MSG_ID_VFR_HUD: Autopilot._send_vfr_hud,
    ml.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: Autopilot._send_gps_global_origin,
    ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION: Autopilot._send_autopilot_version,
    ml.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: Autopilot._send_position_target,
    ml.MAVLINK_MSG_ID_FENCE_STATUS: Autopilot._send_fence_status,
}

_HANDLERS = {
    ml.MAVLINK_MSG_ID_COMMAND_LONG: Autopilot._on_command_long,
    ml.MAVLINK_MSG_ID_COMMAND_INT: Autopilot._on_command_int,
    ml.MAVLINK_MSG_ID_SET_MODE: Autopilot._on_set_mode,
    ml.MAVLINK_MSG_ID_PING: Autopilot._on_ping,
    ml.MAVLINK_MSG_ID_TIMESYNC: Autopilot._on_timesync,
    ml.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: Autopilot._on_param_request_list,
    ml.MAVLINK_MSG_ID_PARAM_REQUEST_READ: Autopilot._on_param_request_read,
    ml.MAVLINK_MSG_ID_PARAM_SET: Autopilot._on_param_set,
    **{mid: Autopilot._on_mission for mid in _MISSION_IDS},
    ml.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN: Autopilot._on_set_gps_global_origin,
    ml.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: Autopilot._on_position_target_global,
    ml.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: Autopilot._on_position_target_local,
}

_COMMANDS = {
    ml.MAV_CMD_COMPONENT_ARM_DISARM: Autopilot._cmd_arm,
    ml.MAV_CMD_DO_SET_MODE: Autopilot._cmd_set_mode,
    ml.MAV_CMD_SET_MESSAGE_INTERVAL: Autopilot._cmd_set_message_interval,
    ml.MAV_CMD_GET_MESSAGE_INTERVAL: Autopilot._cmd_get_message_interval,
    ml.MAV_CMD_REQUEST_MESSAGE: Autopilot._cmd_request_message,
    ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Autopilot._cmd_request_capabilities,
    ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: Autopilot._cmd_rtl,
    ml.MAV_CMD_DO_CHANGE_SPEED: Autopilot._cmd_change_speed,
    ml.MAV_CMD_DO_SET_HOME: Autopilot._cmd_set_home,
    ml.MAV_CMD_DO_FENCE_ENABLE: Autopilot._cmd_fence_enable,
}


class AutopilotEndpoint(asyncio.DatagramProtocol):
    """UDP transport of one ``Autopilot``: listens on a port, answers the last sender.

    Parameters
    ----------
    autopilot : Autopilot
    udpout : (host, port) or None
        An extra peer that always gets everything the autopilot sends.
    tlog : TlogWriter or None
        Log of every datagram sent and received.
    link_up : callable() -> bool or None
        False while the autopilot link is cut (fault injection): every
        datagram in either direction is then dropped and counted.
    """

    def __init__(self, autopilot: Autopilot, *, udpout=None, tlog=None, link_up=None):
        self.autopilot = autopilot
        self.udpout = udpout
        self.tlog = tlog
        self.link_up = link_up
        self.peer = None
        self.transport = None
        self.dropped_link_cut = 0
        self.sent = 0
        self.received = 0

    def connection_made(self, transport):
        self.transport = transport

    def connection_lost(self, exc):
        self.transport = None

    def error_received(self, exc):
        # ICMP port unreachable from a client that went away: keep serving
        pass

    def datagram_received(self, data, addr):
        if self.link_up is not None and not self.link_up():
            self.dropped_link_cut += 1
            return
        self.received += 1
        self.peer = addr
        if self.tlog is not None:
            self.tlog.write(self.autopilot.clock.now_s(), data)
        self.send_all(self.autopilot.receive(data))

    def send_all(self, datagrams: list[bytes]) -> None:
        if not datagrams or self.transport is None:
            return
        if self.link_up is not None and not self.link_up():
            self.dropped_link_cut += len(datagrams)
            return
        if self.peer is None and self.udpout is None:
            return                      # nobody to send to (not logged: nothing was sent)
        t = self.autopilot.clock.now_s()
        for d in datagrams:
            if self.tlog is not None:
                self.tlog.write(t, d)
            if self.peer is not None:
                self.transport.sendto(d, self.peer)
                self.sent += 1
            if self.udpout is not None and self.udpout != self.peer:
                self.transport.sendto(d, self.udpout)
                self.sent += 1
