"""MAVLink links for asyncio: pymavlink connection strings over UDP, TCP and serial.

We use pymavlink's generated MAVLink 2 codec (``pymavlink.dialects.v20.common``)
and own the transport (STYLE: "use the codec, own the transport"); ``mavutil``
is never imported, so nothing blocks the event loop.

Connection strings (the forms pymavlink users know):

==========================  =====================================================
``udpout:HOST:PORT``        send to HOST:PORT from an ephemeral port; read replies
``udpin:HOST:PORT``         bind HOST:PORT; send to whoever was last heard
``udp:HOST:PORT``           same as ``udpin`` (pymavlink's meaning)
``tcp:HOST:PORT``           connect; reconnect every ``retry_s`` while down
``/dev/ttyUSB0,57600``      serial through pyserial (baud defaults to 57600);
``serial:/dev/ttyS0:115200``  the same, explicit form; ``COM3,57600`` on Windows
==========================  =====================================================

A :class:`MavLink` feeds every received byte to the parser with
``robust_parsing`` on and counts what it could not decode: a bad byte stream
never raises into the caller (the setpoint stream must not stop).

Cost per message (a team radio carries every team-mate's traffic: at 50 boats a daemon
hears about 500 datagrams a second): on an unsigned link the frames of message ids the
daemon never reads (:meth:`MavLink.filter_msgids`) are skipped by their header, before the
pure-Python parser decodes them, and :meth:`MavLink.send_many` puts several messages into
one datagram (a UDP datagram may hold several whole packets; every MAVLink parser reads them).
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import logging
import os
import socket
import time
from dataclasses import dataclass
from typing import Callable, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from ..errors import ConfigError

__all__ = ["Endpoint", "parse_connection", "MavLink", "LinkMaker", "make_link", "open_link", "mavlink2",
           "signing_timestamp", "TEAM_LINK_MSGIDS", "AUTOPILOT_UNUSED_MSGIDS"]

log = logging.getLogger("mav_bridge.daemon.links")

#: what the daemon reads on the team radio (``Daemon._on_team``): team-mates' positions and AIS tracks;
#: the rest (team-mates' HEARTBEAT and NAMED_VALUE telemetry, for a ground station) is skipped unparsed
TEAM_LINK_MSGIDS = frozenset({mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_AIS_VESSEL})
#: the autopilot's telemetry streams the daemon never reads (``Daemon._on_autopilot`` and the mission
#: client read the rest): skipped unparsed on its link
AUTOPILOT_UNUSED_MSGIDS = frozenset({
    mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_SYS_STATUS, mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink2.MAVLINK_MSG_ID_VFR_HUD,
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, mavlink2.MAVLINK_MSG_ID_FENCE_STATUS})

#: MAVLink signing epoch: 2015-01-01 00:00:00 UTC; the timestamp unit is 10 us
_SIGNING_EPOCH_S = 1420070400
#: a new signed stream may start at most this far (10 us units: one minute) behind our timestamp
_NEW_STREAM_WINDOW = 60 * 100_000


def signing_timestamp(unix_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp (10 us units since 2015-01-01) of a Unix time (default: now;
    the signing protocol defines its timestamps on the calendar clock, not on the daemon's)."""
    t = time.time() if unix_s is None else unix_s
    return int((t - _SIGNING_EPOCH_S) * 100_000)


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: str            # udpout | udpin | tcp | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600
    text: str = ""


