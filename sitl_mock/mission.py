"""The MAVLink mission microservice of the mock autopilot (mission, fence and rally), sans-IO.

One module: the three mission types share one transfer state machine, and the two flavours
differ in a few of its rules, each written where that step happens.

https://mavlink.io/en/services/mission.html. One ``MissionServer`` per autopilot holds the three
stores and the upload transfers; it is kept apart from what the items mean: the autopilot reads the
stores (``items(mission_type)``) and gets ``on_stored(mission_type)`` after every change. Every
message it sends goes out through ``send(link, msg)`` (a link is the transport's key of the client
that started the exchange) and every STATUSTEXT through ``text(link or EVERYONE, text, severity)``.

Upload (client -> autopilot): MISSION_COUNT -> MISSION_REQUEST_INT (seq 0..n-1, each answered by
MISSION_ITEM_INT or MISSION_ITEM) -> MISSION_ACK. Download: MISSION_REQUEST_LIST -> MISSION_COUNT
-> MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ITEM_INT / MISSION_ITEM (the client's final
MISSION_ACK is not needed). MISSION_CLEAR_ALL -> MISSION_ACK.

What the two flavours do (read in ArduPilot's ``libraries/GCS_MAVLink/MissionItemProtocol*.cpp``
and PX4's ``src/modules/mavlink/mavlink_mission.cpp``; the ArduPilot request type and FENCE_TOTAL
and the PX4 request sequence were measured, DESIGN sec. 7):

ArduPilot
    One transfer per mission type. Every request is MISSION_REQUEST_INT; a request with no answer
    is re-sent after 1 s; no item for 8 s: MISSION_ACK OPERATION_CANCELLED and "<Mission|Fence|
    Rally> upload timeout". An item out of sequence: ACK INVALID_SEQUENCE (the transfer goes on);
    an item, count, download or request from another system/component while an upload of that type
    runs: ACK DENIED; MISSION_CLEAR_ALL during it, or of the mission while armed in AUTO: ACK
    ERROR. Too many items: ACK NO_SPACE and "Only N items are supported". An unknown mission type: ACK UNSUPPORTED. Missions and rally points are
    written item by item as they arrive (the store is truncated to the new count at MISSION_COUNT,
    so an abandoned upload leaves the first items in place, as on the real autopilot); a fence is
    buffered and replaces the old one only when complete and valid (else ACK ERROR). Item 0 of the
    mission is home (a download with no mission has one item). After a mission upload "Flight plan
    received", after rally "Rally points received"; after a fence upload the owner sends PARAM_VALUE
    FENCE_TOTAL. Fence items: MAV_CMD_NAV_FENCE_* in a global frame (else UNSUPPORTED_FRAME),
    param1 finite (polygon vertex count 0..255, else INVALID_PARAM1); rally items:
    MAV_CMD_NAV_RALLY_POINT in GLOBAL_RELATIVE_ALT(_INT).
PX4
    One transfer at a time for all types, downloads included: a download lasts until the client's
    MISSION_ACK (or 5 s without a message), and an upload asked for meanwhile is refused with ACK
    ERROR and "WPM: IGN MISSION_COUNT: Busy" (measured on PX4 SITL after an empty download).
    Requests are MISSION_REQUEST until the link has sent a MISSION_ITEM_INT or MISSION_REQUEST_INT, then MISSION_REQUEST_INT (so a fence upload is asked
    item 0 with MISSION_REQUEST and the rest with MISSION_REQUEST_INT, as measured); re-sent every
    0.25 s; a client's MISSION_ACK UNSUPPORTED switches the request type and asks again (MAVSDK
    answers MISSION_REQUEST so); no message for 5 s: "Operation timeout", transfer dropped without an ACK. An item out of
    sequence is ignored; a count from another client while busy: ACK ERROR; the repeated last item
    after the ACK (ACK lost): ACK ACCEPTED again. Too many items: ACK NO_SPACE. Everything is
    buffered and replaces the store when complete. A polygon with fewer than 3 vertices: ACK ERROR.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .mav import mavlink2 as ml

__all__ = ["Item", "MissionServer", "EVERYONE", "polygon_runs", "MISSION", "FENCE", "RALLY", "TYPE_NAMES", "FENCE_COMMANDS",
           "DEFAULT_MAX_ITEMS", "TIMING_S"]

MISSION, FENCE, RALLY = ml.MAV_MISSION_TYPE_MISSION, ml.MAV_MISSION_TYPE_FENCE, ml.MAV_MISSION_TYPE_RALLY
TYPE_NAMES = {MISSION: "Mission", FENCE: "Fence", RALLY: "Rally"}
FENCE_COMMANDS = frozenset({ml.MAV_CMD_NAV_FENCE_RETURN_POINT, ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, ml.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            ml.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
_POLYGON_COMMANDS = (ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
_INT_FRAMES = frozenset({5, 6, 11})
#: items per store (the mock's figures; the real limits depend on the board's storage)
DEFAULT_MAX_ITEMS = {"ardupilot": {MISSION: 700, FENCE: 100, RALLY: 10},
                     "px4": {MISSION: 1000, FENCE: 64, RALLY: 8}}
#: (re-request after, abandon after) simulated seconds without an item
TIMING_S = {"ardupilot": (1.0, 8.0), "px4": (0.25, 5.0)}
#: the ``text`` destination meaning every link
EVERYONE = object()


@dataclass(frozen=True)
class Item:
    """One stored mission item, as MISSION_ITEM_INT carries it (x, y: degrees * 1e7 in global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @classmethod
    def from_msg(cls, m) -> "Item":
        """From MISSION_ITEM_INT, or MISSION_ITEM (float degrees, scaled to 1e7 in global frames)."""
        x, y = m.x, m.y
        if m.get_type() == "MISSION_ITEM":
            if m.frame in _GLOBAL_FRAMES:
                x, y = _deg_e7(x), _deg_e7(y)
            else:
                x, y = int(round(_finite(x))), int(round(_finite(y)))
        return cls(int(m.seq), int(m.frame), int(m.command), int(m.current), int(m.autocontinue),
                   float(m.param1), float(m.param2), float(m.param3), float(m.param4), int(x), int(y),
                   float(m.z), int(getattr(m, "mission_type", 0)))

    def to_msg(self, target_system: int, target_component: int, *, as_int: bool = True):
        """MISSION_ITEM_INT (``as_int``) or MISSION_ITEM (global frames given in float degrees)."""
        if as_int:
            return ml.MAVLink_mission_item_int_message(
                target_system, target_component, self.seq, self.frame, self.command, self.current,
                self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
                self.mission_type)
        frame = self.frame
        if frame in _GLOBAL_FRAMES:
            x, y = self.x / 1e7, self.y / 1e7
            frame = {5: 0, 6: 3, 11: 10}.get(frame, frame)
        else:
            x, y = float(self.x), float(self.y)
        return ml.MAVLink_mission_item_message(
            target_system, target_component, self.seq, frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, x, y, self.z, self.mission_type)


def _finite(v: float) -> float:
    return v if math.isfinite(v) else 0.0


def _deg_e7(v: float) -> int:
    return int(round(max(-2 ** 31, min(2 ** 31 - 1, _finite(v) * 1e7))))


def polygon_runs(items: list[Item]) -> list[tuple[int, list[Item]]] | None:
    """The fence's polygons as (command, vertices) in store order; None when the vertex counts do not
    add up (a run of one polygon command shorter or longer than its param1, or fewer than 3 vertices).

    >>> v = lambda s, n: Item(s, 0, 5001, 0, 1, n, 0, 0, 0, 0, 0, 0.0, 1)
    >>> [(c, len(vs)) for c, vs in polygon_runs([v(0, 3), v(1, 3), v(2, 3)])]
    [(5001, 3)]
    >>> polygon_runs([v(0, 4), v(1, 4), v(2, 4)]) is None
    True
    """
    out, i = [], 0
    while i < len(items):
        it = items[i]
        if it.command not in _POLYGON_COMMANDS:
            i += 1
            continue
        n = int(it.param1)
        run = items[i:i + n]
        if n < 3 or len(run) != n or any(r.command != it.command or int(r.param1) != n for r in run):
            return None
        out.append((it.command, run))
        i += n
    return out


@dataclass
class _Upload:
    link: object
    sysid: int
    compid: int
    mission_type: int
    count: int
    next_seq: int = 0
    t_recv_s: float = 0.0
    t_request_s: float = 0.0
    items: list | None = None          # buffered items (None: written to the store as they arrive)


@dataclass
class _Done:
    """The last completed upload (PX4: a repeated last item is acknowledged again)."""
    link: object
    sysid: int
    compid: int
    mission_type: int
    last_seq: int


class MissionServer:
    """Mission, fence and rally stores and their transfers for one autopilot (sans-IO).

    Parameters
    ----------
    flavour : "ardupilot" | "px4"
    send : callable(link, msg)
        Send one message to the client on ``link``.
    text : callable(link or EVERYONE, text, severity)
        A STATUSTEXT: to that link, or to every link (``EVERYONE``).
    home_item : callable() -> Item or None
        ArduPilot: the mission's item 0 (home), None while there is no home.
    on_stored : callable(mission_type) or None
        Called after a store changed (upload complete, clear).
    max_items : dict mission_type -> int, optional
    mission_running : callable() -> bool, optional
        ArduPilot: armed and in AUTO; clearing the mission is then refused (ACK ERROR), as
        ``AP_Mission::clear`` does.
    """

    def __init__(self, flavour: str, *, send, text, home_item=None, on_stored=None, max_items=None,
                 mission_running=None):
        self.flavour = flavour
        self._send = send
        self._text = text
        self._home_item = home_item or (lambda: None)
        self._on_stored = on_stored or (lambda mission_type: None)
        #: ArduPilot: armed and running the mission (AUTO): its mission may not be cleared
        self._mission_running = mission_running or (lambda: False)
        self.max_items = dict(DEFAULT_MAX_ITEMS[flavour], **(max_items or {}))
        self.resend_s, self.timeout_s = TIMING_S[flavour]
        self._stores: dict[int, list[Item]] = {MISSION: [], FENCE: [], RALLY: []}
        self._uploads: dict[int, _Upload] = {}
        self._int_mode: dict[object, bool] = {}   # PX4: per link, off until the client shows it speaks INT
        self._done: _Done | None = None
        #: PX4: a download in progress (its partner, type, last message time) until the partner's ACK or
        #: the protocol timeout; meanwhile PX4 refuses uploads ("WPM: IGN MISSION_COUNT: Busy", measured)
        self._sending: dict | None = None
        self.counters = {"uploads_complete": 0, "uploads_failed": 0, "uploads_timed_out": 0, "requests_resent": 0,
                         "downloads": 0}

    # ------------------------------------------------------------------ stores
    def items(self, mission_type: int) -> list[Item]:
        """What a download would return (ArduPilot's mission starts with home)."""
        items = list(self._stores[mission_type])
        if self.flavour == "ardupilot" and mission_type == MISSION:
            home = self._home_item()
            if home is not None:
                items[:1] = [home]
            elif not items:
                items = [Item(0, 0, ml.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0.0, MISSION)]
        return items

    @property
    def busy(self) -> bool:
        return bool(self._uploads) or self._sending is not None

    # ------------------------------------------------------------------ messages
    def handle(self, m, link, now_s: float) -> bool:
        """Handle ``m`` if it is a mission-protocol message for us; True if it was one."""
        t = m.get_type()
        fn = {"MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
              "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
              "MISSION_REQUEST": self._on_request, "MISSION_CLEAR_ALL": self._on_clear_all,
              "MISSION_ACK": self._on_ack}.get(t)
        if fn is None:
            return False
        if self.flavour == "px4" and t in ("MISSION_ITEM_INT", "MISSION_REQUEST_INT"):
            self._int_mode[link] = True
        elif self.flavour == "px4" and t in ("MISSION_ITEM", "MISSION_REQUEST"):
            self._int_mode[link] = False
        fn(m, link, now_s)
        return True

    def update(self, now_s: float) -> None:
        """Re-request a missing item; abandon an upload (PX4: also a download) after the protocol's timeout."""
        if self._sending is not None and now_s - self._sending["t_recv_s"] > self.timeout_s:
            link = self._sending["link"]
            self._sending = None
            self._text(link, "Operation timeout", ml.MAV_SEVERITY_CRITICAL)
        for mtype, up in list(self._uploads.items()):
            if now_s - up.t_recv_s > self.timeout_s:
                del self._uploads[mtype]
                self.counters["uploads_timed_out"] += 1
                if self.flavour == "ardupilot":
                    self._send(up.link, ml.MAVLink_mission_ack_message(up.sysid, up.compid,
                                                                       ml.MAV_MISSION_OPERATION_CANCELLED, mtype))
                    self._text(up.link, f"{TYPE_NAMES[mtype]} upload timeout", ml.MAV_SEVERITY_WARNING)
                else:
                    self._text(up.link, "Operation timeout", ml.MAV_SEVERITY_CRITICAL)
            elif now_s - up.t_request_s > self.resend_s:
                self.counters["requests_resent"] += 1
                self._request(up, now_s)

    # ------------------------------------------------------------------ helpers
    def _ack(self, link, m, result: int, mission_type: int) -> None:
        self._send(link, ml.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(), result, mission_type))

    def _request(self, up: _Upload, now_s: float) -> None:
        up.t_request_s = now_s
        as_int = self.flavour == "ardupilot" or self._int_mode.get(up.link, False)
        cls = ml.MAVLink_mission_request_int_message if as_int else ml.MAVLink_mission_request_message
        self._send(up.link, cls(up.sysid, up.compid, up.next_seq, up.mission_type))

    def _known_type(self, link, m, mission_type: int) -> bool:
        if mission_type in self._stores:
            return True
        if self.flavour == "ardupilot":
            self._ack(link, m, ml.MAV_MISSION_UNSUPPORTED, mission_type)
        else:
            self._ack(link, m, ml.MAV_MISSION_INVALID, mission_type)
        return False

    def _px4_transfer(self) -> _Upload | None:
        return next(iter(self._uploads.values()), None)

    def _same_client(self, up: _Upload, m) -> bool:
        return m.get_srcSystem() == up.sysid and m.get_srcComponent() == up.compid

    # ------------------------------------------------------------------ upload
    def _on_count(self, m, link, now_s: float) -> None:
        mtype = int(getattr(m, "mission_type", 0))
        if not self._known_type(link, m, mtype):
            return
        count = int(m.count)
        if self.flavour == "ardupilot":
            up = self._uploads.get(mtype)
            if up is not None and not self._same_client(up, m):
                self._ack(link, m, ml.MAV_MISSION_DENIED, mtype)
                return
            self._uploads.pop(mtype, None)           # the same client may restart its upload
        else:
            if self._sending is not None:
                self._text(link, "WPM: IGN MISSION_COUNT: Busy", ml.MAV_SEVERITY_CRITICAL)
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                return
            up = self._px4_transfer()
            if up is not None:
                if not self._same_client(up, m) or up.mission_type != mtype:
                    self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                    return
                if up.next_seq == 0:                  # our first request was lost: ask again
                    up.t_recv_s = now_s
                    self._request(up, now_s)
                    return
                self._text(link, "WPM: REJ. CMD: Busy", ml.MAV_SEVERITY_CRITICAL)
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                return
        if count > self.max_items[mtype]:
            self._ack(link, m, ml.MAV_MISSION_NO_SPACE, mtype)
            if self.flavour == "ardupilot":
                self._text(EVERYONE, f"Only {self.max_items[mtype]} items are supported", ml.MAV_SEVERITY_WARNING)
            return
        live = self.flavour == "ardupilot" and mtype in (MISSION, RALLY)
        if live:                                      # ArduPilot truncates its mission / rally list now
            del self._stores[mtype][count:]
        if count == 0:
            self._stores[mtype] = []
            self._complete(link, m.get_srcSystem(), m.get_srcComponent(), mtype, [], -1)
            return
        up = _Upload(link, m.get_srcSystem(), m.get_srcComponent(), mtype, count, t_recv_s=now_s,
                     items=None if live else [])
        self._uploads[mtype] = up
        self._request(up, now_s)

    def _on_item(self, m, link, now_s: float) -> None:
        mtype = int(getattr(m, "mission_type", 0))
        if mtype not in self._stores:
            self._ack(link, m, ml.MAV_MISSION_UNSUPPORTED if self.flavour == "ardupilot" else ml.MAV_MISSION_ERROR,
                      mtype)
            return
        if self.flavour == "ardupilot":
            up = self._uploads.get(mtype)
            if up is None:
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                return
            if m.seq != up.next_seq:
                self._ack(link, m, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return
            if not self._same_client(up, m):
                self._ack(link, m, ml.MAV_MISSION_DENIED, mtype)
                return
        else:
            up = self._px4_transfer()
            if up is None:
                d = self._done
                if (d is not None and d.mission_type == mtype and m.seq == d.last_seq
                        and (m.get_srcSystem(), m.get_srcComponent()) == (d.sysid, d.compid)):
                    self._ack(link, m, ml.MAV_MISSION_ACCEPTED, mtype)      # our ACK was lost
                else:
                    self._text(link, "IGN MISSION_ITEM: No transfer", ml.MAV_SEVERITY_CRITICAL)
                    self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                return
            if not self._same_client(up, m):
                self._text(link, "REJ. MIS ITEM: partner id mismatch", ml.MAV_SEVERITY_CRITICAL)
                return
            if up.mission_type != mtype:
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
                return
            up.t_recv_s = now_s
            if m.seq != up.next_seq:
                return                                # PX4 ignores an item out of sequence
        item = Item.from_msg(m)
        result = self._check_item(item)
        if result != ml.MAV_MISSION_ACCEPTED:
            del self._uploads[mtype]
            self.counters["uploads_failed"] += 1
            self._ack(up.link, m, result, mtype)
            return
        if up.items is None:
            store = self._stores[mtype]
            if item.seq < len(store):
                store[item.seq] = item
            else:
                store.append(item)
        else:
            up.items.append(item)
        up.t_recv_s = now_s
        up.next_seq += 1
        if up.next_seq < up.count:
            self._request(up, now_s)
            return
        del self._uploads[mtype]
        self._complete(up.link, up.sysid, up.compid, mtype, up.items, item.seq)

    def _check_item(self, it: Item) -> int:
        if it.mission_type == FENCE:
            if it.command not in FENCE_COMMANDS:
                return ml.MAV_MISSION_UNSUPPORTED if self.flavour == "ardupilot" else ml.MAV_MISSION_ERROR
            if it.frame not in _GLOBAL_FRAMES:
                return ml.MAV_MISSION_UNSUPPORTED_FRAME
            if not math.isfinite(it.param1):
                return ml.MAV_MISSION_INVALID_PARAM1
            if it.command in _POLYGON_COMMANDS:
                if self.flavour == "ardupilot" and not 0 <= it.param1 <= 255:
                    return ml.MAV_MISSION_INVALID_PARAM1
                if self.flavour == "px4" and it.param1 < 3:
                    return ml.MAV_MISSION_ERROR
        elif it.mission_type == RALLY:
            if it.command != ml.MAV_CMD_NAV_RALLY_POINT:
                return ml.MAV_MISSION_UNSUPPORTED if self.flavour == "ardupilot" else ml.MAV_MISSION_ERROR
            if self.flavour == "ardupilot" and it.frame not in (3, 6):
                return ml.MAV_MISSION_UNSUPPORTED_FRAME
        elif it.command in FENCE_COMMANDS or it.command == ml.MAV_CMD_NAV_RALLY_POINT:
            if self.flavour == "px4":
                return ml.MAV_MISSION_ERROR               # PX4 refuses fence/rally items in a mission
        if it.mission_type in (FENCE, RALLY) and it.frame in _GLOBAL_FRAMES:
            if not (-90e7 <= it.x <= 90e7):
                return ml.MAV_MISSION_INVALID_PARAM5_X
            if not (-180e7 <= it.y <= 180e7):
                return ml.MAV_MISSION_INVALID_PARAM6_Y
        return ml.MAV_MISSION_ACCEPTED

    def _complete(self, link, sysid: int, compid: int, mtype: int, buffered, last_seq: int) -> None:
        if buffered is not None:
            if mtype == FENCE and polygon_runs(buffered) is None:
                self.counters["uploads_failed"] += 1
                self._send(link, ml.MAVLink_mission_ack_message(sysid, compid, ml.MAV_MISSION_ERROR, mtype))
                return
            self._stores[mtype] = [replace(it, seq=i) for i, it in enumerate(buffered)]
        self.counters["uploads_complete"] += 1
        self._done = _Done(link, sysid, compid, mtype, last_seq)
        self._send(link, ml.MAVLink_mission_ack_message(sysid, compid, ml.MAV_MISSION_ACCEPTED, mtype))
        if self.flavour == "ardupilot" and last_seq >= 0:
            if mtype == MISSION:
                self._text(link, "Flight plan received", ml.MAV_SEVERITY_INFO)
            elif mtype == RALLY:
                self._text(link, "Rally points received", ml.MAV_SEVERITY_INFO)
        self._on_stored(mtype)

    # ------------------------------------------------------------------ download, clear
    def _upload_blocks(self, link, m, mtype: int) -> bool:
        """ArduPilot: an upload of that type is running: DENIED (downloads wait for it)."""
        if self.flavour == "ardupilot" and mtype in self._uploads:
            self._ack(link, m, ml.MAV_MISSION_DENIED, mtype)
            return True
        return False

    def _on_request_list(self, m, link, now_s: float) -> None:
        mtype = int(getattr(m, "mission_type", 0))
        if not self._known_type(link, m, mtype) or self._upload_blocks(link, m, mtype):
            return
        if self.flavour == "px4":
            s = self._sending
            same = s is not None and (s["sysid"], s["compid"], s["mtype"]) == (m.get_srcSystem(), m.get_srcComponent(),
                                                                                mtype)
            if self._uploads or (s is not None and not same):
                self._text(link, "Mission download request ignored, already active", ml.MAV_SEVERITY_INFO)
                return
            self._sending = {"link": link, "sysid": m.get_srcSystem(), "compid": m.get_srcComponent(), "mtype": mtype,
                             "t_recv_s": now_s}
        self.counters["downloads"] += 1
        self._send(link, ml.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(),
                                                          len(self.items(mtype)), mtype))

    def _on_request(self, m, link, now_s: float) -> None:
        mtype = int(getattr(m, "mission_type", 0))
        if not self._known_type(link, m, mtype) or self._upload_blocks(link, m, mtype):
            return
        items = self.items(mtype)
        if not 0 <= m.seq < len(items):
            if self.flavour == "ardupilot" and mtype == MISSION:
                self._send(link, ml.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(),
                                                                  len(items), mtype))
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
            elif self.flavour == "ardupilot":
                self._ack(link, m, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
            else:
                self._text(link, "WPM: REJ. CMD: Req. WP was unexpected", ml.MAV_SEVERITY_CRITICAL)
                self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)
            return
        as_int = m.get_type() == "MISSION_REQUEST_INT"
        if self._sending is not None and (self._sending["sysid"], self._sending["compid"]) == (
                m.get_srcSystem(), m.get_srcComponent()):
            self._sending["t_recv_s"] = now_s
        self._send(link, items[m.seq].to_msg(m.get_srcSystem(), m.get_srcComponent(), as_int=as_int))

    def _on_clear_all(self, m, link, now_s: float) -> None:
        mtype = int(getattr(m, "mission_type", 0))
        types = [mtype]
        if mtype == ml.MAV_MISSION_TYPE_ALL and self.flavour == "px4":
            types = [MISSION, FENCE, RALLY]
        elif not self._known_type(link, m, mtype):
            return
        if self.flavour == "ardupilot" and (mtype in self._uploads or (mtype == MISSION and self._mission_running())):
            self._ack(link, m, ml.MAV_MISSION_ERROR, mtype)        # AP_Mission::clear refuses while armed in AUTO
            return
        if self.flavour == "px4" and (self._uploads or self._sending is not None):
            self._text(link, "WPM: IGN CLEAR CMD: Busy", ml.MAV_SEVERITY_CRITICAL)
            return
        for t in types:
            self._stores[t] = []
        self._ack(link, m, ml.MAV_MISSION_ACCEPTED, mtype)
        for t in types:
            self._on_stored(t)

    def _on_ack(self, m, link, now_s: float) -> None:
        """A client's ACK: the end of a download, or a client cancelling its own upload."""
        mtype = int(getattr(m, "mission_type", 0))
        s = self._sending
        if s is not None and (s["sysid"], s["compid"], s["mtype"]) == (m.get_srcSystem(), m.get_srcComponent(), mtype):
            self._sending = None                     # PX4: the partner's ACK ends the download, whatever it says
            return
        up = self._uploads.get(mtype)
        if up is None or not self._same_client(up, m):
            return
        if m.type == ml.MAV_MISSION_OPERATION_CANCELLED:
            del self._uploads[mtype]
            self.counters["uploads_failed"] += 1
        elif m.type == ml.MAV_MISSION_UNSUPPORTED and self.flavour == "px4":
            # PX4: the client does not take this request type: switch INT <-> float and ask again
            self._int_mode[link] = not self._int_mode.get(link, False)
            up.t_recv_s = now_s
            self._request(up, now_s)
