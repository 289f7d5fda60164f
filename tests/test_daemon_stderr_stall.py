"""A stderr nobody reads does not stall the setpoint stream (the daemon logs through a queue).

One real ``python -m mav_bridge daemon`` process at DEBUG, its stderr a pipe this test does not
read, shrunk to one page so it fills within a second; the fake autopilot (tests/daemon_fake.py,
loopback, a free port) sends STATUSTEXT at 50 Hz, which the daemon logs line by line. Once the
pipe is full (the log writer is blocked in write), the setpoint stream at the autopilot must go on:
setpoints keep arriving, no gap beyond the tolerance, the autopilot stays in GUIDED. Then SIGTERM;
reading the pipe at last lets the daemon write what it queued and exit 0 with its event=exit
line. Assertions are on outcomes with generous bounds, never on exact timings.
"""

from __future__ import annotations

import asyncio
import fcntl
import os
import pathlib
import shutil
import signal
import struct
import subprocess
import sys
import termios

import pytest

from daemon_fake import Capture, FakeAutopilot
from mav_bridge.config import load_team

ROOT = pathlib.Path(__file__).resolve().parent.parent
SITE = ROOT / "configs" / "sydney-heads"
F_SETPIPE_SZ, F_GETPIPE_SZ = 1031, 1032         # Linux fcntl commands (not in the fcntl module of 3.11)
PIPE_BYTES = 4096                               # one page: the smallest pipe Linux makes
LINE_MAX = 600                                  # a log line is shorter than this (bytes)
#: the team file's setpoint_gap_tolerance_s for this run: generous, a busy 2-core machine can stall
#: a process for a few periods; a stalled loop stops the stream for good
GAP_TOLERANCE_S = 1.5
WINDOW_S = 4.0                                  # how long the stream is watched with stderr full
CHATTER_HZ = 50.0                               # STATUSTEXT from the autopilot, one log line each

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pipe size control is Linux only")


def _team_file(folder: pathlib.Path, ap_port: int, hub_port: int) -> pathlib.Path:
    """sydney-heads, engage auto, boat b1 on the given loopback ports."""
    folder.mkdir()
    shutil.copy(SITE / "site.geojson", folder / "site.geojson")
    text = (SITE / "team.toml").read_text()
    text = text.replace('engage = "manual"', f'engage = "auto"\nsetpoint_gap_tolerance_s = {GAP_TOLERANCE_S}', 1)
    text = text.replace('autopilot = "udpout:127.0.0.1:14561"', f'autopilot = "udpout:127.0.0.1:{ap_port}"', 1)
    text = text.replace('team_link = "udpout:127.0.0.1:14661"', f'team_link = "udpout:127.0.0.1:{hub_port}"', 1)
    (folder / "team.toml").write_text(text)
    return folder / "team.toml"


def _queued_bytes(fd: int) -> int:
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


async def _until(cond, timeout_s: float) -> bool:
    for _ in range(int(timeout_s / 0.05)):
        if cond():
            return True
        await asyncio.sleep(0.05)
    return bool(cond())


def _max_gap_s(times) -> float:
    return max((b - a for a, b in zip(times, times[1:])), default=float("inf"))


def test_a_stalled_stderr_does_not_stall_the_setpoint_stream(tmp_path):
    team = load_team(SITE)
    lon, lat = (float(v) for v in team.site.static_barrier_lonlat(1)[0])

    async def body():
        ap = FakeAutopilot(team.boats[0].sysid, lon, lat, scale=1.0)
        hub = Capture()
        proc = None
        chatter = None
        try:
            path = _team_file(tmp_path / "site", await ap.start(), await hub.start())
            proc = subprocess.Popen([sys.executable, "-m", "mav_bridge", "daemon", str(path), "--boat", "b1",
                                     "--log-level", "DEBUG"], cwd=ROOT, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE)
            fd = proc.stderr.fileno()
            fcntl.fcntl(fd, F_SETPIPE_SZ, PIPE_BYTES)
            size = fcntl.fcntl(fd, F_GETPIPE_SZ)

            async def chat():
                n = 0
                while True:
                    n += 1
                    ap.send(ap.mav.statustext_encode(6, f"chatty autopilot line {n}".encode()))
                    await asyncio.sleep(1.0 / CHATTER_HZ)
            chatter = asyncio.ensure_future(chat())

            assert await _until(lambda: ap.armed and ap.guided and len(ap.setpoints) >= 10, 60.0), \
                f"the daemon did not engage (armed {ap.armed}, guided {ap.guided}, {len(ap.setpoints)} setpoints)"
            assert await _until(lambda: _queued_bytes(fd) > size - LINE_MAX, 30.0), \
                f"stderr did not fill ({_queued_bytes(fd)} of {size} bytes)"
            # stderr is full and nobody reads it: the daemon's log writer is blocked from here on
            n0 = len(ap.setpoints)
            t0 = ap.now()
            await asyncio.sleep(WINDOW_S)
            t1 = ap.now()
            assert _queued_bytes(fd) > size - LINE_MAX and proc.poll() is None
            during = [t for t, _ in ap.setpoints[max(n0 - 1, 0):] if t <= t1]   # from the last one before
            received = len([t for t in during if t >= t0])
            print(f"with stderr full ({_queued_bytes(fd)} of {size} bytes): {received} setpoints in "
                  f"{t1 - t0:.1f} s, longest gap {_max_gap_s(during):.2f} s (tolerance {GAP_TOLERANCE_S} s)")
            assert received >= 0.5 * (t1 - t0) * 10.0          # 10 Hz; half of it on a busy machine
            assert _max_gap_s(during) <= GAP_TOLERANCE_S
            assert ap.armed and ap.guided
            chatter.cancel()
            proc.send_signal(signal.SIGTERM)
            # reading stderr at last lets the daemon write what it queued, then exit
            _, err = await asyncio.get_running_loop().run_in_executor(None, lambda: proc.communicate(timeout=60))
            lines = err.decode(errors="replace").splitlines()
            assert proc.returncode == 0
            assert "event=exit" in lines[-1] and "setpoint_gaps_over_tolerance=0 " in lines[-1], lines[-1]
        finally:
            if chatter is not None:
                chatter.cancel()
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=30)
            ap.close()
            hub.close()

    asyncio.run(asyncio.wait_for(body(), timeout=240))
