"""The transports of one mock autopilot with several clients: its UDP port and its TCP listeners.

ArduPilot SITL serves several clients at once (TCP 5760 + 10 N, then 5762 + 10 N and 5763 + 10 N,
DESIGN sec. 7), each a link of its own: telemetry to every link, a reply to the link the request came
on, SET_MESSAGE_INTERVAL per link, every link's commands acting on the one autopilot. Here each
client is a link of ``Autopilot`` (its key a tuple naming the transport):

- ``UdpLinks``: the autopilot port the daemon talks to. Every peer address heard is a link
  (``("udp", (host, port))``), plus the fixed ``udpout`` peer from the start; at most
  ``max_peers`` (the one heard least recently makes room). The fault injection's link cut
  (``link_up``) drops this transport's traffic both ways.
- ``TcpListener``: a listening TCP port for ground stations (``mavproxy.py --master
  tcp:127.0.0.1:5762``, QGroundControl's TCP link); every connection is a link
  (``("tcp", port, n)``) until it closes, and a client may connect again.
- ``LinkRouter``: hands each (link key, datagram) the autopilot produced to its transport.
"""

from __future__ import annotations

import asyncio
import errno

__all__ = ["LinkRouter", "UdpLinks", "TcpListener", "MAX_UDP_PEERS", "TCP_WRITE_BUFFER_MAX", "DATAGRAM_MAX_BYTES",
           "pack_datagrams", "split_frames"]

MAX_UDP_PEERS = 8
#: the packets of one step for one link share datagrams of at most this many bytes (a lone larger
#: packet goes alone); every UDP client's receive buffer holds that
DATAGRAM_MAX_BYTES = 1024
#: a TCP client that stops reading loses what would go beyond this many queued bytes
TCP_WRITE_BUFFER_MAX = 1 << 20


def pack_datagrams(packets: list[bytes]) -> list[list[bytes]]:
    """``packets`` in order, grouped into datagrams of at most ``DATAGRAM_MAX_BYTES``.

    >>> [len(g) for g in pack_datagrams([b"x" * 600, b"y" * 400, b"z" * 100, b"w" * 2000])]
    [2, 1, 1]
    """
    groups: list[list[bytes]] = []
    size = DATAGRAM_MAX_BYTES + 1
    for p in packets:
        if size + len(p) > DATAGRAM_MAX_BYTES:
            groups.append([p])
            size = len(p)
        else:
            groups[-1].append(p)
            size += len(p)
    return groups


def split_frames(data: bytes) -> list[bytes]:
    """A datagram's MAVLink 1 / 2 packets, by their headers (signed ones with their signature);
    bytes that are not a whole frame stay together as the last piece.

    >>> [len(p) for p in split_frames(bytes([0xFE, 1, 0, 1, 1, 0, 7, 0, 0]) * 2 + b"junk")]
    [9, 9, 4]
    """
    out = []
    i, n = 0, len(data)
    while i < n:
        if data[i] == 0xFD and i + 3 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif data[i] == 0xFE and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            break
        if i + size > n:
            break
        out.append(data[i:i + size])
        i += size
    if i < n:
        out.append(data[i:])
    return out


class LinkRouter:
    """Delivers an autopilot's output to the transport of each link; logs the UDP link to the tlog."""

    def __init__(self, autopilot, *, tlog=None):
        self.autopilot = autopilot
        self.tlog = tlog
        self.writers: dict[object, object] = {}       # link key -> callable(bytes) -> bool (sent)
        self.udp: UdpLinks | None = None

    def deliver(self, out) -> None:
        """Hand one step's output to the transports: the packets for one link go out together, as
        few datagrams of at most ``DATAGRAM_MAX_BYTES`` as hold them (ArduPilot's UDP link packs
        what is queued the same way); the tlog keeps one record per packet."""
        if not out:
            return
        udp_up = self.udp is None or self.udp.up()
        t = self.autopilot.clock.now_s()
        batches: dict[object, list[bytes]] = {}
        for key, data in out:
            if not udp_up and isinstance(key, tuple) and key[0] == "udp":
                self.udp.dropped_link_cut += 1
                continue
            batches.setdefault(key, []).append(data)
        for key, packets in batches.items():
            w = self.writers.get(key)
            if w is None:
                continue
            is_udp = isinstance(key, tuple) and key[0] == "udp"
            for group in pack_datagrams(packets):
                if w(group[0] if len(group) == 1 else b"".join(group)) and is_udp and self.tlog is not None:
                    for data in group:
                        self.tlog.write(t, data)

    def handle(self, data: bytes, key, *, stream: bool = False) -> None:
        """Hand bytes from a link to the autopilot, deliver what it answers. The tlog is the log of
        the autopilot's UDP link (one packet per record: a datagram holding several is split by the
        frames' headers); ground-station TCP traffic is not in it."""
        if self.tlog is not None and not stream:
            t = self.autopilot.clock.now_s()
            for packet in split_frames(data):
                self.tlog.write(t, packet)
        self.deliver(self.autopilot.handle(data, key, stream=stream))


