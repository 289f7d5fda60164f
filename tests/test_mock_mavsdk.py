"""MAVSDK (native 4.x) against the mock's PX4 flavour, the client in its own process.

The client connects out (``udpout://``, supported by MAVSDK 4.1) to the
mock's listening autopilot port. The test drives it step by step through its
stdin/stdout and judges the boat by the mock's TRUE state.
"""

import json
import math
import subprocess
import sys
import textwrap
import time

import pytest

from sitl_mock.harness import BackgroundWorld
from sitl_mock.world import BoatSpec, WorldConfig
from waiting import wait_for as _wait

SPEEDUP = 2.0

CLIENT = textwrap.dedent("""
    import asyncio, json, sys
    from mavsdk.asyncio import Mavsdk, Configuration, ComponentType
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw

    def say(**kw):
        sys.stdout.write(json.dumps(kw) + "\\n"); sys.stdout.flush()

    async def main(port):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=20)
        if system is None:
            say(step="no_autopilot"); return
        say(step="autopilot", sysid=await system.get_system_id())
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        positions = tel.subscribe_position()
        try:
            pos = await positions.__anext__()
            while pos.latitude_deg == 0.0 and pos.longitude_deg == 0.0:     # ArduPilot before its fix
                pos = await positions.__anext__()
        finally:
            await positions.aclose()
        say(step="position", lat=pos.latitude_deg, lon=pos.longitude_deg)
        loop = asyncio.get_running_loop()
        while True:
            line = (await loop.run_in_executor(None, sys.stdin.readline)).strip()
            try:
                if line == "arm":
                    await act.arm()
                elif line == "go":
                    await off.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
                    await off.start()
                elif line == "back":
                    await off.set_velocity_ned(VelocityNedYaw(-2.0, 0.0, 0.0, 0.0))
                    await off.start()
                elif line == "stop":
                    await off.stop()
                elif line in ("", "quit"):
                    return
                say(step=line, ok=True)
            except Exception as exc:
                say(step=line, ok=False, error=f"{type(exc).__name__}: {exc}")

    asyncio.run(main(int(sys.argv[1])))
""")


class Client:
    def __init__(self, script, port):
        self.p = subprocess.Popen([sys.executable, str(script), str(port)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    def expect(self, step, timeout_s=30):
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(self.p.stdout, selectors.EVENT_READ)
        t_end = time.monotonic() + timeout_s
        try:
            while time.monotonic() < t_end:
                if not sel.select(timeout=0.2):
                    continue
                line = self.p.stdout.readline()
                if not line:
                    raise AssertionError(f"MAVSDK client exited (code {self.p.poll()}) before {step!r}")
                rec = json.loads(line)
                if rec["step"] == step:
                    return rec
                if rec["step"] == "no_autopilot":
                    raise AssertionError("MAVSDK found no autopilot")
        finally:
            sel.close()
        raise AssertionError(f"MAVSDK client: no {step!r} within {timeout_s} s")

    def do(self, step, timeout_s=30):
        self.p.stdin.write(step + "\n")
        self.p.stdin.flush()
        rec = self.expect(step, timeout_s)
        assert rec["ok"], rec
        return rec

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
        self.p.wait(10)
        for f in (self.p.stdin, self.p.stdout):
            try:
                f.close()
            except OSError:
                pass




def _true(bw):
    def read(w):
        ap = w.autopilots["b1"]
        return {"t": w.clock.now_s(), "n": ap.state.north_m, "e": ap.state.east_m, "v": ap.state.speed_m_s,
                "mode": ap.mode, "armed": ap.armed, "texts": list(ap.statustexts)}
    return bw.call(read)


def _rig(tmp_path, flavour):
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, 151.30, -33.83, flavour=flavour, gps_lock_s=1.0)],
                      speedup=SPEEDUP)
    script = tmp_path / "mavsdk_client.py"
    script.write_text(CLIENT)
    with BackgroundWorld(cfg) as bw:
        c = Client(script, bw.autopilot_port("b1"))
        try:
            yield bw, c
        finally:
            c.kill()


@pytest.fixture
def px4(tmp_path):
    yield from _rig(tmp_path, "px4")


@pytest.fixture
def ardupilot(tmp_path):
    yield from _rig(tmp_path, "ardupilot")


