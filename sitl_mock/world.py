"""The mock world: every boat's autopilot, the radio hub and the intruder actor on one loop and one clock.

``World(WorldConfig(...))`` takes plain parameters (ports, start positions,
flavours, speeds, signing keys, faults); only ``sitl_mock.cli`` reads a team
file. Topology (docs/INTERFACES.md "Processes and links"):

- boat i's autopilot listens on UDP ``host:autopilot_port``; every peer it
  hears from is a link of its own (telemetry, and the replies to its own
  requests; ``sitl_mock.links``); with ``udpout`` set that peer is a link
  from the start;
- with ``gcs_tcp_base`` set, boat i also listens for ground stations on TCP
  ``gcs_tcp_base + 10 i`` and ``gcs_tcp_base + 1 + 10 i`` (ArduPilot SITL's
  5762 + 10 N and 5763 + 10 N; 0: free ports; read them with ``gcs_ports``);
- the radio hub listens on ``host:team_port`` for each boat and forwards
  every datagram to the other links, the intruder actor and the optional
  ground station (``ground_station = (host, port)``: the hub sends to it
  from an ephemeral port and forwards what comes back);
- the intruder actor broadcasts AIS_VESSEL at 2 Hz on the hub.

Outputs: ``results_path`` (JSON, written atomically when an outcome is
decided and at exit), ``trace_path`` (JSON lines at 5 Hz simulated, TRUE
state), ``tlog_dir`` (one ``<boat id>.tlog`` per autopilot link).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from .autopilot import RIG_BOAT, Autopilot, AutopilotConfig
from .clock import SimClock
from .dynamics import BoatParams, BoatState, LocalTangentFrame
from .links import LinkRouter, TcpListener, UdpLinks
from .radio import CLEAN, LinkFaults, Partition, RadioHub, RadioRouter, in_window, resolve_bound
from .tlog import TlogWriter

__all__ = ["BoatSpec", "IntruderSetup", "WorldConfig", "World", "GCS_TCP_BASE", "gcs_tcp_ports"]

LOG = logging.getLogger("sitl_mock")
#: a setpoint handled this much later (simulated s) than the first ones were: the mock is reading its
#: sockets late, the host cannot keep up with the speed-up (logged once; results carry the figure)
OVERLOAD_DELAY_S = 0.25
#: ArduPilot SITL's first extra client port (instance N: 5762 + 10 N and 5763 + 10 N)
GCS_TCP_BASE = 5762


def gcs_tcp_ports(base: int, index: int) -> tuple[int, int]:
    """The two ground-station TCP ports of the boat at ``index`` (0 = free ports).

    >>> gcs_tcp_ports(5762, 0), gcs_tcp_ports(5762, 2), gcs_tcp_ports(0, 1)
    ((5762, 5763), (5782, 5783), (0, 0))
    """
    if base == 0:
        return (0, 0)
    return (base + 10 * index, base + 1 + 10 * index)


@dataclass
class BoatSpec:
    """One boat of the mock world."""

    id: str
    sysid: int
    autopilot_port: int                     # 0: any free port (read it back from World.autopilot_port)
    lon_deg: float
    lat_deg: float
    team_port: int | None = None            # radio hub port of this boat's team link (None: no link)
    flavour: str = "ardupilot"
    heading_deg: float = 0.0
    signing_key: bytes | None = None
    udpout: tuple[str, int] | None = None   # extra peer that gets everything the autopilot sends
    boat: BoatParams = RIG_BOAT             # the hull (sitl_mock.teamfile.boat_params from a team file)
    hull_fault: dict = field(default_factory=dict)  # hull limits unlike the team file's: {key: {team_file, mock}}
    cruise_speed_m_s: float | None = None
    gps_noise_m: float = 0.0
    gps_lock_s: float = 43.0
    guided_timeout_s: float = 3.0
    offboard_loss_timeout_s: float = 1.0
    ekf_origin_auto: bool = True
    link_cuts: tuple[tuple, ...] = ()       # autopilot link down in [t0, t1) simulated s (a bound: float or AfterGo)
    team_peer: tuple[str, int] | None = None  # the daemon listens (udpin): the hub sends to it from team_port
    #: the team file's [autopilot_params] (NAME -> value): the ArduPilot flavour starts with those it has
    autopilot_params: dict = field(default_factory=dict)


@dataclass
class IntruderSetup:
    """What the intruder actor needs (see ``sitl_mock.intruder.IntruderActor``)."""

    specs: list
    region: object
    boundary: object
    to_local: object
    to_lonlat: object
    v_i_m_s: float
    v_r_m_s: float
    eps_m: float
    knows: str = "radio"
    ais: object = None                      # sitl_mock.intruder.AisFaults or None
    respawn: object = None                  # sitl_mock.intruder.Respawn or None (soak)
    threat: object = None                   # guidance.hull.Threat: the intruder's limits (None: kinematic)
    detection_range_m: float | None = None  # AIS reports an intruder only this close to S (None: anywhere)


@dataclass
class WorldConfig:
    boats: list[BoatSpec]
    speedup: float = 1.0
    host: str = "127.0.0.1"
    radio_default: LinkFaults = CLEAN
    radio_links: dict[str, LinkFaults] = field(default_factory=dict)
    partitions: tuple[Partition, ...] = ()
    ground_station: tuple[str, int] | None = None
    seed: int = 0
    intruders: IntruderSetup | None = None
    results_path: Path | None = None
    trace_path: Path | None = None
    tlog_dir: Path | None = None
    t_max_s: float = math.inf               # simulated seconds after the intruders set off
    exit_when_done: bool = False
    trace_period_s: float = 0.2
    intruder_go: str = "engaged"            # "engaged": once every boat is armed in GUIDED/OFFBOARD
    intruder_delay_s: float = 0.0           # further wait after the go condition
    intruder_wait_max_s: float = 120.0      # set off by then at the latest
    gcs_tcp_base: int | None = None         # ground-station TCP ports per boat (None: none; 0: free ports)
    gcs_tcp_strict: bool = True             # False: a numbered port in use is replaced by a free one (logged)
    #: boat id -> an autopilot this world does not simulate (lab.sitl: a real ArduPilot SITL's truth); it
    #: needs the Autopilot attributes the world reads (state, config.boat, mode, armed, counters,
    #: setpoint_gaps_long_s, step) and gets no port here: its daemon talks to it directly
    external_autopilots: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.boats:
            raise ValueError("the mock world needs at least one boat")
        ids = [b.id for b in self.boats]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate boat ids {dup}")
        sysids = [b.sysid for b in self.boats]
        if len(set(sysids)) != len(sysids):
            raise ValueError(f"duplicate system ids {sysids}")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup must be a finite number > 0 (got {self.speedup!r})")
        if self.gcs_tcp_base is not None and not (self.gcs_tcp_base == 0 or
                                                  1 <= self.gcs_tcp_base <= 65535 - 1 - 10 * (len(self.boats) - 1)):
            raise ValueError(f"gcs_tcp_base must be 0 (free ports) or a port leaving room for {len(self.boats)} "
                             f"boat(s) at 10 apart (got {self.gcs_tcp_base!r})")
        if self.intruder_go not in ("engaged", "immediate"):
            raise ValueError(f"intruder_go must be 'engaged' or 'immediate' (got {self.intruder_go!r})")


def _hull_record(spec: BoatSpec) -> dict:
    """A boat's hull in results.json: its limits, and whether they are a fault (unlike the team file's)."""
    b = spec.boat
    hull = {"max_speed_m_s": b.max_speed_m_s, "max_accel_m_s2": b.max_accel_m_s2,
            "max_brake_m_s2": b.max_brake_m_s2, "max_turn_rate_deg_s": b.max_turn_rate_deg_s}
    hull.update({k: getattr(b, k) for k in ("lat_accel_max_m_s2", "accel_at_top_speed_m_s2", "brake_at_top_speed_m_s2")
                 if getattr(b, k) is not None})      # [mock.hull]'s speed dependence, when it has one
    return {"hull": hull,
            "hull_fault": bool(spec.hull_fault), "hull_fault_keys": {k: dict(v) for k, v in spec.hull_fault.items()}}


class World:
    """The mock world. ``await world.start()`` binds every socket; ``await world.run(stop)`` runs it.

    Parameters
    ----------
    config : WorldConfig
    clock : SimClock-like, optional
        Default: ``SimClock(config.speedup)``.
    log : logging.Logger, optional
        One line per notable event (default: the ``sitl_mock`` logger).
    """

    def __init__(self, config: WorldConfig, *, clock=None, log: logging.Logger | None = None):
        self.config = config
        self.clock = clock or SimClock(config.speedup, max_step_s=max(0.25, 0.05 * config.speedup))
        self.log = log or LOG
        lat0 = sum(b.lat_deg for b in config.boats) / len(config.boats)
        lon0 = sum(b.lon_deg for b in config.boats) / len(config.boats)
        self.frame = LocalTangentFrame(lat0, lon0)
        self.autopilots: dict[str, Autopilot] = {}
        self._specs = {b.id: b for b in config.boats}
        self.endpoints: dict[str, UdpLinks] = {}
        self.routers: dict[str, LinkRouter] = {}
        self.gcs_listeners: dict[str, list[TcpListener]] = {}
        self._tlogs: dict[str, TlogWriter] = {}
        for i, b in enumerate(config.boats):
            if b.id in config.external_autopilots:
                self.autopilots[b.id] = config.external_autopilots[b.id]
                continue
            cfg = AutopilotConfig(
                sysid=b.sysid, flavour=b.flavour, boat=b.boat, cruise_speed_m_s=b.cruise_speed_m_s,
                guided_timeout_s=b.guided_timeout_s, offboard_loss_timeout_s=b.offboard_loss_timeout_s,
                gps_lock_s=b.gps_lock_s, ekf_origin_auto=b.ekf_origin_auto, signing_key=b.signing_key,
                gps_noise_m=b.gps_noise_m, seed=config.seed * 1000 + i, params=dict(b.autopilot_params))
            start = BoatState.at(b.lat_deg, b.lon_deg, b.heading_deg, frame=self.frame)
            self.autopilots[b.id] = Autopilot(cfg, start, self.clock, on_event=self._event_fn(b.id),
                                              default_link=False)
        links = [b.id for b in config.boats if b.team_port is not None] + ["intruder", "gcs"]
        self.router = RadioRouter(links, faults=dict(config.radio_links), default=config.radio_default,
                                  partitions=tuple(config.partitions), seed=config.seed)
        self.hub = RadioHub(self.router, self.clock, host=config.host)
        self.actor = None
        if config.intruders is not None:
            from .intruder import IntruderActor, team_signing_key
            s = config.intruders
            self.actor = IntruderActor(
                s.specs, region=s.region, boundary=s.boundary, to_local=s.to_local, to_lonlat=s.to_lonlat,
                v_i_m_s=s.v_i_m_s, v_r_m_s=s.v_r_m_s, eps_m=s.eps_m, true_boats=self.true_positions,
                boat_sysids={b.sysid: b.id for b in config.boats}, knows=s.knows,
                send=lambda data: self.hub.submit("intruder", data), on_event=self._event_fn("intruders"),
                t_max_s=math.inf, ais=s.ais, respawn=s.respawn,
                signing_key=team_signing_key(b.signing_key for b in config.boats if b.team_port is not None),
                threat=s.threat, detection_range_m=s.detection_range_m)
        self._go_at_s: float | None = None
        self._partition_on: dict[int, bool] = {}
        self._trace = None
        self._next_trace_s = 0.0
        self._started = False
        self._closed = False
        self._step_max_s = 0.0              #: the largest physics step taken (simulated s)
        self._overload_logged = False
        self._done_at_s: float | None = None
        self.epoch_s = time.time()       # wall time of simulated 0, for tlog stamps only

    # ------------------------------------------------------------------ events
    def _event_fn(self, who: str):
        def event(text: str) -> None:
            self.log.info("t=%8.2f %s: %s", self.clock.now_s(), who, text)
        return event

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Bind every socket and open the output files. Raises OSError naming the port on failure."""
        if self._started:
            return
        self._started = True
        loop = asyncio.get_running_loop()
        c = self.config
        try:
            if c.tlog_dir is not None:
                Path(c.tlog_dir).mkdir(parents=True, exist_ok=True)
            for i_boat, b in enumerate(c.boats):
                if b.id not in c.external_autopilots:
                    ap = self.autopilots[b.id]
                    tlog = None
                    if c.tlog_dir is not None:
                        tlog = TlogWriter(Path(c.tlog_dir) / f"{b.id}.tlog", self.epoch_s)
                        self._tlogs[b.id] = tlog
                    router = LinkRouter(ap, tlog=tlog)
                    self.routers[b.id] = router
                    ep = UdpLinks(router, udpout=b.udpout, link_up=self._link_up_fn(b))
                    try:
                        await loop.create_datagram_endpoint(lambda ep=ep: ep, local_addr=(c.host, b.autopilot_port))
                    except OSError as exc:
                        raise OSError(exc.errno, f"boat {b.id!r}: cannot listen on autopilot port "
                                                 f"{c.host}:{b.autopilot_port}: {exc.strerror}") from None
                    self.endpoints[b.id] = ep
                    self.log.info("t=%8.2f %s: %s autopilot sysid %d on udp %s:%d%s", 0.0, b.id, b.flavour, b.sysid,
                                  c.host, self.autopilot_port(b.id),
                                  f", also sending to {b.udpout[0]}:{b.udpout[1]}" if b.udpout else "")
                    if c.gcs_tcp_base is not None:
                        await self._open_gcs_ports(b, i_boat)
                if b.team_port is not None:
                    try:
                        port = await self.hub.open_link(b.id, b.team_port, peer=b.team_peer)
                    except OSError as exc:
                        raise OSError(exc.errno, f"boat {b.id!r}: cannot listen on team link port "
                                                 f"{c.host}:{b.team_port}: {exc.strerror}") from None
                    self.log.info("t=%8.2f radio: link %s on udp %s:%d", 0.0, b.id, c.host, port)
            if self.actor is not None:
                self.hub.attach("intruder", self.actor.on_radio)
            if c.ground_station is not None:
                port = await self.hub.open_link("gcs", 0, peer=tuple(c.ground_station))
                self.log.info("t=%8.2f radio: ground station %s:%d (from port %d)", 0.0, *c.ground_station, port)
            if c.trace_path is not None:
                Path(c.trace_path).parent.mkdir(parents=True, exist_ok=True)
                self._trace = open(c.trace_path, "w", encoding="utf-8")
        except BaseException:
            self.close()
            raise

    async def _open_gcs_ports(self, b: BoatSpec, index: int) -> None:
        c = self.config
        host = "127.0.0.1"                      # ground-station ports: loopback only
        listeners = []
        self.gcs_listeners[b.id] = listeners
        for want in gcs_tcp_ports(c.gcs_tcp_base, index):
            lst = TcpListener(self.routers[b.id], host, want)
            try:
                port = await lst.start(fallback_to_free=not c.gcs_tcp_strict)
            except OSError as exc:
                raise OSError(exc.errno, f"boat {b.id!r}: cannot listen for ground stations on tcp "
                                         f"{host}:{want}: {exc.strerror}") from None
            listeners.append(lst)
            if want and port != want:
                self.log.warning("t=%8.2f %s: tcp %s:%d is in use; ground stations connect on %d instead",
                                 0.0, b.id, host, want, port)
        ports = [lst.port for lst in listeners]
        self.log.info("t=%8.2f %s: ground stations: tcp %s (e.g. mavproxy.py --master tcp:%s:%d; "
                      "QGroundControl: a TCP link to %s port %d)", 0.0, b.id,
                      ", ".join(f"{host}:{p}" for p in ports), host, ports[0], host, ports[0])

    def gcs_ports(self, boat_id: str) -> list[int]:
        """The ground-station TCP ports of a boat (empty without ``gcs_tcp_base``)."""
        return [lst.port for lst in self.gcs_listeners.get(boat_id, [])]

    def _link_up_fn(self, b: BoatSpec):
        if not b.link_cuts:
            return None
        cuts = tuple(b.link_cuts)
        state = {"up": True}

        def link_up() -> bool:
            t = self.clock.now_s()
            up = not any(in_window(t, t0, t1, self._go_at_s) for t0, t1 in cuts)
            if up != state["up"]:
                state["up"] = up
                self._event_fn(b.id)("autopilot link " + ("restored" if up else "CUT (fault injection)"))
            return up
        return link_up

    def autopilot_port(self, boat_id: str) -> int:
        ep = self.endpoints[boat_id]
        return ep.transport.get_extra_info("sockname")[1]

    def team_port(self, boat_id: str) -> int:
        return self.hub.port_of(boat_id)

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Run until ``stop`` is set (or, with ``exit_when_done``, the intruders are decided)."""
        await self.start()
        stop = stop or asyncio.Event()
        tick_wall_s = min(0.02, max(0.002, 0.02 / self.clock.speedup))
        try:
            while not stop.is_set():
                self.step(self.clock.tick())
                if self._finished():
                    break
                await asyncio.sleep(tick_wall_s)
        finally:
            self.close()

    def step(self, dt_s: float) -> None:
        """Advance everything by ``dt_s`` (the clock already shows the new time)."""
        if dt_s <= 0:
            return
        self._step_max_s = max(self._step_max_s, dt_s)
        if not self._overload_logged:
            growth_s = max((ap.counters["setpoint_delay_growth_ms"] for ap in self.autopilots.values()), default=0) / 1e3
            if growth_s > OVERLOAD_DELAY_S:
                self._overload_logged = True
                self.log.warning("t=%8.2f world: HOST OVERLOADED: setpoints are handled %.2f s later than at the "
                                 "start (the mock reads its sockets late); results at %gx are not representative, "
                                 "use a lower --speedup", self.clock.now_s(), growth_s, self.clock.speedup)
        now = self.clock.now_s()
        for bid, ap in self.autopilots.items():
            out = ap.step(dt_s)
            ep = self.endpoints.get(bid)
            if ep is not None and ep.link_up is not None:
                ep.link_up()           # logs link transitions even when nothing is sent
            router = self.routers.get(bid)
            if router is not None:
                router.deliver(out)
        for i, p in enumerate(self.config.partitions):      # log partition transitions (fault injection)
            on = in_window(now, p.start_s, p.end_s, self._go_at_s)
            if on != self._partition_on.get(i, False):
                self._partition_on[i] = on
                groups = " / ".join(",".join(g) for g in p.groups)
                self._event_fn("radio")(f"partition {groups} / (the rest): "
                                       + ("ACTIVE (fault injection)" if on else "ended"))
        if self.actor is not None:
            decided = self.actor.update(now, dt_s, moving=self._intruders_go(now), since_s=self._go_at_s)
            if decided:
                self.write_results()
        if self._trace is not None and now + 1e-9 >= self._next_trace_s:
            self._next_trace_s = max(self._next_trace_s + self.config.trace_period_s, now)
            self._trace.write(json.dumps(self.snapshot()) + "\n")
            self._trace.flush()

    def _intruders_go(self, now: float) -> bool:
        c = self.config
        if self._go_at_s is None:
            engaged = all(ap.armed and ap.mode in ("GUIDED", "OFFBOARD") for ap in self.autopilots.values())
            if c.intruder_go == "immediate" or engaged or now >= c.intruder_wait_max_s:
                why = ("immediately" if c.intruder_go == "immediate" else
                       "every boat is engaged" if engaged else f"waited {c.intruder_wait_max_s:g} s")
                self._go_at_s = now + c.intruder_delay_s
                self.router.go_s = self._go_at_s      # resolves fault windows given relative to the go
                self.actor.t_max_s = self._go_at_s + c.t_max_s
                self.log.info("t=%8.2f world: intruders set off at t=%.2f (%s)", now, self._go_at_s, why)
        return self._go_at_s is not None and now >= self._go_at_s

    def _finished(self) -> bool:
        now = self.clock.now_s()
        if self.actor is None and now >= self.config.t_max_s:
            self.log.info("t=%8.2f world: t_max %.1f s reached", now, self.config.t_max_s)
            return True
        if self.config.exit_when_done and self.actor is not None and self.actor.done:
            if self._done_at_s is None:
                self._done_at_s = now
                self.log.info("t=%8.2f world: every intruder decided; exiting in 1 s", now)
            return now - self._done_at_s >= 1.0
        return False

    def close(self) -> None:
        """Close every socket and file; write the results. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for ep in self.endpoints.values():
            if ep.transport is not None:
                ep.transport.close()
        for listeners in self.gcs_listeners.values():
            for lst in listeners:
                lst.close()
        self.hub.close()
        if self._started:
            self.write_results()
        for t in self._tlogs.values():
            t.close()
        if self._trace is not None:
            self._trace.close()

    # ------------------------------------------------------------------ state
    def true_positions(self) -> dict[str, tuple[float, float]]:
        """TRUE (lon_deg, lat_deg) of every boat."""
        out = {}
        for bid, ap in self.autopilots.items():
            lat, lon = ap.state.frame.to_latlon(ap.state.north_m, ap.state.east_m)
            out[bid] = (lon, lat)
        return out

    def snapshot(self) -> dict:
        """One trace record: TRUE state of boats and intruders."""
        boats = {}
        for bid, ap in self.autopilots.items():
            lat, lon = ap.state.frame.to_latlon(ap.state.north_m, ap.state.east_m)
            vn, ve = ap.state.velocity_ne(ap.config.boat)
            boats[bid] = [round(lon, 8), round(lat, 8), round(vn, 3), round(ve, 3), ap.mode, ap.armed]
        rec = {"t_s": round(self.clock.now_s(), 3), "boats": boats, "intruders": {}}
        if self.actor is not None:
            # soak: only the intruders still out there (and those decided in the last 2 s), so a long run's
            # trace does not grow with every intruder ever seen
            linger = 2.0 if self.actor.respawn is not None else None
            rec["intruders"] = {k: [round(v[0], 8), round(v[1], 8)]
                                for k, v in self.actor.snapshot(linger).items()}
        return rec

    def results(self) -> dict:
        boats = {}
        for bid, ap in self.autopilots.items():
            st = dict(ap.counters)
            st["setpoint_gaps_long_s"] = list(ap.setpoint_gaps_long_s)
            ep = self.endpoints.get(bid)
            if ep is not None:
                st["link_cut_dropped"] = ep.dropped_link_cut
            st["mode"], st["armed"] = ap.mode, ap.armed
            st.update(_hull_record(self._specs[bid]))
            boats[bid] = st
        return {"t_s": round(self.clock.now_s(), 3),
                "t_go_s": None if self._go_at_s is None else round(self._go_at_s, 3),
                "harness": self.harness(),
                "intruders": self.actor.results() if self.actor is not None else [],
                "radio": self.router.summary(), "boats": boats, "windows": self.fault_windows()}

    def harness(self) -> dict:
        """Did the mock keep up with its speed-up? Simulated seconds its clock refused to follow
        (stalls longer than a step), its largest physics step, and the largest growth of the delay
        with which an autopilot handled setpoints (its socket read late: an overloaded host)."""
        growth_ms = max((int(ap.counters.get("setpoint_delay_growth_ms", 0)) for ap in self.autopilots.values()),
                        default=0)
        return {"speedup": self.clock.speedup, "clock_lag_s": round(float(getattr(self.clock, "lag_s", 0.0)), 3),
                "step_max_s": round(self._step_max_s, 4), "setpoint_delay_growth_s": growth_ms / 1000.0}

    def fault_windows(self) -> dict:
        """Link cuts, partitions and per-link radio fault windows in absolute simulated seconds."""
        def t(bound):                     # null: open-ended, or relative to a go not reached yet
            v = resolve_bound(bound, self._go_at_s)
            return round(v, 3) if math.isfinite(v) else None
        cuts = {b.id: [[t(a), t(z)] for a, z in b.link_cuts] for b in self.config.boats if b.link_cuts}
        parts = [{"groups": [list(g) for g in p.groups], "start_s": t(p.start_s), "end_s": t(p.end_s)}
                 for p in self.config.partitions]
        links = {name: [t(f.start_s), t(f.end_s)] for name, f in self.config.radio_links.items()}
        return {"link_cut": cuts, "partition": parts, "radio_link": links}

    def write_results(self) -> None:
        path = self.config.results_path
        if path is None:
            return
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.results(), indent=1), encoding="utf-8")
        os.replace(tmp, path)
