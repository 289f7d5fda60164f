"""The fence commands against the mock autopilot over loopback: upload, read back, compare, for
both flavours, on the boat's own UDP link and on a ground-station TCP endpoint; `fence check`
exits 1 with what differs after the fence changed, 3 when nobody answers."""

from __future__ import annotations

import asyncio
import pathlib
import subprocess
import sys

import pytest

from mav_bridge.config import load_team
from mav_bridge.cmd_fence import fence_session
from mav_bridge.fence import CMD_INCLUSION, fence_parameters, site_fence
from mav_bridge.mission import MISSION_TYPES
from sitl_mock.harness import BackgroundWorld
from sitl_mock.world import BoatSpec, WorldConfig

ROOT = pathlib.Path(__file__).resolve().parent.parent
SITE = ROOT / "configs" / "sydney-heads"
FENCE = MISSION_TYPES["fence"]


def _team_file(tmp_path, port: int, flavour: str, *, fence: str = "[fence]\nmargin_m = 0.5\n"):
    """The default site with one boat b1 whose autopilot is the mock's port."""
    text = (SITE / "team.toml").read_text()
    head = text[: text.index("[[boat]]")]
    (tmp_path / "site.geojson").write_text((SITE / "site.geojson").read_text())
    path = tmp_path / "team.toml"
    path.write_text(head + f'[[boat]]\nid = "b1"\nsysid = 1\nautopilot = "udpout:127.0.0.1:{port}"\n'
                    f'team_link = "udpout:127.0.0.1:9"\nflavour = "{flavour}"\n\n' + fence)
    return path


def _world(flavour: str, lon: float, lat: float) -> BackgroundWorld:
    cfg = WorldConfig(boats=[BoatSpec("b1", 1, 0, lon, lat, flavour=flavour, gps_lock_s=0.0)], speedup=1.0,
                      gcs_tcp_base=0, exit_when_done=False)
    return BackgroundWorld(cfg).start()


def _start_lonlat():
    team = load_team(SITE)
    return tuple(float(v) for v in team.site.static_barrier_lonlat(1)[0])


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_upload_then_check_round_trip_through_the_mock(tmp_path, flavour):
    lon, lat = _start_lonlat()
    bw = _world(flavour, lon, lat)
    try:
        port = bw.call(lambda w: w.autopilot_port("b1"))
        team = load_team(_team_file(tmp_path, port, flavour))
        fence = site_fence(team.site, team.fence.margin_m, team.fence.max_vertices)
        boat = team.boat("b1")
        up = asyncio.run(asyncio.wait_for(fence_session("upload", team, boat, fence, "hold", boat.autopilot, 10.0),
                                          60))
        assert "error" not in up, up.get("error")
        assert up["differences"] == []
        stored = bw.call(lambda w: list(w.autopilots["b1"].mission.items(FENCE)))
        assert len(stored) == fence.n_vertices
        assert all(int(it.command) == CMD_INCLUSION for it in stored[: fence.polygons[0].n])
        params = bw.call(lambda w: dict(w.autopilots["b1"].params))
        for name, value, _ in fence_parameters(flavour, "hold"):
            assert params[name] == pytest.approx(value), name
        # the same fence read back on a ground-station TCP endpoint, while the UDP link stays
        gcs = bw.call(lambda w: w.gcs_ports("b1"))[0]
        check = asyncio.run(asyncio.wait_for(
            fence_session("check", team, boat, fence, "hold", f"tcp:127.0.0.1:{gcs}", 10.0), 60))
        assert "error" not in check, check.get("error")
        assert check["differences"] == []
    finally:
        bw.stop()


