"""The daemon's event loop against an in-process fake autopilot over loopback UDP.

Each test runs one daemon (mav_bridge.daemon.app.Daemon) in this process's
event loop with a fake autopilot (tests/daemon_fake.py) and a UDP sink as the
team radio, on free ports, at a clock scale of 4 (every rate and timeout 4x
faster). Assertions are on outcomes (what was sent, in which state), never on
wall-clock durations.
"""

import asyncio
import dataclasses
import os
import pathlib
import pty
import socket

import pytest

from daemon_fake import GUIDED, HOLD, Capture, FakeAutopilot
from mav_bridge.config import load_team
from mav_bridge.daemon.app import (POSITION_MASK, VELOCITY_MASK, Clock, Daemon, decision_config, make_link,
                                  settings_from_team)
from mav_bridge.daemon.links import MavLink, mavlink2, parse_connection

SITE = pathlib.Path(__file__).resolve().parent.parent / "configs" / "sydney-heads" / "team.toml"
SCALE = 4.0


@pytest.fixture(scope="module")
def team():
    return load_team(SITE)


_OPEN: list = []


def _run(coro):
    """Run a test body; whatever happens, stop its daemons and close its sockets."""
    async def guarded():
        try:
            return await coro
        finally:
            for d, ap, hub, task in _OPEN:
                if not task.done():
                    d.stop()
                    try:
                        await asyncio.wait_for(task, 10)
                    except Exception:  # noqa: BLE001 - cleanup after a failure
                        pass
                ap.close()
                hub.close()
            _OPEN.clear()
    return asyncio.run(asyncio.wait_for(guarded(), timeout=60))


async def _sleep_sim(dt):
    await asyncio.sleep(dt / SCALE)


async def _until(cond, sim_timeout_s=10.0):
    """Wait (bounded) until cond() is true; return whether it became true."""
    for _ in range(int(sim_timeout_s / 0.05)):
        if cond():
            return True
        await _sleep_sim(0.05)
    return cond()


async def _start(team, *, auto=True, flavour="ardupilot", key=None, ap_kw=None, **fake_kw):
    b1 = team.boats[0]
    lon, lat = team.site.static_barrier_lonlat(1)[0]
    ap = FakeAutopilot(b1.sysid, float(lon), float(lat), flavour=flavour, key=key, scale=SCALE, **(ap_kw or {}))
    ap_port = await ap.start()
    hub = Capture(key=key)
    hub_port = await hub.start()
    s = settings_from_team(team, b1)
    s = dataclasses.replace(s, autopilot=f"udpout:127.0.0.1:{ap_port}", team_link=f"udpout:127.0.0.1:{hub_port}",
                            engage_auto=auto, flavour=flavour, signing_key=key)
    d = Daemon(s, decision_config(team, dataclasses.replace(b1, flavour=flavour)), clock=Clock(SCALE),
               make_link=make_link, **fake_kw)
    task = asyncio.ensure_future(d.run(install_signals=False))
    _OPEN.append((d, ap, hub, task))
    return d, ap, hub, task


async def _stop(d, ap, hub, task):
    d.stop()
    rc = await asyncio.wait_for(task, 10)
    await asyncio.sleep(0.1)          # let the fake read the last datagrams
    ap.close()
    hub.close()
    return rc


def _types(msgs):
    return [m.get_type() for m in msgs]


def test_auto_engage_ardupilot_streams_velocity_setpoints(team):
    """engage = auto: the daemon switches to GUIDED and arms by itself, then streams velocity-only
    SET_POSITION_TARGET_GLOBAL_INT (frame 5, mask 0x0DC7) or position holds; it publishes its
    position on the team link and heartbeats as a companion computer."""
    async def body():
        d, ap, hub, task = await _start(team, auto=True)
        assert await _until(lambda: len(ap.setpoints) >= 20)
        assert ap.guided and ap.armed
        assert [c.command for _, c in ap.commands[:2]] == [176, 400]
        hbs = [m for _, m in ap.received if m.get_type() == "HEARTBEAT"]
        assert hbs and all(m.get_srcComponent() == 191 and m.type == 18 for m in hbs)
        for _, m in ap.setpoints:
            assert m.coordinate_frame == 5 and m.type_mask in (VELOCITY_MASK, POSITION_MASK)
            assert m.target_system == ap.sysid and m.target_component == 1
        pos = [m for m in hub.messages if m.get_type() == "GLOBAL_POSITION_INT"]
        assert pos and all(m.get_srcSystem() == ap.sysid for m in pos)
        st = [m.text for m in hub.messages if m.get_type() == "STATUSTEXT"]
        assert any("engaged" in t for t in st)
        nvf = {m.name for m in hub.messages if m.get_type() == "NAMED_VALUE_FLOAT"}
        assert {"margin", "s_m", "rank"} <= nvf
        # the MMSI goes out only as an integer: a float32 cannot hold 9 digits (503000001 -> 503000000.0)
        assert "target" not in nvf
        assert "target_id" in {m.name for m in hub.messages if m.get_type() == "NAMED_VALUE_INT"}
        rc = await _stop(d, ap, hub, task)
        assert rc == 0
        # shutdown: the boat is held (position target) and, engaged by itself, switched to HOLD
        assert ap.setpoints[-1][1].type_mask == POSITION_MASK
        assert ap.custom_mode == HOLD
    _run(body())


