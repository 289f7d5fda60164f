"""The demo re-runs a run the host could not keep up with at half the speed-up (as the fault campaign
does): an overloaded mock hands the autopilots setpoints seconds old, which measures the host, not
the law; the discarded run stays on disk and the summary's notes say so."""

from pathlib import Path

from lab.cmd_demo import _run_kept_up
from lab.loopback import RunSpec


class _Status:
    def __init__(self):
        self.lines = []

    def line(self, text):
        self.lines.append(text)


def _runner(harnesses):
    calls = []

    def run(spec, team_cfg, base, speedup, t_max_s, status):
        calls.append(speedup)
        spec.folder.mkdir(parents=True, exist_ok=True)
        (spec.folder / "results.json").write_text("{}")
        return {"results": {"harness": harnesses[len(calls) - 1]}, "speedup": speedup}

    return run, calls


def test_an_overloaded_run_is_run_again_slower_and_the_discarded_one_kept(tmp_path: Path):
    bad = {"setpoint_delay_growth_s": 15.9, "clock_lag_s": 11.8}
    good = {"setpoint_delay_growth_s": 0.1, "clock_lag_s": 0.0}
    run, calls = _runner([bad, bad, good])
    status = _Status()
    raw, notes = _run_kept_up(run, RunSpec("greedy", "certified", tmp_path / "greedy-certified"), None, {},
                              8.0, 100.0, status, mock=True)
    assert calls == [8.0, 4.0, 2.0]
    assert raw["speedup"] == 2.0
    assert (tmp_path / "greedy-certified-overloaded-8x" / "results.json").exists()
    assert (tmp_path / "greedy-certified-overloaded-4x" / "results.json").exists()
    assert len(notes) == 2 and "did not keep up at 8x" in notes[0] and "run again at 2x" in notes[1]
    assert status.lines == [f"usv-intercept demo: {n}" for n in notes]


def test_a_run_at_1x_or_on_sitl_is_kept_whatever_its_harness(tmp_path: Path):
    bad = {"setpoint_delay_growth_s": 15.9, "clock_lag_s": 11.8}
    for speedup, mock in ((1.0, True), (4.0, False)):
        run, calls = _runner([bad])
        raw, notes = _run_kept_up(run, RunSpec("slide", "paper", tmp_path / f"slide-paper-{speedup:g}"), None,
                                  {}, speedup, 100.0, _Status(), mock=mock)
        assert calls == [speedup] and notes == []


def test_the_report_names_the_backend_that_ran():
    from lab.report import summary_md
    from mav_bridge.config import load_team

    team = load_team("sydney-heads")
    mock = summary_md(team, "sydney-heads", 4.0, 10.0, [])
    sitl = summary_md(team, "sydney-heads-sitl", 1.0, 10.0, [], backend="sitl")
    assert "Mock and daemons ran at 4x" in mock and "measured by the mock" in mock
    assert "ArduPilot SITL autopilots" in sitl and "SIM_STATE" in sitl and "Mock and daemons" not in sitl