def parse_connection(text: str, *, key: str = "connection") -> Endpoint:
    """Parse a pymavlink-style connection string.

    Raises
    ------
    ConfigError
        Naming ``key`` and the value when the string is not understood.

    Examples
    --------
    >>> parse_connection("udpout:127.0.0.1:14550")
    Endpoint(kind='udpout', host='127.0.0.1', port=14550, device='', baud=57600, text='udpout:127.0.0.1:14550')
    >>> parse_connection("/dev/ttyUSB0,921600").baud
    921600
    >>> parse_connection("udp:0.0.0.0:14550").kind
    'udpin'
    """
    s = str(text).strip()
    low = s.lower()
    for prefix, kind in (("udpout:", "udpout"), ("udpin:", "udpin"), ("udp:", "udpin"), ("tcp:", "tcp")):
        if low.startswith(prefix):
            rest = s[len(prefix):]
            host, sep, port = rest.rpartition(":")
            if not sep or not host:
                raise ConfigError("expected HOST:PORT after the link type", key=key, value=text)
            try:
                p = int(port)
            except ValueError:
                raise ConfigError("port is not an integer", key=key, value=text) from None
            if not 0 < p < 65536:
                raise ConfigError("port out of range 1..65535", key=key, value=text)
            return Endpoint(kind, host=host, port=p, text=s)
    if low.startswith(("tcpin:", "udpbcast:", "mcast:", "ws", "file:")):
        raise ConfigError("link type not supported by the daemon (udpout, udpin, udp, tcp, serial)",
                          key=key, value=text)
    if low.startswith("serial:"):
        dev, sep, baud = s[len("serial:"):].rpartition(":")
        if not sep:
            dev, baud = baud, ""
    else:
        dev, sep, baud = s.partition(",")
    baud_i = 57600
    if sep:
        try:
            baud_i = int(baud)
        except ValueError:
            raise ConfigError("serial baud rate is not an integer", key=key, value=text) from None
        if baud_i <= 0:
            raise ConfigError("serial baud rate must be > 0", key=key, value=text)
    if not dev or not (dev.startswith("/") or dev.upper().startswith("COM")):
        raise ConfigError("not a connection string (udpout:H:P, udpin:H:P, tcp:H:P, /dev/ttyX[,baud])",
                          key=key, value=text)
    return Endpoint("serial", device=dev, baud=baud_i, text=s)


class _Writer:
    """The ``file`` the codec writes to: forwards to the link."""

    def __init__(self, link: "MavLink"):
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link.send_bytes(bytes(buf))