def test_manual_waits_for_operator_then_override_stops_within_a_period(team):
    """engage = manual: no arm or mode command ever; the operator engages; a mode switch by the
    operator stops the stream at once (no setpoint accepted after the next period), STATUSTEXT
    says so, and the daemon does not switch back by itself."""
    async def body():
        d, ap, hub, task = await _start(team, auto=False)
        await _sleep_sim(3.0)
        assert ap.commands == [] or all(c.command == 511 for _, c in ap.commands)
        assert not [m for _, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
        ap.armed = True
        ap.operator_mode(GUIDED)
        assert await _until(lambda: len(ap.setpoints) >= 10)
        ap.operator_mode(HOLD)
        t_switch = ap.now()
        await _sleep_sim(3.0)
        late = [t for t, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
                and t > t_switch + 0.1 + 0.05]
        assert late == []
        assert d.engagement.state == "override"
        assert any("override" in m.text for m in hub.messages if m.get_type() == "STATUSTEXT")
        assert ap.custom_mode == HOLD and all(c.command == 511 for _, c in ap.commands)
        # the operator puts it back in GUIDED: the daemon engages again
        ap.operator_mode(GUIDED)
        n = len(ap.setpoints)
        assert await _until(lambda: len(ap.setpoints) > n + 5)
        assert await _stop(d, ap, hub, task) == 0
        assert ap.custom_mode == GUIDED         # it did not engage by itself: no HOLD on exit
    _run(body())


def test_own_position_stale_sends_nothing_then_recovers(team):
    async def body():
        d, ap, hub, task = await _start(team, auto=True)
        assert await _until(lambda: len(ap.setpoints) >= 10)
        ap.send_position = False
        t_cut = ap.now()
        await _sleep_sim(5.0)
        sent = [t for t, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" and t > t_cut + 1.3]
        assert sent == []
        assert d.stats.suppressed_stale > 0
        assert any("stale" in m.text for m in hub.messages if m.get_type() == "STATUSTEXT")
        # and it asked the autopilot for the position stream (SET_MESSAGE_INTERVAL 33)
        assert any(c.command == 511 and int(c.param1) == 33 for t, c in ap.commands if t > t_cut)
        ap.send_position = True
        n = len(ap.setpoints)
        assert await _until(lambda: len(ap.setpoints) > n + 5)
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_a_stalled_loop_is_a_missed_period_beyond_tolerance_and_a_stale_silence_is_not(team, caplog):
    """[team] setpoint_gap_tolerance_s (0.5 s): the event loop blocked for 2 s simulated leaves a gap
    in the setpoint stream that the daemon counts and logs as a WARNING (event=setpoint_gap). The
    silence it keeps on purpose while its own position is stale (5 s here) is the safe state, not
    a gap: the stream's longest gap stays far below it."""
    import logging
    import time

    async def body():
        d, ap, hub, task = await _start(team, auto=True)
        assert d.s.setpoint_gap_tolerance_s == 0.5
        assert await _until(lambda: len(ap.setpoints) >= 10)
        ap.send_position = False
        await _sleep_sim(5.0)
        ap.send_position = True
        n = len(ap.setpoints)
        assert await _until(lambda: len(ap.setpoints) > n + 10)
        assert d.stats.setpoint_gap_max_s < 3.0          # the 5 s of stale silence ended the run
        before = d.stats.setpoint_gaps_over_tolerance
        with caplog.at_level(logging.WARNING, logger="mav_bridge"):
            asyncio.get_running_loop().call_soon(time.sleep, 2.0 / SCALE)   # the loop stalls 2 s simulated
            n = len(ap.setpoints)
            assert await _until(lambda: len(ap.setpoints) > n + 10)
        assert d.stats.setpoint_gaps_over_tolerance >= before + 1
        assert d.stats.setpoint_gap_max_s >= 1.9
        assert any(getattr(r, "fields", {}).get("event") == "setpoint_gap" for r in caplog.records)
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_a_slow_position_stream_is_asked_for_10_hz(team):
    """An autopilot that sends GLOBAL_POSITION_INT at 2 Hz (ArduPilot's SRn_POSITION defaults are a
    few Hz) is asked for 10 Hz with SET_MESSAGE_INTERVAL; the fake then obeys."""
    async def body():
        d, ap, hub, task = await _start(team, auto=True, ap_kw={"pos_period_s": 0.5})
        assert await _until(lambda: any(c.command == 511 and int(c.param1) == 33 for _, c in ap.commands), 10.0)
        assert await _until(lambda: ap.pos_period_s == pytest.approx(0.1), 2.0)
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_garbage_bytes_do_not_stop_the_setpoint_stream(team):
    """A bad byte stream on the autopilot link is counted and ignored; setpoints keep flowing."""
    async def body():
        d, ap, hub, task = await _start(team, auto=True)
        assert await _until(lambda: len(ap.setpoints) >= 5)
        rng = __import__("random").Random(7)
        good = ap.mav.heartbeat_encode(11, 3, 129, 15, 4).pack(ap.mav)
        for i in range(200):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if i % 3 == 0:
                junk = b"\xfd" + junk                        # looks like a v2 header
            if i % 5 == 0:
                junk = good[: rng.randrange(1, len(good))] + junk   # a truncated real packet
            ap.transport.sendto(junk, ap.peer)
            if i % 20 == 0:
                await asyncio.sleep(0)
        n = len(ap.setpoints)
        assert await _until(lambda: len(ap.setpoints) > n + 10), (d.engagement.state, d.state, d.stats.summary())
        assert d.ap.parse_errors > 0
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_px4_streams_first_then_switches_to_offboard(team):
    """PX4 refuses OFFBOARD without a setpoint stream: the daemon streams, then asks."""
    async def body():
        d, ap, hub, task = await _start(team, auto=True, flavour="px4", ap_kw={"custom_mode": 0x3040000})
        assert await _until(lambda: ap.guided and len(ap.setpoints) >= 10)
        t_mode = [t for t, c in ap.commands if c.command == 176][0]
        first_sp = [t for t, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"][0]
        assert first_sp < t_mode
        assert all(m.type_mask == VELOCITY_MASK for _, m in ap.setpoints)    # PX4 holds on zero velocity
        assert await _stop(d, ap, hub, task) == 0
        assert ap.custom_mode == 0x3040000      # AUTO.LOITER (Hold) after engaging by itself
    _run(body())


def test_px4_manual_streams_proof_of_life_so_the_operator_can_engage(team):
    """PX4, engage = manual: zero-velocity setpoints while waiting (PX4 refuses OFFBOARD without a
    stream); no arm or mode command; the operator's OFFBOARD is accepted and guidance starts."""
    async def body():
        d, ap, hub, task = await _start(team, auto=False, flavour="px4", ap_kw={"custom_mode": 0x3040000})
        assert await _until(lambda: d.stats.proof_of_life_sent >= 15)
        sent = [m for _, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
        assert sent and all(m.vx == 0.0 and m.vy == 0.0 and m.type_mask == VELOCITY_MASK for m in sent)
        assert ap.setpoints == []                               # not armed / not OFFBOARD: not obeyed
        ap.armed = True
        assert ap.operator_mode(6 << 16)                        # refused without a stream
        assert await _until(lambda: len(ap.setpoints) >= 10)
        assert d.engagement.state == "engaged"
        assert all(c.command == 511 for _, c in ap.commands)
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_dry_run_sends_no_setpoint_and_no_command(team):
    async def body():
        d, ap, hub, task = await _start(team, auto=True, dry_run=True)
        ap.armed = True
        ap.operator_mode(GUIDED)
        await _sleep_sim(3.0)
        assert not [m for _, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]
        # only stream-rate requests (SET_MESSAGE_INTERVAL), never arm or mode
        assert all(m.command == 511 for _, m in ap.commands)
        assert d.last_command.kind in ("velocity", "position")
        assert d.engagement.state == "engaged"
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_signed_links_accept_the_daemon_and_refuse_forgeries(team):
    """MAVLink 2 signing: the fake autopilot (keyed) accepts the daemon's signed setpoints and refuses
    an unsigned one forged with the same content and ids; the daemon refuses unsigned input."""
    key = bytes(range(32))

    async def body():
        d, ap, hub, task = await _start(team, auto=True, key=key)
        assert await _until(lambda: len(ap.setpoints) >= 10)
        forger = mavlink2.MAVLink(None, srcSystem=ap.sysid, srcComponent=191)
        n_before, rej = len(ap.setpoints), ap.rejected
        forged = forger.set_position_target_global_int_encode(0, ap.sysid, 1, 5, VELOCITY_MASK, 0, 0, 0,
                                                              -9.0, 0.0, 0, 0, 0, 0, 0, 0).pack(forger)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for _ in range(20):
                sock.sendto(forged, ap.transport.get_extra_info("sockname"))
        await _sleep_sim(0.5)
        assert ap.rejected >= rej + 20
        assert all(m.vx != -9.0 for _, m in ap.setpoints[n_before:])
        assert len(ap.setpoints) > n_before                   # the signed stream goes on
        # unsigned packets to the daemon are refused too
        unsigned = mavlink2.MAVLink(None, srcSystem=ap.sysid, srcComponent=1)
        errs = d.ap.parse_errors
        ap.transport.sendto(unsigned.heartbeat_encode(11, 3, 0, 4, 4).pack(unsigned), ap.peer)
        await _sleep_sim(0.5)
        assert d.ap.parse_errors > errs and d.engagement.state == "engaged"
        assert await _stop(d, ap, hub, task) == 0
    _run(body())


def test_serial_link_over_a_pty():
    """The serial transport (pyserial) reads and writes MAVLink through a pseudo-terminal."""
    async def body():
        master, slave = os.openpty()
        got = []
        link = MavLink(parse_connection(f"{os.ttyname(slave)},115200"), 7, 191, name="serial",
                       on_message=lambda m, _l: got.append(m))
        await link.open()
        peer = mavlink2.MAVLink(None, 7, 1)
        os.write(master, peer.heartbeat_encode(11, 3, 0, 15, 4).pack(peer) + b"\x00\x01garbage")
        for _ in range(100):
            if got:
                break
            await asyncio.sleep(0.01)
        assert got and got[0].get_type() == "HEARTBEAT" and got[0].custom_mode == 15
        link.send(link.mav.statustext_encode(6, b"hello"))
        await asyncio.sleep(0.05)
        data = os.read(master, 1024)
        msgs = peer.parse_buffer(data)
        assert msgs and msgs[0].get_type() == "STATUSTEXT" and msgs[0].text == "hello"
        link.close()
        os.close(master)
        os.close(slave)
    tty_ok = hasattr(pty, "openpty")
    assert tty_ok
    asyncio.run(asyncio.wait_for(body(), 20))


def test_a_truncated_datagram_cannot_swallow_the_next_one():
    """UDP holds whole packets: the parser restarts at every datagram, so a forged v2 header that
    announces 255 bytes does not eat the following good packets (they would be lost otherwise)."""
    link = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191)
    peer = mavlink2.MAVLink(None, 1, 1)
    good = peer.heartbeat_encode(11, 3, 129, 15, 4).pack(peer)
    assert link.feed(b"\xfd\xff\x00\x00\x00", datagram=True) == []
    got = link.feed(good, datagram=True)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert link.parse_errors >= 1
    # as a byte stream (serial, TCP) the same bytes are one stream and the header does swallow it
    stream = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191)
    stream.feed(b"\xfd\xff\x00\x00\x00")
    assert stream.feed(good) == []


def test_tcp_link_reconnects_when_the_peer_comes_back():
    """tcp:HOST:PORT connects, exchanges MAVLink, and reconnects after the server went away."""
    async def body():
        got_server, got_client = [], []
        peer = mavlink2.MAVLink(None, 7, 1)

        async def handle(reader, writer):
            writer.write(peer.heartbeat_encode(11, 3, 0, 15, 4).pack(peer))
            await writer.drain()
            data = await reader.read(1024)
            got_server.extend(peer.parse_buffer(data) or [])
            writer.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = MavLink(parse_connection(f"tcp:127.0.0.1:{port}"), 7, 191, name="tcp", retry_s=0.1,
                       on_message=lambda m, _l: got_client.append(m))
        await link.open()
        for _ in range(100):
            if got_client:
                break
            await asyncio.sleep(0.02)
        link.send(link.mav.statustext_encode(6, b"over tcp"))
        for _ in range(100):
            if got_server:
                break
            await asyncio.sleep(0.02)
        assert got_client[0].get_type() == "HEARTBEAT"
        assert got_server and got_server[0].text == "over tcp"
        # the server closed the connection: writes are dropped (counted), then the link reconnects
        n = len(got_client)
        for _ in range(100):
            if len(got_client) > n:
                break
            await asyncio.sleep(0.05)
        assert len(got_client) > n, "no reconnection"
        link.close()
        server.close()
        await server.wait_closed()
    asyncio.run(asyncio.wait_for(body(), 30))


def test_a_forged_far_future_timestamp_does_not_lock_out_the_signed_stream():
    """The signature is checked before the stream's timestamp moves (MAVLink signing spec): a packet
    with a bad signature and timestamp 2^48 - 1 is refused and the genuine stream goes on. With
    pymavlink's own check the forged timestamp was recorded first and every genuine packet after it
    was refused as old. Replays stay refused."""
    key = bytes(range(32))
    got = []
    rx = MavLink(parse_connection("udpout:127.0.0.1:9"), 1, 191, on_message=lambda m, _l: got.append(m))
    rx.setup_signing(key, link_id=0)
    tx = mavlink2.MAVLink(None, 1, 1)
    tx.signing.secret_key, tx.signing.sign_outgoing = key, True
    tx.signing.timestamp = __import__("mav_bridge.daemon.links", fromlist=["x"]).signing_timestamp()

    def pkt():
        return bytes(tx.global_position_int_encode(0, -338300000, 1513000000, 0, 0, 0, 0, 0, 0).pack(tx))

    first = pkt()
    rx.feed(first, datagram=True)
    assert len(got) == 1
    forged = bytearray(pkt())
    forged[-12:-6] = ((1 << 48) - 1).to_bytes(6, "little")       # same stream, far future, signature now wrong
    rx.feed(bytes(forged), datagram=True)
    assert len(got) == 1 and rx.parse_errors == 1
    rx.feed(pkt(), datagram=True)
    assert len(got) == 2                                          # not locked out
    rx.feed(first, datagram=True)                                 # a replay is still refused
    assert len(got) == 2 and rx.parse_errors == 2
    unsigned = mavlink2.MAVLink(None, 1, 1)
    rx.feed(bytes(unsigned.heartbeat_encode(11, 3, 0, 15, 4).pack(unsigned)), datagram=True)
    assert len(got) == 2 and rx.parse_errors == 3


def test_own_fixes_later_than_their_stamps_are_reported_not_acted_on(team):
    """The autopilot's stamps fall behind the daemon's clock by 0.5 s per second, to 2.5 s. That is
    a queue on the link, or an autopilot clock slower than the daemon's (SITL below real time): the
    stamps alone cannot tell, so the daemon keeps commanding on the arrival time and says what it
    measured (STATUSTEXT, own_fix_delay_max_s); a 0.95x SITL must not go stale for good."""
    async def body():
        d, ap, hub, task = await _start(team, auto=True)
        assert await _until(lambda: len(ap.setpoints) >= 10)
        while ap.pos_stamp_lag_s < 2.5:          # the stamps fall behind by 0.5 s per second
            await _sleep_sim(0.1)
            ap.pos_stamp_lag_s += 0.05
        t_late = ap.now()
        await _sleep_sim(1.5)
        sent = [t for t, m in ap.received if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" and t > t_late]
        assert len(sent) >= 10, "the daemon stopped commanding on fixes that keep arriving"
        assert d.stats.suppressed_stale == 0
        assert d.stats.own_fix_delay_max_s >= 2.0
        texts = [m.text for m in hub.messages if m.get_type() == "STATUSTEXT"]
        assert any("late by stamp" in t for t in texts) and not any("stale" in t for t in texts)
        assert d.stats.summary()["own_fix_delay_max_s"] >= 2.0
        assert await _stop(d, ap, hub, task) == 0
    _run(body())
