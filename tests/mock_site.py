"""Shared fixtures of the mock tests: the 200 m x 150 m test patch of sea, and a copy of the demo
test site's team file on free loopback ports."""

import re
import shutil
from pathlib import Path

import numpy as np

from guidance.geometry import Boundary, Region
from lab.procs import free_udp_ports
from sitl_mock.dynamics import LocalTangentFrame

DEMO = Path(__file__).resolve().parent / "data" / "demo-site"
FRAME = LocalTangentFrame(-33.85, 151.30)          # x east, y north (metres)
S = Boundary([[0.0, 0.0], [200.0, 0.0]])
R = Region([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]], [[0.0, 0.0], [200.0, 0.0]])
MMSI = 503000001


def to_local(lon, lat):
    lon, lat = np.broadcast_arrays(np.asarray(lon, float), np.asarray(lat, float))
    ne = [FRAME.to_ne(la, lo) for la, lo in zip(lat.ravel(), lon.ravel())]
    return (np.array([p[1] for p in ne]).reshape(lat.shape), np.array([p[0] for p in ne]).reshape(lat.shape))


def to_lonlat(x, y):
    lat, lon = FRAME.to_latlon(float(y), float(x))
    return lon, lat


def demo_team_on_free_ports(folder: Path):
    """The demo test site copied into ``folder`` with every udpout port replaced by a free one.

    Returns (team.toml path, the new ports in file order)."""
    shutil.copy(DEMO / "site.geojson", folder / "site.geojson")
    text = (DEMO / "team.toml").read_text()
    old = re.findall(r'"udpout:127\.0\.0\.1:(\d+)"', text)
    for o, p in zip(old, free_udp_ports(len(old))):
        text = text.replace(f"127.0.0.1:{o}\"", f"127.0.0.1:{p}\"")
    path = folder / "team.toml"
    path.write_text(text)
    return path, [int(p) for p in re.findall(r'"udpout:127\.0\.0\.1:(\d+)"', text)]
