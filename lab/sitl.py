"""The SITL backend: the team on real ArduPilot Rover SITL motor boats instead of the mock's autopilots.

``usv-intercept demo --backend sitl`` and ``usv-intercept faults --backend sitl`` run each boat of the
team on one ArduPilot SITL process (``build/sitl/bin/ardurover --model motorboat``, found under
``$ARDUPILOT_DIR``, default ``$HOME/ardupilot``). What runs, per intrusion (:func:`run_world`, the SITL
counterpart of ``lab.loopback.run_world``, same return value):

- one SITL per boat, instance N (ports 5760 + 10 N, 5762 + 10 N, 5763 + 10 N; N chosen so that all
  three are free), system id from the team file, home at the boat's start point (the mock's
  ``boat_start``, so both backends start the boats alike) heading along S, in its own scratch folder (it writes
  eeprom.bin and logs there) and its own session, so it is stopped by its own process group;
- one daemon per boat (``python -m mav_bridge daemon``), its autopilot link ``tcp:127.0.0.1:5760+10N``,
  SITL's first port, exactly as a companion computer connects to a serial port (SITL waits for this
  client before it boots);
- the world (``python -m lab.sitl world``): the mock's radio hub and intruder actor with the autopilots
  it does not simulate (``sitl_mock.world.WorldConfig.external_autopilots``). For each boat a
  :class:`SitlTruth` on SITL's second port (5762 + 10 N) sets the run's autopilot parameters (the team
  file's ``[autopilot_params]`` and the calm sea, :data:`CALM_SEA`) with PARAM_SET until PARAM_VALUE echoes
  them, reads the simulator's own state (SIM_STATE: ``lat_int``/``lon_int``, ``vn``/``ve``; never what the
  daemons report) for the TRUE positions the intruder actor judges misses from, the mode and armed state
  from HEARTBEAT, the firmware version from AUTOPILOT_VERSION, and SITL's simulated time from SYSTEM_TIME.
  The world's clock (:class:`SitlClock`) follows the slowest SITL's simulated time, so misses and fault
  windows are timed on the simulation's clock.

Harness check (the counterpart of the mock's ``setpoint_delay_growth_s``): Rover echoes
POSITION_TARGET_GLOBAL_INT only for a position target (``GCS_MAVLINK_Rover::send_position_target_global_int``
returns unless the mode has a desired location), never for the daemons' velocity setpoints, so the echo
cannot be timed. Instead each truth link sends TIMESYNC once a second; SITL answers with its simulated time
when it handled it. ``lag = wall x speedup - sim`` grows when SITL falls behind the speed-up asked of it (a
starved host), and the wall round trip grows when it reads its sockets late: ``setpoint_delay_growth_ms`` =
the largest growth of lag + round trip x speedup over the run (simulated ms), the figure the world's
overload warning and ``cmd_faults.harness_ok`` read. ``speedup_kept`` = simulated / wall seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mav_bridge.errors import UsageError
from sitl_mock.clock import SimClock

__all__ = ["ENV_VAR", "SitlBuild", "find_build", "sitl_ports", "pick_instances", "sitl_argv", "boat_homes",
           "SitlFleet", "SitlTruth", "SitlClock", "run_world", "CALM_SEA", "ROVER_MODES", "firmware_text",
           "add_arguments", "run", "backend_note", "autopilot_params"]

LOG = logging.getLogger("sitl_mock")
#: where the SITL build is looked for (default ``$HOME/ardupilot``)
ENV_VAR = "ARDUPILOT_DIR"
BINARY = Path("build/sitl/bin/ardurover")
DEFAULT_PARAMS = (Path("Tools/autotest/default_params/rover.parm"),
                  Path("Tools/autotest/default_params/motorboat.parm"))
MODEL = "motorboat"
FIRST_PORT = 5760
#: the first instance the backend tries: 10 (TCP 5860 up) keeps the SITLs off 5762 + 10 i, where a mock world
#: (``usv-intercept mock``) opens its ground-station ports by default: a SITL binds its second and third port
#: only once its first client came, and a mock started meanwhile took 5762 (measured: 'bind failed on port 5762')
FIRST_INSTANCE = 10
#: the simulated sea of every run: no waves, no wind (the motorboat defaults have both; DESIGN sec. 7)
CALM_SEA = {"SIM_WAVE_ENABLE": 0.0, "SIM_WIND_SPD": 0.0}
#: ArduPilot Rover custom modes (Rover/mode.h)
ROVER_MODES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE",
               8: "DOCK", 9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING"}
#: our system id on the truth links (a ground station's), and its component (MAV_COMP_ID_MISSIONPLANNER)
TRUTH_SYSID, TRUTH_COMPID = 255, 190
#: SIM_STATE (the simulator's own state) and SYSTEM_TIME, Hz, asked with SET_MESSAGE_INTERVAL
TRUTH_RATE_HZ = 20.0
CLOCK_RATE_HZ = 10.0
#: seconds of wall time a SITL gets to boot far enough to answer (it waits for its first client before that)
CONNECT_TIMEOUT_S = 60.0
#: SITL's cold start until arming is accepted (DESIGN sec. 7: 42-45 s simulated) plus the daemons' engage
SITL_START_S = 60.0

MSG_SYSTEM_TIME, MSG_GLOBAL_POSITION_INT, MSG_SIM_STATE, MSG_AUTOPILOT_VERSION = 2, 33, 108, 148


# ---------------------------------------------------------------------------- the build
@dataclass(frozen=True)
class SitlBuild:
    """An ArduPilot tree with a built Rover SITL."""

    root: Path
    binary: Path
    defaults: tuple[Path, ...]


def find_build(env: dict | None = None) -> SitlBuild:
    """The SITL build under ``$ARDUPILOT_DIR`` (default ``$HOME/ardupilot``); ``UsageError`` (exit 2) naming
    what was looked for when it is not there."""
    env = os.environ if env is None else env
    given = env.get(ENV_VAR)
    root = Path(given).expanduser() if given else Path(env.get("HOME", "~")).expanduser() / "ardupilot"
    binary = root / BINARY
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        how = f"{ENV_VAR}={given}" if given else f"{ENV_VAR} unset, default $HOME/ardupilot"
        raise UsageError(f"--backend sitl: no ArduPilot SITL build: {binary} is not an executable ({how}; "
                         f"build one with ../shared/tools/build-ardupilot-sitl.sh)")
    defaults = tuple(root / p for p in DEFAULT_PARAMS)
    missing = [str(p) for p in defaults if not p.is_file()]
    if missing:
        raise UsageError(f"--backend sitl: the SITL build at {root} lacks its default parameter files {missing}")
    return SitlBuild(root.resolve(), binary.resolve(), tuple(p.resolve() for p in defaults))


def sitl_ports(instance: int) -> tuple[int, int, int]:
    """TCP ports of SITL instance N: the first client's (it waits for it), then two more.

    >>> sitl_ports(0), sitl_ports(3)
    ((5760, 5762, 5763), (5790, 5792, 5793))
    """
    base = FIRST_PORT + 10 * instance
    return (base, base + 2, base + 3)


def _tcp_free(port: int) -> bool:
    """Nobody listens on ``port`` (SITL binds every interface, so we test that)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind(("", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def pick_instances(count: int, *, first: int = 0, limit: int = 400) -> list[int]:
    """``count`` SITL instance numbers from ``first`` up whose three TCP ports are free right now."""
    out = []
    for n in range(first, first + limit):
        ports = sitl_ports(n)
        if ports[-1] > 65535:
            break
        if all(_tcp_free(p) for p in ports):
            out.append(n)
            if len(out) == count:
                return out
    raise UsageError(f"--backend sitl: no {count} SITL instances with free TCP ports from {FIRST_PORT + 10 * first}")


def sitl_argv(build: SitlBuild, *, instance: int, sysid: int, lat_deg: float, lon_deg: float,
              heading_deg: float, speedup: float) -> list[str]:
    """The command line of one SITL motor boat (it runs in its own scratch folder: ``-w`` wipes its eeprom)."""
    return [str(build.binary), "--model", MODEL, "--defaults", ",".join(str(p) for p in build.defaults),
            "-I", str(instance), "--sysid", str(sysid),
            "--home", f"{lat_deg:.8f},{lon_deg:.8f},0,{heading_deg % 360:.1f}", "-w", "--speedup", f"{speedup:g}"]


def boat_homes(team_cfg, mock) -> list[tuple[float, float, float]]:
    """(lat_deg, lon_deg, heading_deg) per boat: its start point (``[mock] boat_start``; its default is the
    world's, ``sitl_mock.teamfile.load_mock``), heading along S (true bearing of S's tangent there)."""
    site = team_cfg.site
    out = []
    for lon, lat in mock.boat_start:
        x, y = site.frame.to_local(lon, lat)
        s, _ = site.boundary.project([[float(x), float(y)]])
        s0 = float(s[0])
        ds = min(1.0, site.length_m / 2)
        a = min(max(s0 - ds, 0.0), site.length_m - 2 * ds)
        lon_a, lat_a = site.lonlat_at(a)
        lon_b, lat_b = site.lonlat_at(a + 2 * ds)
        north = (lat_b - lat_a)
        east = (lon_b - lon_a) * math.cos(math.radians(lat))
        out.append((float(lat), float(lon), math.degrees(math.atan2(east, north)) % 360.0))
    return out


def autopilot_params(team_cfg) -> dict[str, float]:
    """The parameters the tools set on every autopilot of a SITL run: the team file's
    ``[autopilot_params]`` (``TeamConfig.autopilot_params`` when the loader has it) and the calm sea,
    less the fence's (FENCE_*): those go with the fence, from ``usv-intercept fence upload``, and an
    enabled fence without its polygon would stop the SITL arming."""
    from mav_bridge.fence import FENCE_PARAM_PREFIX

    table = {k: v for k, v in dict(getattr(team_cfg, "autopilot_params", None) or {}).items()
             if not k.startswith(FENCE_PARAM_PREFIX["ardupilot"])}
    return {**table, **CALM_SEA}


# ---------------------------------------------------------------------------- the processes
@dataclass
class _Sitl:
    boat_id: str
    instance: int
    argv: list[str]
    cwd: Path
    log_path: Path
    popen: subprocess.Popen

    def tail(self, lines: int = 5) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").strip().splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class SitlFleet:
    """The SITL processes of one run; a context manager that stops each by its own process group.

    Every SITL starts in a new session (``start_new_session``: its process group is its pid), so a
    Ctrl-C in the terminal reaches only the supervisor, and :meth:`stop` signals exactly the groups it
    created: SIGTERM, then SIGKILL after ``grace_s``.
    """

    sitls: list[_Sitl] = field(default_factory=list)

    def start(self, boat_id: str, instance: int, argv: list[str], folder: Path) -> _Sitl:
        cwd = folder / f"sitl-{boat_id}"
        cwd.mkdir(parents=True, exist_ok=True)
        log_path = folder / f"sitl-{boat_id}.log"
        with open(log_path, "wb") as log:
            popen = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        sitl = _Sitl(boat_id, instance, argv, cwd, log_path, popen)
        self.sitls.append(sitl)
        return sitl

    def check(self) -> None:
        from .procs import ChildFailed

        for s in self.sitls:
            rc = s.popen.poll()
            if rc is not None:
                raise ChildFailed(f"SITL of boat {s.boat_id} (instance {s.instance}) exited with code {rc}; "
                                  f"last lines of {s.log_path}:\n{s.tail()}")

    def pids(self) -> dict[str, int]:
        return {s.boat_id: s.popen.pid for s in self.sitls}

    def stop(self, *, grace_s: float = 3.0) -> dict[str, int]:
        """Stop every SITL (its process group); returns each one's exit code."""
        for s in self.sitls:
            if s.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(s.popen.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        codes = {}
        for s in self.sitls:
            try:
                codes[s.boat_id] = s.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(s.popen.pid, signal.SIGKILL)
                codes[s.boat_id] = s.popen.wait()
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(s.popen.pid, signal.SIGKILL)          # anything it left in its group
        return codes

    def __enter__(self) -> "SitlFleet":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (``/proc/PID/stat``), None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# ---------------------------------------------------------------------------- truth and clock
def firmware_text(flight_sw_version: int, custom: bytes | list | None = None) -> str:
    """AUTOPILOT_VERSION's flight_sw_version (major << 24 | minor << 16 | patch << 8 | type) as text.

    >>> firmware_text((4 << 24) | (7 << 16) | 0, b"2598e9d4")
    '4.7.0-dev (git 2598e9d4)'
    >>> firmware_text((4 << 24) | (6 << 16) | (2 << 8) | 255)
    '4.6.2'
    """
    v = int(flight_sw_version)
    kind = v & 0xFF
    tag = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}.get(kind, f"-type{kind}")
    text = f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}{tag}"
    raw = bytes(custom or b"")
    git = raw.split(b"\0", 1)[0].decode("ascii", "replace")
    return f"{text} (git {git})" if git else text


class _Boat:
    """What the world reads of a boat's hull (``config.boat``): no water current in a calm SITL sea."""

    current_north_m_s = 0.0
    current_east_m_s = 0.0


class SitlTruth:
    """One SITL boat as the world sees it: an autopilot it does not simulate (read on a TCP port of its own).

    It has the attributes ``sitl_mock.world.World`` reads of an autopilot: ``state`` (a
    ``sitl_mock.dynamics.BoatState`` at the simulator's TRUE position and velocity), ``config.boat``,
    ``mode``, ``armed``, ``counters``, ``setpoint_gaps_long_s`` and ``step(dt_s)`` (nothing to send).
    ``run(stop)`` connects (retrying), sets ``params`` (PARAM_SET until PARAM_VALUE echoes each), asks for
    SIM_STATE, SYSTEM_TIME and GLOBAL_POSITION_INT, and reads until ``stop`` is set. The position comes from
    SIM_STATE; GLOBAL_POSITION_INT (the autopilot's estimate: the truth only with the simulated GPS noise
    off) is used while no SIM_STATE arrived in the last second, and ``truth_source`` says which was used.
    """

    def __init__(self, boat_id: str, sysid: int, host: str, port: int, *, lat_deg: float, lon_deg: float,
                 heading_deg: float = 0.0, params: dict | None = None, speedup: float = 1.0,
                 on_event=None, tlog=None, wall=time.monotonic):
        from sitl_mock.dynamics import BoatState, LocalTangentFrame

        self.boat_id, self.sysid, self.host, self.port = boat_id, int(sysid), host, int(port)
        self._frame = LocalTangentFrame(lat_deg, lon_deg)
        self._BoatState = BoatState
        self.state = BoatState.at(lat_deg, lon_deg, heading_deg, frame=self._frame)
        self.config = type("SitlConfig", (), {"boat": _Boat(), "sysid": int(sysid)})()
        self.mode = "NO LINK"
        self.armed = False
        self.params = dict(params or {})
        self.params_confirmed: dict[str, float] = {}
        self.speedup = float(speedup)
        self.setpoint_gaps_long_s: list[float] = []
        self.firmware: str | None = None
        self.statustexts: list[str] = []
        self.truth_source: str | None = None
        self.counters = {"setpoint_delay_growth_ms": 0, "sim_state": 0, "global_position_int": 0,
                         "heartbeats": 0, "guided_timeouts": 0, "timesync_replies": 0, "timesync_rtt_max_ms": 0.0,
                         "sim_lag_growth_ms": 0, "connects": 0, "params_set": 0, "firmware": None,
                         "truth_source": None, "speedup_kept": None}
        self._on_event = on_event or (lambda text: None)
        self._tlog = tlog
        self._wall = wall
        self._sim_s: float | None = None            # SITL's simulated time at its last SYSTEM_TIME
        self._sim_wall: float | None = None          # wall time it arrived
        self._sim_first: tuple[float, float] | None = None   # (sim_s, wall) of the first sample
        self._last_sim_state_wall = -math.inf
        self._lag_min_s = math.inf
        self._rtt_min_s = math.inf
        self._writer = None
        self._codec = None
        self._sink: list[bytes] = []

    # -- the world's autopilot interface
    def step(self, dt_s: float) -> list:
        return []

    # -- simulated time
    def sim_elapsed_s(self, wall_s: float) -> float | None:
        """Simulated seconds since the first time sample, extrapolated at the speed-up for at most
        one sample period; None before any sample."""
        if self._sim_s is None or self._sim_first is None:
            return None
        ahead = min(max(0.0, wall_s - self._sim_wall) * self.speedup, 1.0 / CLOCK_RATE_HZ)
        return self._sim_s - self._sim_first[0] + ahead

    # -- link
    def _mav(self):
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        class _Sink:
            def __init__(self, out):
                self.out = out

            def write(self, data):
                self.out.append(bytes(data))

        self._sink = []
        codec = mavlink.MAVLink(_Sink(self._sink), srcSystem=TRUTH_SYSID, srcComponent=TRUTH_COMPID)
        codec.robust_parsing = True
        return mavlink, codec

    def _send(self, msg) -> None:
        if self._writer is None:
            return
        self._codec.send(msg)
        data = b"".join(self._sink)
        self._sink.clear()
        with contextlib.suppress(Exception):
            self._writer.write(data)

    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(self._m.MAVLink_command_long_message(self.sysid, 1, command, 0, *p))

    async def run(self, stop: asyncio.Event) -> None:
        self._m, self._codec = self._mav()
        while not stop.is_set():
            try:
                reader, self._writer = await asyncio.open_connection(self.host, self.port)
            except OSError:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stop.wait(), 0.5)
                continue
            self.counters["connects"] += 1
            self._on_event(f"SITL truth link tcp {self.host}:{self.port} connected")
            tasks = [asyncio.ensure_future(self._talk(stop))]
            tasks[0].add_done_callback(self._talk_ended)
            try:
                while not stop.is_set():
                    read = asyncio.ensure_future(reader.read(65536))
                    halt = asyncio.ensure_future(stop.wait())
                    done, _ = await asyncio.wait({read, halt}, return_when=asyncio.FIRST_COMPLETED)
                    halt.cancel()
                    if read not in done:
                        read.cancel()
                        break
                    data = read.result()
                    if not data:
                        self._on_event("SITL truth link closed by SITL")
                        break
                    self._feed(data)
            except (OSError, ConnectionError):
                self._on_event("SITL truth link lost")
            finally:
                for t in tasks:
                    t.cancel()
                with contextlib.suppress(Exception):
                    self._writer.close()
                self._writer = None
                self.mode = "NO LINK"

    def _talk_ended(self, task: asyncio.Task) -> None:
        if not task.cancelled() and task.exception() is not None:
            exc = task.exception()
            self._on_event(f"SITL truth link: requests stopped: {type(exc).__name__}: {exc}")

    async def _talk(self, stop: asyncio.Event) -> None:
        """Heartbeat, stream requests, parameters until echoed, the firmware version, TIMESYNC: 1 Hz."""
        m = self._m
        while not stop.is_set():
            self._send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                                   m.MAV_STATE_ACTIVE, 3))
            if self.counters["sim_state"] == 0:
                self._command(m.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_SIM_STATE, 1e6 / TRUTH_RATE_HZ)
                self._command(m.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_GLOBAL_POSITION_INT, 1e6 / TRUTH_RATE_HZ)
            if self._sim_s is None:
                self._command(m.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_SYSTEM_TIME, 1e6 / CLOCK_RATE_HZ)
            if self.firmware is None:
                self._command(m.MAV_CMD_REQUEST_MESSAGE, MSG_AUTOPILOT_VERSION)
            for name, value in self.params.items():
                if name not in self.params_confirmed:
                    self._send(m.MAVLink_param_set_message(self.sysid, 1, name.encode(), float(value),
                                                           m.MAV_PARAM_TYPE_REAL32))
                    self.counters["params_set"] += 1
            self._timesync_sent = self._wall()
            self._send(m.MAVLink_timesync_message(0, int(self._timesync_sent * 1e9)))
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), 1.0)

    def _feed(self, data: bytes) -> None:
        wall = self._wall()
        try:
            msgs = self._codec.parse_buffer(data) or []
        except Exception:                       # a torn or bad frame: the parser resynchronises
            msgs = []
        for msg in msgs:
            if self._tlog is not None:
                with contextlib.suppress(Exception):
                    self._tlog.write(self.sim_elapsed_s(wall) or 0.0, msg.get_msgbuf())
            if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != 1:
                continue
            handler = getattr(self, "_on_" + msg.get_type(), None)
            if handler is not None:
                handler(msg, wall)

    # -- messages
    def _on_HEARTBEAT(self, msg, wall) -> None:
        self.counters["heartbeats"] += 1
        mode = ROVER_MODES.get(msg.custom_mode, f"MODE{msg.custom_mode}")
        armed = bool(msg.base_mode & 128)
        if (mode, armed) != (self.mode, self.armed):
            self._on_event(f"SITL {mode}{' armed' if armed else ''}")
        self.mode, self.armed = mode, armed

    def _set_position(self, lat_deg: float, lon_deg: float, vn: float, ve: float, source: str) -> None:
        n, e = self._frame.to_ne(lat_deg, lon_deg)
        speed = math.hypot(vn, ve)
        heading = math.atan2(ve, vn) if speed > 1e-6 else self.state.heading_rad
        self.state = self._BoatState(frame=self._frame, north_m=n, east_m=e, heading_rad=heading, speed_m_s=speed)
        if source != self.truth_source:
            self.truth_source = self.counters["truth_source"] = source
            self._on_event(f"TRUE position from {source}")

    def _on_SIM_STATE(self, msg, wall) -> None:
        self.counters["sim_state"] += 1
        self._last_sim_state_wall = wall
        if msg.lat_int or msg.lon_int:
            self._set_position(msg.lat_int / 1e7, msg.lon_int / 1e7, msg.vn, msg.ve, "SIM_STATE")

    def _on_GLOBAL_POSITION_INT(self, msg, wall) -> None:
        self.counters["global_position_int"] += 1
        if not getattr(self, "_system_time", False):
            self._time_sample(msg.time_boot_ms / 1000.0, wall)
        if wall - self._last_sim_state_wall > 1.0 and (msg.lat or msg.lon):
            self._set_position(msg.lat / 1e7, msg.lon / 1e7, msg.vx / 100.0, msg.vy / 100.0, "GLOBAL_POSITION_INT")

    def _on_SYSTEM_TIME(self, msg, wall) -> None:
        self._system_time = True
        self._time_sample(msg.time_boot_ms / 1000.0, wall)

    def _time_sample(self, sim_s: float, wall: float) -> None:
        """SITL's time since boot (SYSTEM_TIME; GLOBAL_POSITION_INT's, the same clock, while no
        SYSTEM_TIME came)."""
        if self._sim_s is not None and sim_s + 1.0 < self._sim_s:
            self._on_event("SITL time went back (reboot?)")
            self._sim_first = (sim_s - (self._sim_s - self._sim_first[0]), wall)
        self._sim_s, self._sim_wall = sim_s, wall
        if self._sim_first is None:
            self._sim_first = (sim_s, wall)
        dw = wall - self._sim_first[1]
        if dw > 5.0:
            self.counters["speedup_kept"] = round((sim_s - self._sim_first[0]) / dw, 3)

    def _on_TIMESYNC(self, msg, wall) -> None:
        if msg.tc1 == 0:                         # SITL asking us: answer, as a ground station does
            self._send(self._m.MAVLink_timesync_message(int(wall * 1e9), msg.ts1))
            return
        sent = msg.ts1 / 1e9
        if abs(sent - getattr(self, "_timesync_sent", math.nan)) > 1e-3:
            return
        self.counters["timesync_replies"] += 1
        rtt = max(0.0, wall - sent)
        lag = sent * self.speedup - msg.tc1 / 1e9        # grows when SITL falls behind the speed-up
        self._lag_min_s = min(self._lag_min_s, lag)
        self._rtt_min_s = min(self._rtt_min_s, rtt)
        self.counters["timesync_rtt_max_ms"] = round(max(self.counters["timesync_rtt_max_ms"], rtt * 1e3), 2)
        lag_growth = lag - self._lag_min_s
        self.counters["sim_lag_growth_ms"] = max(self.counters["sim_lag_growth_ms"], round(lag_growth * 1e3))
        growth = lag_growth + (rtt - self._rtt_min_s) * self.speedup
        self.counters["setpoint_delay_growth_ms"] = max(self.counters["setpoint_delay_growth_ms"], round(growth * 1e3))

    def _on_PARAM_VALUE(self, msg, wall) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\0")
        if name in self.params and name not in self.params_confirmed:
            if math.isclose(msg.param_value, float(self.params[name]), rel_tol=1e-5, abs_tol=1e-6):
                self.params_confirmed[name] = float(msg.param_value)
                if len(self.params_confirmed) == len(self.params):
                    self._on_event("parameters set: " + ", ".join(f"{k} {v:g}"
                                                                  for k, v in self.params_confirmed.items()))

    def _on_AUTOPILOT_VERSION(self, msg, wall) -> None:
        if self.firmware is None:
            self.firmware = self.counters["firmware"] = firmware_text(msg.flight_sw_version,
                                                                      bytes(msg.flight_custom_version))
            self._on_event(f"firmware ArduPilot {self.firmware}")

    def _on_STATUSTEXT(self, msg, wall) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\0")
        if "target not received" in text:
            self.counters["guided_timeouts"] += 1
        if len(self.statustexts) < 200:
            self.statustexts.append(text)
        self._on_event(f"STATUSTEXT {text!r}")


