"""The per-boat guidance daemon: one asyncio loop, every task in one TaskGroup.

One piece because every task and handler below shares the daemon's state (the
latest own fix, tracks and mates, the engagement machine, the links) and runs on
one event loop; the parts that need none of it live beside it: the pure decision
step (``decision``), the engagement machine (``engage``), the links (``links``),
the configuration (``settings``), the clock (``clock``) and the counters and log
format (``reporting``).

Tasks (DESIGN sec. 4, 7):

- ``heartbeat``: our HEARTBEAT at 1 Hz on both links, as a companion computer
  (MAV_TYPE_ONBOARD_CONTROLLER, the boat's system id, component 191).
- ``control``: the ONE task that streams setpoints. Every period it runs the
  pure decision step on the latest inputs, advances the engagement state
  machine, sends the arm / mode commands that machine asks for, and, while
  engaged, sends the setpoint whether or not it changed. STATUSTEXT on every
  state change, NAMED_VALUE_FLOAT (margin, s_m, rank) and NAMED_VALUE_INT target_id (the MMSI answered, 0 for none) at 1 Hz.
- ``publish``: own GLOBAL_POSITION_INT (own system id) on the team link at 5 Hz.
- ``streams``: asks the autopilot for GLOBAL_POSITION_INT when none arrives.
- SIGUSR1 logs the counters (``event=stats``: periods, late ticks, setpoint gaps
  beyond the tolerance, latency, tick jitter, CPU) and starts new ones.
- ``stop``: waits for SIGINT/SIGTERM (or :meth:`Daemon.stop`), then the loop
  holds the boat (position target on ArduPilot, zero velocity on PX4), switches
  to HOLD if it engaged by itself, closes the links and returns 0.

Time: the daemon is given its :class:`~mav_bridge.daemon.clock.Clock` and every
behaviour (timeouts, rates, input stamps) runs on it. Wall-clock reads
(``time.perf_counter``, ``time.process_time``) appear only where something is
measured for the counters (latency, tick intervals, work per tick, CPU).
Inputs are timestamped on arrival with the clock; the autopilot's fixes also
carry its stamp (``time_boot_ms``): how much later than the link's best they
arrive (``stamps.BacklogMeter``) is logged (``event=own_fix_late``,
``own_fix_delay_max_s``) but not acted on, because a queue on the link and an
autopilot clock that runs slower than the daemon's look the same.

The daemon logs through ``logging`` only (``mav_bridge.daemon``); the command
line puts a queue between its loggers and stderr, so a slow stderr never stalls
the loop.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import statistics
import time
from collections import deque

import numpy as np

from .clock import Clock
from .decision import Command, DecisionConfig, DecisionState, Fix, Inputs, Track, TrackGate, decide, gate_track
from .engage import (ARDUPILOT_GUIDED, ARDUPILOT_HOLD, PX4_AUTO_MAIN, PX4_LOITER_SUB, PX4_OFFBOARD_MAIN,
                     Engagement, Heartbeat)
from .links import AUTOPILOT_UNUSED_MSGIDS, TEAM_LINK_MSGIDS, LinkMaker, MavLink, make_link, mavlink2
from .reporting import EventFormatter, Stats
from .settings import DaemonSettings, decision_config, settings_from_team
from .stamps import BacklogMeter

__all__ = ["Daemon", "DaemonSettings", "settings_from_team", "decision_config", "Clock", "make_link",
           "VELOCITY_MASK", "POSITION_MASK", "EventFormatter", "Stats"]

log = logging.getLogger("mav_bridge.daemon")

#: ignore position (1|2|4), acceleration (64|128|256), yaw (1024), yaw rate (2048): velocity only
VELOCITY_MASK = 0x0DC7
#: ignore velocity (8|16|32), acceleration, yaw, yaw rate: position only (Rover: set_desired_location)
POSITION_MASK = 0x0DF8
COMP_AUTOPILOT = 1
#: with [fence] require and a fence that does not match: read it again this often (s)
FENCE_RETRY_S = 10.0
COMP_ONBOARD = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER      # 191
MSG_GLOBAL_POSITION_INT = 33
MAV_CMD_SET_MESSAGE_INTERVAL = 511
#: message ids accepted unsigned on a signed link (a SiK radio injects RADIO_STATUS unsigned)
_UNSIGNED_OK = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


def _valid_latlon_e7(lat_e7: int, lon_e7: int) -> bool:
    """A position report we can use: |lat| <= 90, |lon| <= 180, and not exactly (0, 0) (what a
    receiver without a fix sends; AIS uses 91 / 181 deg for "not available")."""
    return -900_000_000 <= lat_e7 <= 900_000_000 and -1_800_000_000 <= lon_e7 <= 1_800_000_000 \
        and not (lat_e7 == 0 and lon_e7 == 0)


#: phase lock of the streamer onto the position stream: tick this fraction of a period after a fix,
#: correct by this gain of the phase error per tick, never more than this fraction of a period
_LOCK_OFFSET = 0.1
_LOCK_GAIN = 0.2
_LOCK_MAX_STEP = 0.05

#: a team-mate's published fix is stamped (time_boot_ms) with its sample time on the shared clock
#: (Clock.shared_offset_s); a transit outside [0, this] (clocks not synchronised, a foreign sender)
#: is not believed and the fix is aged from its arrival only
_MAX_TRANSIT_S = 2.0
#: own fixes this much later than the link's best (s) are logged as late (an episode, WARNING)
OWN_FIX_LATE_S = 0.25
#: a rejected AIS report: STATUSTEXT at most once per this many seconds per MMSI (the log has them all)
_REJECT_STATUSTEXT_S = 5.0


class _Stop(Exception):
    """Raised inside the TaskGroup to end it on a signal."""


class Daemon:
    """The guidance daemon for one boat.

    Parameters
    ----------
    settings : DaemonSettings
    dcfg : DecisionConfig
    clock : Clock
        The one time source of the daemon's behaviour (``now``, ``sleep``, ``shared_offset_s``,
        ``scale``): ``Clock(scale)`` in the field and in simulation (every rate and timeout runs
        ``scale`` times faster), a hand-driven one in tests.
    make_link : LinkMaker
        Makes the (not yet open) link of a connection string: :func:`mav_bridge.daemon.links.make_link`
        opens real sockets.
    dry_run : bool
        Connect, read, compute and log; never send setpoints or mode / arm commands.
    """

    def __init__(self, settings: DaemonSettings, dcfg: DecisionConfig, *, clock: Clock, make_link: LinkMaker,
                 dry_run: bool = False):
        self.s = settings
        self.dcfg = dcfg
        self.clock = clock
        self._make_link = make_link
        self.dry_run = dry_run
        self.stats = Stats()
        self.engagement = Engagement(settings.flavour, settings.engage_auto,
                                     heartbeat_timeout_s=settings.heartbeat_timeout_s)
        self.state = DecisionState()
        self.own: Fix | None = None
        self._own_backlog = BacklogMeter()            # extra delay of the autopilot's stamped fixes
        self._own_late = False
        self._own_raw = None
        self._own_rx_wall: float | None = None
        self._own_used = True
        self.heartbeat: Heartbeat | None = None
        self.mates: dict[int, Fix] = {}
        self.tracks: dict[int, Track] = {}
        self.track_gates: dict[int, TrackGate] = {}
        self._reject_text_s: dict[int, float] = {}
        self.mate_transit_s: dict[int, float] = {}    # last measured transit of each mate's fix
        self.last_command: Command = Command("none")
        self.streaming_now = False
        self._stop_event: asyncio.Event | None = None
        self._t0 = self.clock.now()
        self.ap: MavLink | None = None
        self.team: MavLink | None = None
        self._unknown_mates: set[int] = set()
        self._last_fix_rx_s: float | None = None
        self._hb_times: deque = deque(maxlen=8)
        self._fix_times: deque = deque(maxlen=8)
        self._last_work_s = 0.0
        self._stream_prev_t_s: float | None = None   # the last setpoint of the current streaming run
        self._rejected_logged: dict[str, float] = {}
        self._running = False
        self._log_fields = {"boat": settings.boat_id, "sysid": settings.sysid}
        self._autopilot_type: int | None = None       # HEARTBEAT.autopilot (ArduPilot / PX4)
        self._mission = None                          # a MissionClient while the fence is being read
        self.fence_report: dict | None = None         # what the fence check at start found
        #: why the daemon may not command ([fence] require: until the autopilot's fence matches)
        self._fence_block: str | None = (
            "waiting for the check of the autopilot's fence ([fence] require)"
            if settings.fence is not None and settings.fence_require else None)

    # -- logging --------------------------------------------------------------------
    def event(self, tag: str, text: str, level: int = logging.INFO, /, exc_info=False, **fields) -> None:
        """One structured log line: ``event=tag`` plus the boat's identity and ``fields``."""
        log.log(level, text, exc_info=exc_info, extra={"fields": {**self._log_fields, "event": tag, **fields}})

    def _boot_ms(self) -> int:
        return int((self.clock.now() - self._t0) * 1000) & 0xFFFFFFFF

    # -- receive --------------------------------------------------------------------
    def _on_autopilot(self, msg, link: MavLink) -> None:
        t = msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if t == "AIS_VESSEL":
            self._on_ais(msg)
            return
        if src != self.s.sysid or comp != COMP_AUTOPILOT:
            return
        if self._mission is not None:
            self._mission.handle(msg)
        now = self.clock.now()
        if t == "GLOBAL_POSITION_INT":
            if msg.lat == 0 and msg.lon == 0:
                # no position yet: ArduPilot reports (0, 0) until its GPS fix (measured on SITL)
                self.stats.no_fix_reports += 1
                if self.stats.no_fix_reports == 1:
                    self.event("position", "the autopilot has no position yet (GLOBAL_POSITION_INT at 0, 0): "
                               "waiting for its fix", logging.INFO)
                return
            if not _valid_latlon_e7(msg.lat, msg.lon):
                self._reject("position", f"own GLOBAL_POSITION_INT lat {msg.lat} lon {msg.lon} (degE7)")
                return
            hdg = msg.hdg * 0.01 if msg.hdg != 65535 else math.nan       # UINT16_MAX: unknown
            # how much later than the link's best the fix arrives, from the autopilot's stamp: logged,
            # NOT acted on. A queue on the link and an autopilot clock slower than ours (SITL or a
            # lockstep simulator below real time) look the same from stamps, and ageing fixes by it
            # would make a boat on a slow simulator stale for good
            self._note_own_delay(self._own_backlog.update(now, int(msg.time_boot_ms)))
            self.own = Fix(msg.lon * 1e-7, msg.lat * 1e-7, msg.vx * 0.01, msg.vy * 0.01, now, hdg)
            self._own_raw = msg
            self._own_rx_wall = time.perf_counter()     # measured: fix -> setpoint latency (Stats)
            self._own_used = False
            self._last_fix_rx_s = now
            self._fix_times.append(now)
            self.stats.fixes_in += 1
        elif t == "HEARTBEAT":
            if msg.type in (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER):
                return
            armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat = Heartbeat(armed, int(msg.custom_mode), now)
            self._autopilot_type = int(msg.autopilot)
            self._hb_times.append(now)
            if self._running:
                # react at once (an operator's mode switch stops the stream before the next tick)
                self._engage(now)
        elif t == "COMMAND_ACK":
            self.event("ack", f"command {msg.command} result {msg.result}", logging.DEBUG,
                       command=msg.command, result=msg.result)
        elif t == "STATUSTEXT":
            self.event("autopilot", msg.text, logging.INFO, severity=msg.severity)

    def _on_team(self, msg, link: MavLink) -> None:
        t = msg.get_type()
        if t == "AIS_VESSEL":
            self._on_ais(msg)
        elif t == "GLOBAL_POSITION_INT":
            src = msg.get_srcSystem()
            if src == self.s.sysid:
                return
            if src not in self.s.team_sysids:
                if src not in self._unknown_mates:
                    self._unknown_mates.add(src)
                    self.event("team", f"ignoring position from system {src}: not in the team file",
                               logging.WARNING, src=src)
                return
            if not _valid_latlon_e7(msg.lat, msg.lon):
                self._reject("mate", f"team-mate {src} GLOBAL_POSITION_INT lat {msg.lat} lon {msg.lon} (degE7)")
                return
            now = self.clock.now()
            transit = self._transit_s(now, int(msg.time_boot_ms))
            if transit is not None:
                self.mate_transit_s[src] = transit
                self.stats.mate_transit_s.append(transit)
            else:                                   # an unbelievable stamp: no transit known for it now
                self.mate_transit_s.pop(src, None)
            self.mates[src] = Fix(msg.lon * 1e-7, msg.lat * 1e-7, msg.vx * 0.01, msg.vy * 0.01, now,
                                  transit_s=transit or 0.0)
            self.stats.mates_in += 1

    def _note_own_delay(self, delay_s: float) -> None:
        """Log when the autopilot's fixes start and stop arriving late (an episode, not each fix)."""
        self.stats.own_fix_delay_max_s = max(self.stats.own_fix_delay_max_s, round(delay_s, 3))
        if not self._own_late and delay_s > OWN_FIX_LATE_S:
            self._own_late = True
            self.event("own_fix_late", f"own fixes arrive {delay_s:.2f} s later than their stamps say: a queue on "
                       "the autopilot link, or the autopilot's clock slower than ours (a simulator below real time)",
                       logging.WARNING, delay_s=round(delay_s, 3))
            self._statustext(f"own fixes {delay_s:.2f}s late by stamp", 4)
        elif self._own_late and delay_s < 0.5 * OWN_FIX_LATE_S:
            self._own_late = False
            self.event("own_fix_late", f"own fixes on time again ({delay_s:.2f} s)", logging.INFO,
                       delay_s=round(delay_s, 3))

    def _shared_ms(self, t_s: float) -> int:
        """A daemon-clock time as the stamp of a published fix (ms on the shared clock, mod 2^32)."""
        return int(round((t_s + self.clock.shared_offset_s()) * 1000.0)) & 0xFFFFFFFF

    def _transit_s(self, now: float, stamp_ms: int) -> float | None:
        """Seconds from a team-mate's sample (its stamp) to ``now``, or None when not believable."""
        if not self.dcfg.timing.predict_input_age:
            return None
        d = (self._shared_ms(now) - stamp_ms) & 0xFFFFFFFF
        if d >= 1 << 31:
            d -= 1 << 32
        transit = d / 1000.0
        return transit if 0.0 <= transit <= _MAX_TRANSIT_S else None

    def _radio_transit_s(self, now: float) -> float:
        """The team radio's transit now: the median of the last measured transit of every team-mate
        heard within the team-mate timeout (0 when none, or input-age compensation is off), at most
        ``timing.max_extrapolation_s``: a mate's measured transit includes its own publishing lag
        (up to a publish period, more on a loaded machine), which an AIS report does not have."""
        recent = [self.mate_transit_s[src] for src, fix in self.mates.items()
                  if src in self.mate_transit_s and now - fix.t_s <= self.dcfg.timing.mate_timeout_s]
        if not recent:
            return 0.0
        return min(float(statistics.median(recent)), self.dcfg.timing.max_extrapolation_s)

    def _reject(self, kind: str, text: str) -> None:
        """Count an unusable input; log it at most once per 10 s per kind."""
        self.stats.inputs_rejected += 1
        now = self.clock.now()
        if now - self._rejected_logged.get(kind, -1e18) >= 10.0:
            self._rejected_logged[kind] = now
            self.event("rejected", f"ignored {text}", logging.WARNING, kind=kind,
                       total=self.stats.inputs_rejected)

    def _on_ais(self, msg) -> None:
        if not _valid_latlon_e7(msg.lat, msg.lon):
            self._reject("ais", f"AIS_VESSEL {msg.MMSI} lat {msg.lat} lon {msg.lon} (degE7)")
            return
        flags = int(msg.flags)
        speed = msg.velocity * 0.01 if (flags & mavlink2.AIS_FLAGS_VALID_VELOCITY) else 0.0
        if not flags & mavlink2.AIS_FLAGS_VALID_COG or msg.COG >= 36000:
            speed = 0.0
        has_velocity = bool(flags & mavlink2.AIS_FLAGS_VALID_VELOCITY) and bool(
            flags & mavlink2.AIS_FLAGS_VALID_COG) and msg.COG < 36000
        cog = math.radians(msg.COG * 0.01)
        mmsi = int(msg.MMSI)
        now = self.clock.now()
        # AIS_VESSEL carries no sample time: its age is estimated as the radio's measured transit
        # (the median over team-mates heard lately; 0 without input-age compensation)
        report = Track(mmsi, msg.lon * 1e-7, msg.lat * 1e-7, speed * math.cos(cog), speed * math.sin(cog),
                       now, has_velocity=has_velocity, transit_s=self._radio_transit_s(now))
        self.stats.tracks_in += 1
        try:
            g = gate_track(self.dcfg, self.track_gates.get(mmsi), report)
        except (ValueError, RuntimeError, ArithmeticError):     # cannot be placed in the frame
            self._reject("ais", f"AIS_VESSEL {mmsi} lat {msg.lat} lon {msg.lon} (degE7): outside the frame")
            return
        self.track_gates[mmsi] = g.gate
        self.tracks[mmsi] = g.gate.track
        if g.verdict == "rejected":
            self.stats.tracks_rejected += 1
            self.event("track_rejected", f"AIS {mmsi}: implausible jump of {g.distance_m:.0f} m "
                       f"({g.implied_speed_m_s:.1f} m/s implied, at most {g.allowed_m:.0f} m allowed): "
                       "keeping the previous track", logging.WARNING, mmsi=mmsi, distance_m=g.distance_m,
                       implied_speed_m_s=g.implied_speed_m_s, allowed_m=g.allowed_m, pending=len(g.gate.pending),
                       total=self.stats.tracks_rejected)
            if now - self._reject_text_s.get(mmsi, -1e18) >= _REJECT_STATUSTEXT_S:
                self._reject_text_s[mmsi] = now
                self._statustext(f"AIS {mmsi % 100000} implausible {g.implied_speed_m_s:.0f}m/s: ignored", 4)
        elif g.verdict == "confirmed":
            self.stats.tracks_confirmed += 1
            self.event("track_confirmed", f"AIS {mmsi}: new position confirmed by {self.dcfg.gate.confirm_n} "
                       "consistent reports: taken", logging.WARNING, mmsi=mmsi, distance_m=g.distance_m)
            self._statustext(f"AIS {mmsi % 100000} jump confirmed: track moved", 4)

    # -- send -----------------------------------------------------------------------
    def _statustext(self, text: str, severity: int) -> None:
        body = f"{self.s.boat_id}: {text}"[:50].encode("ascii", "replace")
        for link in (self.ap, self.team):
            if link is not None:
                link.send(link.mav.statustext_encode(severity, body))

    def _setpoint(self, cmd: Command) -> None:
        ap = self.ap
        if cmd.kind == "velocity":
            m = ap.mav.set_position_target_global_int_encode(
                self._boot_ms(), self.s.sysid, COMP_AUTOPILOT, mavlink2.MAV_FRAME_GLOBAL_INT, VELOCITY_MASK,
                0, 0, 0.0, cmd.vn_m_s, cmd.ve_m_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            self.stats.setpoints_sent += 1
        else:
            m = ap.mav.set_position_target_global_int_encode(
                self._boot_ms(), self.s.sysid, COMP_AUTOPILOT, mavlink2.MAV_FRAME_GLOBAL_INT, POSITION_MASK,
                int(round(cmd.lat_deg * 1e7)), int(round(cmd.lon_deg * 1e7)), 0.0,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            self.stats.positions_sent += 1
        ap.send(m)

    def _command(self, command: int, p1=0.0, p2=0.0, p3=0.0) -> None:
        self.ap.send(self.ap.mav.command_long_encode(self.s.sysid, COMP_AUTOPILOT, command, 0,
                                                     p1, p2, p3, 0.0, 0.0, 0.0, 0.0))

    def _do_action(self, kind: str) -> None:
        px4 = self.s.flavour == "px4"
        if kind == "arm":
            self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        elif kind == "guided":
            if px4:
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, float(PX4_OFFBOARD_MAIN), 0.0)
            else:
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, float(ARDUPILOT_GUIDED))
        elif kind == "hold":
            if px4:
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, float(PX4_AUTO_MAIN), float(PX4_LOITER_SUB))
            else:
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, float(ARDUPILOT_HOLD))
        self.event("command", f"sent {kind}", logging.INFO, action=kind)

    def _hold_command(self) -> Command:
        """Stop where the boat is: a position target on ArduPilot, zero velocity on PX4."""
        if self.s.flavour == "px4" or self.own is None:
            return Command("velocity", 0.0, 0.0)
        return Command("position", lat_deg=self.own.lat_deg, lon_deg=self.own.lon_deg)

    # -- tasks ----------------------------------------------------------------------
    async def _heartbeat_task(self) -> None:
        while True:
            for link in (self.ap, self.team):
                link.send(link.mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                                                    mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                                    mavlink2.MAV_STATE_ACTIVE))
            await self.clock.sleep(1.0 / self.s.heartbeat_rate_hz)

    async def _fence_task(self) -> None:
        """At start: does the autopilot hold the site's fence (the team file's ``[fence]``, or the
        defaults)? Read back with the mission protocol on the autopilot link, logged (``event=fence``)
        and sent as STATUSTEXT. With ``[fence] require`` the daemon engages only once it matches,
        reading it again every ``FENCE_RETRY_S`` until then."""
        from ..fence import fence_exchange
        from ..mission import MissionClient

        if self.s.fence is None:
            self.event("fence", f"the autopilot's fence is not checked: {self.s.fence_note}")
            return
        # without a [fence] table a missing fence is news, not a fault: a notice
        level, severity = (logging.WARNING, 4) if self.s.fence_configured else (logging.INFO, 5)
        while True:
            while self.heartbeat is None:
                await self.clock.sleep(0.2)
            self._mission = MissionClient(self.ap, self.s.sysid, COMP_AUTOPILOT, clock=self.clock)
            try:
                report = await fence_exchange(self._mission, "check", self.s.fence, self.s.fence_action,
                                              self.s.flavour, frame=self.dcfg.frame,
                                              autopilot_type=self._autopilot_type,
                                              params_table=dict(self.s.fence_params))
            finally:
                self._mission = None
            self.fence_report = report
            diffs = report["differences"]
            if report.get("error"):
                why = f"fence not read: {report['error']}"
            elif diffs:
                why = f"fence differs from the site: {diffs[0]}" + (f" (+{len(diffs) - 1} more)" if len(diffs) > 1 else "")
            else:
                why = None
            if why is None:
                self.event("fence", f"the autopilot's fence matches the site ({self.s.fence.n_vertices} vertices)",
                           match=True)
                self._statustext("fence matches the site", 6)
                self._fence_block = None
                return
            self.event("fence", why, level, match=False, differences=len(diffs), require=self.s.fence_require)
            self._statustext("fence DIFFERS from the site" if diffs else "fence not read", severity)
            if not self.s.fence_require:
                return
            self._fence_block = f"the autopilot's fence does not match the site ([fence] require); {why}"
            await self.clock.sleep(FENCE_RETRY_S)

    async def _publish_task(self) -> None:
        period = 1.0 / self.s.publish_rate_hz
        while True:
            own, raw = self.own, self._own_raw
            if own is not None and raw is not None and self.clock.now() - own.t_s <= self.dcfg.timing.own_timeout_s:
                # time_boot_ms: the fix's arrival on the shared clock, so a team-mate can measure its age
                self.team.send(self.team.mav.global_position_int_encode(
                    self._shared_ms(own.t_s), raw.lat, raw.lon, raw.alt, raw.relative_alt, raw.vx, raw.vy, raw.vz,
                    raw.hdg))
            await self.clock.sleep(period)

    async def _streams_task(self) -> None:
        """Ask for the streams the daemon needs when they do not arrive (or arrive too slowly)."""
        want_hb = self.s.heartbeat_request_hz
        while True:
            await self.clock.sleep(2.0)
            now = self.clock.now()
            hb = self.heartbeat
            if hb is None or now - hb.t_s > self.s.heartbeat_timeout_s:
                continue
            fixes = list(self._fix_times)
            fix_period = (fixes[-1] - fixes[0]) / (len(fixes) - 1) if len(fixes) >= 4 else None
            if self._last_fix_rx_s is None or now - self._last_fix_rx_s > 2.0 or (
                    fix_period is not None and fix_period > 0.15):
                # missing, or slower than 10 Hz (ArduPilot's SRn_POSITION default is a few Hz)
                self._command(MAV_CMD_SET_MESSAGE_INTERVAL, float(MSG_GLOBAL_POSITION_INT), 100_000.0)
                self.event("streams", "asked the autopilot for GLOBAL_POSITION_INT at 10 Hz", logging.INFO)
            times = list(self._hb_times)
            if want_hb > 0 and len(times) >= 2:
                period = (times[-1] - times[0]) / (len(times) - 1)
                if period > 1.5 / want_hb:
                    self._command(MAV_CMD_SET_MESSAGE_INTERVAL, 0.0, 1e6 / want_hb)
                    self.event("streams", f"asked the autopilot for HEARTBEAT at {want_hb:g} Hz "
                               f"(seen every {period:.2f} s)", logging.DEBUG)

    async def _control_task(self) -> None:
        """The setpoint streamer: one tick per period, at a fixed rate.

        Phase lock: when the autopilot's GLOBAL_POSITION_INT comes at the setpoint rate (or
        an integer fraction of it), the tick's phase is pulled, a little each period, to just
        after the fix arrives, so a setpoint leaves a few milliseconds after the position it
        answers instead of up to one period later. The rate stays fixed: a correction is
        at most ``_LOCK_MAX_STEP`` of a period per tick. A tick later than half a period is a
        late tick (counted; the schedule skips ahead, it never bursts); the gap it leaves in the
        setpoint stream is measured against the tolerance by ``_note_stream``.
        """
        period = 1.0 / self.s.setpoint_rate_hz
        tele_every = max(1, int(round(self.s.setpoint_rate_hz / self.s.telemetry_rate_hz)))
        next_t = self.clock.now()
        last_tick_wall = None
        tick_n = 0
        while True:
            now = self.clock.now()
            late = now - next_t
            if late > 0.5 * period:
                skipped = int(late / period + 0.5)
                self.stats.late_ticks += max(skipped, 1)
                next_t += skipped * period
                self.event("late", "control tick late", logging.DEBUG, late_ms=1e3 * late / self.clock.scale,
                           last_work_ms=1e3 * self._last_work_s)
            wall = time.perf_counter()      # measured: tick intervals and work per tick (Stats, logs)
            if last_tick_wall is not None:
                self.stats.tick_intervals_s.append(wall - last_tick_wall)
            last_tick_wall = wall
            try:
                self._tick(now, telemetry=(tick_n % tele_every == 0))
            except Exception:   # noqa: BLE001 - nothing in a tick may stop the stream
                self.event("error", "control tick failed", logging.ERROR, exc_info=True)
            self._last_work_s = time.perf_counter() - wall      # measured (logged with late ticks, gaps)
            tick_n += 1
            self.stats.periods += 1
            next_t += period
            next_t -= self._phase_correction(next_t, period)
            await self.clock.sleep(next_t - self.clock.now())

    def _phase_correction(self, next_t: float, period: float) -> float:
        """How much earlier (s, may be negative) the next tick should come to lock onto the fixes."""
        times = self._fix_times
        if len(times) < 4 or self.clock.now() - times[-1] > 2.0 * period * 5:
            return 0.0
        t_fix = (times[-1] - times[0]) / (len(times) - 1)
        m = round(t_fix / period)
        if not 1 <= m <= 5 or abs(t_fix - m * period) > 0.1 * period:
            return 0.0
        desired = times[-1] + _LOCK_OFFSET * period
        e = ((next_t - desired + 0.5 * period) % period) - 0.5 * period
        return float(np.clip(_LOCK_GAIN * e, -_LOCK_MAX_STEP * period, _LOCK_MAX_STEP * period))

    def _tick(self, now: float, *, telemetry: bool) -> None:
        """One control period: decide, engage, stream, report. Never raises."""
        try:
            d = decide(self.dcfg, Inputs(now, self.own, dict(self.mates), dict(self.tracks), want_margin=telemetry),
                       self.state)
        except Exception:   # noqa: BLE001 - a fault in the law must not kill the stream
            self.event("error", "decision step failed: not commanding", logging.ERROR, exc_info=True)
            d = None
        cmd = d.command if d is not None else Command("none")
        if d is not None:
            self.state = d.state
            for e in d.events:
                self._report(e)
        self._engage(now)
        self.last_command = cmd
        stream = self.engagement.streaming and cmd.kind != "none"
        if self.engagement.streaming and cmd.kind == "none":
            self.stats.suppressed_stale += 1
        if stream and not self.dry_run:
            self._setpoint(cmd)
            if not self._own_used and self._own_rx_wall is not None:
                self.stats.latency_s.append(time.perf_counter() - self._own_rx_wall)     # measured latency
            self._own_used = True
        elif self.engagement.proof_of_life and cmd.kind != "none" and not self.dry_run:
            self._setpoint(Command("velocity", 0.0, 0.0))
            self.stats.proof_of_life_sent += 1
        self.streaming_now = stream and not self.dry_run
        self._note_stream(now, sent=(stream or self.engagement.proof_of_life) and cmd.kind != "none"
                          and not self.dry_run)
        if telemetry:
            self._telemetry(cmd)
            if self.dry_run and cmd.kind != "none":
                self.event("setpoint", "would send", logging.INFO, kind=cmd.kind, vn_m_s=cmd.vn_m_s,
                           ve_m_s=cmd.ve_m_s, lat_deg=cmd.lat_deg, lon_deg=cmd.lon_deg, posture=cmd.posture,
                           s_m=cmd.s_m, rank=cmd.rank, n=cmd.n_boats, engagement=self.engagement.state)
        if self.dry_run and cmd.kind != "none":
            self.event("setpoint", "would send", logging.DEBUG, kind=cmd.kind, vn_m_s=cmd.vn_m_s,
                       ve_m_s=cmd.ve_m_s, posture=cmd.posture)

    def _note_stream(self, now: float, *, sent: bool) -> None:
        """Measure the setpoint stream: a gap beyond the tolerance after a setpoint of a streaming run
        is counted and logged (the first ten, then every hundredth), whether or not this tick sends
        (a stalled daemon may wake to a stale own position). A tick that sends nothing on purpose
        (not engaged, own position stale) one period after the last setpoint ends the run: that
        silence is the safe state, not a gap."""
        prev, self._stream_prev_t_s = self._stream_prev_t_s, (now if sent else None)
        if prev is None:
            return
        gap = now - prev
        st = self.stats
        st.setpoint_gap_max_s = max(st.setpoint_gap_max_s, gap)
        if gap > self.s.setpoint_gap_tolerance_s:
            st.setpoint_gaps_over_tolerance += 1
            n = st.setpoint_gaps_over_tolerance
            if n <= 10 or n % 100 == 0:
                self.event("setpoint_gap", f"setpoint stream gap {gap:.2f} s > tolerance "
                           f"{self.s.setpoint_gap_tolerance_s:g} s", logging.WARNING, gap_s=round(gap, 3),
                           count=n, last_work_ms=round(1e3 * self._last_work_s, 1))

    def _engage(self, now: float) -> None:
        """Advance the engagement state machine; report its events, send its commands."""
        actions, events = self.engagement.step(now, self.heartbeat, was_streaming=self.streaming_now,
                                               blocked=self._fence_block)
        for e in events:
            self._report(e)
        if not self.dry_run:
            for a in actions:
                self._do_action(a.kind)
        if not self.engagement.streaming:
            self.streaming_now = False

    def _report(self, e) -> None:
        level = logging.WARNING if e.severity <= 4 else logging.INFO
        self.event(e.kind, e.text, level, engagement=self.engagement.state, posture=self.state.posture)
        self._statustext(e.text, e.severity)

    def _telemetry(self, cmd: Command) -> None:
        ms = self._boot_ms()
        values = ((b"margin", cmd.margin_m), (b"s_m", cmd.s_m), (b"rank", float(cmd.rank)))
        for link in (self.ap, self.team):          # one datagram per link (the radio carries every boat's)
            link.send_many([link.mav.named_value_float_encode(ms, name, float(v)) for name, v in values]
                           + [link.mav.named_value_int_encode(ms, b"target_id", int(cmd.target_mmsi or 0) & 0x7FFFFFFF)])

    async def _stop_task(self) -> None:
        await self._stop_event.wait()
        raise _Stop()

    # -- lifecycle ------------------------------------------------------------------
    def dump_stats(self) -> None:
        """Log the counters since the last dump (``event=stats``) and start new ones (SIGUSR1)."""
        self.event("stats", "statistics since the last dump", logging.INFO, **self.stats.summary(),
                   engagement=self.engagement.state, parse_errors_ap=self.ap.parse_errors if self.ap else 0,
                   parse_errors_team=self.team.parse_errors if self.team else 0)
        self.stats = Stats()

    def stop(self) -> None:
        """Ask the daemon to shut down (what SIGINT/SIGTERM do)."""
        if self._stop_event is not None:
            self._stop_event.set()

    async def run(self, *, install_signals: bool = True) -> int:
        """Open the links, run until stopped, hold the boat, close. Returns the exit code (0)."""
        self._stop_event = asyncio.Event()
        loop = asyncio.get_running_loop()
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self._stop_event.set)
            loop.add_signal_handler(signal.SIGUSR1, self.dump_stats)
        self.ap = self._make_link(self.s.autopilot, key="boat.autopilot", src_system=self.s.sysid,
                                  src_component=COMP_ONBOARD, name="autopilot", on_message=self._on_autopilot)
        self.team = self._make_link(self.s.team_link, key="boat.team_link", src_system=self.s.sysid,
                                    src_component=COMP_ONBOARD, name="team", on_message=self._on_team)
        self.team.filter_msgids(keep=TEAM_LINK_MSGIDS)          # what _on_team reads; the rest unparsed
        self.ap.filter_msgids(drop=AUTOPILOT_UNUSED_MSGIDS)
        if self.s.signing_key is not None:
            # Everything signed on both links, RADIO_STATUS excepted (a SiK radio injects it). The
            # AIS gateway of the team signs its AIS_VESSEL with the team key, unless told otherwise.
            team_ok = _UNSIGNED_OK | ({mavlink2.MAVLINK_MSG_ID_AIS_VESSEL} if self.s.accept_unsigned_ais else set())
            self.ap.setup_signing(self.s.signing_key, link_id=0, accept_unsigned=lambda mid: mid in _UNSIGNED_OK)
            self.team.setup_signing(self.s.signing_key, link_id=1, accept_unsigned=lambda mid: mid in team_ok)
        try:
            await self.ap.open()
            await self.team.open()
            self.event("start", f"daemon up ({self.s.flavour}, engage {'auto' if self.s.engage_auto else 'manual'}"
                       f"{', dry run' if self.dry_run else ''})", logging.INFO,
                       autopilot=self.s.autopilot, team_link=self.s.team_link,
                       signing=self.s.signing_key is not None, clock_scale=self.clock.scale)
            self._running = True
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._heartbeat_task(), name="heartbeat")
                    tg.create_task(self._control_task(), name="control")
                    tg.create_task(self._publish_task(), name="publish")
                    tg.create_task(self._streams_task(), name="streams")
                    tg.create_task(self._fence_task(), name="fence")
                    tg.create_task(self._stop_task(), name="stop")
            except* _Stop:
                pass
            self._running = False
            self._shutdown()
        finally:
            if install_signals:
                for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
                    loop.remove_signal_handler(sig)
            for link in (self.ap, self.team):
                if link is not None:
                    link.close()
        self.event("exit", "daemon stopped", logging.INFO, **self.stats.summary(),
                   parse_errors_ap=self.ap.parse_errors, parse_errors_team=self.team.parse_errors)
        return 0

    def _shutdown(self) -> None:
        """On a signal: hold the boat if we were commanding it, HOLD if we engaged by ourselves."""
        if self.dry_run:
            return
        if self.streaming_now or self.engagement.state in ("engaged", "engaging"):
            hold = self._hold_command()
            for _ in range(3):
                self._setpoint(hold)
            self.event("shutdown", f"holding ({hold.kind})", logging.WARNING)
            self._statustext("daemon stopping: boat held", 4)
        if self.engagement.engaged_by_self:
            self._do_action("hold")
            self._do_action("hold")
