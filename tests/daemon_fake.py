"""A small in-process fake autopilot for the daemon's loop tests (not the sitl_mock).

It speaks MAVLink 2 through pymavlink's codec over a UDP socket on 127.0.0.1
(a free port from the OS), answers the address it last heard from (like the
mock and ``udpin:``), and behaves like the parts of ArduPilot Rover / PX4 the
daemon relies on: HEARTBEAT with armed flag and custom mode (sent at once on
every mode change), GLOBAL_POSITION_INT at 10 Hz, COMMAND_LONG arm / set mode
with COMMAND_ACK, setpoints obeyed only while armed and guided, a guided
timeout, optional MAVLink 2 signing that refuses unsigned packets. Time is
simulated seconds = monotonic * scale.
"""

from __future__ import annotations

import asyncio
import math
import time

from pymavlink.dialects.v20 import common as mav2

GUIDED = 15
HOLD = 4


class FakeAutopilot(asyncio.DatagramProtocol):
    def __init__(self, sysid: int, lon_deg: float, lat_deg: float, *, flavour: str = "ardupilot",
                 key: bytes | None = None, scale: float = 1.0, armed: bool = False, custom_mode: int = HOLD,
                 pos_period_s: float = 0.1):
        self.sysid = sysid
        self.flavour = flavour
        self.scale = scale
        self.lon, self.lat = lon_deg, lat_deg
        self.vn = self.ve = 0.0
        self.armed = armed
        self.custom_mode = custom_mode
        self.mav = mav2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.peer = None
        self.transport = None
        self.received: list = []            # (sim_t, msg) of every decoded message
        self.setpoints: list = []           # (sim_t, msg) of accepted SET_POSITION_TARGET_GLOBAL_INT
        self.commands: list = []            # (sim_t, msg) of COMMAND_LONG
        self.rejected = 0                   # packets refused (bad signature, unsigned) or bad bytes
        self.send_position = True
        #: stamp positions this much before they are sent (s): raise it gradually for a link whose
        #: queue grows (a message sampled at t arrives at t + lag)
        self.pos_stamp_lag_s = 0.0
        self.hb_period_s = 1.0
        self.pos_period_s = pos_period_s
        self.mode_changes: list = []        # (sim_t, custom_mode, by)
        self._last_sp_t = -1e9
        self._target = None                 # position target (lon, lat)
        self._tasks = []

    # -- time ----------------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() * self.scale

    async def sleep(self, dt):
        await asyncio.sleep(dt / self.scale)

    # -- lifecycle -------------------------------------------------------------------
    async def start(self) -> int:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=("127.0.0.1", 0))
        self._tasks = [asyncio.ensure_future(self._heartbeats()), asyncio.ensure_future(self._positions()),
                       asyncio.ensure_future(self._physics())]
        return self.transport.get_extra_info("sockname")[1]

    def close(self):
        for t in self._tasks:
            t.cancel()
        if self.transport is not None:
            self.transport.close()

    # -- io ------------------------------------------------------------------------
    def send(self, msg):
        if self.peer is not None and self.transport is not None:
            self.transport.sendto(msg.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256

    def datagram_received(self, data, addr):
        self.peer = addr
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001
            self.rejected += 1
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.rejected += 1
                continue
            self._handle(m)

    def _handle(self, m):
        t = self.now()
        self.received.append((t, m))
        kind = m.get_type()
        if kind == "SET_POSITION_TARGET_GLOBAL_INT":
            if self.armed and self.guided:
                self.setpoints.append((t, m))
                self._last_sp_t = t
                if m.type_mask & 0x38 == 0:                 # velocity used
                    self.vn, self.ve = m.vx, m.vy
                    self._target = None
                else:
                    self._target = (m.lon_int * 1e-7, m.lat_int * 1e-7)
        elif kind == "COMMAND_LONG":
            self.commands.append((t, m))
            result = 0
            if m.command == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 == 1.0
            elif m.command == mav2.MAV_CMD_DO_SET_MODE:
                if self.flavour == "px4":
                    mode = (int(m.param2) << 16) | (int(m.param3) << 24)
                    if int(m.param2) == 6 and self.now() - self._last_sp_t > 1.0 and not self._recent_stream():
                        result = 4                          # PX4 refuses OFFBOARD without a stream
                        mode = self.custom_mode
                else:
                    mode = int(m.param2)
                self._set_mode(mode, "command")
            elif m.command == 511:
                if int(m.param1) == 0 and m.param2 > 0:
                    self.hb_period_s = m.param2 * 1e-6
                elif int(m.param1) == 33 and m.param2 > 0:
                    self.pos_period_s = m.param2 * 1e-6
            self.send(self.mav.command_ack_encode(m.command, result))

    def _recent_stream(self) -> bool:
        t = self.now()
        return any(t - ts < 1.0 for ts, msg in self.received[-50:]
                   if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT")

    @property
    def guided(self) -> bool:
        if self.flavour == "px4":
            return (self.custom_mode >> 16) & 0xFF == 6
        return self.custom_mode == GUIDED

    def _set_mode(self, mode: int, by: str):
        if mode != self.custom_mode:
            self.custom_mode = mode
            self.mode_changes.append((self.now(), mode, by))
            self.vn = self.ve = 0.0
            self._send_heartbeat()

    def operator_mode(self, mode: int) -> bool:
        """What a pilot's mode switch on the RC or a GCS does (PX4: OFFBOARD needs a live stream)."""
        if self.flavour == "px4" and (mode >> 16) & 0xFF == 6 and not self._recent_stream():
            return False
        self._set_mode(mode, "operator")
        return True

    def _send_heartbeat(self):
        base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        ap = mav2.MAV_AUTOPILOT_PX4 if self.flavour == "px4" else mav2.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.send(self.mav.heartbeat_encode(mav2.MAV_TYPE_SURFACE_BOAT, ap, base, self.custom_mode,
                                            mav2.MAV_STATE_ACTIVE))

    async def _heartbeats(self):
        while True:
            self._send_heartbeat()
            await self.sleep(self.hb_period_s)

    async def _positions(self):
        while True:
            if self.send_position:
                self.send(self.mav.global_position_int_encode(
                    int((self.now() - self.pos_stamp_lag_s) * 1000) & 0xFFFFFFFF, int(round(self.lat * 1e7)),
                    int(round(self.lon * 1e7)),
                    0, 0, int(round(self.vn * 100)), int(round(self.ve * 100)), 0, 0))
            await self.sleep(self.pos_period_s)

    async def _physics(self):
        dt = 0.02
        while True:
            await self.sleep(dt)
            if not (self.armed and self.guided) or self.now() - self._last_sp_t > 3.0:
                self.vn = self.ve = 0.0
                continue
            if self._target is not None:
                dn = (self._target[1] - self.lat) * 111_320.0
                de = (self._target[0] - self.lon) * 111_320.0 * math.cos(math.radians(self.lat))
                d = math.hypot(dn, de)
                sp = min(2.0, d / dt) if d > 0 else 0.0
                self.vn, self.ve = (dn / d * sp, de / d * sp) if d > 0 else (0.0, 0.0)
            self.lat += self.vn * dt / 111_320.0
            self.lon += self.ve * dt / (111_320.0 * math.cos(math.radians(self.lat)))


class Capture(asyncio.DatagramProtocol):
    """A UDP sink on 127.0.0.1 that decodes what it receives (a stand-in for the radio hub)."""

    def __init__(self, key: bytes | None = None):
        self.mav = mav2.MAVLink(None, 250, 1)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
        self.messages: list = []
        self.transport = None
        self.peer = None

    async def start(self) -> int:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=("127.0.0.1", 0))
        return self.transport.get_extra_info("sockname")[1]

    def datagram_received(self, data, addr):
        self.peer = addr
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                self.messages.append(m)

    def sendto_peer(self, data: bytes):
        if self.peer is not None:
            self.transport.sendto(data, self.peer)

    def close(self):
        if self.transport is not None:
            self.transport.close()
