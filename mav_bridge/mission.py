"""The client side of the MAVLink mission protocol (mission, fence, rally) and of the parameter
protocol's PARAM_SET, over a :class:`mav_bridge.daemon.links.MavLink`.

Written to the MAVLink mission microservice (https://mavlink.io/en/services/mission.html):

- upload: MISSION_COUNT -> the autopilot asks for each item (MISSION_REQUEST_INT, or the older
  MISSION_REQUEST, which PX4 still sends for item 0) -> MISSION_ITEM_INT -> MISSION_ACK. A
  MISSION_COUNT nobody answers is sent again; once the autopilot has asked for an item it drives
  the transfer and re-asks for what it missed, so we answer every request, repeats included;
- download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per item (re-sent on a
  timeout) -> MISSION_ITEM_INT -> our MISSION_ACK (also after an empty list: PX4 waits for it);
- clear: MISSION_CLEAR_ALL -> MISSION_ACK.

Every wait is ``timeout_s`` (the protocol's default 1.5 s) and every request is tried
``retries`` + 1 times; then :class:`MissionError` says which step failed. Parameters are set with
PARAM_SET and confirmed by the PARAM_VALUE echo (ArduPilot sends floats C-cast; PX4 carries an
INT32 parameter's bits in the float, "bytewise").
"""

from __future__ import annotations

import asyncio
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["MissionClient", "MissionError", "MissionItem", "MISSION_TYPES", "TIMEOUT_S", "RETRIES"]

#: mission_type names -> MAV_MISSION_TYPE
MISSION_TYPES = {"mission": mavlink2.MAV_MISSION_TYPE_MISSION, "fence": mavlink2.MAV_MISSION_TYPE_FENCE,
                 "rally": mavlink2.MAV_MISSION_TYPE_RALLY}
#: the mission protocol's default timeout, s, and how often a request is repeated after it
TIMEOUT_S = 1.5
RETRIES = 5

_RESULT_NAMES = {k: v.name for k, v in mavlink2.enums["MAV_MISSION_RESULT"].items()}


class MissionError(RuntimeError):
    """A mission-protocol or parameter transfer that did not complete (says which step, why)."""


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT (x, y in degE7 for global frames)."""

    command: int
    frame: int = 0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1

    @classmethod
    def from_message(cls, m) -> "MissionItem":
        return cls(int(m.command), int(m.frame), float(m.param1), float(m.param2), float(m.param3),
                   float(m.param4), int(m.x), int(m.y), float(m.z), int(m.autocontinue))


class _LoopClock:
    """The event loop's own time: for a command-line tool that has no other clock."""

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep(self, dt_s: float) -> None:
        await asyncio.sleep(dt_s)


