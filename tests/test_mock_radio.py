"""The mock radio: loss, latency, jitter, duplication and partitions, as configured (seeded)."""

import asyncio
import math
import socket
import struct
import time

import numpy as np
import pytest

from sitl_mock.clock import SimClock
from sitl_mock.radio import LinkFaults, Partition, RadioHub, RadioRouter

N = 2000


def test_router_loss_latency_duplication_statistics():
    """2,000 datagrams a->b: the loss fraction, delay range and mean, and duplicates match the faults."""
    f = LinkFaults(loss=0.2, latency_s=0.05, jitter_s=0.02, duplicate=0.1)
    r = RadioRouter(["a", "b", "c"], faults={"a": LinkFaults(loss=0.2, latency_s=0.05, jitter_s=0.02),
                                             "b": LinkFaults(duplicate=0.1)}, seed=3)
    to_b = [d for i in range(N) for dst, d in r.route("a", i * 0.01) if dst == "b"]
    st = r.stats["b"]
    delivered_once = N - st.lost_uplink
    # loss ~ Binomial(N, 0.2): 4.5 sigma tolerance
    sigma = math.sqrt(N * 0.2 * 0.8)
    assert abs(st.lost_uplink - 0.2 * N) < 4.5 * sigma
    assert len(to_b) == delivered_once + st.duplicated
    assert abs(st.duplicated - 0.1 * delivered_once) < 4.5 * math.sqrt(delivered_once * 0.09)
    d = np.array(to_b)
    assert d.min() >= 0.05 and d.max() <= 0.07 + 1e-12
    assert d.mean() == pytest.approx(0.06, abs=0.002)           # U(0, 0.02): mean 0.01, sd of mean ~1.3e-4
    # c gets the same uplink losses (one hop in), no downlink faults
    assert r.stats["c"].lost_uplink == st.lost_uplink and r.stats["c"].duplicated == 0
    assert f.active(0.0)


def test_router_same_seed_same_decisions():
    def run(seed):
        r = RadioRouter(["a", "b"], default=LinkFaults(loss=0.3, jitter_s=0.1), seed=seed)
        return [tuple(r.route("a", t)) for t in range(500)]
    assert run(1) == run(1) and run(1) != run(2)


def test_partition_isolates_exactly_the_named_links_during_its_window():
    links = ["b1", "b2", "b3", "b4", "intruder"]
    r = RadioRouter(links, partitions=(Partition([["b1", "b2"], ["b3"]], 10.0, 20.0),), seed=0)
    heard = {t: {src: sorted(dst for dst, _ in r.route(src, t)) for src in links} for t in (5.0, 15.0, 25.0)}
    everyone = {src: sorted(set(links) - {src}) for src in links}
    assert heard[5.0] == everyone and heard[25.0] == everyone
    assert heard[15.0] == {"b1": ["b2"], "b2": ["b1"], "b3": [], "b4": ["intruder"], "intruder": ["b4"]}


def test_fault_window_and_validation():
    r = RadioRouter(["a", "b"], faults={"a": LinkFaults(loss=1.0, start_s=1.0, end_s=2.0)})
    assert r.route("a", 0.5) and not r.route("a", 1.5) and r.route("a", 2.0)
    with pytest.raises(ValueError, match="unknown links"):
        RadioRouter(["a"], faults={"zz": LinkFaults()})
    with pytest.raises(ValueError, match="probability"):
        LinkFaults(loss=1.5)
    with pytest.raises(ValueError, match="two groups"):
        Partition([["a"], ["a", "b"]])