class UdpLinks(asyncio.DatagramProtocol):
    """The autopilot's UDP port, one link per peer (see the module docstring)."""

    def __init__(self, router: LinkRouter, *, udpout=None, link_up=None, max_peers: int = MAX_UDP_PEERS):
        self.router = router
        router.udp = self
        self.autopilot = router.autopilot
        self.udpout = tuple(udpout) if udpout is not None else None
        self.link_up = link_up
        self.max_peers = max_peers
        self.transport = None
        self.dropped_link_cut = 0
        self.sent = 0
        self.received = 0
        self._heard: dict[object, float] = {}        # peer link key -> simulated time last heard

    def up(self) -> bool:
        return self.link_up is None or self.link_up()

    @property
    def peers(self) -> list:
        return [key[1] for key in self._heard]

    def connection_made(self, transport):
        self.transport = transport
        if self.udpout is not None:
            self._add(("udp", self.udpout))

    def connection_lost(self, exc):
        for key in list(self._heard):
            self._remove(key)
        self.transport = None

    def error_received(self, exc):
        pass                     # ICMP port unreachable from a client that went away: keep serving

    def _add(self, key) -> None:
        if len(self._heard) >= self.max_peers:
            fixed = ("udp", self.udpout) if self.udpout is not None else None
            old = min((k for k in self._heard if k != fixed), key=self._heard.get, default=None)
            if old is not None:
                self._remove(old)
        addr = key[1]
        self.autopilot.open_link(key)
        self._heard[key] = self.autopilot.clock.now_s()

        def write(data: bytes, addr=addr) -> bool:
            if self.transport is None:
                return False
            self.transport.sendto(data, addr)
            self.sent += 1
            return True
        self.router.writers[key] = write

    def _remove(self, key) -> None:
        self._heard.pop(key, None)
        self.router.writers.pop(key, None)
        self.autopilot.close_link(key)

    def datagram_received(self, data, addr):
        if not self.up():
            self.dropped_link_cut += 1
            return
        self.received += 1
        key = ("udp", (addr[0], addr[1]))
        if key not in self._heard:
            self._add(key)
        self._heard[key] = self.autopilot.clock.now_s()
        self.router.handle(data, key)


class TcpListener:
    """A TCP port for ground stations; every connection is a link of the autopilot."""

    def __init__(self, router: LinkRouter, host: str, port: int):
        self.router = router
        self.autopilot = router.autopilot
        self.host = host
        self.requested_port = port
        self.port: int | None = None
        self.server = None
        self.clients = 0                 # connections so far
        self.dropped_slow_client = 0
        self._writers: dict[object, asyncio.StreamWriter] = {}

    async def start(self, *, fallback_to_free: bool = False) -> int:
        """Listen; with ``fallback_to_free`` a port in use is replaced by a free one. Returns the port."""
        try:
            self.server = await asyncio.start_server(self._client, self.host, self.requested_port)
        except OSError as exc:
            if not (fallback_to_free and exc.errno == errno.EADDRINUSE):
                raise
            self.server = await asyncio.start_server(self._client, self.host, 0)
        self.port = self.server.sockets[0].getsockname()[1]
        return self.port

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.clients += 1
        key = ("tcp", self.port, self.clients)
        self.autopilot.open_link(key)
        self._writers[key] = writer

        def write(data: bytes) -> bool:
            if writer.is_closing():
                return False
            if writer.transport.get_write_buffer_size() > TCP_WRITE_BUFFER_MAX:
                self.dropped_slow_client += 1
                return False
            writer.write(data)
            return True
        self.router.writers[key] = write
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                self.router.handle(data, key, stream=True)
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            # the loop is shutting down: end normally (a cancelled connection callback is logged by asyncio)
            return
        finally:
            self.router.writers.pop(key, None)
            self._writers.pop(key, None)
            self.autopilot.close_link(key)
            writer.close()

    @property
    def connected(self) -> int:
        return len(self._writers)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for w in list(self._writers.values()):
            w.close()