class MissionClient:
    """Mission and parameter transfers with one autopilot over an open link.

    Feed it every message the link receives (:meth:`handle`, e.g. from the link's
    ``on_message``); it keeps those from the target system and component. ``clock`` (``now()``,
    ``async sleep(s)``) times every wait: the daemon passes its own, so a sped-up or hand-driven
    daemon clock drives the protocol's timeouts too; the default is the event loop's time.
    """

    def __init__(self, link, target_system: int, target_component: int = 1, *, timeout_s: float = TIMEOUT_S,
                 retries: int = RETRIES, clock=None):
        self.link = link
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self._queue: asyncio.Queue = asyncio.Queue()
        self._clock = clock if clock is not None else _LoopClock()
        self.resent = 0                 #: requests we sent again after a timeout

    # -- receiving ------------------------------------------------------------------------
    def handle(self, msg, _link=None) -> None:
        if msg.get_srcSystem() != self.target_system or msg.get_srcComponent() != self.target_component:
            return
        if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                              "MISSION_ITEM_INT", "PARAM_VALUE", "HEARTBEAT"):
            self._queue.put_nowait(msg)

    async def _next(self, types: tuple[str, ...], deadline: float):
        """The next message of one of ``types`` before ``deadline`` (on ``clock``), or None."""
        while True:
            if self._queue.empty():
                left = deadline - self._clock.now()
                if left <= 0:
                    return None
                getter = asyncio.ensure_future(self._queue.get())
                timer = asyncio.ensure_future(self._clock.sleep(left))
                done, _ = await asyncio.wait({getter, timer}, return_when=asyncio.FIRST_COMPLETED)
                timer.cancel()
                if getter not in done:
                    getter.cancel()
                    continue                   # the deadline passed (or a message came at that moment)
                msg = getter.result()
            else:
                msg = self._queue.get_nowait()
            if msg.get_type() in types:
                return msg

    def _deadline(self) -> float:
        return self._clock.now() + self.timeout_s

    def _drain(self) -> None:
        while not self._queue.empty():
            self._queue.get_nowait()

    async def heartbeat(self, timeout_s: float):
        """The autopilot's next HEARTBEAT (None after ``timeout_s``)."""
        return await self._next(("HEARTBEAT",), self._clock.now() + timeout_s)

    # -- the mission protocol -------------------------------------------------------------
    async def upload(self, items: list[MissionItem], mission_type: int) -> None:
        """Upload ``items`` as the whole list of ``mission_type``; MissionError on failure."""
        mav = self.link.mav
        self._drain()
        count_msg = mav.mission_count_encode(self.target_system, self.target_component, len(items), mission_type)
        self.link.send(count_msg)
        tries, requested = 0, False
        while True:
            msg = await self._next(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), self._deadline())
            if msg is None:
                tries += 1
                if tries > self.retries:
                    step = "no request for the next item" if requested else "no answer to MISSION_COUNT"
                    raise MissionError(f"upload of {len(items)} {_type_name(mission_type)} items: {step} "
                                       f"after {tries} waits of {self.timeout_s:g} s")
                if not requested:
                    self.resent += 1
                    self.link.send(count_msg)
                continue
            if getattr(msg, "mission_type", mission_type) != mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mavlink2.MAV_MISSION_ACCEPTED and (requested or not items):
                    return
                if msg.type == mavlink2.MAV_MISSION_ACCEPTED:
                    continue            # an ACK of an earlier transfer
                raise MissionError(f"upload of {len(items)} {_type_name(mission_type)} items refused: "
                                   f"{_RESULT_NAMES.get(msg.type, msg.type)}")
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise MissionError(f"the autopilot asked for item {seq} of {len(items)}")
            requested, tries = True, 0
            it = items[seq]
            self.link.send(mav.mission_item_int_encode(
                self.target_system, self.target_component, seq, it.frame, it.command, 0, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type))

    async def download(self, mission_type: int) -> list[MissionItem]:
        """The autopilot's list of ``mission_type``."""
        mav = self.link.mav
        self._drain()
        count = await self._request(
            lambda: mav.mission_request_list_encode(self.target_system, self.target_component, mission_type),
            ("MISSION_COUNT",), lambda m: getattr(m, "mission_type", mission_type) == mission_type,
            f"the count of {_type_name(mission_type)} items")
        items = []
        for seq in range(int(count.count)):
            m = await self._request(
                lambda seq=seq: mav.mission_request_int_encode(self.target_system, self.target_component, seq,
                                                               mission_type),
                ("MISSION_ITEM_INT",), lambda m, seq=seq: int(m.seq) == seq and
                getattr(m, "mission_type", mission_type) == mission_type,
                f"{_type_name(mission_type)} item {seq} of {count.count}")
            items.append(MissionItem.from_message(m))
        # the ACK ends the transfer, an empty one too: PX4 stays busy until it (or its 5 s timeout)
        # and refuses the next MISSION_COUNT meanwhile ("WPM: IGN MISSION_COUNT: Busy", measured)
        self.link.send(mav.mission_ack_encode(self.target_system, self.target_component,
                                              mavlink2.MAV_MISSION_ACCEPTED, mission_type))
        return items

    async def clear(self, mission_type: int) -> None:
        """Clear the autopilot's list of ``mission_type``."""
        mav = self.link.mav
        self._drain()
        ack = await self._request(
            lambda: mav.mission_clear_all_encode(self.target_system, self.target_component, mission_type),
            ("MISSION_ACK",), lambda m: getattr(m, "mission_type", mission_type) == mission_type,
            f"an answer to clearing the {_type_name(mission_type)} items")
        if ack.type != mavlink2.MAV_MISSION_ACCEPTED:
            raise MissionError(f"clearing the {_type_name(mission_type)} items refused: "
                               f"{_RESULT_NAMES.get(ack.type, ack.type)}")

    # -- parameters -----------------------------------------------------------------------
    async def set_param(self, name: str, value: float, *, int32: bool = False, bytewise: bool = False) -> float:
        """Set ``name`` and return the value the autopilot echoes. ``int32``: an INT32 parameter;
        ``bytewise``: carry its bits in the float (PX4) rather than the value (ArduPilot)."""
        mav = self.link.mav
        ptype = mavlink2.MAV_PARAM_TYPE_INT32 if int32 else mavlink2.MAV_PARAM_TYPE_REAL32
        wire = _int_bits_as_float(int(value)) if (int32 and bytewise) else float(value)
        echo = await self._request(
            lambda: mav.param_set_encode(self.target_system, self.target_component, name.encode(), wire, ptype),
            ("PARAM_VALUE",), lambda m: _param_id(m) == name, f"the echo of {name}")
        got = _int_from_float_bits(echo.param_value) if (int32 and bytewise) else float(echo.param_value)
        if abs(got - float(value)) > 1e-6 * max(1.0, abs(float(value))):
            raise MissionError(f"{name}: set {value:g}, the autopilot kept {got:g}")
        return got

    async def get_param(self, name: str, *, int32: bool = False, bytewise: bool = False) -> float:
        mav = self.link.mav
        echo = await self._request(
            lambda: mav.param_request_read_encode(self.target_system, self.target_component, name.encode(), -1),
            ("PARAM_VALUE",), lambda m: _param_id(m) == name, f"the value of {name}")
        return _int_from_float_bits(echo.param_value) if (int32 and bytewise) else float(echo.param_value)

    # -- one request, repeated until answered -------------------------------------------------
    async def _request(self, make, types: tuple[str, ...], match, what: str):
        for attempt in range(self.retries + 1):
            if attempt:
                self.resent += 1
            self.link.send(make())
            deadline = self._deadline()
            while True:
                msg = await self._next(types + ("MISSION_ACK",), deadline)
                if msg is None:
                    break
                if msg.get_type() == "MISSION_ACK" and "MISSION_ACK" not in types:
                    if msg.type != mavlink2.MAV_MISSION_ACCEPTED:
                        raise MissionError(f"waiting for {what}: the autopilot answered "
                                           f"{_RESULT_NAMES.get(msg.type, msg.type)}")
                    continue
                if match(msg):
                    return msg
        raise MissionError(f"waiting for {what}: no answer after {self.retries + 1} requests {self.timeout_s:g} s apart")


def _type_name(mission_type: int) -> str:
    return {v: k for k, v in MISSION_TYPES.items()}.get(mission_type, str(mission_type))


def _param_id(m) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


def _int_bits_as_float(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", v))[0]


def _int_from_float_bits(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", f))[0]