def _free_udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def test_hub_over_udp_loss_and_latency_statistics():
    """Real sockets: 2,000 datagrams from link a's daemon reach link b's daemon with the configured
    loss and at least the configured latency (scheduling only adds delay)."""
    loss, lat, jit = 0.25, 0.03, 0.02
    result = {}

    async def main():
        clock = SimClock(1.0)
        router = RadioRouter(["a", "b"], faults={"a": LinkFaults(loss=loss, latency_s=lat, jitter_s=jit)}, seed=9)
        hub = RadioHub(router, clock)
        pa = await hub.open_link("a", 0)
        pb = await hub.open_link("b", 0)
        sa, sb = _free_udp(), _free_udp()
        try:
            sb.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        sa.setblocking(False)
        sb.setblocking(False)
        loop = asyncio.get_running_loop()
        got = {}

        def on_b():
            while True:
                try:
                    data, _ = sb.recvfrom(64)
                except BlockingIOError:
                    return
                i, t_sent = struct.unpack("<Id", data)
                got[i] = time.monotonic() - t_sent
        loop.add_reader(sb.fileno(), on_b)

        async def ticker():
            while True:
                clock.tick()
                await asyncio.sleep(0.002)
        tick = asyncio.create_task(ticker())
        try:
            sb.sendto(b"hello", ("127.0.0.1", pb))          # b's daemon announces itself
            await asyncio.sleep(0.05)
            for i in range(N):
                sa.sendto(struct.pack("<Id", i, time.monotonic()), ("127.0.0.1", pa))
                if i % 10 == 9:
                    await asyncio.sleep(0.004)
            t_end = time.monotonic() + 10
            while time.monotonic() < t_end and router.stats["b"].delivered + router.stats["b"].lost_uplink < N:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.2)
        finally:
            tick.cancel()
            loop.remove_reader(sb.fileno())
            hub.close()
            sa.close()
            sb.close()
        result.update(got=got, stats=router.summary())

    asyncio.run(main())
    got, st = result["got"], result["stats"]
    received = st["a"]["received"]          # what reached the hub (a starved loop may let loopback drop some)
    assert received >= 0.9 * N
    n_lost = received - len(got)
    sigma = math.sqrt(received * loss * (1 - loss))
    print(f"lost {n_lost}/{received} (configured {loss:.0%}), latency min {min(got.values()) * 1e3:.1f} ms "
          f"median {np.median(list(got.values())) * 1e3:.1f} ms (configured {lat * 1e3:.0f} + U(0, {jit * 1e3:.0f}) ms)")
    assert n_lost == st["b"]["lost_uplink"], "every datagram the radio let through arrived"
    assert abs(n_lost - loss * received) < 4.5 * sigma
    d = np.array(list(got.values()))
    assert d.min() >= lat - 0.002
    assert lat + jit / 2 - 0.003 <= np.median(d) <= lat + jit / 2 + 0.1   # the loop only adds delay


def test_hub_partition_over_udp():
    """b1 isolated from 10 s to 20 s (simulated at 10x): b2 hears b3 throughout, b1 hears nobody during."""
    from sitl_mock.clock import ManualClock
    heard = {"b1": [], "b2": [], "b3": []}

    async def main():
        clock = ManualClock()
        router = RadioRouter(["b1", "b2", "b3"], partitions=(Partition([["b1"]], 10.0, 20.0),))
        hub = RadioHub(router, clock)
        ports = {n: await hub.open_link(n, 0) for n in heard}
        socks = {n: _free_udp() for n in heard}
        try:
            for n, s in socks.items():
                s.settimeout(0.05)
                s.sendto(b"hi", ("127.0.0.1", ports[n]))
            await asyncio.sleep(0.05)
            for n, s in socks.items():          # drain the hellos
                try:
                    while True:
                        s.recvfrom(64)
                except socket.timeout:
                    pass
            for t in (5.0, 15.0, 25.0):
                clock.advance(t - clock.now_s())
                for n, s in socks.items():
                    s.sendto(f"{n}@{t}".encode(), ("127.0.0.1", ports[n]))
                await asyncio.sleep(0.05)
                for n, s in socks.items():
                    try:
                        while True:
                            heard[n].append(s.recvfrom(64)[0].decode())
                    except socket.timeout:
                        pass
        finally:
            hub.close()
            for s in socks.values():
                s.close()

    asyncio.run(main())
    assert sorted(heard["b1"]) == ["b2@25.0", "b2@5.0", "b3@25.0", "b3@5.0"]
    assert sorted(heard["b2"]) == ["b1@25.0", "b1@5.0", "b3@15.0", "b3@25.0", "b3@5.0"]
    assert sorted(heard["b3"]) == ["b1@25.0", "b1@5.0", "b2@15.0", "b2@25.0", "b2@5.0"]