def test_mavsdk_against_ardupilot_reverses_on_a_southward_velocity(ardupilot):
    """DESIGN sec. 7: MAVSDK's offboard uses yaw (mask 0x9C7); ArduPilot then reads vx < 0 as reverse.
    The mock copies it: offboard.start() -> GUIDED, and (-2, 0) with yaw 0 drives backwards, facing north."""
    bw, c = ardupilot
    c.expect("position")
    c.do("arm")
    c.do("back")
    s0 = _true(bw)
    assert s0["mode"] == "GUIDED"
    s1 = _wait(lambda: (lambda s: s if s["t"] - s0["t"] > 3.0 else None)(_true(bw)), 20, "3 s simulated")
    assert s1["v"] < 0 and s1["n"] < s0["n"] - 1.0
    heading = bw.call(lambda w: w.autopilots["b1"].state.heading_rad)
    assert abs(heading) < 1e-6
    c.do("stop")
    assert _true(bw)["mode"] == "HOLD"


def test_mavsdk_offboard_moves_the_boat_then_stop_holds_then_loss_goes_to_posctl(px4):
    bw, c = px4
    assert c.expect("autopilot")["sysid"] == 1
    pos = c.expect("position")
    assert pos["lat"] == pytest.approx(-33.83, abs=1e-5) and pos["lon"] == pytest.approx(151.30, abs=1e-5)
    c.do("arm")
    assert _true(bw)["armed"]
    c.do("go")
    s0 = _wait(lambda: (lambda s: s if s["mode"] == "OFFBOARD" else None)(_true(bw)), 10, "OFFBOARD")
    s1 = _wait(lambda: (lambda s: s if s["t"] - s0["t"] > 6.0 else None)(_true(bw)), 20, "6 s simulated")
    moved_n, moved_e = s1["n"] - s0["n"], s1["e"] - s0["e"]
    print(f"OFFBOARD 2 m/s north: moved {moved_n:.2f} m north, {moved_e:.2f} m east in {s1['t'] - s0['t']:.2f} s")
    assert s1["mode"] == "OFFBOARD"
    assert moved_n > 6.0 and abs(moved_e) < 0.05 * moved_n
    assert s1["v"] == pytest.approx(2.0, abs=0.01)

    c.do("stop")
    s2 = _true(bw)
    assert s2["mode"] == "HOLD"
    _wait(lambda: abs(_true(bw)["v"]) < 1e-6, 20, "the boat to stop in Hold")

    c.do("go")
    _wait(lambda: _true(bw)["mode"] == "OFFBOARD", 10, "OFFBOARD again")
    c.kill()
    t_kill = _true(bw)["t"]
    s3 = _wait(lambda: (lambda s: s if s["mode"] == "POSCTL" else None)(_true(bw)), 20,
               "POSCTL after the client died")
    # the exact 1 s loss timeout is checked sans-IO (test_mock_autopilot); here: the failsafe comes, and
    # soon, to POSCTL still armed (as the real PX4 SITL does, DESIGN sec. 7)
    assert s3["t"] - t_kill < 3.0, f"POSCTL {s3['t'] - t_kill:.2f} s after the kill (loss timeout 1 s)"
    assert s3["armed"] and "Failsafe activated" in s3["texts"]


def test_mavsdk_offboard_refused_without_setpoint_stream(px4):
    """PX4: OFFBOARD without a live setpoint stream is refused; MAVSDK reports the failure."""
    bw, c = px4
    c.expect("position")
    c.do("arm")
    # a raw DO_SET_MODE OFFBOARD before any setpoint, sent as MAVSDK would (NaN unused params)
    from sitl_mock.mav import Codec, mavlink2 as ml
    import socket
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.5)
    try:
        codec = Codec(254, 190)
        port = bw.autopilot_port("b1")
        sock.sendto(codec.encode(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, *[math.nan] * 4)),
                    ("127.0.0.1", port))
        ack = None
        t_end = time.monotonic() + 10
        while ack is None and time.monotonic() < t_end:
            try:
                data, _ = sock.recvfrom(4096)
            except socket.timeout:
                continue
            for m in codec.decode(data):
                if m.get_type() == "COMMAND_ACK" and m.command == 176:
                    ack = m
        assert ack is not None and ack.result == ml.MAV_RESULT_TEMPORARILY_REJECTED
        assert ack.target_system == 254 and ack.target_component == 190
    finally:
        sock.close()
    assert _true(bw)["mode"] == "HOLD"