class SitlClock(SimClock):
    """The world's clock on the SITLs' simulated time: the slowest SITL's time since its first sample.

    ``tick()`` returns the step to it (capped as ``sitl_mock.clock.SimClock`` caps a step, the rest
    counted in ``lag_s``), and 0 until every SITL has sent its time. The mock's radio hub schedules
    latency with ``wall_delay_s`` at the nominal speed-up.
    """

    def __init__(self, truths, speedup: float, *, max_step_s: float = 0.25, wall=time.monotonic):
        super().__init__(speedup, max_step_s=max_step_s, wall=wall)
        self.truths = list(truths)

    def tick(self) -> float:
        w = self._wall()
        samples = [t.sim_elapsed_s(w) for t in self.truths]
        if not samples or any(s is None for s in samples):
            return 0.0
        return self._step(max(0.0, min(samples) - self._t_s))


# ---------------------------------------------------------------------------- the world process
def add_arguments(parser, command: str) -> None:
    """``python -m lab.sitl world``: the mock world's arguments, and where the SITLs are."""
    from sitl_mock.cli import add_arguments as mock_arguments

    mock_arguments(parser, "mock")
    parser.description = ("the mock's radio hub and intruder actor with real SITL autopilots (started by "
                          "usv-intercept demo/faults --backend sitl)")
    parser.add_argument("--truth", action="append", default=[], metavar="ID=PORT", required=True,
                        help="boat ID's SITL truth port on 127.0.0.1 (repeatable, one per boat)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="an autopilot parameter to set on every SITL (repeatable)")


def _pairs(items, what: str, convert) -> dict:
    out = {}
    for text in items:
        name, sep, value = text.partition("=")
        if not sep or not name:
            raise UsageError(f"{what} {text!r}: want NAME=VALUE")
        try:
            out[name] = convert(value)
        except ValueError:
            raise UsageError(f"{what} {text!r}: bad value {value!r}") from None
    return out


def run(args) -> int:
    from mav_bridge.config import load_team
    from sitl_mock.cli import build_world_config, load_faults, log_to_stderr
    from sitl_mock.teamfile import load_mock
    from sitl_mock.tlog import TlogWriter
    from sitl_mock.world import World

    team = load_team(args.team_config)
    mock = load_mock(team)
    if args.faults is None and mock.faults is not None:
        args.faults = mock.faults
    faults = load_faults(args.faults)
    truth_ports = _pairs(args.truth, "--truth", int)
    params = _pairs(args.param, "--param", float)
    unknown = sorted(set(truth_ports) - {b.id for b in team.boats})
    missing = sorted({b.id for b in team.boats} - set(truth_ports))
    if unknown or missing:
        raise UsageError(f"--truth must name every boat once (unknown {unknown}, missing {missing})")
    # the daemons' autopilot links go to the SITLs (tcp:); the world opens no port for them
    world_team = dataclasses.replace(team, boats=tuple(dataclasses.replace(b, autopilot="udpout:127.0.0.1:0")
                                                       for b in team.boats))
    args.no_gcs_tcp = True
    config = build_world_config(world_team, args, faults, mock)
    handler = log_to_stderr("world")
    epoch_s = time.time()
    truths, tlogs = {}, []
    for spec, (lat, lon, hdg) in zip(config.boats, boat_homes(team, mock)):
        tlog = None
        if config.tlog_dir is not None:
            Path(config.tlog_dir).mkdir(parents=True, exist_ok=True)
            tlog = TlogWriter(Path(config.tlog_dir) / f"{spec.id}.tlog", epoch_s)
            tlogs.append(tlog)

        def event(text, who=spec.id):
            LOG.info("t=%8.2f %s: %s", clock.now_s(), who, text)
        truths[spec.id] = SitlTruth(spec.id, spec.sysid, "127.0.0.1", truth_ports[spec.id], lat_deg=lat,
                                    lon_deg=lon, heading_deg=hdg, params=params, speedup=config.speedup,
                                    on_event=event, tlog=tlog)
    clock = SitlClock(truths.values(), config.speedup)
    config = dataclasses.replace(config, external_autopilots=truths, gcs_tcp_base=None)
    try:
        return asyncio.run(_serve(config, clock, truths))
    finally:
        for t in tlogs:
            t.close()
        LOG.removeHandler(handler)


async def _serve(config, clock, truths) -> int:
    from sitl_mock.world import World

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    world = World(config, clock=clock, log=LOG)
    try:
        await world.start()
    except OSError as exc:
        LOG.error("cannot start the world: %s", exc.strerror or exc)
        return 1
    readers = [asyncio.ensure_future(t.run(stop)) for t in truths.values()]
    LOG.info("t=%8.2f world: %d SITL boat(s), speedup %gx; SIGINT/SIGTERM to stop", 0.0, len(truths),
             config.speedup)
    try:
        await world.run(stop)
    finally:
        stop.set()
        await asyncio.gather(*readers, return_exceptions=True)
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    LOG.info("t=%8.2f world: stopped", world.clock.now_s())
    return 0


# ---------------------------------------------------------------------------- one run, supervised
def _sitl_team(team_path: Path, instances: list[int]) -> None:
    """Point each boat's autopilot link at its SITL's first port (rewrites the run's team file)."""
    import tomli_w

    cfg = tomllib.loads(team_path.read_text())
    for boat, n in zip(cfg["boat"], instances):
        boat["autopilot"] = f"tcp:127.0.0.1:{sitl_ports(n)[0]}"
    team_path.write_text("# generated for one SITL run (usv-intercept demo / faults --backend sitl)\n"
                         + tomli_w.dumps(cfg))


def run_world(spec, team_cfg, base: dict, speedup: float, t_max_s: float, status, *, on_poll=None,
              team_overrides: dict | None = None, build: SitlBuild | None = None,
              first_instance: int = FIRST_INSTANCE) -> dict:
    """``lab.loopback.run_world`` on SITL boats: the same arguments and return value, plus ``backend``
    (``{"name": "sitl", "firmware", "instances", "cpu_s": {...}, "speedup_kept", ...}``).

    SITL processes, the world and the daemons are stopped whatever way the run ends (daemons first,
    then the world, then each SITL's process group). Raises ``ChildFailed`` naming a child that failed.
    """
    from sitl_mock.teamfile import load_mock

    from .loopback import daemon_exit_stats, go_time, last_trace, read_json, status_text, write_team
    from .procs import ChildFailed, ProcessGroup, free_udp_ports, python_cmd

    build = build or find_build()
    n = len(team_cfg.boats)
    ports = free_udp_ports(2 * n)
    team_path = write_team(base, spec, team_cfg.site.geojson_path, ports, speedup, team_overrides)
    instances = pick_instances(n, first=first_instance)
    _sitl_team(team_path, instances)
    from mav_bridge.config import load_team

    run_team = load_team(team_path)          # the run's law decides the patrol posture the boats start in
    homes = boat_homes(run_team, load_mock(run_team))
    params = autopilot_params(team_cfg)
    results_path = spec.folder / "results.json"
    trace_path = spec.folder / "trace.jsonl"
    tlog_dir = spec.folder / "tlogs"
    for p in (results_path, trace_path):
        p.unlink(missing_ok=True)
    started = time.monotonic()
    cpu: dict[str, float] = {}
    with SitlFleet() as fleet, ProcessGroup() as group:
        for b, inst, (lat, lon, hdg) in zip(team_cfg.boats, instances, homes):
            fleet.start(b.id, inst, sitl_argv(build, instance=inst, sysid=b.sysid, lat_deg=lat, lon_deg=lon,
                                              heading_deg=hdg, speedup=speedup), spec.folder)
        world = group.start(
            "world",
            [sys.executable, "-m", "lab.sitl", "world", str(team_path),
                "--speedup", f"{speedup:g}", "--attacker", spec.attack, "--results", str(results_path),
                "--trace", str(trace_path), "--tlog-dir", str(tlog_dir), "--exit-when-done",
                "--t-max", f"{t_max_s:g}",
                *[f"--truth={b.id}={sitl_ports(i)[1]}" for b, i in zip(team_cfg.boats, instances)],
                *[f"--param={k}={v:g}" for k, v in params.items()], *spec.mock_args],
            spec.folder / "mock.log", expect_exit=True)   # the name supervisors read (go_time)
        daemons = {b.id: group.start(f"daemon {b.id}",
                                     python_cmd("daemon", str(team_path), "--boat", b.id, "--clock-scale",
                                                f"{speedup:g}"),
                                     spec.folder / f"daemon-{b.id}.log")
                   for b in team_cfg.boats}
        from .loopback import watch_run

        notes: dict = {}
        wall_limit_s = t_max_s / speedup + SITL_START_S / speedup + 120.0
        pids = {**{f"sitl {k}": v for k, v in fleet.pids().items()}, "world": world.popen.pid,
                **{f"daemon {k}": d.popen.pid for k, d in daemons.items()}}
        def every():
            fleet.check()
            for name, pid in pids.items():
                c = cpu_s(pid)
                if c is not None:
                    cpu[name] = c

        watch_run(spec, team_cfg, group, world, "SITL world", daemons, notes, trace_path, status, on_poll,
                  started, wall_limit_s, every)
        codes = group.stop([d for d in daemons.values() if d.popen.poll() is None] +
                           [d for d in daemons.values() if d.popen.poll() is not None])
        sitl_codes = fleet.stop()
    expected = {d.name for d in daemons.values() if d.expect_exit}
    bad = {name: rc for name, rc in codes.items() if rc not in (0, -signal.SIGTERM) and name not in expected}
    if bad:
        raise ChildFailed(f"daemons did not stop cleanly: {bad}")
    results = read_json(results_path)
    if not results or not results.get("intruders"):
        raise ChildFailed(f"SITL world wrote no results to {results_path}")
    boats = results.get("boats", {})
    firmware = sorted({b.get("firmware") for b in boats.values() if b.get("firmware")})
    kept = [b.get("speedup_kept") for b in boats.values() if b.get("speedup_kept")]
    wall_s = time.monotonic() - started
    backend = {"name": "sitl", "model": MODEL, "binary": str(build.binary), "firmware": firmware,
               "instances": dict(zip([b.id for b in team_cfg.boats], instances)), "params": params,
               "speedup": speedup, "speedup_kept_min": min(kept) if kept else None,
               "truth_source": sorted({b.get("truth_source") for b in boats.values() if b.get("truth_source")}),
               "setpoint_delay_growth_s": (results.get("harness") or {}).get("setpoint_delay_growth_s"),
               "cpu_s": {"sitl": round(sum(v for k, v in cpu.items() if k.startswith("sitl")), 1),
                         "daemons": round(sum(v for k, v in cpu.items() if k.startswith("daemon")), 1),
                         "world": round(cpu.get("world", 0.0), 1)},
               "wall_s": round(wall_s, 1), "sitl_exit_codes": sitl_codes, "pids": pids,
               "load_avg": Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else None}
    backend["cpu_cores_used"] = round(sum(backend["cpu_s"].values()) / wall_s, 2) if wall_s > 0 else None
    (spec.folder / "backend.json").write_text(json.dumps(backend, indent=1))
    return {"wall_s": wall_s, "results": results, "team_path": team_path, "trace_path": trace_path,
            "tlog_dir": tlog_dir, "t_go_s": results.get("t_go_s", go_time(world.log_path)),
            "daemon_stats": {b.id: daemon_exit_stats(spec.folder / f"daemon-{b.id}.log") for b in team_cfg.boats},
            "exit_codes": codes, "notes": notes, "folder": spec.folder, "backend": backend}


def backend_note(raws: list[dict]) -> list[str]:
    """Report lines naming the backend that ran: ArduPilot's firmware version (AUTOPILOT_VERSION), the
    model, the speed-up asked and kept, and the harness figure."""
    if not raws:
        return []
    fw = sorted({f for r in raws for f in r["backend"]["firmware"]})
    kept = [r["backend"]["speedup_kept_min"] for r in raws if r["backend"]["speedup_kept_min"]]
    growth = [r["backend"]["setpoint_delay_growth_s"] for r in raws
              if r["backend"]["setpoint_delay_growth_s"] is not None]
    b = raws[0]["backend"]
    return [f"backend: ArduPilot Rover SITL ({b['model']}), firmware {', '.join(fw) or 'unknown'} "
            f"(AUTOPILOT_VERSION), {b['binary']}; speed-up {b['speedup']:g}x asked, "
            f"{min(kept):g}x kept at worst" if kept else "backend: ArduPilot Rover SITL",
            f"SITL harness: largest growth of the SITL's handling delay {max(growth):.3f} s" if growth else
            "SITL harness: no TIMESYNC answered"]


# ---------------------------------------------------------------------------- the commands' option
BACKENDS = ("mock", "sitl")
#: the fault campaign's cells that make sense on SITL: what the world still owns (the team radio, the AIS
#: track) and the daemons (a kill). GPS noise and a cut autopilot link are the mock's own knobs: the
#: world does not simulate a SITL boat's GPS nor carry its daemon's link
SITL_CELL_KINDS = ("baseline", "radio", "kill", "gap", "jump", "stale")


def add_backend_argument(parser) -> None:
    """``--backend mock|sitl`` for the demo and the fault campaign."""
    parser.add_argument("--backend", choices=BACKENDS, default="mock",
                        help="the boats' autopilots: the mock's, or one ArduPilot Rover SITL motor boat per boat "
                             f"(the build under ${ENV_VAR}, default $HOME/ardupilot; SITL runs at 1x unless "
                             "--speedup is given)")


def backend_runner(args, mock_run_world, speedup: float | None, *, default: float):
    """(the run function, the speed-up) for ``args.backend``: the mock's ``run_world``, or this module's
    :func:`run_world` on the build found (``UsageError``, exit 2, before anything starts when there is
    none). The speed-up is ``speedup`` when the command line gave one, else ``default`` for the mock and
    1x for SITL (issue 18: the SITLs run at 1x by default)."""
    if getattr(args, "backend", "mock") != "sitl":
        return mock_run_world, (default if speedup is None else speedup)
    import functools

    build = find_build()
    return functools.partial(run_world, build=build), (1.0 if speedup is None else speedup)


def main(argv: list[str] | None = None) -> int:
    from mav_bridge.cli import dispatch

    return dispatch(list(sys.argv[1:] if argv is None else argv),
                    {"world": ("lab.sitl", "the world with SITL autopilots")}, "python -m lab.sitl")


if __name__ == "__main__":
    sys.exit(main())
