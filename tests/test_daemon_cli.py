"""`usv-intercept daemon`: errors are found before any socket opens, one line, exit 2."""

import pathlib
import subprocess
import sys

from mav_bridge.cli import main

TEAM = pathlib.Path(__file__).resolve().parent.parent / "configs" / "sydney-heads" / "team.toml"


def test_unknown_boat_is_one_line_exit_2(capsys):
    assert main(["daemon", str(TEAM), "--boat", "zz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--boat 'zz'" in err[0] and "b1, b2, b3, b4, b5" in err[0]


def test_bad_clock_scale_and_missing_team_file(capsys, tmp_path):
    assert main(["daemon", str(TEAM), "--boat", "b1", "--clock-scale", "0"]) == 2
    assert "--clock-scale" in capsys.readouterr().err
    assert main(["daemon", str(tmp_path / "nope.toml"), "--boat", "b1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.toml" in err[0]


def test_python_m_mav_bridge_daemon_help():
    out = subprocess.run([sys.executable, "-m", "mav_bridge", "daemon", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0
    for flag in ("--boat", "--dry-run", "--log-level", "--clock-scale"):
        assert flag in out.stdout