class MavLink:
    """One MAVLink 2 link: a transport, the codec, counters, optional signing.

    ``on_message(msg, link)`` is called for every decoded message (never with
    bad data). Send with :meth:`send` (a message built with ``link.mav.*_encode``).

    Parameters
    ----------
    endpoint : Endpoint
    src_system, src_component : int
        Our identity in outgoing packets.
    name : str
        For logs ("autopilot", "team").
    """

    def __init__(self, endpoint: Endpoint, src_system: int, src_component: int, *, name: str = "link",
                 on_message: Callable | None = None, retry_s: float = 1.0):
        self.endpoint = endpoint
        self.name = name
        self.on_message = on_message
        self.retry_s = retry_s
        self.mav = mavlink2.MAVLink(_Writer(self), srcSystem=src_system, srcComponent=src_component)
        self.mav.robust_parsing = True
        self.bytes_in = self.bytes_out = 0
        self.messages_in = self.messages_out = 0
        self.parse_errors = 0          # bad data, bad CRC, bad signature, callback exceptions
        self.write_errors = 0          # dropped writes (link down, no peer yet, socket error)
        self._transport = None
        self._peer = None
        self._serial = None
        self._closed = False
        self._reconnect_task: asyncio.Task | None = None
        self.connected = False
        self._keep_msgids: frozenset | None = None
        self._drop_msgids: frozenset = frozenset()
        self.skipped = 0               # frames skipped unparsed by their message id (filter_msgids)

    # -- what is read ---------------------------------------------------------------
    def filter_msgids(self, *, keep=None, drop=()) -> None:
        """Skip, unparsed, the frames of message ids this link's reader never uses: every id not in
        ``keep`` (None: keep all) and every id in ``drop``. Only on datagram links without signing
        (a signed link checks every frame's signature, so that refusals are counted); a skipped frame
        is counted in ``skipped``, not decoded, and not CRC-checked (a corrupt one is not a parse
        error). Frames are told apart by their MAVLink 1 / 2 headers; bytes that are not a whole
        frame go to the parser as they are."""
        self._keep_msgids = None if keep is None else frozenset(int(i) for i in keep)
        self._drop_msgids = frozenset(int(i) for i in drop)

    def _wanted_frames(self, data: bytes) -> bytes:
        """``data`` (one datagram) less the whole frames of skipped message ids."""
        keep, drop = self._keep_msgids, self._drop_msgids
        n = len(data)
        i = 0
        parts = []
        start = 0                      # first byte not yet decided on
        while i < n:
            magic = data[i]
            if magic == 0xFD and i + 10 <= n:
                size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
                msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            elif magic == 0xFE and i + 6 <= n:
                size = 8 + data[i + 1]
                msgid = data[i + 5]
            else:
                break                  # not a frame start: the parser gets the rest
            if i + size > n:
                break                  # truncated: the parser counts it
            if (keep is not None and msgid not in keep) or msgid in drop:
                if start < i:
                    parts.append(data[start:i])
                start = i + size
                self.skipped += 1
            i += size
        if start == 0:
            return data
        parts.append(data[start:])
        return b"".join(parts)

    # -- signing -----------------------------------------------------------------
    def setup_signing(self, key: bytes, *, link_id: int = 0, accept_unsigned=None) -> None:
        """Sign every outgoing packet with ``key`` (32 bytes) and refuse unsigned or
        wrongly signed incoming packets (except message ids for which
        ``accept_unsigned(msg_id)`` is true)."""
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.sign_outgoing = True
        s.link_id = int(link_id) & 0xFF
        s.timestamp = signing_timestamp()
        if accept_unsigned is not None:
            s.allow_unsigned_callback = lambda _mav, msg_id: bool(accept_unsigned(msg_id))
        # our own check replaces pymavlink's, which records a stream's timestamp BEFORE it checks
        # the signature: one forged packet with a far-future timestamp would then lock the genuine
        # stream out ("old timestamp"). The MAVLink signing spec checks the signature first.
        self.mav.check_signature = self._check_signature

    def _check_signature(self, msgbuf, src_system: int, src_component: int) -> bool:
        """MAVLink 2 signature check: signature first, then the stream's timestamp.

        Signature = first 6 bytes of SHA-256(key + packet up to and including the
        timestamp). A stream is (link id, system, component); its timestamps must
        increase; a stream not seen before is accepted if its timestamp is at most
        one minute behind ours. Only a good packet moves any timestamp.
        """
        s = self.mav.signing
        buf = bytes(msgbuf)
        if len(buf) < 13 + 12 or s.secret_key is None:
            return False
        digest = hashlib.sha256(s.secret_key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, buf[-6:]):
            return False
        link_id = buf[-13]
        ts = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if last is not None:
            if ts <= last:
                return False                      # replayed or reordered
        elif ts + _NEW_STREAM_WINDOW < s.timestamp:
            return False                          # a new stream recorded more than a minute ago
        s.stream_timestamps[stream] = ts
        s.timestamp = max(s.timestamp, ts)
        return True

    # -- receive ------------------------------------------------------------------
    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def feed(self, data: bytes, *, datagram: bool = False) -> list:
        """Parse ``data``; deliver and return the decoded messages. Never raises.

        ``datagram``: ``data`` is one UDP datagram, which holds whole packets only, so the
        parser starts clean (a truncated or forged header in an earlier datagram cannot swallow
        the packets of the next one) and bytes left over at its end are dropped and counted.
        """
        self.bytes_in += len(data)
        if datagram and self.mav.buf_len():
            self.parse_errors += 1
            self._reset_parser()
        if datagram and (self._keep_msgids is not None or self._drop_msgids) and self.mav.signing.secret_key is None:
            data = self._wanted_frames(data)
            if not data:
                return []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:        # noqa: BLE001 - a parser fault must not stop the daemon
            self.parse_errors += 1
            self._reset_parser()
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.parse_errors += 1
                continue
            out.append(m)
        if out:
            self.messages_in += len(out)
            if self.on_message is not None:
                for m in out:
                    try:
                        self.on_message(m, self)
                    except Exception:    # noqa: BLE001
                        self.parse_errors += 1
                        log.exception("%s: handler failed on %s", self.name, m.get_type())
        return out

    # -- send ---------------------------------------------------------------------
    def send(self, msg) -> bool:
        """Encode and send one message. Returns False when it was dropped."""
        try:
            buf = msg.pack(self.mav)
        except Exception:        # noqa: BLE001
            self.write_errors += 1
            log.exception("%s: cannot encode %s", self.name, msg.get_type())
            return False
        self.mav.seq = (self.mav.seq + 1) % 256
        return self.send_bytes(buf)

    def send_many(self, msgs) -> bool:
        """Encode ``msgs`` and send them as one datagram (one write on a stream). False when dropped
        (an encoding error drops that message only)."""
        bufs = []
        for msg in msgs:
            try:
                bufs.append(bytes(msg.pack(self.mav)))
            except Exception:        # noqa: BLE001
                self.write_errors += 1
                log.exception("%s: cannot encode %s", self.name, msg.get_type())
                continue
            self.mav.seq = (self.mav.seq + 1) % 256
        if not bufs:
            return False
        return self.send_bytes(b"".join(bufs), messages=len(bufs))

    def send_bytes(self, buf: bytes, *, messages: int = 1) -> bool:
        """Send encoded bytes (``messages`` packets, for the counters). False when dropped."""
        if self._closed:
            self.write_errors += 1
            return False
        try:
            if self._serial is not None:
                self._serial.write(buf)
            elif self._transport is None:
                self.write_errors += 1
                return False
            elif self.endpoint.kind == "udpin":
                if self._peer is None:        # udpin cannot send before it has heard someone
                    self.write_errors += 1
                    return False
                self._transport.sendto(buf, self._peer)
            elif self.endpoint.kind == "udpout":
                self._transport.sendto(buf)
            else:
                self._transport.write(buf)
        except Exception:        # noqa: BLE001 - a write error is counted, never raised
            self.write_errors += 1
            return False
        self.bytes_out += len(buf)
        self.messages_out += messages
        return True

    # -- lifecycle ----------------------------------------------------------------
    async def open(self) -> None:
        """Open the transport. UDP and serial fail at once on error; TCP keeps retrying."""
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        if ep.kind == "udpout":
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), remote_addr=(ep.host, ep.port))
            self.connected = True
        elif ep.kind == "udpin":
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(ep.host, ep.port))
            self.connected = True
        elif ep.kind == "tcp":
            self._reconnect_task = asyncio.ensure_future(self._tcp_keepalive())
        else:
            self._open_serial(loop)

    def _open_serial(self, loop) -> None:
        import serial  # pyserial

        ser = serial.Serial(self.endpoint.device, self.endpoint.baud, timeout=0, write_timeout=0)
        self._serial = ser
        fd = ser.fileno()
        os.set_blocking(fd, False)

        def _readable():
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                return
            except OSError:
                self.parse_errors += 1
                return
            if data:
                self.feed(data)

        loop.add_reader(fd, _readable)
        self.connected = True

    async def _tcp_keepalive(self) -> None:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        while not self._closed:
            if self._transport is None:
                try:
                    self._transport, _ = await loop.create_connection(lambda: _Stream(self), ep.host, ep.port)
                    self.connected = True
                    log.info("%s: tcp connected to %s:%d", self.name, ep.host, ep.port)
                except OSError as exc:
                    log.debug("%s: tcp connect failed: %s", self.name, exc)
            await asyncio.sleep(self.retry_s)

    def _lost(self) -> None:
        self._transport = None
        self.connected = False

    @property
    def transport(self):
        """The open asyncio transport (None before :meth:`open`, on serial, or once closed): for
        tools that feed the exact input path, such as the lab's fuzzer."""
        return self._transport

    def close(self) -> None:
        self._closed = True
        if self._reconnect_task is not None:
            self._reconnect_task.cancel()
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._serial is not None:
            try:
                asyncio.get_running_loop().remove_reader(self._serial.fileno())
            except (RuntimeError, ValueError, OSError):
                pass
            self._serial.close()
            self._serial = None
        self.connected = False


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: MavLink):
        self.link = link

    def datagram_received(self, data, addr):
        if self.link.endpoint.kind == "udpin":
            self.link._peer = addr
        self.link.feed(data, datagram=True)

    def error_received(self, exc):          # e.g. ICMP port unreachable: peer not up yet
        self.link.write_errors += 1


class _Stream(asyncio.Protocol):
    def __init__(self, link: MavLink):
        self.link = link

    def data_received(self, data):
        self.link.feed(data)

    def connection_lost(self, exc):
        self.link._lost()


class LinkMaker(Protocol):
    """What makes a daemon's links: a connection string -> a :class:`MavLink`, not yet open."""

    def __call__(self, text: str, *, key: str, src_system: int, src_component: int, name: str,
                 on_message: Callable | None = None) -> "MavLink": ...


def make_link(text: str, *, key: str, src_system: int, src_component: int, name: str,
              on_message: Callable | None = None) -> MavLink:
    """The real :class:`LinkMaker`: parse ``text`` (``key`` names it in errors) into a link whose
    :meth:`MavLink.open` opens the socket, TCP connection or serial port."""
    return MavLink(parse_connection(text, key=key), src_system, src_component, name=name, on_message=on_message)


async def open_link(text: str, src_system: int, src_component: int, *, name: str, key: str,
                    on_message: Callable | None = None) -> MavLink:
    """Parse ``text`` and open the link."""
    link = make_link(text, key=key, src_system=src_system, src_component=src_component, name=name,
                     on_message=on_message)
    await link.open()
    return link


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (for tests and benchmarks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
