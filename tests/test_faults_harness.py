"""The fault campaign checks its own harness (issue 9): a cell the host could not keep up with is
discarded and run again at half the speed-up; the report says so and keeps the discarded result.

On a slowed host the mock read its sockets seconds late and its boats weaved across S (measured:
at 16x a baseline run handled setpoints 43 s late and went unsafe; at 8x the same cell was safe).
These tests drive the retry with fake cell runs, so they need no host to be slow.
"""

from pathlib import Path

import pytest

from lab import cmd_faults
from lab.cmd_faults import harness_ok


def _row(folder, speedup, growth_s, *, safe=True, miss=61.0):
    h = {"speedup": speedup, "clock_lag_s": 0.0, "step_max_s": 0.1, "setpoint_delay_growth_s": growth_s}
    return {"cell": "baseline (no fault)", "kind": "baseline", "outcome": "escaped", "miss_m": miss,
            "certificate_m": 62.2, "safe": safe, "checks": {"boats_in_water": safe}, "detail": {},
            "setpoints_sent": 100, "missed_periods": 0, "autopilot_gaps_over_tolerance": 0, "late_ticks": 0,
            "radio_packets_lost": 0, "unhandled_exceptions": 0, "loss": 0.0, "latency_s": 0.0,
            "predict_input_age": True, "eps_m": 20.0, "speedup": speedup, "harness": h,
            "harness_ok": harness_ok(h), "folder": folder}


@pytest.mark.parametrize("growth_s, lag_s, ok", [(0.0, 0.0, True), (0.25, 1.0, True), (0.26, 0.0, False),
                                                  (0.1, 1.5, False)])
def test_harness_ok_limits(growth_s, lag_s, ok):
    assert harness_ok({"setpoint_delay_growth_s": growth_s, "clock_lag_s": lag_s}) is ok


def test_overloaded_cell_is_rerun_slower_and_the_discarded_run_is_kept(tmp_path, monkeypatch):
    calls = []
    growth = {16.0: 43.5, 8.0: 0.9, 4.0: 0.1}

    def fake_run_cell(cell, team_cfg, base, out, speedup, seed, t_max_s, runner=None):
        calls.append(speedup)
        (out / "baseline-no-fault").mkdir(exist_ok=True)
        (out / "baseline-no-fault" / "mock.log").write_text(f"run at {speedup}\n")
        return _row("baseline-no-fault", speedup, growth[speedup], safe=speedup < 8, miss=100 + speedup)

    monkeypatch.setattr(cmd_faults, "_run_cell", fake_run_cell)
    said = []
    row = cmd_faults._run_cell_kept_up(None, None, {}, tmp_path, 16.0, 1, 200.0, said.append)
    assert calls == [16.0, 8.0, 4.0]
    assert row["speedup"] == 4.0 and row["harness_ok"]
    assert [d["speedup"] for d in row["overloaded_runs"]] == [16.0, 8.0]
    assert [d["safe"] for d in row["overloaded_runs"]] == [False, False]
    # every run's logs are on disk, each in its own folder
    assert (tmp_path / "baseline-no-fault-overloaded-16x" / "mock.log").read_text() == "run at 16.0\n"
    assert (tmp_path / "baseline-no-fault-overloaded-8x" / "mock.log").read_text() == "run at 8.0\n"
    assert (tmp_path / "baseline-no-fault" / "mock.log").read_text() == "run at 4.0\n"
    assert any("did not keep up at 16x" in s and "43.50 s late" in s and "UNSAFE" in s for s in said)
    # the report shows the speed-up each result was measured at and what was discarded
    summary = {"site": "t", "boats": 3, "seed": 1, "speedup": 16.0, "mate_timeout_s": 3.0, "command": "x",
               "cells": [row]}
    cmd_faults.write_report(tmp_path, summary)
    md = (tmp_path / "faults.md").read_text()
    assert "| 4x (0.10); 16x discarded (43.50 s late: miss 116.0 m, UNSAFE); 8x discarded" in md
    assert "The host did not keep up with the speed-up in 1 cell(s)" in md


def test_a_cell_still_overloaded_at_1x_is_reported_not_valid(tmp_path, monkeypatch):
    monkeypatch.setattr(cmd_faults, "_run_cell",
                        lambda cell, team_cfg, base, out, speedup, seed, t_max_s, runner=None: _row("c", speedup, 2.0))
    (tmp_path / "c").mkdir()
    row = cmd_faults._run_cell_kept_up(None, None, {}, tmp_path, 2.0, 1, 200.0, lambda s: None)
    assert row["speedup"] == 1.0 and not row["harness_ok"]
    summary = {"site": "t", "boats": 3, "seed": 1, "speedup": 2.0, "mate_timeout_s": 3.0, "command": "x",
               "cells": [row]}
    cmd_faults.write_report(Path(tmp_path), summary)
    md = (tmp_path / "faults.md").read_text()
    assert "HOST TOO SLOW: not valid" in md and "NOT VALID, the host was too slow even at 1x" in md


def test_killed_boat_rest_allows_the_loiter_return_and_catches_a_boat_that_keeps_going():
    """killed_boat_rest (the killed-daemon check): ArduPilot loiters at its stopping point after the
    guided timeout, so a boat brakes, overshoots and comes back (SITL and the mock both do). It is at
    rest from its last sample faster than 0.5 m/s; one that is still moving at the end is not; the
    run-on is the farthest from where it was at the timeout (3 s after the kill)."""
    from mav_bridge.config import load_team

    site = load_team(Path(__file__).resolve().parent.parent / "configs" / "sydney-heads").site
    lon0, lat0 = (float(v) for v in site.lonlat_at(900.0))
    east_deg = 1.0 / 92_500.0            # about 1 m of longitude at -33.8 deg

    def trace(speeds):
        x, out = 0.0, []
        for i, v in enumerate(speeds):
            x += v * 1.0
            out.append({"t_s": 100.0 + i, "boats": {"b3": [lon0 + x * east_deg, lat0, 0.0, v, "GUIDED", True]}})
        return out

    # 8 m/s for the 3 s timeout, braking at 1 m/s^2, 2 s at rest, a 5 s return at -1 m/s, then at rest
    speeds = [8.0] * 4 + [8.0 - k for k in range(1, 9)] + [0.0] * 2 + [-1.0] * 5 + [0.0] * 10
    rest = cmd_faults.killed_boat_rest(trace(speeds), "b3", 100.0, site)
    assert rest["killed_boat_at_rest_after_s"] == pytest.approx(18.0)
    assert rest["killed_boat_run_on_m"] == pytest.approx(7.0 + 6 + 5 + 4 + 3 + 2 + 1, abs=0.5)   # braking, before the return
    moving = cmd_faults.killed_boat_rest(trace([8.0] * 30), "b3", 100.0, site)
    assert moving["killed_boat_at_rest_after_s"] is None
    assert cmd_faults.killed_boat_rest([], "b3", 100.0, site)["killed_boat_at_rest_after_s"] is None
