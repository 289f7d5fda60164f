"""The team radio of the mock world: a hub that forwards MAVLink datagrams among links, with faults.

Every link is a name: one per boat (its daemon's ``team_link`` port), plus
internal ones (``"intruder"``, the actor) and an optional ground station
(``"gcs"``). A datagram that arrives on link A is forwarded to every other
link whose peer is known. Faults (seeded, reproducible) are configured per
link and apply on each hop: once on the way in (A's uplink) and once on the
way out (each receiver's downlink). A datagram from A to B is therefore lost
with probability ``1 - (1 - loss_A) (1 - loss_B)`` and delayed by
``latency_A + U(0, jitter_A) + latency_B + U(0, jitter_B)`` simulated seconds;
a downlink may deliver it twice (``duplicate``). Partitions cut given groups
of links from one another during a time window. Every drop is counted.

A window bound is a number (absolute simulated seconds) or ``AfterGo(x)``:
``x`` simulated seconds after the intruders set off (the world tells the
router when, ``RadioRouter.go_s``). Until then a relative bound is
unknown: a window that starts relative is not active yet, one that ends
relative stays open.

``RadioRouter`` is the sans-IO decision core (tested directly);
``RadioHub`` binds it to asyncio UDP endpoints on the world's clock.

Cost: every datagram is forwarded to every other link, n (n - 1) sends for n boats each
publishing once. With ``RadioHub.coalesce_s`` > 0 the datagrams due for one UDP link within
that many wall seconds leave together, concatenated (MAVLink packets are self-delimiting; a
real radio frames several packets together too), at most ``sitl_mock.links.DATAGRAM_MAX_BYTES``
per datagram: the hub's sends, and the receivers' reads, drop by the number of datagrams per
window, at up to ``coalesce_s`` more latency. Off by default (0: each datagram alone, at once).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field

import numpy as np

from .links import pack_datagrams

__all__ = ["AfterGo", "LinkFaults", "Partition", "RadioRouter", "RadioHub", "parse_bound", "resolve_bound",
           "in_window", "window_ok"]


@dataclass(frozen=True)
class AfterGo:
    """A time bound ``offset_s`` simulated seconds after the intruders set off (t_go_s)."""

    offset_s: float

    def __post_init__(self):
        if not (math.isfinite(self.offset_s) and self.offset_s >= 0):
            raise ValueError(f"a relative time bound must be >= 0 seconds (got +{self.offset_s!r})")

    def __str__(self) -> str:
        return f"+{self.offset_s:g}"


def parse_bound(value) -> "float | AfterGo":
    """A window bound from a number (absolute s) or a string: "12.5" absolute, "+15" after the go.

    >>> parse_bound("+15"), parse_bound(3), parse_bound("7")
    (AfterGo(offset_s=15.0), 3.0, 7.0)
    """
    if isinstance(value, AfterGo):
        return value
    if isinstance(value, bool):
        raise ValueError(f"a time bound must be a number or '+N' (got {value!r})")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        text = value.strip()
        try:
            if text.startswith("+"):
                return AfterGo(float(text[1:]))
            return float(text)
        except ValueError:
            pass
    raise ValueError(f"a time bound must be a number of simulated seconds or '+N' (N s after the intruders "
                     f"set off) (got {value!r})")


def resolve_bound(bound, go_s: float | None) -> float:
    """Absolute simulated seconds of a bound; an ``AfterGo`` before the go is known: +inf."""
    if isinstance(bound, AfterGo):
        return math.inf if go_s is None else go_s + bound.offset_s
    return float(bound)


def in_window(t_s: float, start, end, go_s: float | None = None) -> bool:
    """``start <= t_s < end`` with either bound possibly relative to the go (see ``resolve_bound``)."""
    return resolve_bound(start, go_s) <= t_s < resolve_bound(end, go_s)


def window_ok(start, end) -> bool:
    """False for a window that surely ends before it starts (bounds of the same kind only)."""
    if isinstance(start, AfterGo) and isinstance(end, AfterGo):
        return end.offset_s >= start.offset_s
    if not isinstance(start, AfterGo) and not isinstance(end, AfterGo):
        return float(end) >= float(start)
    return True


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one link, applied on each hop through it (simulated seconds).

    ``start_s``/``end_s`` bound the window in which the faults are active
    (default: always); either may be an ``AfterGo``.
    """

    loss: float = 0.0          # probability that a hop loses the datagram
    latency_s: float = 0.0     # fixed delay per hop
    jitter_s: float = 0.0      # extra delay per hop, uniform in [0, jitter_s]
    duplicate: float = 0.0     # probability that a downlink hop delivers twice
    start_s: "float | AfterGo" = 0.0
    end_s: "float | AfterGo" = math.inf

    def __post_init__(self):
        for name in ("loss", "duplicate"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"radio {name} must be a probability in [0, 1] (got {v!r})")
        for name in ("latency_s", "jitter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"radio {name} must be >= 0 seconds (got {v!r})")
        if not window_ok(self.start_s, self.end_s):
            raise ValueError(f"radio fault window ends ({self.end_s}) before it starts ({self.start_s})")

    def active(self, t_s: float, go_s: float | None = None) -> bool:
        return in_window(t_s, self.start_s, self.end_s, go_s)

    @property
    def is_clean(self) -> bool:
        return self.loss == 0 and self.latency_s == 0 and self.jitter_s == 0 and self.duplicate == 0


CLEAN = LinkFaults()


@dataclass(frozen=True)
class Partition:
    """During [start_s, end_s), links in different groups cannot hear each other.

    Links named in no group form one more group together. ``groups=[["b1"]]``
    isolates b1 from everyone else; ``[["b1", "b2"], ["b3"]]`` splits the team
    three ways (b1+b2, b3, and all the others).
    """

    groups: tuple[tuple[str, ...], ...]
    start_s: "float | AfterGo" = 0.0
    end_s: "float | AfterGo" = math.inf

    def __post_init__(self):
        object.__setattr__(self, "groups", tuple(tuple(g) for g in self.groups))
        seen: set[str] = set()
        for g in self.groups:
            for name in g:
                if name in seen:
                    raise ValueError(f"radio partition names link {name!r} in two groups")
                seen.add(name)
        if not window_ok(self.start_s, self.end_s):
            raise ValueError(f"radio partition window ends ({self.end_s}) before it starts ({self.start_s})")

    def _group(self, name: str) -> int:
        for i, g in enumerate(self.groups):
            if name in g:
                return i
        return -1

    def separates(self, a: str, b: str, t_s: float, go_s: float | None = None) -> bool:
        return in_window(t_s, self.start_s, self.end_s, go_s) and self._group(a) != self._group(b)


@dataclass
class LinkStats:
    received: int = 0          # datagrams that came in on this link
    delivered: int = 0         # datagrams handed to this link's peer
    lost_uplink: int = 0
    lost_downlink: int = 0
    partitioned: int = 0       # not delivered to this link because of a partition
    duplicated: int = 0
    no_peer: int = 0           # this link's peer address is not known yet

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class RadioRouter:
    """Decides, for one datagram from ``src`` at time ``t_s``, who gets it and when.

    Parameters
    ----------
    links : iterable of str
        Link names.
    faults : dict name -> LinkFaults
        Per-link faults; links not named use ``default``.
    default : LinkFaults
    partitions : sequence of Partition
    seed : int

    ``go_s`` (set by the world when the intruders set off) resolves window
    bounds given as ``AfterGo``.
    """

    links: list[str]
    faults: dict[str, LinkFaults] = field(default_factory=dict)
    default: LinkFaults = CLEAN
    partitions: tuple[Partition, ...] = ()
    seed: int = 0

    def __post_init__(self):
        self.links = list(self.links)
        unknown = sorted(set(self.faults) - set(self.links))
        if unknown:
            raise ValueError(f"radio faults name unknown links {unknown} (links: {', '.join(self.links)})")
        for p in self.partitions:
            bad = sorted({n for g in p.groups for n in g} - set(self.links))
            if bad:
                raise ValueError(f"radio partition names unknown links {bad} (links: {', '.join(self.links)})")
        self._rng = np.random.default_rng(self.seed)
        self.stats = {name: LinkStats() for name in self.links}
        self.go_s: float | None = None

    def add_link(self, name: str) -> None:
        if name not in self.stats:
            self.links.append(name)
            self.stats[name] = LinkStats()

    def _faults(self, name: str, t_s: float) -> LinkFaults:
        f = self.faults.get(name, self.default)
        return f if f.active(t_s, self.go_s) else CLEAN

    def _hop(self, f: LinkFaults) -> float | None:
        """Delay of one hop, or None if the hop loses the datagram."""
        if f.loss > 0 and self._rng.random() < f.loss:
            return None
        d = f.latency_s
        if f.jitter_s > 0:
            d += self._rng.uniform(0.0, f.jitter_s)
        return d

    def route(self, src: str, t_s: float, *, has_peer=lambda name: True) -> list[tuple[str, float]]:
        """[(destination, delay_s), ...] for a datagram that arrived on ``src`` at ``t_s``."""
        self.stats[src].received += 1
        if not self.partitions and not self.faults and self.default.is_clean:
            # a clean radio (no fault anywhere, so no random draw either): every peer at once. The same
            # answer and counts as the general path below, without its per-destination fault lookups
            # (a 50-boat team's every datagram goes to 51 links)
            out = []
            for dst in self.links:
                if dst == src:
                    continue
                if has_peer(dst):
                    out.append((dst, 0.0))
                else:
                    self.stats[dst].no_peer += 1
            return out
        up = self._hop(self._faults(src, t_s))
        out: list[tuple[str, float]] = []
        for dst in self.links:
            if dst == src:
                continue
            st = self.stats[dst]
            if any(p.separates(src, dst, t_s, self.go_s) for p in self.partitions):
                st.partitioned += 1
                continue
            if up is None:
                st.lost_uplink += 1
                continue
            if not has_peer(dst):
                st.no_peer += 1
                continue
            f = self._faults(dst, t_s)
            down = self._hop(f)
            if down is None:
                st.lost_downlink += 1
                continue
            out.append((dst, up + down))
            if f.duplicate > 0 and self._rng.random() < f.duplicate:
                st.duplicated += 1
                extra = self._hop(CLEAN if f.jitter_s == 0 else LinkFaults(jitter_s=f.jitter_s))
                out.append((dst, up + down + (extra or 0.0)))
        return out

    def summary(self) -> dict[str, dict[str, int]]:
        return {name: st.as_dict() for name, st in self.stats.items()}


class _LinkProtocol(asyncio.DatagramProtocol):
    def __init__(self, hub: "RadioHub", name: str):
        self.hub, self.name = hub, name
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def error_received(self, exc):
        pass

    def datagram_received(self, data, addr):
        if self.hub.fixed_peers.get(self.name) is None:
            self.hub.peers[self.name] = addr
        self.hub.submit(self.name, data)


class RadioHub:
    """The radio on the world's event loop.

    Parameters
    ----------
    router : RadioRouter
    clock : object with ``now_s()`` and ``wall_delay_s(sim_s)``
    host : str
        Address the link ports bind to (loopback).

    coalesce_s : float
        Wall seconds during which datagrams for one UDP link are gathered into one (0: off; see the
        module docstring). May be set before the first datagram.

    ``await open_link(name, port)`` binds a UDP port for a link whose peer
    is learnt from the last datagram received (a daemon's ``udpout``);
    ``await open_link(name, 0, peer=(host, port))`` binds an ephemeral port
    that always sends to ``peer`` (a ground station listening with
    ``udpin``); ``attach(name, callback)`` adds an in-process link
    (``callback(data)`` receives, ``submit(name, data)`` sends).
    """

    def __init__(self, router: RadioRouter, clock, *, host: str = "127.0.0.1", coalesce_s: float = 0.0):
        if not (math.isfinite(coalesce_s) and coalesce_s >= 0):
            raise ValueError(f"radio coalesce_s must be >= 0 wall seconds (got {coalesce_s!r})")
        self.router = router
        self.clock = clock
        self.host = host
        self.coalesce_s = float(coalesce_s)
        self._pending: dict[str, list[bytes]] = {}      # coalescing: datagrams waiting per link
        self._flush_handle: asyncio.TimerHandle | None = None
        self.sends = 0                                  # datagrams actually sent (after coalescing)
        self.peers: dict[str, tuple] = {}
        self.fixed_peers: dict[str, tuple | None] = {}
        self._protocols: dict[str, _LinkProtocol] = {}
        self._callbacks: dict[str, object] = {}
        self._timers: dict[int, asyncio.TimerHandle] = {}
        self._next_key = 0
        self._closed = False

    async def open_link(self, name: str, port: int, *, peer: tuple | None = None) -> int:
        loop = asyncio.get_running_loop()
        transport, proto = await loop.create_datagram_endpoint(
            lambda: _LinkProtocol(self, name), local_addr=(self.host, port))
        self.router.add_link(name)
        self._protocols[name] = proto
        self.fixed_peers[name] = peer
        if peer is not None:
            self.peers[name] = peer
        return transport.get_extra_info("sockname")[1]

    def attach(self, name: str, callback) -> None:
        self.router.add_link(name)
        self._callbacks[name] = callback

    def port_of(self, name: str) -> int:
        return self._protocols[name].transport.get_extra_info("sockname")[1]

    def _has_peer(self, name: str) -> bool:
        return name in self._callbacks or name in self.peers

    def submit(self, src: str, data: bytes) -> None:
        """A datagram arrived on link ``src``: route it."""
        if self._closed:
            return
        loop = asyncio.get_running_loop()
        for dst, delay_s in self.router.route(src, self.clock.now_s(), has_peer=self._has_peer):
            if delay_s <= 0:
                self._deliver(dst, data)
            else:
                key = self._next_key
                self._next_key += 1
                self._timers[key] = loop.call_later(self.clock.wall_delay_s(delay_s), self._fire, key, dst, data)

    def _fire(self, key: int, dst: str, data: bytes) -> None:
        self._timers.pop(key, None)
        self._deliver(dst, data)

    def _deliver(self, dst: str, data: bytes) -> None:
        if self._closed:
            return
        cb = self._callbacks.get(dst)
        if cb is not None:
            self.router.stats[dst].delivered += 1
            cb(data)
            return
        proto = self._protocols.get(dst)
        peer = self.peers.get(dst)
        if proto is None or proto.transport is None or peer is None:
            return
        self.router.stats[dst].delivered += 1
        if self.coalesce_s <= 0:
            proto.transport.sendto(data, peer)
            self.sends += 1
            return
        self._pending.setdefault(dst, []).append(data)
        if self._flush_handle is None:
            self._flush_handle = asyncio.get_running_loop().call_later(self.coalesce_s, self._flush)

    def _flush(self) -> None:
        """Send what each UDP link gathered (coalescing), in arrival order."""
        self._flush_handle = None
        pending, self._pending = self._pending, {}
        if self._closed:
            return
        for dst, datas in pending.items():
            proto, peer = self._protocols.get(dst), self.peers.get(dst)
            if proto is None or proto.transport is None or peer is None:
                continue
            for group in pack_datagrams(datas):
                proto.transport.sendto(group[0] if len(group) == 1 else b"".join(group), peer)
                self.sends += 1

    def close(self) -> None:
        self._closed = True
        if self._flush_handle is not None:
            self._flush_handle.cancel()
            self._flush_handle = None
        self._pending.clear()
        for h in self._timers.values():
            h.cancel()
        self._timers.clear()
        for proto in self._protocols.values():
            if proto.transport is not None:
                proto.transport.close()