def test_check_exits_1_naming_the_difference_and_3_without_an_autopilot(tmp_path):
    lon, lat = _start_lonlat()
    bw = _world("ardupilot", lon, lat)
    try:
        port = bw.call(lambda w: w.autopilot_port("b1"))
        path = _team_file(tmp_path, port, "ardupilot")
        cmd = [sys.executable, "-m", "mav_bridge", "fence"]
        up = subprocess.run(cmd + ["upload", str(path), "--boat", "b1"], capture_output=True, text=True, timeout=90)
        assert up.returncode == 0, up.stdout + up.stderr
        assert "matches the site's fence" in up.stdout
        ok = subprocess.run(cmd + ["check", str(path), "--boat", "b1"], capture_output=True, text=True, timeout=90)
        assert ok.returncode == 0, ok.stdout + ok.stderr
        # a wider margin is another fence: the autopilot's no longer matches
        wider = _team_file(tmp_path, port, "ardupilot", fence="[fence]\nmargin_m = 0.9\n")
        bad = subprocess.run(cmd + ["check", str(wider), "--boat", "b1"], capture_output=True, text=True,
                             timeout=90)
        assert bad.returncode == 1, bad.stdout + bad.stderr
        assert "DIFFERS" in bad.stdout and "m off" in bad.stdout
    finally:
        bw.stop()
    gone = subprocess.run(cmd + ["check", str(path), "--boat", "b1", "--timeout", "1"], capture_output=True,
                          text=True, timeout=60)
    assert gone.returncode == 3 and "no HEARTBEAT" in gone.stderr and len(gone.stderr.strip().splitlines()) == 1


def test_fence_parameters_come_from_the_team_files_one_table(tmp_path):
    """Issue 18: the parameters the tools set come from one table. `fence upload` sets the FENCE_*
    entries of [autopilot_params] with the fence (here FENCE_RADIUS, which [fence] has no key for),
    `fence check` then reads them back as part of the fence; a FENCE_ACTION that contradicts
    [fence] action is refused by the loader naming the key, exit 2; the SITL backend leaves
    FENCE_* to the fence command (an enabled fence without its polygon stops a SITL arming)."""
    from lab.sitl import autopilot_params

    lon, lat = _start_lonlat()
    bw = _world("ardupilot", lon, lat)
    try:
        port = bw.call(lambda w: w.autopilot_port("b1"))
        table = "[autopilot_params]\nWP_SPEED = 8.0\nFENCE_RADIUS = 750.0\n\n"
        path = _team_file(tmp_path, port, "ardupilot", fence=table + "[fence]\nmargin_m = 0.5\n")
        team = load_team(path)
        assert ("FENCE_RADIUS", 750.0, False) in fence_parameters("ardupilot", "hold", team.autopilot_params)
        assert all(not n.startswith("FENCE_") for n in autopilot_params(team)) and "WP_SPEED" in autopilot_params(team)
        cmd = [sys.executable, "-m", "mav_bridge", "fence"]
        up = subprocess.run(cmd + ["upload", str(path), "--boat", "b1"], capture_output=True, text=True, timeout=90)
        assert up.returncode == 0, up.stdout + up.stderr
        params = bw.call(lambda w: dict(w.autopilots["b1"].params))
        assert params["FENCE_RADIUS"] == pytest.approx(750.0) and params["FENCE_ENABLE"] == 1
        # the autopilot's radius changed behind our back: the check names it
        bw.call(lambda w: w.autopilots["b1"].params.__setitem__("FENCE_RADIUS", 300.0))
        bad = subprocess.run(cmd + ["check", str(path), "--boat", "b1"], capture_output=True, text=True, timeout=90)
        assert bad.returncode == 1 and "FENCE_RADIUS is 300, want 750" in bad.stdout, bad.stdout + bad.stderr
    finally:
        bw.stop()
    clash = _team_file(tmp_path, 7, "ardupilot", fence="[autopilot_params]\nFENCE_ACTION = 1\n\n[fence]\naction = \"hold\"\n")
    run = subprocess.run([sys.executable, "-m", "mav_bridge", "fence", "check", str(clash), "--boat", "b1"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    assert "autopilot_params.FENCE_ACTION" in run.stderr and "[fence] action" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
