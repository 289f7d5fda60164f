"""The daemon checks the autopilot's fence at start (mock world over loopback, a real daemon
process): with [fence] require = true it does not engage until the autopilot holds the site's
fence; once the fence is uploaded (on a ground-station endpoint, the daemon still running) it
reads it again, engages, and says so. Without require it only reports."""

from __future__ import annotations

import asyncio
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np

from mav_bridge.cmd_fence import fence_session
from mav_bridge.config import load_team
from mav_bridge.fence import site_fence
from sitl_mock.harness import BackgroundWorld
from sitl_mock.world import BoatSpec, WorldConfig

ROOT = pathlib.Path(__file__).resolve().parent.parent
SITE = ROOT / "configs" / "sydney-heads"
SPEEDUP = 8.0


def _team_file(tmp_path, port: int, require: bool | None):
    text = (SITE / "team.toml").read_text()
    head = text[: text.index("[[boat]]")].replace('engage = "manual"', 'engage = "auto"')
    (tmp_path / "site.geojson").write_text((SITE / "site.geojson").read_text())
    path = tmp_path / "team.toml"
    path.write_text(head + f'[[boat]]\nid = "b1"\nsysid = 1\nautopilot = "udpout:127.0.0.1:{port}"\n'
                    f'team_link = "udpout:127.0.0.1:9"\n\n'
                    + ("" if require is None else f'[fence]\nrequire = {"true" if require else "false"}\n'))
    return path


def _run(tmp_path, require: bool, upload_after_s: float | None):
    # the boat starts 30 m into the water from the middle of S: on S it would be outside the fence,
    # and the autopilot would refuse to arm ("PreArm: vehicle outside fence"), as ArduPilot does
    site = load_team(SITE).site
    p = site.boundary.point_at(site.length_m / 2)
    c = np.asarray(site.region.polygon.centroid.coords[0])
    lon, lat = (float(v) for v in site.to_lonlat(*(p + 30.0 * (c - p) / np.hypot(*(c - p)))))
    bw = BackgroundWorld(WorldConfig(boats=[BoatSpec("b1", 1, 0, lon, lat, gps_lock_s=0.0)], speedup=SPEEDUP,
                                     gcs_tcp_base=0, exit_when_done=False)).start()
    log = tmp_path / "daemon.log"
    proc = None
    try:
        path = _team_file(tmp_path, bw.call(lambda w: w.autopilot_port("b1")), require)
        with open(log, "w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "mav_bridge", "daemon", str(path), "--boat", "b1",
                                     "--clock-scale", str(SPEEDUP)], stdout=subprocess.DEVNULL, stderr=err,
                                    env=dict(os.environ, PYTHONUNBUFFERED="1"))
        seen = []

        def armed_guided():
            return bw.call(lambda w: (w.autopilots["b1"].armed, w.autopilots["b1"].mode))

        t0 = bw.call(lambda w: w.clock.now_s())
        end_wall = time.monotonic() + 90
        uploaded = False
        while time.monotonic() < end_wall:
            now = bw.call(lambda w: w.clock.now_s()) - t0
            seen.append((now, armed_guided()))
            # upload once the daemon has checked the fence it found (its start-up, which computes the
            # law's gains, can outlast 15 simulated s at 8x on a busy machine)
            if (upload_after_s is not None and not uploaded and now >= upload_after_s
                    and "event=fence" in log.read_text()):
                team = load_team(path)
                fence = site_fence(team.site, team.fence.margin_m, team.fence.max_vertices)
                gcs = bw.call(lambda w: w.gcs_ports("b1"))[0]
                rep = asyncio.run(asyncio.wait_for(fence_session("upload", team, team.boat("b1"), fence, "hold",
                                                                 f"tcp:127.0.0.1:{gcs}", 10.0), 60))
                assert rep["differences"] == [] and "error" not in rep, rep
                uploaded, upload_after_s = True, now
            if (upload_after_s is None or uploaded) and now > (upload_after_s or 0) + 40:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        return seen, log.read_text()
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        bw.stop()


def test_require_blocks_engagement_until_the_fence_matches(tmp_path):
    seen, text = _run(tmp_path, require=True, upload_after_s=15.0)
    before = [ag for t, ag in seen if t < 15.0]
    after = [ag for t, ag in seen if t > 15.0 + 25.0]
    assert before and not any(armed for armed, _ in before), "engaged without a matching fence"
    assert after and all(armed for armed, _ in after), f"never engaged after the upload: {seen[-5:]}"
    assert "event=fence" in text and "fence differs from the site" in text
    assert "not engaging" in text and "fence matches the site" in text


def test_without_a_fence_table_the_default_fence_is_checked_reported_and_the_boat_engages(tmp_path):
    """No [fence] table: the daemon still reads the fence back (against the defaults) and says it
    differs, as a notice (level INFO, not a warning), and engages as usual."""
    seen, text = _run(tmp_path, require=None, upload_after_s=None)
    assert any(armed for _, (armed, _) in seen)
    [line] = [ln for ln in text.splitlines() if "event=fence" in ln]
    assert "level=INFO" in line and "fence differs from the site" in line and "not engaging" not in text
